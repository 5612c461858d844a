"""Bootstrap intervals: against the normal-theory interval, paired differences, and in compare folders."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from asvctl.stats import mean_interval, paired_difference


def test_the_interval_of_a_large_sample_matches_the_normal_theory_one():
    x = np.random.default_rng(0).normal(5.0, 2.0, 400)
    ci = mean_interval(x)
    half = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
    assert ci.mean == pytest.approx(x.mean())
    assert ci.low == pytest.approx(x.mean() - half, abs=0.1 * half)
    assert ci.high == pytest.approx(x.mean() + half, abs=0.1 * half)
    assert mean_interval(x, seed=3) == mean_interval(x, seed=3)  # seeded


def test_paired_differences_and_degenerate_samples():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    d = paired_difference(a + 0.5 + np.array([0.01, -0.01, 0.02, -0.02]), a)
    assert d.mean == pytest.approx(0.5) and d.excludes_zero and 0.48 <= d.low <= d.high <= 0.52
    assert not paired_difference(a, a[::-1]).excludes_zero
    one = mean_interval([0.3])
    assert one.mean == 0.3 and math.isnan(one.low) and math.isnan(one.high) and not one.excludes_zero
    assert mean_interval([2.0, 2.0, 2.0]) == (type(one))(2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="same shape"):
        paired_difference([1, 2], [1, 2, 3])


def test_compare_writes_intervals_and_paired_differences(tmp_path):
    from asvctl.evaluate import compare
    from asvctl.report import report

    res = compare(["pid", "nmpc"], "line", scenario="paper", repeats=4, duration=10, out_dir=tmp_path / "c")
    runs = res.runs.pivot(index="repeat", columns="controller", values="mean_error")
    diff = pd.read_csv(tmp_path / "c" / "differences.csv").set_index("metric").loc["mean_error"]
    assert diff["mean_difference"] == pytest.approx((runs["nmpc"] - runs["pid"]).mean())
    assert diff["ci_low"] <= diff["mean_difference"] <= diff["ci_high"]
    agg = res.summary.set_index("controller")
    for c in ("pid", "nmpc"):
        assert agg.loc[c, "mean_error_ci_low"] <= agg.loc[c, "mean_error"] <= agg.loc[c, "mean_error_ci_high"]
        assert runs[c].min() <= agg.loc[c, "mean_error_ci_low"] and agg.loc[c, "mean_error_ci_high"] <= runs[c].max()
    md = report(tmp_path / "c")["md"].read_text()
    assert "95 % bootstrap interval" in md and "nmpc minus pid, mean error" in md
