"""Student t intervals: against scipy's t test, their coverage by simulation, paired and Welch differences,
and in compare folders."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from asvctl.stats import group_difference, mean_interval, paired_difference, welch_difference


def test_the_interval_is_scipys_one_sample_t_interval():
    x = np.random.default_rng(0).normal(5.0, 2.0, 7)
    ci = mean_interval(x)
    ref = stats.ttest_1samp(x, 0.0).confidence_interval(0.95)
    assert (ci.low, ci.high) == pytest.approx((ref.low, ref.high), rel=1e-12)
    assert (ci.n, ci.method, ci.basis) == (7, "Student t", "95 % Student t, n = 7")


def test_welch_difference_is_scipys_welch_interval():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 1.0, 5), rng.normal(0.0, 3.0, 4)
    d = welch_difference(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert (d.low, d.high) == pytest.approx((ref.low, ref.high), rel=1e-12)
    assert d.n == 9 and d.method == "Welch t"
    g = group_difference(np.tile(a[:, None], (1, 3)), np.tile(b[:, None], (1, 3)))  # seeds x repeats
    assert (g.low, g.high) == pytest.approx((ref.low, ref.high), rel=1e-12)


# The coverage study: 4000 samples per case; the standard error of a coverage near 95 % is 0.34 points, so
# "within 3 points" fails only for a real bias. Skewed: gamma with shape 4 (skewness 1), about what the
# tracking errors of repeats show; heavier skew (lognormal, sigma 0.5: skewness 1.75) gives 91-92 %
# (docs/statistics.md).
DISTRIBUTIONS = {"normal": (lambda rng, size: rng.normal(2.0, 0.5, size), 2.0),
                 "skewed": (lambda rng, size: rng.gamma(4.0, 0.5, size), 2.0)}


@pytest.mark.parametrize("n", [3, 4, 5, 10])
@pytest.mark.parametrize("dist", sorted(DISTRIBUTIONS))
def test_the_95_percent_interval_covers_95_percent(dist, n):
    draw, truth = DISTRIBUTIONS[dist]
    rng = np.random.default_rng(100 + n)
    hits = 0
    for _ in range(4000):
        ci = mean_interval(draw(rng, n))
        hits += ci.low <= truth <= ci.high
    assert abs(hits / 4000 - 0.95) <= 0.03, hits / 4000


def test_paired_and_welch_differences_cover_95_percent():
    rng = np.random.default_rng(7)
    paired = welch = 0
    for _ in range(3000):
        common = rng.normal(0.0, 1.0, 3)  # the repeat's disturbance, shared by both controllers
        a, b = common + 0.3 + rng.normal(0, 0.2, 3), common + rng.normal(0, 0.2, 3)
        d = paired_difference(a, b)
        paired += d.low <= 0.3 <= d.high
        w = welch_difference(rng.normal(0.3, 1.0, 4), rng.normal(0.0, 2.0, 5))
        welch += w.low <= 0.3 <= w.high
    assert abs(paired / 3000 - 0.95) <= 0.03 and abs(welch / 3000 - 0.95) <= 0.03


def test_paired_differences_and_degenerate_samples():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    d = paired_difference(a + 0.5 + np.array([0.01, -0.01, 0.02, -0.02]), a)
    assert d.mean == pytest.approx(0.5) and d.excludes_zero and 0.47 <= d.low <= d.high <= 0.53
    assert not paired_difference(a, a[::-1]).excludes_zero
    one = mean_interval([0.3])
    assert one.mean == 0.3 and math.isnan(one.low) and math.isnan(one.high) and not one.excludes_zero
    assert mean_interval([2.0, 2.0, 2.0]) == (type(one))(2.0, 2.0, 2.0, 3)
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
    ref = stats.ttest_rel(runs["nmpc"], runs["pid"]).confidence_interval(0.95)
    assert (diff["ci_low"], diff["ci_high"]) == pytest.approx((ref.low, ref.high), rel=1e-9)
    assert (diff["ci_n"], diff["ci_method"]) == (4, "paired t")
    for c in ("pid", "nmpc"):
        ref = stats.ttest_1samp(runs[c], 0.0).confidence_interval(0.95)
        assert (agg.loc[c, "mean_error_ci_low"], agg.loc[c, "mean_error_ci_high"]) == pytest.approx(
            (ref.low, ref.high), rel=1e-9)
        assert (agg.loc[c, "ci_n"], agg.loc[c, "ci_method"]) == (4, "Student t")
    md = report(tmp_path / "c")["md"].read_text()
    assert "95 % Student t interval" in md and "n = 4" in md and "nmpc minus pid, mean error" in md


def test_group_samples_equals_pandas_pivot_table():
    """The seeds x repeats table (rows and columns in order of appearance, means of duplicates, NaN where a run is
    missing) against pandas' own pivot_table, on random tables."""
    import numpy as np
    import pandas as pd

    from asvctl.metrics import group_samples

    rng = np.random.default_rng(0)
    for _ in range(100):
        n = int(rng.integers(1, 30))
        df = pd.DataFrame({"controller": rng.choice(["b", "a", "c", "d"], n), "repeat": rng.choice([3, 1, 2, 0], n),
                           "x": rng.normal(size=n), "group": "g"})
        want = df.pivot_table(index="controller", columns="repeat", values="x", sort=False).to_numpy(dtype=float)
        np.testing.assert_allclose(group_samples(df, "g", "x"), want)
