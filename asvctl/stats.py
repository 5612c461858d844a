"""Confidence intervals for summaries across repeats (and, later, training seeds): SPEC §13 "Statistics".

Intervals are 95 % bootstrap intervals from :func:`scipy.stats.bootstrap` (percentile method,
seeded), not hand-written resampling. A difference between two controllers is the mean of the
*paired* differences (the same repeat faced the same disturbance draws: common random numbers).
With a single value there is no interval (NaN).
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
