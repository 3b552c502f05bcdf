"""Small statistics for comparisons over seeds: mean with a Student-t interval, and a paired test.

``lanenav compare`` reports every metric as the mean over seeds with a 95 % two-sided t-interval
(``mean +- t_{0.975, n-1} * s / sqrt(n)``, ``s`` the sample standard deviation); with one seed there is
no interval (``n=1``). Differences between a controller and the *first* controller are tested with a
two-sided paired t-test over matched laps (same track, speed and seed), see :func:`paired_test`.
scipy is imported lazily.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

#: two-sided significance level of :func:`paired_test` and confidence of :func:`mean_interval`
ALPHA = 0.05


@dataclass(frozen=True)
class Interval:
    """Mean of ``n`` finite values and a two-sided ``level`` t-interval ``[lo, hi]`` (None when n < 2)."""

    mean: float | None
    lo: float | None
    hi: float | None
    n: int
    level: float = 1.0 - ALPHA

    @property
    def half_width(self) -> float | None:
        """Half the interval width (same unit as the values); None without an interval."""
        return None if self.lo is None or self.hi is None else 0.5 * (self.hi - self.lo)


def _finite(values: Sequence[object]) -> list[float]:
    out = []
    for v in values:
        if v is None:
            continue
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out.append(f)
    return out


def mean_interval(values: Sequence[object], level: float = 1.0 - ALPHA) -> Interval:
    """Mean and Student-t interval of the finite values (None, NaN and inf are dropped)."""
    if not 0.0 < level < 1.0:
        from lanenav_gym.errors import ConfigError

        raise ConfigError(f"interval level must be in (0, 1), got {level!r}")
    xs = _finite(values)
    n = len(xs)
    if n == 0:
        return Interval(None, None, None, 0, level)
    m = sum(xs) / n
    if n == 1:
        return Interval(m, None, None, 1, level)
    from scipy import stats

    s = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    h = float(stats.t.ppf(0.5 + 0.5 * level, n - 1)) * s / math.sqrt(n)
    return Interval(m, m - h, m + h, n, level)


@dataclass(frozen=True)
class PairedResult:
    """Paired comparison of b against a: mean of (b - a), p-value, pairs used, significant at ``alpha``."""

    mean_diff: float | None
    p_value: float | None
    n: int
    significant: bool | None
    alpha: float = ALPHA


def paired_test(a: Sequence[object], b: Sequence[object], alpha: float = ALPHA) -> PairedResult:
    """Two-sided paired t-test of ``b`` against ``a`` (element i of both belong to the same lap setting).

    Pairs where either value is missing or not finite are dropped. Fewer than 2 pairs: no test
    (``p_value`` and ``significant`` None). All differences equal: zero difference is "not significant"
    (p = 1), a constant nonzero difference is significant (p = 0), since its sample variance is 0.
    """
    if len(a) != len(b):
        from lanenav_gym.errors import ConfigError

        raise ConfigError(f"paired_test needs equally long samples, got {len(a)} and {len(b)}")
    pairs = [(x[0], y[0]) for x, y in ((_finite([u]), _finite([w])) for u, w in zip(a, b)) if x and y]
    n = len(pairs)
    if n == 0:
        return PairedResult(None, None, 0, None, alpha)
    d = [y - x for x, y in pairs]
    md = sum(d) / n
    if n < 2:
        return PairedResult(md, None, n, None, alpha)
    spread = max(d) - min(d)
    scale = max(abs(v) for v in d) or 1.0
    if spread <= 1e-12 * scale:
        p = 1.0 if abs(md) <= 1e-12 * max(max(abs(x) for x, _ in pairs), 1.0) else 0.0
    else:
        from scipy import stats

        p = float(stats.ttest_rel([y for _, y in pairs], [x for x, _ in pairs]).pvalue)
    return PairedResult(md, p, n, p < alpha, alpha)
