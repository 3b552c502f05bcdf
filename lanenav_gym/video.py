"""H.264 MP4 writing (plays in browsers): imageio-ffmpeg's bundled ffmpeg, libx264, yuv420p, even size.

Needs the ``video`` extra (``pip install 'lanenav-gym[video]'``); imported lazily, so ``import lanenav_gym``
does not load it.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError

EXTRA_HINT = "pip install 'lanenav-gym[video]'"


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary shipped by imageio-ffmpeg; ConfigError if the extra is missing."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ConfigError(f"writing MP4 videos needs imageio-ffmpeg: {EXTRA_HINT}") from None
    return str(imageio_ffmpeg.get_ffmpeg_exe())


def even_frame(frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 RGB padded by edge replication to even H and W (yuv420p halves the chroma)."""
    f = np.asarray(frame)
    if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
        raise ConfigError(f"video frames must be (H, W, 3) uint8 RGB, got shape {f.shape} dtype {f.dtype}")
    ph, pw = f.shape[0] % 2, f.shape[1] % 2
    if ph or pw:
        f = np.pad(f, ((0, ph), (0, pw), (0, 0)), mode="edge")
    return np.ascontiguousarray(f)


class Mp4Writer:
    """Streams RGB frames into an H.264 (libx264, yuv420p) MP4 at ``fps`` frames per second.

    Args:
        path: output file; its folder is created.
        fps: frame rate [1/s]; use ``1 / dt`` for one frame per control step (the control rate).
        quality: imageio-ffmpeg quality 0-10 (10 best).

    All frames must have the size of the first one (after padding to even size). Use as a context
    manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path, fps: float, quality: float = 6.0) -> None:
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"video fps must be a positive number, got {fps!r}")
        ffmpeg_exe()  # clear error if the extra is missing
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        self.quality = float(quality)
        self.frames = 0
        self._size: tuple[int, int] | None = None
        self._gen: Any = None

    def write(self, frame: NDArray[np.uint8]) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        f = even_frame(frame)
        size = (f.shape[1], f.shape[0])
        if self._gen is None:
            import imageio_ffmpeg

            self._size = size
            self._gen = imageio_ffmpeg.write_frames(
                str(self.path), size, pix_fmt_in="rgb24", pix_fmt_out="yuv420p", fps=self.fps,
                codec="libx264", quality=self.quality, macro_block_size=2, ffmpeg_log_level="error",
                output_params=["-movflags", "+faststart"])
            self._gen.send(None)
        elif size != self._size:
            raise ConfigError(f"video frame size {size} differs from the first frame's {self._size}")
        self._gen.send(f)
        self.frames += 1

    def close(self) -> None:
        """Finish the file (no-op if no frame was written or already closed)."""
        if self._gen is not None:
            self._gen.close()
            self._gen = None

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def probe(path: str | Path) -> str:
    """ffmpeg's description of a media file (the ``Stream #...`` lines of ``ffmpeg -i``)."""
    import subprocess

    res = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True)
    keep = ("Stream #", "Duration")
    return "\n".join(line.strip() for line in res.stderr.splitlines() if any(k in line for k in keep))
