"""Tracks: the immutable ``Track`` (uniform samples of a closed reference line, Frenet projection,
lookahead points), its markings, and the builders (``ai_formula``, ``tum``, ``procedural``, ``io``).

Load tracks through ``lanenav_gym.tracks.load(name_or_path, **opts)``.
"""

from __future__ import annotations

from lanenav_gym.track.core import Track
from lanenav_gym.track.markings import LineMarking, Markings, StopLine, ZebraCrossing

__all__ = ["Track", "Markings", "LineMarking", "ZebraCrossing", "StopLine"]
