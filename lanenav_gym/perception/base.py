"""The pluggable perception stage of the simulation core.

A perception stage turns the true robot poses into what a controller sees: the three target points
A, B, C in the robot frame (x forward, y left, metres) and whether the left/right lane lines were found.
Preset mode uses :class:`GroundTruthPerception`; vision mode renders camera images and runs the lane
pipeline (``lanenav_gym.perception.vision``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from lanenav_gym.track import Track


@dataclass
class PerceptionResult:
    """Output of a perception stage for a batch of N robots.

    Attributes:
        targets: (N, K, 2) target points in the robot frame [m] (K = number of look-ahead distances).
        left_seen: (N,) bool, the left line of the ego lane was found.
        right_seen: (N,) bool, the right line of the ego lane was found.
        image: (N, H, W, 3) uint8 camera frames when the stage renders them, else None.
        extras: free-form per-stage diagnostics (e.g. masks, fitted polynomials) for rendering.
    """

    targets: NDArray[np.float64]
    left_seen: NDArray[np.bool_]
    right_seen: NDArray[np.bool_]
    image: NDArray[np.uint8] | None = None
    extras: dict | None = None


@runtime_checkable
class PerceptionStage(Protocol):
    """What the simulation core needs from a perception stage."""

    def reset(self, mask: NDArray[np.bool_]) -> None:
        """Forget per-robot state (e.g. temporal filters) of the rows where ``mask`` is True."""

    def observe(
        self,
        track: Track,
        pose: NDArray[np.float64],
        s: NDArray[np.float64],
        rngs: list[np.random.Generator],
    ) -> PerceptionResult:
        """Perceive from world poses (M, 3) = (x, y, phi) at stations s (M,), one generator per pose.

        The core calls it once per control period with every frame captured in the period by every row
        (M may differ from the number of rows; rows in ascending order, each row's captures in time
        order). Stages that model a misaligned camera also accept ``camera_offsets`` (M, 2) = (yaw, pitch)
        [rad]; it is passed only when the sensors make it non-zero. A stage with a ``row_params`` attribute
        (a tuple of dotted parameter names) also gets ``rows`` (M,) (the row of each frame) and ``params``
        (name -> (M,) per-frame values): per-row state such as lane tracking.
        """


class GroundTruthPerception:
    """Preset mode: targets where the true reference line crosses x = d ahead; both lines seen."""

    def __init__(self, distances: tuple[float, ...] = (2.0, 2.5, 3.0)) -> None:
        self.distances = tuple(float(d) for d in distances)

    def reset(self, mask: NDArray[np.bool_]) -> None:  # stateless
        return None

    def observe(self, track, pose, s, rngs) -> PerceptionResult:
        n = pose.shape[0]
        targets = track.lookahead_points(pose, s, self.distances)
        ones = np.ones(n, dtype=bool)
        return PerceptionResult(targets=targets, left_seen=ones, right_seen=ones.copy())
