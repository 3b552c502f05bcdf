"""Station intervals on a closed track: the one rule for wrap-around ranges of s [m].

A range ``s_start -> s_end`` runs forward along the reference and may pass through ``s = 0``
(``s_end < s_start``); equal ends mean the whole loop. Membership is half-open, ``[s_start, s_end)``, so
consecutive ranges (a dashed stretch following a solid one) partition the loop. Markings, course zones,
perception scenes and their evaluation, and the camera renderer all use these functions.

``ZEBRA_LEAD_M`` is the stretch before a zebra crossing that counts as "at the zebra" (course zones,
scene tags, hard-negative frames): 12 m. The lane pipeline fits lines over 0.3-20 m ahead, so a crossing
starts to disturb the fits well before the 2-3 m target points reach it; 12 m covers the near, high-
resolution part of the image where the bars are several pixels wide (at 8 m the zone started only when
the bars already filled the lower image).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ZEBRA_LEAD_M", "span_length", "unwrap_interval", "in_interval", "distance_ahead", "zebra_interval"]

ZEBRA_LEAD_M = 12.0


def span_length(s_start: float, s_end: float, length: float) -> float:
    """Forward distance [m] from ``s_start`` to ``s_end`` on a loop of ``length`` (equal ends: a full lap)."""
    span = (s_end - s_start) % length
    return length if span == 0.0 else span


def unwrap_interval(s_start: float, s_end: float, length: float) -> tuple[float, float]:
    """The range as ``(a, b)`` with ``a = s_start mod length`` in [0, length) and ``b - a`` its forward
    length (``b`` exceeds ``length`` when the range passes s = 0; equal ends: ``b = a + length``)."""
    a = float(s_start) % length
    b = float(s_end) % length
    if b <= a:
        b += length
    return a, b


def in_interval(s: ArrayLike, s_start: float, s_end: float, length: float) -> NDArray[np.bool_]:
    """Whether stations ``s`` (any shape, any lap) lie in the range ``[s_start, s_end)`` (wrapping)."""
    rel = (np.asarray(s, dtype=np.float64) - s_start) % length
    return rel < span_length(s_start, s_end, length)


def distance_ahead(s_from: ArrayLike, s_to: float, length: float) -> NDArray[np.float64]:
    """Forward distance [m] from stations ``s_from`` to ``s_to``, in [0, length)."""
    return (s_to - np.asarray(s_from, dtype=np.float64)) % length


def zebra_interval(zebra, lead_m: float = ZEBRA_LEAD_M) -> tuple[float, float]:
    """The station range "at the zebra": ``lead_m`` before the crossing to its end."""
    return float(zebra.s_start) - lead_m, float(zebra.s_end)
