"""`asvctl tune` on a real local Ray with Optuna's sampler: the best settings are the best trial's and reproduce
through compare, a rerun resumes without trying again, bad input is one line before any trial."""

import json
import os
import subprocess
import sys

import pandas as pd
import pytest

pytest.importorskip("ray")
pytest.importorskip("optuna")

TINY = ["--trials", "2", "--repeats", "1", "--duration", "3", "--cpus", "1", "--trajectory", "line"]


def asvctl(*args, cwd):
    return subprocess.run([sys.executable, "-m", "asvctl", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300, env={**os.environ, "COLUMNS": "100"})


def test_a_tune_writes_its_best_trial_which_compare_reproduces_and_a_rerun_resumes(tmp_path):
    """Long for a reason (about 20 s): a Ray start and Ray Tune's own, the floor of any tune."""
    res = asvctl("tune", "pid", "--space", "kp[0]=0.3:3:log", "--space", "kv[0]=0.5:5", *TINY, "--out", "tn",
                 cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    trials = pd.read_csv(tmp_path / "tn" / "trials.csv")
    assert len(trials) == 2 and set(trials.columns) >= {"setting.kp[0]", "setting.kv[0]", "score", "mean_error"}
    assert (trials["score"] == trials["mean_error"]).all()  # criterion error
    assert trials["setting.kp[0]"].between(0.3, 3).all() and trials["setting.kv[0]"].between(0.5, 5).all()
    best = json.loads((tmp_path / "tn" / "best.json").read_text())
    row = trials.loc[trials.score.idxmin()]
    assert best["schema"] == "asvctl.settings/1" and best["controller"] == "pid"
    assert best["settings"]["kp"][0] == pytest.approx(row["setting.kp[0]"], rel=1e-12)
    assert best["settings"]["kv"] == [pytest.approx(row["setting.kv[0]"], rel=1e-12), 2.0, 3.0]  # others: defaults
    # the best trial again, through compare on the same selection seed: the same figure
    res = asvctl("compare", "pid:config=tn/best.json", "--trajectory", "line", "--repeats", "1", "--duration", "3",
                 "--seed", "2000001", "--out", "c", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "is a selection seed" in res.stderr
    summary = pd.read_csv(tmp_path / "c" / "summary.csv")
    assert summary.loc[summary.repeat == "aggregate", "mean_error"].iloc[0] == pytest.approx(row["mean_error"],
                                                                                            rel=1e-9)
    before = (tmp_path / "tn" / "trials.csv").read_text()
    res = asvctl("tune", "pid", "--space", "kp[0]=0.3:3:log", "--space", "kv[0]=0.5:5", *TINY, "--out", "tn",
                 cwd=tmp_path)  # the same command again: nothing is tried again
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "tn" / "trials.csv").read_text() == before
    timing = json.loads((tmp_path / "tn" / "timing.json").read_text())
    assert len(timing["sessions"]) == 1  # every trial had finished: the rerun started no Ray, changed nothing


@pytest.mark.parametrize("args, message", [
    (["--space", "kq=1:2"], "controller 'pid' has no setting 'kq'; it takes kp, ki, kv, i_max"),
    (["--space", "i_max=2:1"], "--space i_max=2:1: the range is empty or inverted (2 to 1); give LOW < HIGH"),
    (["--space", "i_max=1:1"], "the range is empty or inverted"),
    (["--space", "i_max=0:1:log"], "a log range must be above 0"),
    (["--space", "kp=1:2"], "--space kp: kp is not a number; name an element, e.g. kp[0]"),
    (["--space", "kp[5]=1:2"], "kp is not a list with an element 5"),
    (["--trials", "0"], "--trials must be"),
    (["--criterion", "speed"], "unknown criterion 'speed'; use one of error, mean_thrust"),
    (["--seed", "4"], "--seed 4 is a reporting seed"),
])
def test_bad_tunes_are_one_line_and_start_nothing(tmp_path, args, message):
    res = asvctl("tune", "pid", "--out", "tn", *args, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.stderr and message in lines[0], res.stderr
    assert not (tmp_path / "tn").exists()


def test_a_preset_is_a_settings_file_shipped_with_asvctl(tmp_path, monkeypatch):
    from asvctl.controllers import make_controller
    from asvctl.errors import InputError
    from asvctl.registry import presets

    for name in ("pid", "nmpc-offset-free"):
        assert "tuned" in presets(name)
        doc = json.loads((__import__("asvctl.registry").registry.PRESETS / f"{name}-tuned.json").read_text())
        ctrl = make_controller(f"{name}:config=tuned")
        got = ctrl.settings()
        for key, value in doc["settings"].items():
            assert (list(got[key]) if isinstance(got[key], tuple) else got[key]) == value, key
    with pytest.raises(InputError, match="config=best is neither a settings file nor a preset of pid"):
        make_controller("pid:config=best")
    assert make_controller("pid:config=tuned,kp=[1,1,1]").settings()["kp"] == (1.0, 1.0, 1.0)  # the spec wins
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tuned").write_text('{"kp": [0.1, 0.1, 0.1]}')  # a local file named like the preset: ambiguous
    with pytest.raises(InputError, match="config=tuned names both a file here and the shipped preset tuned; write "
                                         "config=./tuned for the file"):
        make_controller("pid:config=tuned")
    assert make_controller("pid:config=./tuned").settings()["kp"] == (0.1, 0.1, 0.1)


def test_a_tune_of_the_estimator_fed_nmpc_is_checked_with_the_estimators_disturbance():
    """nmpc-offset-free:disturbance_source=estimator needs the estimator's disturbance: with --estimator ekf the
    check passes (its probe gets one), without it the check says what to pass."""
    from asvctl.errors import InputError
    from asvctl.tune import TuneSpec, check, parse_param

    spec = TuneSpec("nmpc-offset-free:disturbance_source=estimator", (parse_param("q_pos=2:200:log"),),
                    estimator="ekf:wave_freq=0.8")
    check(spec)
    with pytest.raises(InputError, match="needs an estimator with a disturbance estimate"):
        check(TuneSpec(spec.controller, spec.space))


def test_the_blends_share_and_schedule_can_be_tuned():
    """hybrid's blend defaults to None (the design's own share), its gate and blend_high to "auto": each is still
    a number tune may search, behind an estimator; without one, each given is refused as track refuses it."""
    from asvctl.errors import InputError
    from asvctl.tune import TuneSpec, check, parse_param

    for space in ("blend=0:0.3", "blend_high=0.1:0.6", "gate=0.05:0.2", "wander_low=0.4:0.7"):
        check(TuneSpec("hybrid", (parse_param(space),), estimator="ekf"))
    check(TuneSpec("hybrid", (parse_param("blend=0:0.3"),)))  # the share acts without an estimate too
    for space in ("wander_low=0.4:0.7", "blend_high=0.1:0.6", "gate=0.05:0.2"):  # each needs the estimate
        setting = space.split("=")[0]
        with pytest.raises(InputError, match=f"hybrid setting {setting} needs the estimator's disturbance estimate; "
                                             "run with --estimator ekf"):
            check(TuneSpec("hybrid", (parse_param(space),)))


def test_the_nmpc_presets_derived_from_tuned_are_what_their_records_say():
    """tuned-least: the tuned weights with allocation least; robust-blend-base: the tuned preset with the base
    weights of the best trial benchmarks/results/hybrid_search.json records (the preset's provenance)."""
    from pathlib import Path

    from asvctl.controllers import make_controller

    root = Path(__file__).resolve().parents[1]
    tuned = make_controller("nmpc-offset-free:config=tuned").settings()
    least = make_controller("nmpc-offset-free:config=tuned-least").settings()
    assert least == {**tuned, "allocation": "least"}
    best = json.loads((root / "benchmarks" / "results" / "hybrid_search.json").read_text())["best"]
    changed = dict(kv.split("=") for kv in best["base"].split(",")[1:])
    assert set(changed) == {"r_l1", "q_pos", "r_rate"}
    base = make_controller("nmpc-offset-free:config=robust-blend-base").settings()
    assert base == {**tuned, **{k: float(v) for k, v in changed.items()}}
    assert best["params"]["policy"] == "robust" and best["score"] < 1.01
