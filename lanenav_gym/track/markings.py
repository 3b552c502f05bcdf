"""Painted road markings of a track, as data for the camera and top-down renderers.

All positions are given in track coordinates: a station ``s`` [m] along the track reference line and a
lateral offset ``d`` [m] from it, positive to the left of the driving direction. Station ranges go
forward from ``s_start`` to ``s_end`` and may wrap through ``s = 0`` (``s_end <= s_start``); a range with
``s_end == s_start`` covers the whole loop. Dash lengths are measured along the marking's own arc length
(an offset line is longer than the reference on the outside of a curve), see ``Track.line_pieces``.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from lanenav_gym.errors import ConfigError
from lanenav_gym.track.stations import span_length  # noqa: F401  (re-exported: the one interval rule)
from lanenav_gym.spec import param, validate

__all__ = ["LineMarking", "ZebraCrossing", "StopLine", "Markings", "span_length"]

Pattern = Literal["solid", "dashed", "dotted"]
PATTERNS = ("solid", "dashed", "dotted")


def _finite(owner: str, name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{owner}.{name} must be finite, got {value!r}")
    return v


def _positive(owner: str, name: str, value: float, *, allow_zero: bool = False) -> float:
    v = _finite(owner, name, value)
    if v < 0 or (v == 0 and not allow_zero):
        allowed = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{owner}.{name} must be {allowed}, got {value!r}")
    return v


@dataclass(frozen=True)
class LineMarking:
    """A painted line parallel to the reference line.

    Args:
        offset_m: lateral offset of the line's centre [m], + left.
        width_m: painted width [m].
        s_start, s_end: station range [m] (forward, may wrap; equal = whole loop).
        pattern: "solid", "dashed" or "dotted" (dotted = short dashes, e.g. junction mouths).
        on_m, off_m: painted / unpainted lengths [m] along the line's own arc length (dashed/dotted).
        phase_m: painted where ``(sigma - phase_m) mod (on_m + off_m) < on_m``, ``sigma`` [m] being the arc
            length along the line from ``s_start``; 0 = the first dash starts at ``s_start``.
    """

    offset_m: float = param(dataclasses.MISSING, lo=-100.0, hi=100.0, unit="m")
    width_m: float = param(0.15, lo=0.0, hi=5.0, lo_open=True, unit="m")
    s_start: float = param(0.0, lo=-1e7, hi=1e7, unit="m")
    s_end: float = param(0.0, lo=-1e7, hi=1e7, unit="m")
    pattern: Pattern = "solid"
    on_m: float = param(0.0, lo=0.0, hi=1000.0, unit="m")
    off_m: float = param(0.0, lo=0.0, hi=1000.0, unit="m")
    phase_m: float = param(0.0, lo=-1e7, hi=1e7, unit="m")

    def __post_init__(self) -> None:
        validate(self)
        o = "LineMarking"
        _finite(o, "offset_m", self.offset_m)
        _positive(o, "width_m", self.width_m)
        _positive(o, "s_start", self.s_start, allow_zero=True)
        _positive(o, "s_end", self.s_end, allow_zero=True)
        _finite(o, "phase_m", self.phase_m)
        if self.pattern not in PATTERNS:
            raise ConfigError(f"LineMarking.pattern must be one of {PATTERNS}, got {self.pattern!r}")
        if self.pattern == "solid":
            _positive(o, "on_m", self.on_m, allow_zero=True)
            _positive(o, "off_m", self.off_m, allow_zero=True)
        else:
            _positive(o, "on_m", self.on_m)
            _positive(o, "off_m", self.off_m)

    @property
    def period_m(self) -> float:
        """Dash period ``on_m + off_m`` [m] (0 for a solid line)."""
        return 0.0 if self.pattern == "solid" else self.on_m + self.off_m


@dataclass(frozen=True)
class ZebraCrossing:
    """A zebra crossing: ``n_bars`` bars parallel to traffic, each spanning ``s_start .. s_end``.

    Bar ``k`` covers offsets ``d_min + k*(bar_width_m + gap_m) .. + bar_width_m`` [m].
    """

    s_start: float = param(dataclasses.MISSING, lo=-1e7, hi=1e7, unit="m")
    s_end: float = param(dataclasses.MISSING, lo=-1e7, hi=1e7, unit="m")
    d_min: float = param(dataclasses.MISSING, lo=-100.0, hi=100.0, unit="m")
    d_max: float = param(dataclasses.MISSING, lo=-100.0, hi=100.0, unit="m")
    n_bars: int = param(8, lo=1, hi=1000)
    bar_width_m: float = param(0.45, lo=0.0, hi=10.0, lo_open=True, unit="m")
    gap_m: float = param(0.45, lo=0.0, hi=10.0, unit="m")

    def __post_init__(self) -> None:
        validate(self)
        o = "ZebraCrossing"
        _positive(o, "s_start", self.s_start, allow_zero=True)
        _positive(o, "s_end", self.s_end, allow_zero=True)
        _finite(o, "d_min", self.d_min)
        _finite(o, "d_max", self.d_max)
        if not self.d_max > self.d_min:
            raise ConfigError(f"ZebraCrossing.d_max must be > d_min, got d_min={self.d_min}, d_max={self.d_max}")
        if not isinstance(self.n_bars, int) or self.n_bars < 1:
            raise ConfigError(f"ZebraCrossing.n_bars must be an int >= 1, got {self.n_bars!r}")
        _positive(o, "bar_width_m", self.bar_width_m)
        _positive(o, "gap_m", self.gap_m, allow_zero=True)
        need = self.n_bars * self.bar_width_m + (self.n_bars - 1) * self.gap_m
        if need > (self.d_max - self.d_min) + 1e-6:
            raise ConfigError(
                f"ZebraCrossing: {self.n_bars} bars of {self.bar_width_m} m with {self.gap_m} m gaps need "
                f"{need:.3f} m, but d_max - d_min = {self.d_max - self.d_min:.3f} m")

    def bars(self) -> list[tuple[float, float]]:
        """Lateral extent ``(d_lo, d_hi)`` [m] of each bar, right to left."""
        p = self.bar_width_m + self.gap_m
        return [(self.d_min + k * p, self.d_min + k * p + self.bar_width_m) for k in range(self.n_bars)]


@dataclass(frozen=True)
class StopLine:
    """A transverse stop line centred on station ``s`` [m], from ``d_min`` to ``d_max`` [m], ``width_m`` along s."""

    s: float = param(dataclasses.MISSING, lo=-1e7, hi=1e7, unit="m")
    d_min: float = param(dataclasses.MISSING, lo=-100.0, hi=100.0, unit="m")
    d_max: float = param(dataclasses.MISSING, lo=-100.0, hi=100.0, unit="m")
    width_m: float = param(0.30, lo=0.0, hi=10.0, lo_open=True, unit="m")

    def __post_init__(self) -> None:
        validate(self)
        o = "StopLine"
        _positive(o, "s", self.s, allow_zero=True)
        _finite(o, "d_min", self.d_min)
        _finite(o, "d_max", self.d_max)
        if not self.d_max > self.d_min:
            raise ConfigError(f"StopLine.d_max must be > d_min, got d_min={self.d_min}, d_max={self.d_max}")
        _positive(o, "width_m", self.width_m)


@dataclass(frozen=True)
class Markings:
    """All painted markings of a track (tuples, immutable)."""

    lines: tuple[LineMarking, ...] = field(default_factory=tuple)
    zebras: tuple[ZebraCrossing, ...] = field(default_factory=tuple)
    stop_lines: tuple[StopLine, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for name, typ in (("lines", LineMarking), ("zebras", ZebraCrossing), ("stop_lines", StopLine)):
            value = getattr(self, name)
            if not isinstance(value, tuple):
                value = tuple(value)
                object.__setattr__(self, name, value)
            for item in value:
                if not isinstance(item, typ):
                    raise ConfigError(f"Markings.{name} must hold {typ.__name__} items, got {item!r}")

    def validate_for(self, length: float) -> None:
        """Raise ConfigError unless every station lies in ``[0, length]``."""
        def chk(what: str, s: float) -> None:
            if not 0.0 <= s <= length:
                raise ConfigError(f"{what} = {s} is outside the track stations [0, {length}]")

        for m in self.lines:
            chk("LineMarking.s_start", m.s_start)
            chk("LineMarking.s_end", m.s_end)
        for z in self.zebras:
            chk("ZebraCrossing.s_start", z.s_start)
            chk("ZebraCrossing.s_end", z.s_end)
        for sl in self.stop_lines:
            chk("StopLine.s", sl.s)
