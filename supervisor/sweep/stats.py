"""The statistics of ``aggregate.csv``: one summary of one metric over the runs of one point.

Rules of this file: every statistic a sweep reports is computed here, from the list of
per-run values alone (no order dependence: the values are sorted before summing, so the
last bits of a mean never depend on which run finished first).

Theory of operation
-------------------
*Numeric* metrics: ``n`` runs with a value, the mean, the sample standard deviation
(``ddof = 1``) and the two-sided 95 % confidence interval of the mean from Student's t,
``mean ± t(0.975, n - 1) s / sqrt(n)`` (``scipy.stats.t``). With ``n = 1`` there is no
spread: std and interval are missing.

*Boolean* metrics: ``n`` runs with a value, the proportion ``p = k / n`` of true ones and
the 95 % Wilson score interval (``scipy.stats.binomtest(k, n).proportion_ci(method=
"wilson")``)

    (p + z²/2n ± z sqrt(p (1 - p)/n + z²/4n²)) / (1 + z²/n),   z = 1.95996...

which, unlike the normal approximation, stays inside [0, 1] and is not empty at p = 0 or
p = 1 (20 out of 20 still gives [0.839, 1]). ``std`` is missing for proportions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CONFIDENCE", "Summary", "summarise", "summarise_boolean", "summarise_numeric"]

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Summary:
    """One metric at one point: ``mean`` is the proportion for a boolean metric."""

    kind: str  # "numeric" | "boolean"
    n: int
    mean: float | None
    std: float | None
    ci_low: float | None
    ci_high: float | None
    n_missing: int


def summarise_numeric(values: list[float], n_missing: int = 0) -> Summary:
    from scipy import stats

    xs = sorted(float(v) for v in values)
    n = len(xs)
    if n == 0:
        return Summary("numeric", 0, None, None, None, None, n_missing)
    mean = math.fsum(xs) / n
    if n == 1:
        return Summary("numeric", 1, mean, None, None, None, n_missing)
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * std / math.sqrt(n)
    return Summary("numeric", n, mean, std, mean - half, mean + half, n_missing)


def summarise_boolean(values: list[bool], n_missing: int = 0) -> Summary:
    from scipy import stats

    n = len(values)
    if n == 0:
        return Summary("boolean", 0, None, None, None, None, n_missing)
    k = sum(1 for v in values if v)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return Summary("boolean", n, k / n, None, float(ci.low), float(ci.high), n_missing)


def summarise(kind: str, values: list) -> Summary | None:
    """Summary of one metric's values at one point (None entries are missing runs)."""
    present = [v for v in values if v is not None]
    missing = len(values) - len(present)
    if kind == "numeric":
        return summarise_numeric(present, missing)
    if kind == "boolean":
        return summarise_boolean(present, missing)
    return None
