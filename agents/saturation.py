"""The one saturation block shared by all controllers.

``v in [v_min, v_max]`` with ``v_max = max(v_t + v_max_offset, v_min)`` (the thesis: 0.6 <= v <= 1.75 m/s at
v_t = 1.5, 0.6 <= v <= 2.25 m/s at v_t = 2.0) and ``|omega| <= omega_max`` (0.4 rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError


def batch_size_of(obj: Any) -> int | None:
    """N if any dataclass field of ``obj`` is an array (N,) (one value per batch row), else None."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            return int(v.shape[0])
    return None


def _field(name: str, value: Any, *, positive: bool) -> float | NDArray[np.float64]:
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"Saturation.{name} must be a number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"Saturation.{name} must be a number or a 1-D array, got {value!r}") from None
    if arr.ndim > 1:
        raise ConfigError(f"Saturation.{name} must be a scalar or a 1-D array (N,), got shape {arr.shape}")
    if isinstance(value, str):
        raise ConfigError(f"Saturation.{name} must be a number or a 1-D array, got {value!r}")
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(arr) | ((arr <= 0) if positive else np.zeros(arr.shape, bool))
    if np.any(bad):
        allowed = "finite and > 0" if positive else "finite"
        shown = value if arr.ndim == 0 else arr[np.flatnonzero(bad)[0]]
        raise ConfigError(f"Saturation.{name} must be {allowed}, got {shown!r}")
    if arr.ndim == 0:
        return float(arr)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Saturation:
    """Actuator bounds (fields may be arrays (N,) like gains).

    Attributes:
        v_min: lower speed bound [m/s] (0.6).
        v_max_offset: v_max = v_t + v_max_offset [m/s] (0.25), never below v_min.
        omega_max: yaw-rate bound [rad/s] (0.4), > 0.
    """

    v_min: float | NDArray[np.float64] = 0.6
    v_max_offset: float | NDArray[np.float64] = 0.25
    omega_max: float | NDArray[np.float64] = 0.4

    def __post_init__(self) -> None:
        n = None
        for f in fields(self):
            val = _field(f.name, getattr(self, f.name), positive=f.name == "omega_max")
            object.__setattr__(self, f.name, val)
            if isinstance(val, np.ndarray):
                if n is not None and val.shape[0] != n:
                    raise ConfigError(f"Saturation.{f.name} has {val.shape[0]} elements, other fields {n}")
                n = val.shape[0]

    @property
    def batch_size(self) -> int | None:
        """N if any field is an array (N,), else None."""
        return batch_size_of(self)

    def replace(self, **kwargs: Any) -> "Saturation":
        """A copy with some fields changed."""
        names = {f.name for f in fields(self)}
        for k in kwargs:
            if k not in names:
                from agents.base import unknown_parameter

                raise unknown_parameter("saturation field", k, sorted(names))
        return replace(self, **kwargs)

    def v_bounds(self, v_t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(v_lo, v_hi) [m/s] for target speeds ``v_t``."""
        v_t = np.asarray(v_t, dtype=np.float64)
        lo = np.broadcast_to(np.asarray(self.v_min, dtype=np.float64), np.broadcast(v_t, self.v_min).shape)
        hi = np.maximum(v_t + self.v_max_offset, self.v_min)
        return lo, hi

    def clip_v(self, v: ArrayLike, v_t: ArrayLike) -> NDArray[np.float64]:
        """Clip speeds to [v_min, v_max(v_t)]."""
        lo, hi = self.v_bounds(v_t)
        return np.minimum(np.maximum(v, lo), hi)

    def clip_omega(self, omega: ArrayLike) -> NDArray[np.float64]:
        """Clip yaw rates to [-omega_max, omega_max]."""
        return np.clip(omega, -np.asarray(self.omega_max), np.asarray(self.omega_max))

    def apply(
        self, v: ArrayLike, omega: ArrayLike, v_t: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Clip both inputs."""
        return self.clip_v(v, v_t), self.clip_omega(omega)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Saturation):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def __hash__(self) -> int:
        return hash(tuple(np.asarray(getattr(self, f.name)).tobytes() for f in fields(self)))
