"""Confidence intervals for summaries across repeats and training seeds (docs/statistics.md).

Every interval is a 95 % **Student t** interval of a mean, ``mean +- t_{0.975, n-1} s / sqrt(n)``, and
says so: :class:`Interval` carries its ``n`` and its ``method``, and every table and file that shows
an interval shows both. The percentile bootstrap used before covered far less than it said at the
sample sizes asvctl uses (74-76 % at n = 3, 81-85 % at n = 5: with three values it is the range of
the three); the t interval's coverage is checked by simulation in the suite (``tests/test_stats.py``:
normal and skewed data, n = 3, 4, 5, 10, within 3 points of 95 %).

A difference between two controllers is the mean of the *paired* differences (the same repeat faced
the same disturbance draws: common random numbers), with the t interval of those differences.

Several training seeds of one policy (a *group*): the unit is the training run, as in Agarwal et al.
(2021, "Deep RL at the edge of the statistical precipice"): each seed's score is its mean over the
repeats and the interval is over those scores (n = the number of seeds). Two groups of independent
trainings (e.g. two rewards): Welch's interval for the difference of the seeds' means.

With a single value there is no interval (NaN); with identical values the interval is that value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
T = "Student t"
WELCH = "Welch t"


@dataclass(frozen=True)
class Interval:
    """A mean and its 95 % interval, with the sample size and method it rests on."""

    mean: float
    low: float
    high: float
    n: int = 0
    method: str = T

    @property
    def excludes_zero(self) -> bool:
        return bool(self.low > 0 or self.high < 0)

    @property
    def basis(self) -> str:
        """What the interval rests on, for tables and reports: ``95 % Student t, n = 5``."""
        return f"{100 * CONFIDENCE:.0f} % {self.method}, n = {self.n}"


def mean_interval(values, seed: int = 0) -> Interval:
    """Mean of ``values`` with its 95 % Student t interval (NaN bounds for fewer than 2 values).

    ``seed`` is accepted for callers of the earlier bootstrap interval; the t interval draws nothing.
    """
    from scipy.special import stdtrit  # t.ppf without importing scipy.stats (a second per process)

    x = np.asarray(values, dtype=float).ravel()
    n = int(x.size)
    m = float(x.mean()) if n else math.nan
    if n < 2:
        return Interval(m, math.nan, math.nan, n)
    if np.all(x == x[0]):
        return Interval(m, m, m, n)
    half = float(stdtrit(n - 1, 0.5 + CONFIDENCE / 2) * x.std(ddof=1) / math.sqrt(n))
    return Interval(m, m - half, m + half, n)


def paired_difference(a, b, seed: int = 0) -> Interval:
    """Mean of ``a - b`` over paired samples, with its 95 % t interval."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples must have the same shape, got {a.shape} and {b.shape}")
    return mean_interval(a - b, seed)


def pooled_interval(samples, seed: int = 0) -> Interval:
    """Mean and interval of a group's ``samples`` (rows: training seeds, columns: repeats).

    One row: the interval over the repeats. Several rows: the interval over the rows' means
    (the training run is the unit; n = the number of seeds). The mean is over all samples.
    """
    x = np.atleast_2d(np.asarray(samples, dtype=float))
    if x.shape[0] == 1:
        return mean_interval(x[0], seed)
    ci = mean_interval(x.mean(axis=1), seed)
    return Interval(float(x.mean()), ci.low, ci.high, ci.n, ci.method)


def welch_difference(a, b) -> Interval:
    """Mean of ``a`` minus mean of ``b`` for independent samples: Welch's 95 % interval (n = both sizes)."""
    from scipy.special import stdtrit  # t.ppf without importing scipy.stats (a second per process)

    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    m = float(a.mean() - b.mean())
    n = int(a.size + b.size)
    if a.size < 2 or b.size < 2:
        return Interval(m, math.nan, math.nan, n, WELCH)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    if va + vb == 0:
        return Interval(m, m, m, n, WELCH)
    df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))  # Welch-Satterthwaite
    half = float(stdtrit(df, 0.5 + CONFIDENCE / 2) * math.sqrt(va + vb))
    return Interval(m, m - half, m + half, n, WELCH)


def group_difference(a, b, seed: int = 0) -> Interval:
    """Mean of group ``a`` minus group ``b`` with its 95 % interval (rows: seeds, columns: repeats).

    When either group has one row (a deterministic baseline, or one policy), the difference is
    paired by repeat: every row of the other group minus it, repeat by repeat, then
    :func:`pooled_interval`. When both have several rows (two trainings, e.g. two rewards), their
    seeds are independent: Welch's interval of the difference of the seeds' means.
    """
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"groups must have the same repeats, got {a.shape[1]} and {b.shape[1]}")
    if a.shape[0] == 1 or b.shape[0] == 1:
        return pooled_interval(a - b, seed)
    d = welch_difference(a.mean(axis=1), b.mean(axis=1))
    return Interval(float(a.mean() - b.mean()), d.low, d.high, d.n, d.method)


def slope_interval(x, y) -> Interval:
    """Least-squares slope of ``y`` on ``x`` with its 95 % t interval (n - 2 degrees of freedom); ``mean`` is the
    slope. NaN bounds for fewer than 3 points."""
    from scipy.special import stdtrit  # t.ppf without importing scipy.stats (a second per process)

    x, y = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    n = int(x.size)
    if n < 2 or np.ptp(x) == 0:
        return Interval(math.nan, math.nan, math.nan, n, "OLS slope, t")
    xc = x - x.mean()
    slope = float((xc * (y - y.mean())).sum() / (xc ** 2).sum())
    if n < 3:
        return Interval(slope, math.nan, math.nan, n, "OLS slope, t")
    resid = y - y.mean() - slope * xc
    se = math.sqrt(float((resid ** 2).sum()) / (n - 2) / float((xc ** 2).sum()))
    half = float(stdtrit(n - 2, 0.5 + CONFIDENCE / 2) * se)
    return Interval(slope, slope - half, slope + half, n, "OLS slope, t")
