"""The effort figures (mean thrust, thrust rate, power proxy, high-frequency thrust and the chatter flag) against
hand-computed values, and the verdict and its Pareto front on constructed runs."""

import numpy as np
import pandas as pd
import pytest

from asvctl.errors import InputError
from asvctl.metrics import metrics, verdict


def _log(f: np.ndarray, dt: float = 0.1) -> pd.DataFrame:
    n = len(f)
    t = np.arange(n) * dt
    zeros = np.zeros(n)
    cols = {"t": t, "x": zeros, "y": zeros, "psi": zeros, "x_ref": zeros + 0.01, "y_ref": zeros, "psi_ref": zeros}
    return pd.DataFrame({**cols, **{f"f{i + 1}": f[:, i] for i in range(4)}})


def test_mean_thrust_rate_and_power_by_hand():
    f = np.array([[1.0, -2.0, 0.0, 0.5], [2.0, -2.0, 1.0, -0.5], [0.0, 0.0, 1.0, 0.5]])
    m = metrics(_log(f))
    assert m.mean_thrust == pytest.approx(np.mean([3.5, 5.5, 1.5]))
    assert m.e_ave == pytest.approx(np.sqrt(m.mean_thrust))
    assert m.thrust_rate == pytest.approx(np.mean([1 + 0 + 1 + 1, 2 + 2 + 0 + 1]))
    power = [1 + 2 ** 1.5 + 0 + 0.5 ** 1.5, 2 ** 1.5 + 2 ** 1.5 + 1 + 0.5 ** 1.5, 0 + 0 + 1 + 0.5 ** 1.5]
    assert m.power == pytest.approx(np.mean(power))


def test_tracking_thrust_is_not_chatter_and_a_limit_cycle_is():
    t = np.arange(600) * 0.1  # 60 s: 3 periods at 0.05 Hz, 24 at 0.4 Hz (whole periods: no leakage)
    slow = np.tile((3.0 * np.sin(2 * np.pi * 0.05 * t))[:, None], (1, 4))
    m = metrics(_log(slow))
    assert m.hf_thrust == pytest.approx(0.0, abs=1e-9) and m.chatter == 0.0
    cycle = slow + np.tile((2.5 * np.sin(2 * np.pi * 0.4 * t))[:, None], (1, 4))
    m = metrics(_log(cycle))
    assert m.hf_thrust == pytest.approx(2.5 / np.sqrt(2), rel=1e-9)  # a sinusoid's RMS
    assert m.chatter == 1.0  # 1.77 N > 0.25 x 6 N
    assert metrics(_log(cycle), f_max=50.0).chatter == 0.0  # the same swing on a boat with 50 N thrusters


def _runs(table: dict[str, list[tuple[float, float]]]) -> pd.DataFrame:
    rows = [{"controller": c, "group": c, "repeat": r, "mean_error": e, "mean_thrust": f}
            for c, values in table.items() for r, (e, f) in enumerate(values)]
    return pd.DataFrame(rows)


def test_the_verdict_names_the_best_its_ties_and_the_pareto_front():
    runs = _runs({"a": [(1.0, 5.0), (1.2, 5.1), (1.1, 4.9), (1.3, 5.0)],   # accurate, expensive
                  "b": [(1.05, 3.0), (1.16, 3.1), (1.13, 2.9), (1.28, 3.0)],  # as accurate (paired), cheaper
                  "c": [(2.0, 4.0), (2.2, 4.1), (2.1, 3.9), (2.3, 4.0)],   # worse on both than b
                  "d": [(3.0, 1.0), (3.2, 1.1), (3.1, 0.9), (3.3, 1.0)]})  # the cheapest
    v = verdict(runs, "mean_error")
    assert v.best == "a" and v.ties == ("b",) and (v.n, v.method) == (4, "Student t")
    assert v.pareto == ("a", "b", "d")  # c is dominated by b
    cheap = verdict(runs, "mean_thrust")
    assert cheap.best == "d" and cheap.ties == () and cheap.cheaper == ()  # ranked by thrust: nothing cheaper
    noisy = _runs({"a": [(1.0, 5.0), (1.1, 3.0), (1.2, 5.0)], "b": [(1.5, 4.0), (1.6, 4.1), (1.7, 3.9)]})
    assert verdict(noisy).cheaper == ()  # b spends less on average, but its paired interval includes 0
    assert "deploy a" in v.text() and "cannot be told apart from it" in v.text()
    # the trade-off a ranking by error leaves out: b and d are on the front and spend less (paired, excluding 0)
    assert [c for c, _, _ in v.cheaper] == ["b", "d"]
    assert v.cheaper[0][1:] == pytest.approx((1 - 3.0 / 5.0, (1.05 + 1.16 + 1.13 + 1.28) / (1.0 + 1.2 + 1.1 + 1.3) - 1))
    assert v.lines()[-1] == ("  on the front at less thrust than a (interval excluding 0): b (40.0 % less mean "
                             "thrust, 0.4 % more mean error); d (80.0 % less mean thrust, 173.9 % more mean error); "
                             "weigh it, or rank by --criterion mean_thrust")
    assert v.as_dict()["cheaper"][1] == {"name": "d", "thrust_below": pytest.approx(0.8),
                                         "criterion_above": pytest.approx(3.15 / 1.15 - 1)}
    with pytest.raises(InputError, match="unknown criterion 'speed'; use one of mean_error"):
        verdict(runs, "speed")
    assert verdict(runs[runs.controller == "a"]) is None  # one controller: nothing to choose


def test_identical_repeats_are_said_to_give_exact_differences():
    runs = _runs({"a": [(2.0e-3, 1.6)] * 3, "b": [(2.0037e-3, 1.6)] * 3})  # calm water: every repeat the same
    v = verdict(runs, "mean_error")
    assert v.identical_repeats and v.best == "a" and v.ties == ()
    assert ("  the repeats are identical (nothing random in this setting: no noise, no disturbance), so the "
            "intervals have no width and any difference, however small, is exact") in v.lines()
    assert not verdict(_runs({"a": [(1.0, 1.0), (1.1, 1.0)], "b": [(2.0, 1.0), (2.0, 1.0)]})).identical_repeats


def test_a_controller_that_left_the_corridor_is_never_the_one_to_deploy():
    runs = _runs({"a": [(1.0, 5.0), (1.2, 5.1), (1.1, 4.9)], "b": [(2.0, 3.0), (2.1, 3.1), (2.2, 2.9)]})
    runs["left_corridor"] = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]  # a's second run left the 1 m corridor
    v = verdict(runs, "mean_error")
    assert v.best == "b" and v.left_corridor == ("a",) and v.deployable
    assert v.lines()[:3] == ["verdict by mean error (lower is better): deploy b",
                             "  left the 1 m corridor in at least one run, so not chosen: a",
                             "  Pareto front of mean error vs mean thrust: a, b"]  # no interval line: no rival
    runs["left_corridor"] = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0]  # and one of b's
    v = verdict(runs, "mean_error")
    assert v.best == "a" and not v.deployable and v.as_dict()["deployable"] is False
    assert v.lines()[0] == ("verdict by mean error (lower is better): deploy none: every controller left the 1 m "
                            "corridor in at least one run (the lowest: a)")
    runs["left_corridor"] = 0.0
    assert verdict(runs, "mean_error").lines()[0] == "verdict by mean error (lower is better): deploy a"
    # a third that stayed in: the leaver is not listed as a tie of the chosen one
    runs = pd.concat([runs, _runs({"c": [(1.1, 5.0), (1.3, 5.1), (1.2, 4.9)]})], ignore_index=True)
    runs["left_corridor"] = [0.0, 1.0, 0.0] + [0.0] * 6
    v = verdict(runs, "mean_error")
    assert v.best == "c"
    assert "a" not in v.ties and v.left_corridor == ("a",)


def test_selection_and_reporting_seeds_are_disjoint_and_a_selection_compare_is_flagged(tmp_path):
    from asvctl.evaluate import compare
    from asvctl.experiment import SELECTION_SEED_BASE, seed_purpose
    from asvctl.report import report
    from asvctl.sweep import Evaluation

    assert seed_purpose(Evaluation().seed) == "selection"  # the sweep chooses on its own repeats by default
    assert seed_purpose(0) == seed_purpose(SELECTION_SEED_BASE - 1) == "reporting"
    res = compare(["pid", "nmpc"], "line", scenario="paper", repeats=2, duration=3, seed=SELECTION_SEED_BASE + 1,
                  out_dir=tmp_path / "sel")
    assert res.settings["seed_purpose"] == "selection"
    assert "SELECTION SEEDS: base seed 1000001" in report(tmp_path / "sel")["md"].read_text()
    res = compare(["pid"], "line", scenario="paper", repeats=2, duration=3, seed=4, out_dir=tmp_path / "rep")
    assert res.settings["seed_purpose"] == "reporting"
    assert "SELECTION SEEDS" not in report(tmp_path / "rep")["md"].read_text()
