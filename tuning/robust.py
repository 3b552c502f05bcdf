"""Robust evaluation under an uncertain profile: per-row parameter samples and risk measures.

``lanenav tune --randomize`` evaluates every candidate on K rows whose uncertain profile parameters
(those with a ``range`` in the profile) are drawn uniformly inside their ranges. Sample k is drawn
from a generator seeded by the k-th evaluation seed, so all candidates of a generation meet the same K
robots (common random numbers: differences between candidates are not sampling noise).

The cost of a candidate over its K samples is a risk measure of the per-sample costs:
``mean`` (the expectation) or ``cvar:A`` (the mean of the worst fraction A, e.g. ``cvar:0.25``: gains
that are good on the bad robots too).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError


def sample_row_params(profile: Any, seeds: Sequence[int], names: Sequence[str] | None = None,
                      ) -> dict[str, NDArray[np.float64]]:
    """One uniform draw of the profile's uncertain parameters per seed: ``{name: (len(seeds),)}``.

    ``names`` restricts the draw (default: every parameter with a range). Sample k depends only on
    ``seeds[k]`` and the names, never on the other seeds.
    """
    ranges = dict(profile.ranges)
    names = sorted(ranges) if names is None else list(names)
    missing = [n for n in names if n not in ranges]
    if missing:
        raise ConfigError(f"parameter {missing[0]!r} has no range in profile {profile.name!r}; "
                          f"uncertain parameters: {', '.join(sorted(ranges)) or 'none'}")
    out = {n: np.empty(len(seeds)) for n in names}
    for k, sd in enumerate(seeds):
        rng = np.random.default_rng([int(sd) & 0xFFFFFFFF, 0x5EED])
        for n in names:
            lo, hi = ranges[n]
            out[n][k] = rng.uniform(lo, hi)
    return out


def parse_risk(text: str) -> tuple[str, float]:
    """``"mean"`` -> ("mean", 1.0); ``"cvar:0.25"`` -> ("cvar", 0.25); else ConfigError."""
    t = str(text).strip().lower()
    if t == "mean":
        return "mean", 1.0
    if t.startswith("cvar:"):
        try:
            a = float(t.split(":", 1)[1])
        except ValueError:
            a = math.nan
        if 0 < a <= 1:
            return "cvar", a
    raise ConfigError(f"risk must be 'mean' or 'cvar:A' with A in (0, 1], got {text!r}")


def risk(costs: Sequence[float], measure: str = "mean") -> float:
    """The risk measure of per-sample costs (NaN-free input)."""
    kind, a = parse_risk(measure)
    c = np.sort(np.asarray(costs, dtype=np.float64))[::-1]  # worst first
    if kind == "mean" or c.size == 0:
        return float(np.mean(c)) if c.size else math.nan
    k = max(1, int(math.ceil(a * c.size)))
    return float(np.mean(c[:k]))
