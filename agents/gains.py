"""Frozen, validated gain dataclasses of the controllers (defaults = the thesis's experiment values).

Every field is a float or a read-only float64 array of shape (N,) (a population of N gain sets evaluated
in one batch: row i of the observation batch uses element i). All array fields of one instance must have
the same N. Validation raises :class:`lanenav_gym.errors.ConfigError` naming the field and the value.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar, Sequence

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError

from agents.base import unknown_parameter
from agents.saturation import batch_size_of

#: upper bound of every gain without an explicit range (generous: the tuned gains are below 100)
GAIN_MAX = 1e6


def _coerce(
    owner: str, name: str, value: Any, *, positive: bool, bounds: tuple[float, float] | None = None
) -> float | NDArray[np.float64]:
    """Validate one gain: finite, >= 0 (> 0 if ``positive``) and <= GAIN_MAX (in [lo, hi] if ``bounds``),
    a number (not a bool or string) or a 1-D array of numbers."""
    if isinstance(value, str) or (isinstance(value, np.ndarray) and value.dtype.kind not in "iuf"):
        raise ConfigError(f"{owner}.{name} must be a number or a 1-D array of numbers, got {value!r}")
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{owner}.{name} must be a number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{owner}.{name} must be a number or a 1-D array of numbers, got {value!r}"
        ) from None
    if arr.ndim > 1:
        raise ConfigError(f"{owner}.{name} must be a scalar or a 1-D array (N,), got shape {arr.shape}")
    with np.errstate(invalid="ignore"):
        if bounds is not None:
            allowed = f"in [{bounds[0]}, {bounds[1]}]"
            bad = ~np.isfinite(arr) | (arr < bounds[0]) | (arr > bounds[1])
        else:
            allowed = f"{'> 0' if positive else '>= 0'} and <= {GAIN_MAX:g}"
            bad = ~np.isfinite(arr) | (arr <= 0 if positive else arr < 0) | (arr > GAIN_MAX)
    if np.any(bad):
        if arr.ndim == 0:
            raise ConfigError(f"{owner}.{name} must be finite and {allowed}, got {value!r}")
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{owner}.{name}[{i}] must be finite and {allowed}, got {float(arr[i])!r}")
    if arr.ndim == 0:
        return float(arr)
    if arr.shape[0] == 0:
        raise ConfigError(f"{owner}.{name} must not be an empty array")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Gains:
    """Base class: validation, batch helpers, equality on values."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset()  # fields that must be > 0 (the others >= 0)
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {}  # fields with an explicit closed range instead
    ALIASES: ClassVar[dict[str, str]] = {}  # alias keyword -> the field it sets (see from_kwargs)

    def __post_init__(self) -> None:
        n = None
        owner = type(self).__name__
        for f in fields(self):
            val = _coerce(
                owner,
                f.name,
                getattr(self, f.name),
                positive=f.name in self.POSITIVE,
                bounds=self.BOUNDS.get(f.name),
            )
            object.__setattr__(self, f.name, val)
            if isinstance(val, np.ndarray):
                if n is not None and val.shape[0] != n:
                    raise ConfigError(
                        f"{owner}.{f.name} has {val.shape[0]} elements but other gain arrays have {n}"
                    )
                n = val.shape[0]
        self._check()

    def _check(self) -> None:
        """Cross-field checks of subclasses."""

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The dataclass field names."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "Gains":
        """Build from keywords (fields or aliases); unknown keywords raise UnknownParameterError."""
        names = cls.field_names()
        for k in kwargs:
            if k not in names and k not in cls.ALIASES:
                raise unknown_parameter(f"gain for {cls.__name__}:", k, list(names) + list(cls.ALIASES))
        return cls(**kwargs)

    @property
    def batch_size(self) -> int | None:
        """N if any field is an array (N,), else None."""
        return batch_size_of(self)

    def as_dict(self) -> dict[str, Any]:
        """Field name -> value (floats or arrays)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def replace(self, **kwargs: Any) -> "Gains":
        """A copy with some fields (or aliases) changed."""
        d = self.as_dict()
        for alias, target in self.ALIASES.items():
            if alias in kwargs and target not in kwargs:
                d.pop(target, None)
        d.update(kwargs)
        return self.from_kwargs(**d)

    def row(self, i: int) -> "Gains":
        """Scalar gains of batch element ``i`` (identity for scalar gains)."""
        d = {k: (float(v[i]) if isinstance(v, np.ndarray) else v) for k, v in self.as_dict().items()}
        return type(self)(**d)

    @classmethod
    def stack(cls, items: Sequence["Gains"]) -> "Gains":
        """Stack scalar gain sets into one batched instance (arrays of shape (len(items),))."""
        if not items:
            raise ConfigError(f"{cls.__name__}.stack needs at least one gain set")
        return cls(**{n: np.array([float(getattr(g, n)) for g in items]) for n in cls.field_names()})

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(getattr(self, n), getattr(other, n)) for n in self.field_names())

    def __hash__(self) -> int:
        vals = (getattr(self, n) for n in self.field_names())
        key = tuple(v.tobytes() if isinstance(v, np.ndarray) else v for v in vals)
        return hash((type(self).__name__,) + key)


@dataclass(frozen=True, eq=False)
class ThesisGains(Gains):
    """Corrected thesis law (controllers.md section 2).

    lambda_v [1/s] speed gain of eq. 4.25; lambda_a [1/s] heading gain; k1, k2 [-] weights of V2 (only
    kappa_r = k1/k2 enters the corrected law; keyword ``k_ratio`` sets k1 = k_ratio * k2); eps [rad]
    regularisation of 1/sin(alpha); rho_min [m] floor on rho.
    """

    lambda_v: float | NDArray[np.float64] = 0.075
    lambda_a: float | NDArray[np.float64] = 0.15
    k1: float | NDArray[np.float64] = 0.8
    k2: float | NDArray[np.float64] = 50.0
    eps: float | NDArray[np.float64] = 0.02
    rho_min: float | NDArray[np.float64] = 0.1

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"k1", "k2", "eps", "rho_min"})
    ALIASES: ClassVar[dict[str, str]] = {"k_ratio": "k1"}

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "ThesisGains":
        """As Gains.from_kwargs; ``k_ratio`` (> 0) sets ``k1 = k_ratio * k2`` (not together with k1)."""
        if "k_ratio" in kwargs:
            kr = kwargs.pop("k_ratio")
            if "k1" in kwargs:
                raise ConfigError("give k_ratio or k1, not both (k_ratio sets k1 = k_ratio * k2)")
            kr_v = _coerce(cls.__name__, "k_ratio", kr, positive=True)
            k2 = _coerce(cls.__name__, "k2", kwargs.get("k2", 50.0), positive=True)
            kwargs["k1"] = np.multiply(kr_v, k2)
        return super().from_kwargs(**kwargs)  # type: ignore[return-value]

    @property
    def kappa_r(self) -> float | NDArray[np.float64]:
        """k1/k2 [-], the only combination of k1, k2 the corrected law uses."""
        return self.k1 / self.k2

    k_ratio = kappa_r


@dataclass(frozen=True, eq=False)
class ThesisPrintedGains(Gains):
    """Eq. 4.29 as printed: lambda_v [1/s], lambda_a [1/s], k1, k2 [-] (both matter here)."""

    lambda_v: float | NDArray[np.float64] = 0.075
    lambda_a: float | NDArray[np.float64] = 0.15
    k1: float | NDArray[np.float64] = 0.8
    k2: float | NDArray[np.float64] = 50.0

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"k1", "k2"})


@dataclass(frozen=True, eq=False)
class HuangGains(Gains):
    """Huang 2009 comparative law, regularised: lambda_v, lambda_a [1/s], eps [rad] (a/(a^2+eps^2)),
    rho_min [m]."""

    lambda_v: float | NDArray[np.float64] = 0.075
    lambda_a: float | NDArray[np.float64] = 0.15
    eps: float | NDArray[np.float64] = 0.02
    rho_min: float | NDArray[np.float64] = 0.1

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"eps", "rho_min"})


@dataclass(frozen=True, eq=False)
class HuangPrintedGains(Gains):
    """Huang 2009 comparative law as printed in the thesis: lambda_v, lambda_a [1/s]."""

    lambda_v: float | NDArray[np.float64] = 0.075
    lambda_a: float | NDArray[np.float64] = 0.15


@dataclass(frozen=True, eq=False)
class PurePursuitGains(Gains):
    """Pure pursuit (controllers.md 6.3).

    lookahead_offset [m]: arc length from A along the estimated path to the pursuit point (0 = A, so
    L_d = |A|; negative values move it toward the robot); a_lat_max [m/s^2]: lateral-acceleration limit of
    the curvature-based speed reduction ``v = min(v_t, omega_max/|kappa|, sqrt(a_lat_max/|kappa|))``.
    """

    lookahead_offset: float | NDArray[np.float64] = 0.0
    a_lat_max: float | NDArray[np.float64] = 1.0

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"a_lat_max"})

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"lookahead_offset": (-1.5, 1.5)}


@dataclass(frozen=True, eq=False)
class StanleyGains(Gains):
    """Stanley (controllers.md 6.4): k [-] cross-track gain, k_h [1/s] heading gain, k_s [m/s] softening."""

    k: float | NDArray[np.float64] = 1.0
    k_h: float | NDArray[np.float64] = 2.0
    k_s: float | NDArray[np.float64] = 0.5

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"k_s"})


@dataclass(frozen=True, eq=False)
class SamsonGains(Gains):
    """Samson path following (controllers.md 6.5): k_e [1/m^2] lateral gain (the doc's k2),
    k_psi [1/m] heading gain (the doc's k3)."""

    k_e: float | NDArray[np.float64] = 0.45
    k_psi: float | NDArray[np.float64] = 1.0


@dataclass(frozen=True, eq=False)
class ClfQpGains(Gains):
    """CLF-QP on the thesis's V2 (controllers.md 6.1).

    lambda_v [1/s] (reference speed eq. 4.25); k1, k2 [-] weights of V2; gamma [1/s] decay rate in
    ``V2' <= -gamma V2 + d``; w_v [s^2/m^2], w_omega [s^2] input weights; p slack weight; rho_min [m].
    """

    lambda_v: float | NDArray[np.float64] = 0.075
    k1: float | NDArray[np.float64] = 0.8
    k2: float | NDArray[np.float64] = 50.0
    gamma: float | NDArray[np.float64] = 0.5
    w_v: float | NDArray[np.float64] = 1.0
    w_omega: float | NDArray[np.float64] = 1.0
    p: float | NDArray[np.float64] = 1.0e3
    rho_min: float | NDArray[np.float64] = 0.1

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"k1", "k2", "w_v", "w_omega", "p", "rho_min"})


@dataclass(frozen=True, eq=False)
class MpcGains(Gains):
    """Frenet MPC (controllers.md 6.2, simple variant): stage weights q_y [1/m^2] on e_y, q_psi [1/rad^2]
    on e_psi, r_w [s^2] on omega - kappa v, r_dw [s^2] on omega_k - omega_{k-1}; terminal [-] multiplies
    the state weights at the last step."""

    q_y: float | NDArray[np.float64] = 10.0
    q_psi: float | NDArray[np.float64] = 2.0
    r_w: float | NDArray[np.float64] = 1.0
    r_dw: float | NDArray[np.float64] = 5.0
    terminal: float | NDArray[np.float64] = 5.0

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"r_w"})
