"""Declared types, ranges, units and sources of configuration fields (one validation rule for all).

Every numeric field of a frozen config dataclass is declared with :func:`param`::

    @dataclass(frozen=True, kw_only=True)
    class DiffDriveParams:
        tread_m: float = param(0.60, lo=0.1, hi=2.0, unit="m", doc="distance between the driven wheels")

        def __post_init__(self) -> None:
            validate(self)

:func:`validate` checks each declared field: its type (a bool is not a number, numpy integers are
accepted where ints are, numpy floats where floats are, a float is not an int; values are stored as plain Python numbers),
finiteness, and the documented range; it raises :class:`~lanenav_gym.errors.ConfigError` naming
``Class.field``, the bad value and what is allowed. :func:`describe` lists the declarations (for docs,
``--help`` and profile files).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lanenav_gym.errors import ConfigError

_KEY = "lanenav_spec"


@dataclass(frozen=True)
class Spec:
    """What a field allows. ``lo``/``hi`` are inclusive bounds (None = unbounded); ``kind`` is
    ``"float"``, ``"int"`` or ``"bool"``; ``optional`` allows None."""

    kind: str = "float"
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    doc: str = ""
    source: str = ""
    optional: bool = False
    lo_open: bool = False

    def allowed(self) -> str:
        """Human-readable allowed range, e.g. ``a number in (0, 10] s``."""
        if self.kind == "bool":
            return "true or false"
        what = "an integer" if self.kind == "int" else "a finite number"
        if self.lo is not None and self.hi is not None:
            rng = f" in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"
        elif self.lo is not None:
            rng = f" {'>' if self.lo_open else '>='} {self.lo:g}"
        elif self.hi is not None:
            rng = f" <= {self.hi:g}"
        else:
            rng = ""
        unit = f" {self.unit}" if self.unit and self.unit != "-" else ""
        none = " or None" if self.optional else ""
        return f"{what}{rng}{unit}{none}"


def param(default: Any, *, kind: str | None = None, lo: float | None = None, hi: float | None = None,
          unit: str = "", doc: str = "", source: str = "", optional: bool = False,
          lo_open: bool = False) -> Any:
    """A dataclass field with a declared :class:`Spec` (the kind is inferred from the default; a required
    field passes ``dataclasses.MISSING`` as the default and ``kind``)."""
    if default is dataclasses.MISSING:
        spec = Spec(kind=kind or "float", lo=lo, hi=hi, unit=unit, doc=doc, source=source, optional=optional,
                    lo_open=lo_open)
        return dataclasses.field(metadata={_KEY: spec})
    if kind is None:
        kind = ("bool" if isinstance(default, bool) else "int" if isinstance(default, int) else "float")
    spec = Spec(kind=kind, lo=lo, hi=hi, unit=unit, doc=doc, source=source, optional=optional,
                lo_open=lo_open)
    return dataclasses.field(default=default, metadata={_KEY: spec})


def spec_of(field: dataclasses.Field) -> Spec | None:
    """The Spec of a dataclass field, or None if it has none."""
    return field.metadata.get(_KEY)


def check_value(name: str, value: Any, spec: Spec) -> Any:
    """``value`` converted to a plain Python number if it satisfies ``spec``; ConfigError otherwise."""
    if value is None:
        if spec.optional:
            return None
        raise ConfigError(f"{name} must be {spec.allowed()}, got None")
    if spec.kind == "bool":
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be {spec.allowed()}, got {value!r} ({type(value).__name__})")
    if spec.kind == "int":
        if isinstance(value, (float, np.floating)):   # 2.0 is not an int field's value: say so
            raise ConfigError(f"{name} must be {spec.allowed()}, got {value!r} (a float)")
        out: float | int = int(value)
    else:
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(f"{name} must be {spec.allowed()}, got {value!r}")
    lo_bad = spec.lo is not None and (out < spec.lo or (spec.lo_open and out == spec.lo))
    hi_bad = spec.hi is not None and out > spec.hi
    if lo_bad or hi_bad:
        raise ConfigError(f"{name} must be {spec.allowed()}, got {value!r}")
    return out


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of the string ``choices``; ConfigError naming ``name`` and the choices."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


def check_type(name: str, value: Any, types: type | tuple[type, ...], what: str) -> Any:
    """``value`` if ``isinstance(value, types)``; ConfigError ``name must be <what>, got ...`` otherwise."""
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _as_tuple(types)):
        raise ConfigError(f"{name} must be {what}, got {value!r} ({type(value).__name__})")
    return value


def check_numbers(name: str, value: Any, spec: Spec, *, length: int | None = None,
                  increasing: bool = False) -> tuple[Any, ...]:
    """A list/tuple (or 1-D array) of numbers each satisfying ``spec`` -> tuple of plain numbers."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        n = f"{length} " if length else ""
        raise ConfigError(f"{name} must be a list of {n}numbers, got {value!r} ({type(value).__name__})")
    if length is not None and len(value) != length:
        raise ConfigError(f"{name} must have {length} entries, got {len(value)}: {list(value)!r}")
    out = tuple(check_value(f"{name}[{i}]", v, spec) for i, v in enumerate(value))
    if increasing and any(b <= a for a, b in zip(out, out[1:])):
        raise ConfigError(f"{name} must be strictly increasing, got {list(value)!r}")
    return out


def _as_tuple(types: type | tuple[type, ...]) -> tuple[type, ...]:
    return types if isinstance(types, tuple) else (types,)


def validate(obj: Any) -> None:
    """Check (and normalise to plain Python numbers) every declared field of a frozen dataclass."""
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        spec = spec_of(f)
        if spec is None:
            continue
        value = check_value(f"{cls}.{f.name}", getattr(obj, f.name), spec)
        object.__setattr__(obj, f.name, value)


def describe(cls: type) -> list[tuple[str, Any, Spec]]:
    """(name, default, spec) of every declared field of a dataclass type, in declaration order."""
    out = []
    for f in dataclasses.fields(cls):
        spec = spec_of(f)
        if spec is not None:
            out.append((f.name, f.default, spec))
    return out
