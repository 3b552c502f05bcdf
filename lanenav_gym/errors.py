"""Exceptions raised by lanenav. Every message names the bad value and what is allowed."""

from __future__ import annotations


class LanenavError(Exception):
    """Base class of all lanenav errors."""


class ConfigError(LanenavError, ValueError):
    """An invalid configuration value (names the field, the value and the allowed range)."""


class TrackError(LanenavError, ValueError):
    """A track that cannot be loaded or is malformed (names the file, the line and the reason)."""


def check_known_keys(kind: str, keys, allowed) -> None:
    """Raise ConfigError ``unknown {kind} 'k' (did you mean ...?); allowed: ...`` for the first key of
    ``keys`` not in ``allowed`` (close matches by difflib)."""
    import difflib

    allowed = sorted(allowed)
    for key in keys:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"unknown {kind} {key!r}{hint}; allowed: {', '.join(allowed)}")


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise ConfigError unless ``value`` is a finite number > 0 (or >= 0 with ``allow_zero``)."""
    import math

    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        allowed = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be finite and {allowed}, got {value!r}")
