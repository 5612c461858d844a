"""compare with several policies (pooled as training seeds) and several trajectories; the pooled statistics."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.evaluate import compare, resolve_policies
from asvctl.report import load_compare, report
from asvctl.stats import group_difference, mean_interval, paired_difference, pooled_interval

runner = CliRunner()


def test_pooled_interval_is_over_the_seeds_means():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 3))
    ci = pooled_interval(x, seed=4)
    ref = mean_interval(x.mean(axis=1), seed=4)
    assert ci.mean == pytest.approx(x.mean(), rel=1e-12)
    assert (ci.low, ci.high) == (ref.low, ref.high)
    one = pooled_interval(x[:1], seed=4)  # one seed: over its repeats
    assert (one.low, one.high) == (mean_interval(x[0], seed=4).low, mean_interval(x[0], seed=4).high)


def test_group_difference_pairs_by_repeat_against_one_row_and_not_between_two_trainings():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(1, 4))
    seeds = base + 0.5 + 0.01 * rng.normal(size=(5, 4))  # common repeats: the pairing removes the repeat noise
    d = group_difference(seeds, base)
    assert d.mean == pytest.approx(0.5, abs=0.01) and d.excludes_zero and d.high - d.low < 0.05
    one = group_difference(seeds[:1], base)
    ref = paired_difference(seeds[0], base[0])
    assert (one.mean, one.low, one.high) == (ref.mean, ref.low, ref.high)
    a, b = rng.normal(0.0, 1.0, size=(6, 3)), rng.normal(0.0, 1.0, size=(6, 3))
    same = group_difference(a, b)
    assert same.mean == pytest.approx(a.mean() - b.mean(), rel=1e-12) and not same.excludes_zero
    assert group_difference(a + 5.0, b).excludes_zero


def test_several_policies_are_one_controller_each_and_pool_into_one_group(tmp_path):
    res = compare(["drl", "pid"], "sinusoid", policy=["default", "simple", "robust"], repeats=2, seed=1,
                  duration=4.0, out_dir=tmp_path / "c")
    assert res.settings["controllers"] == ["drl[default]", "drl[simple]", "drl[robust]", "pid"]
    assert res.settings["groups"] == {"drl[default]": "drl", "drl[simple]": "drl", "drl[robust]": "drl", "pid": "pid"}
    s = res.summary.set_index("controller")
    per_policy = [s.loc[f"drl[{n}]", "mean_error"] for n in ("default", "simple", "robust")]
    assert s.loc["drl", "repeat"] == "pooled" and s.loc["drl", "members"] == 3
    assert s.loc["drl", "mean_error"] == pytest.approx(np.mean(per_policy), rel=1e-12)
    ci = mean_interval(per_policy, seed=1)
    assert (s.loc["drl", "mean_error_ci_low"], s.loc["drl", "mean_error_ci_high"]) == (ci.low, ci.high)
    d = res.differences.set_index("metric").loc["mean_error"]
    assert (d["controller"], d["minus"], d["seeds"]) == ("pid", "drl", 3)
    runs = res.runs
    pid = runs[runs.controller == "pid"].sort_values("repeat").mean_error.to_numpy()
    paired = [pid - runs[runs.controller == f"drl[{n}]"].sort_values("repeat").mean_error.to_numpy()
              for n in ("default", "simple", "robust")]
    assert d["mean_difference"] == pytest.approx(np.mean(paired), rel=1e-12)
    settings, summary, logs = load_compare(tmp_path / "c")  # the pooled row is not a run: the folder is consistent
    assert len(logs) == 8
    files = report(tmp_path / "c")
    assert {"repeats", "metrics"} <= set(files)


def test_policy_files_and_run_folders_are_labelled_by_their_run(tmp_path):
    from asvctl.controllers.policy import shipped_policy_path

    run = tmp_path / "paper-seed3"
    run.mkdir()
    (run / "policy.pt").write_bytes(shipped_policy_path("default").read_bytes())
    entries = resolve_policies([run, run / "policy.pt", shipped_policy_path("simple")])
    assert [(e.label, e.group) for e in entries] == [("paper-seed3", ""), ("paper-seed3.1", ""),
                                                     ("simple-policy", "")]
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["compare", "drl", "--policy", str(empty), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.output.strip() == (f"error: --policy {empty} is a folder without policy.pt; give a policy file, "
                                  "a run folder or a sweep folder")


def test_several_trajectories_write_one_compare_folder_each(tmp_path):
    out = tmp_path / "multi"
    res = runner.invoke(app, ["compare", "pid", "--trajectory", "line", "c-curve", "--repeats", "1", "--duration",
                              "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["c-curve", "line", "summary.csv"]
    table = pd.read_csv(out / "summary.csv")
    assert sorted(set(table.trajectory)) == ["c-curve", "line"]
    for name in ("line", "c-curve"):
        settings = json.loads((out / name / "settings.json").read_text())
        assert settings["trajectory_name"] == name
        mine = table[(table.trajectory == name) & (table.repeat == "aggregate")].mean_error.iloc[0]
        theirs = pd.read_parquet(out / name / "summary.parquet")
        assert mine == theirs[theirs.repeat == "aggregate"].mean_error.iloc[0]
    # the repeated form is the same command
    again = runner.invoke(app, ["compare", "pid", "-t", "line", "-t", "c-curve", "--repeats", "1", "--duration", "3",
                                "--out", str(tmp_path / "again")])
    assert again.exit_code == 0
    same = pd.read_csv(tmp_path / "again" / "summary.csv")
    cols = [c for c in table.columns if not c.startswith("compute")]  # wall times differ run to run
    assert same[cols].equals(table[cols])
    rep = runner.invoke(app, ["report", str(out)])
    assert rep.exit_code == 0 and rep.output.count("report written to") == 2
