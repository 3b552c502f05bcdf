"""Classical OpenCV lane-line segmentation baseline: white top-hat + threshold.

The thesis argues that such hand-tuned methods fail on curves, dashed lines and glare; the evaluation
(``perception.evaluate``) measures whether this one does. Bright, thin structures (paint) are extracted
with a morphological white top-hat (image minus its opening with a horizontal structuring element wider
than a near lane line), then thresholded at ``max(min_contrast, Otsu)`` below the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.spec import param, validate


@dataclass(frozen=True)
class ClassicalConfig:
    """Attributes: kernel_px: width of the top-hat's horizontal element [px]; min_contrast: lowest
    accepted top-hat response [grey levels]; blur_px: pre-smoothing box size (0 = none)."""

    kernel_px: int = param(31, kind="int", lo=3, hi=201, unit="px")
    min_contrast: int = param(35, kind="int", lo=0, hi=255, unit="grey levels")
    blur_px: int = param(3, kind="int", lo=0, hi=15, unit="px")

    def __post_init__(self) -> None:
        validate(self)
        if not isinstance(self.kernel_px, int) or not 3 <= self.kernel_px <= 201:
            raise ConfigError(f"ClassicalConfig.kernel_px must be an int in [3, 201], got {self.kernel_px!r}")
        if not isinstance(self.min_contrast, int) or not 0 <= self.min_contrast <= 255:
            raise ConfigError(f"ClassicalConfig.min_contrast must be an int in [0, 255], got {self.min_contrast!r}")
        if not isinstance(self.blur_px, int) or not 0 <= self.blur_px <= 15:
            raise ConfigError(f"ClassicalConfig.blur_px must be an int in [0, 15], got {self.blur_px!r}")


class ClassicalSegmenter:
    """``segment(rgb) -> bool mask``; ``ground_rows`` limits detection to rows below the horizon."""

    def __init__(self, config: ClassicalConfig | None = None, ground_row: int = 0) -> None:
        import cv2

        self.config = config if config is not None else ClassicalConfig()
        self.ground_row = int(ground_row)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (self.config.kernel_px, 1))

    def segment(self, rgb: NDArray[np.uint8]) -> NDArray[np.bool_]:
        """(H, W, 3) uint8 RGB -> (H, W) bool lane-line mask."""
        import cv2

        cfg = self.config
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        if cfg.blur_px > 1:
            gray = cv2.blur(gray, (cfg.blur_px, cfg.blur_px))
        r0 = self.ground_row
        th = cv2.morphologyEx(gray[r0:], cv2.MORPH_TOPHAT, self._kernel)
        otsu, _ = cv2.threshold(th, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        thr = max(float(cfg.min_contrast), float(otsu))
        out = np.zeros(gray.shape, bool)
        out[r0:] = th > thr
        return out
