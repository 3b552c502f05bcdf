"""The feature extractor of image policies (``lanenav train --obs image``): a small CNN for CPU training.

SB3's NatureCNN needs inputs of about 36 x 36 px or more and, at 64 x 128, costs about 10 M multiply-adds
per frame; this one (three convolutions and one linear layer) costs about 1 M at 32 x 64 and keeps the
saved model under 1 MB. torch is imported here: import this module lazily.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class SmallCNN(BaseFeaturesExtractor):
    """(N, C, H, W) images scaled to [0, 1] (SB3 divides uint8 by 255) -> (N, features_dim) features.

    conv 5x5/2 (16) -> conv 3x3/2 (32) -> conv 3x3/2 (32), ReLU after each, flatten, linear, ReLU.
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 128) -> None:
        super().__init__(observation_space, features_dim)
        c = observation_space.shape[0]
        self.cnn = nn.Sequential(
            nn.Conv2d(c, 16, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten())
        with torch.no_grad():
            n = self.cnn(torch.zeros(1, *observation_space.shape)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n, features_dim), nn.ReLU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.linear(self.cnn(observations))
