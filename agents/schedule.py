"""Gain schedule: target speed v_t [m/s] -> gains, linear interpolation, clamped outside the table.

JSON format (what the tuning toolkit writes)::

    {
      "controller": "thesis",            # optional; checked against the policy using it
      "speeds": [1.5, 2.0],               # strictly increasing target speeds [m/s]
      "gains": {"lambda_a": [0.15, 0.2], "k_ratio": [0.016, 0.02]}
    }

Fields not listed keep the policy's fixed gains. Interpolation is per field and per observation row
(``numpy.interp``: below the first / above the last speed the end values are used).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError, read_text
from lanenav_gym.spec import Spec, check_numbers


@dataclass(frozen=True)
class Schedule:
    """A speed-indexed gain table.

    Attributes:
        speeds: strictly increasing target speeds [m/s], at least one.
        gains: field name -> values, one per speed.
        controller: controller name the table is for (None = any).
    """

    speeds: tuple[float, ...]
    gains: Mapping[str, tuple[float, ...]]
    controller: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.speeds, (list, tuple)) and not self.speeds:
            raise ConfigError("Schedule.speeds must hold at least one speed")
        speeds = check_numbers("Schedule.speeds", self.speeds, Spec(lo=0.0, hi=10.0, lo_open=True, unit="m/s"),
                               increasing=True)
        if not isinstance(self.gains, Mapping) or not self.gains:
            raise ConfigError(
                f"Schedule.gains must be a non-empty mapping name -> values, got {self.gains!r}"
            )
        table: dict[str, tuple[float, ...]] = {}
        for name, vals in self.gains.items():
            tv = check_numbers(f"Schedule.gains[{name!r}]", vals, Spec())
            if len(tv) != len(speeds):
                raise ConfigError(
                    f"Schedule.gains[{name!r}] has {len(tv)} values but there are {len(speeds)} speeds"
                )
            if not all(math.isfinite(x) for x in tv):
                raise ConfigError(f"Schedule.gains[{name!r}] must be finite, got {list(tv)}")
            table[str(name)] = tv
        if self.controller is not None and not isinstance(self.controller, str):
            raise ConfigError(f"Schedule.controller must be a string or None, got {self.controller!r}")
        object.__setattr__(self, "speeds", speeds)
        object.__setattr__(self, "gains", table)

    # ------------------------------------------------------------------ io
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Schedule":
        """Build from the JSON structure (see module docstring)."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"a gain schedule must be a JSON object, got {type(d).__name__}")
        extra = set(d) - {"speeds", "gains", "controller", "meta"}
        if extra:
            raise ConfigError(
                f"unknown schedule keys {sorted(extra)}; allowed: controller, speeds, gains, meta"
            )
        for k in ("speeds", "gains"):
            if k not in d:
                raise ConfigError(f"gain schedule is missing {k!r}")
        return cls(speeds=d["speeds"], gains=d["gains"], controller=d.get("controller"))

    @classmethod
    def from_points(
        cls, points: Mapping[float, Mapping[str, float]], controller: str | None = None
    ) -> "Schedule":
        """Build from ``{v_t: {field: value}}``; every point must give the same fields."""
        items = sorted((float(k), dict(v)) for k, v in points.items())
        if not items:
            raise ConfigError("Schedule.from_points needs at least one point")
        keys = set(items[0][1])
        for s, g in items:
            if set(g) != keys:
                raise ConfigError(f"schedule point v_t={s} has fields {sorted(g)}, expected {sorted(keys)}")
        return cls(
            speeds=tuple(s for s, _ in items),
            gains={k: tuple(g[k] for _, g in items) for k in sorted(keys)},
            controller=controller,
        )

    @classmethod
    def load(cls, path: str | Path) -> "Schedule":
        """Read a JSON schedule file."""
        p = Path(path)
        try:
            d = json.loads(read_text(p, "gain schedule (JSON file)"))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"gain schedule {p} is not valid JSON: {exc}") from None
        try:
            return cls.from_dict(d)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """The JSON structure."""
        d: dict[str, Any] = {
            "speeds": list(self.speeds),
            "gains": {k: list(v) for k, v in self.gains.items()},
        }
        if self.controller is not None:
            d = {"controller": self.controller, **d}
        return d

    def save(self, path: str | Path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    # ------------------------------------------------------------------ use
    def check_for(self, controller: str, allowed: Iterable[str]) -> None:
        """Raise ConfigError unless the table fits ``controller`` with gain names ``allowed``."""
        if self.controller is not None and self.controller != controller:
            raise ConfigError(f"gain schedule is for controller {self.controller!r}, not {controller!r}")
        allowed = sorted(set(allowed))
        for k in self.gains:
            if k not in allowed:
                raise ConfigError(
                    f"gain schedule field {k!r} is not a gain of {controller!r}; allowed: {allowed}"
                )

    def evaluate(self, v_t: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """Interpolated gains at target speeds ``v_t`` (N,) -> field -> (N,) arrays."""
        x = np.atleast_1d(np.asarray(v_t, dtype=np.float64))
        xp = np.asarray(self.speeds)
        return {k: np.interp(x, xp, np.asarray(v)) for k, v in self.gains.items()}
