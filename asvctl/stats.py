"""Confidence intervals for summaries across repeats and training seeds (docs/results.md).

Intervals are 95 % bootstrap intervals from :func:`scipy.stats.bootstrap` (percentile method,
seeded), not hand-written resampling. A difference between two controllers is the mean of the
*paired* differences (the same repeat faced the same disturbance draws: common random numbers).
With a single value there is no interval (NaN).

Several training seeds of one policy (a *group*): the unit of resampling is the training run,
as in Agarwal et al. (2021, "Deep RL at the edge of the statistical precipice"): each seed's
score is its mean over the repeats, and the interval is the bootstrap interval of the mean of
those scores. Resampling seeds x repeats as if they were independent would shrink the interval
by ignoring that runs of one seed share its network. With five seeds the percentile interval is
known to be somewhat narrow (coverage below 95 %); more seeds narrow it honestly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000


@dataclass(frozen=True)
class Interval:
    """A mean and its 95 % bootstrap interval."""

    mean: float
    low: float
    high: float

    @property
    def excludes_zero(self) -> bool:
        return bool(self.low > 0 or self.high < 0)


def mean_interval(values, seed: int = 0) -> Interval:
    """Mean of ``values`` with its 95 % percentile-bootstrap interval (NaN bounds for fewer than 2 values)."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float)
    m = float(x.mean()) if x.size else math.nan
    if x.size < 2:
        return Interval(m, math.nan, math.nan)
    if np.all(x == x[0]):
        return Interval(m, m, m)
    res = bootstrap((x,), np.mean, confidence_level=CONFIDENCE, n_resamples=RESAMPLES, method="percentile",
                    random_state=np.random.default_rng(seed))
    return Interval(m, float(res.confidence_interval.low), float(res.confidence_interval.high))


def paired_difference(a, b, seed: int = 0) -> Interval:
    """Mean of ``a - b`` over paired samples, with its 95 % bootstrap interval."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples must have the same shape, got {a.shape} and {b.shape}")
    return mean_interval(a - b, seed)


def pooled_interval(samples, seed: int = 0) -> Interval:
    """Mean and interval of a group's ``samples`` (rows: training seeds, columns: repeats).

    One row: the interval over the repeats. Several rows: the interval over the rows' means
    (the training run is the unit; see the module's docstring). The mean is over all samples.
    """
    x = np.atleast_2d(np.asarray(samples, dtype=float))
    if x.shape[0] == 1:
        return mean_interval(x[0], seed)
    ci = mean_interval(x.mean(axis=1), seed)
    return Interval(float(x.mean()), ci.low, ci.high)


def group_difference(a, b, seed: int = 0) -> Interval:
    """Mean of group ``a`` minus group ``b`` with its 95 % interval (rows: seeds, columns: repeats).

    When either group has one row (a deterministic baseline, or one policy), the difference is
    paired by repeat: every row of the other group minus it, repeat by repeat, then
    :func:`pooled_interval`. When both have several rows (two trainings, e.g. two rewards), their
    seeds are independent: the two-sample bootstrap of the difference of the seeds' means.
    """
    from scipy.stats import bootstrap

    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"groups must have the same repeats, got {a.shape[1]} and {b.shape[1]}")
    if a.shape[0] == 1 or b.shape[0] == 1:
        return pooled_interval(a - b, seed)
    ma, mb = a.mean(axis=1), b.mean(axis=1)
    m = float(a.mean() - b.mean())
    res = bootstrap((ma, mb), lambda x, y, axis=-1: x.mean(axis=axis) - y.mean(axis=axis), confidence_level=CONFIDENCE,
                    n_resamples=RESAMPLES, method="percentile", vectorized=True, paired=False,
                    random_state=np.random.default_rng(seed))
    return Interval(m, float(res.confidence_interval.low), float(res.confidence_interval.high))
