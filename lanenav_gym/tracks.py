"""Public track facade: ``load(name_or_path, **opts) -> Track`` and ``names()``.

Names (case-insensitive; spaces, ``-`` and ``_`` ignored):

- ``"ai-formula"``: the built-in default course, the real loop (options: lane_width, line_width,
  junctions, opposite_lane_markings, direction "ccw"|"cw", centre_line "mixed"|"solid", ds);
- ``"ai-formula-v1"``: its first version, 265 m (course.md section 2; same options);
- the 20 TUM racetrack-database circuits, e.g. ``"suzuka"``, ``"Monza"`` (options: lane_width,
  line_width, centre_line, smoothing_m, ds);
- ``"random"`` (seed 0) or ``"random:<seed>"``: a procedural track (options of
  ``track.procedural.random_track``);
- a path to a CSV file (TUM 4-column or plain x,y; options of ``track.io.load_file``).

Loaded tracks are immutable and cached per (name, options) (files: per path, size and mtime).
"""

from __future__ import annotations

import functools
import inspect
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lanenav_gym.errors import ConfigError, TrackError, check_known_keys, close_matches
from lanenav_gym.track import Track

__all__ = ["load", "names", "TrackError", "DEFAULT"]

DEFAULT = "ai-formula"
V1 = "ai-formula-v1"
_RANDOM = re.compile(r"^\s*random\s*(?::\s*(\S*))?\s*$", re.IGNORECASE)


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def names() -> list[str]:
    """Built-in track names: "ai-formula", "ai-formula-v1", then the 20 TUM circuits (lowercase). Also
    accepted by ``load``: "random" / "random:<seed>" and CSV file paths."""
    from lanenav_gym.track import tum

    return [DEFAULT, V1, *tum.builtin_names()]


def _builder(kind: str) -> Callable[..., Track]:
    if kind == "ai-formula":
        from lanenav_gym.track import ai_formula

        return ai_formula.build
    if kind == V1:
        from lanenav_gym.track import ai_formula

        return ai_formula.build_v1
    if kind == "tum":
        from lanenav_gym.track import tum

        return tum.load_builtin
    if kind == "random":
        from lanenav_gym.track import procedural

        return procedural.random_track
    from lanenav_gym.track import io

    return io.load_file


def _check_opts(kind: str, target: str, opts: dict[str, Any]) -> None:
    fn = _builder(kind)
    params = [p for p in inspect.signature(fn).parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY]
    check_known_keys(f"option for track {target!r}:", sorted(opts), {p.name for p in params})


def _freeze(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return tuple(_freeze(x) for x in v)
    if isinstance(v, dict):
        return tuple(sorted((k, _freeze(x)) for k, x in v.items()))
    if hasattr(v, "item") and callable(v.item) and getattr(v, "shape", None) == ():
        return v.item()
    return v


@functools.lru_cache(maxsize=64)
def _cached(kind: str, key: Any, frozen: tuple[tuple[str, Any], ...]) -> Track:
    opts = dict(frozen)
    fn = _builder(kind)
    if kind in ("ai-formula", V1):
        return fn(**opts)
    if kind == "tum":
        return fn(key, **opts)
    if kind == "random":
        return fn(key, **opts)
    return fn(key[0], **opts)


def _looks_like_path(s: str) -> bool:
    return (s.lower().endswith((".csv", ".txt")) or "/" in s or os.sep in s or os.path.exists(s))


def load(name_or_path: str | os.PathLike[str] | Track, **opts: Any) -> Track:
    """Load a track by name or CSV path (see module docstring); the result is immutable and cached.

    Raises:
        TrackError: unknown name (the message lists the names and a close match), malformed file.
        ConfigError: unknown or out-of-range options.
    """
    if isinstance(name_or_path, Track):
        if opts:
            raise ConfigError("options cannot be applied to an already built Track")
        return name_or_path
    if isinstance(name_or_path, os.PathLike):
        kind, key, target = "file", None, os.fspath(name_or_path)
    elif isinstance(name_or_path, str):
        target = name_or_path
        m = _RANDOM.match(target)
        norm = _norm(target)
        tum_names = names()[2:]
        if m:
            raw = m.group(1)
            if raw is None or raw == "":
                seed = 0
            else:
                try:
                    seed = int(raw)
                except ValueError:
                    raise TrackError(f"random track seed must be an integer >= 0, got {raw!r} "
                                     f"in {target!r}") from None
            if seed < 0:
                raise TrackError(f"random track seed must be an integer >= 0, got {seed} in {target!r}")
            kind, key = "random", seed
        elif norm == _norm(DEFAULT):
            kind, key = "ai-formula", DEFAULT
        elif norm == _norm(V1):
            kind, key = V1, V1
        elif norm in {_norm(n): n for n in tum_names}:
            kind, key = "tum", {_norm(n): n for n in tum_names}[norm]
        elif _looks_like_path(target):
            kind, key = "file", None
        else:
            all_names = names()
            by_norm = {_norm(n): n for n in all_names}
            close = close_matches(norm, by_norm)
            hint = f" Did you mean {', '.join(repr(by_norm[c]) for c in close)}?" if close else ""
            raise TrackError(f"unknown track {target!r}.{hint} Available: {', '.join(all_names)}, "
                             "'random', 'random:<seed>', or a path to a CSV file.")
    else:
        raise TrackError(f"track must be a name, a path or a Track, got {type(name_or_path).__name__}")

    if kind == "file":
        p = Path(target).expanduser()
        try:
            st = p.stat()
            key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
        except OSError:
            key = (str(p), 0, 0)           # let the loader raise its TrackError (missing / unreadable)
    _check_opts(kind, target, opts)
    frozen = tuple(sorted((k, _freeze(v)) for k, v in opts.items()))
    try:
        hash(frozen)
    except TypeError:
        raise ConfigError(f"track options must be hashable values, got {opts!r}") from None
    return _cached(kind, key, frozen)
