"""When is training long enough: the held-out curve's trend (a slope with its t interval) and --until-plateau."""

import math

import numpy as np
import pytest
from scipy import stats

from asvctl.rl.train import PLATEAU_WINDOW, learning_trend, trend_text


def _curve(errors, every=25):
    rows = []
    for k, e in enumerate(errors, start=1):  # an evaluated row every `every` episodes, others in between
        rows += [{"episode": k * every - 1, "eval_mean_error": math.nan},
                 {"episode": k * every, "eval_mean_error": e}]
    return rows


def test_the_trend_is_the_least_squares_slope_of_the_last_evaluations():
    rng = np.random.default_rng(0)
    errors = 0.05 - 0.002 * np.arange(12) + rng.normal(0, 0.0005, 12)  # still falling
    trend = learning_trend(_curve(errors))
    x, y = 25 * np.arange(5, 13), errors[-PLATEAU_WINDOW:]
    ref = stats.linregress(x, y)
    half = stats.t.ppf(0.975, PLATEAU_WINDOW - 2) * ref.stderr
    assert trend["slope_m_per_100"] == pytest.approx(100 * ref.slope, rel=1e-9)
    assert (trend["low"], trend["high"]) == pytest.approx((100 * (ref.slope - half), 100 * (ref.slope + half)), rel=1e-9)
    assert trend["improving"] and trend["evaluations"] == PLATEAU_WINDOW
    assert trend_text(trend).startswith("still improving: -8.")
    flat = learning_trend(_curve(0.02 + rng.normal(0, 0.0005, 12)))
    assert not flat["improving"] and trend_text(flat).startswith("plateau")
    assert learning_trend(_curve([0.1, 0.05, 0.03])) is None  # too few evaluations to tell


def test_until_plateau_stops_a_run_that_no_longer_improves(tmp_path):
    """No gradient step before 10 000 steps: the held-out error is the same at every evaluation, a plateau
    after the window of 8 evaluations; the run stops there, cleanly, long before its 200 episodes."""
    from typer.testing import CliRunner

    from asvctl.cli import app
    from asvctl.folders import read_counters

    (tmp_path / "tiny.toml").write_text("learning_starts = 100000\neval_duration = 1.0\n")
    res = CliRunner().invoke(app, ["train", "--config", str(tmp_path / "tiny.toml"), "--episodes", "200",
                                   "--eval-every", "1", "--until-plateau", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert "the held-out error stopped falling (--until-plateau)" in res.output
    assert "plateau (the slope's interval includes 0" in res.output
    episodes = read_counters(tmp_path / "r")["episodes"]
    assert PLATEAU_WINDOW <= episodes < 200
