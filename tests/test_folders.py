"""Folders as units: compare and train folders are never left mixed, whatever happens to the writer.

Faults are injected from outside the product code: the CLI runs in a subprocess that
receives SIGKILL or SIGINT at a random moment (seeded, so a failure reproduces).
"""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.report import load_compare

runner = CliRunner()
CLI = [sys.executable, "-m", "asvctl.cli"]
COMPARE = ["compare", "pid", "nmpc", "--duration", "2", "--repeats", "3", "--scenario", "paper"]


def _compare(out: Path, *extra: str):
    return runner.invoke(app, [*COMPARE, "--out", str(out), *extra])


def test_compare_refuses_a_non_empty_folder_and_force_replaces_it_whole(tmp_path):
    out = tmp_path / "cmp"
    assert _compare(out).exit_code == 0
    first = (out / "summary.csv").read_text()
    res = _compare(out, "--seed", "7")
    assert res.exit_code == 2 and "already holds files; pass --force" in " ".join(res.output.split())
    assert (out / "summary.csv").read_text() == first  # untouched
    assert _compare(out, "--seed", "7", "--force").exit_code == 0
    assert (out / "summary.csv").read_text() != first
    assert json.loads((out / "settings.json").read_text())["seed"] == 7
    load_compare(out)  # consistent
    assert not list(tmp_path.glob(".cmp.*"))  # no staging folder or lock left


def test_a_failing_compare_leaves_the_old_folder_as_it_was(tmp_path):
    out = tmp_path / "cmp"
    assert _compare(out).exit_code == 0
    before = sorted(p.name for p in out.iterdir())
    # a controller that fails half-way: the policy is checked before any run, so use a vessel the drl policy refuses
    (tmp_path / "v.json").write_text(json.dumps({"schema": "asvctl.vessel/1", "m11": 12, "m22": 24, "m33": 1.5,
                                                 "d11": 6, "d22": 8, "d33": 1.35, "a": 0.45, "b": 0.9, "f_max": 4}))
    res = runner.invoke(app, ["compare", "pid", "drl", "--vessel", str(tmp_path / "v.json"), "--out", str(out),
                              "--force"])
    assert res.exit_code == 2
    assert sorted(p.name for p in out.iterdir()) == before


def test_report_refuses_mixed_folders(tmp_path):
    out = tmp_path / "cmp"
    assert _compare(out).exit_code == 0
    other = tmp_path / "other"
    assert runner.invoke(app, [*COMPARE, "--seed", "5", "--out", str(other)]).exit_code == 0
    # a log from another compare under the same name: metrics disagree with the summary
    shutil.copy(other / "pid-sinusoid-1.parquet", out / "pid-sinusoid-1.parquet")
    res = runner.invoke(app, ["report", str(out)])
    assert res.exit_code == 2 and "pid-sinusoid-1.parquet was changed after the compare wrote it" in " ".join(
        res.output.split())
    # a folder from before the checksums: the log's own metadata and figures give it away
    settings = json.loads((out / "settings.json").read_text())
    (out / "settings.json").write_text(json.dumps({k: v for k, v in settings.items() if k != "log_sha256"}))
    (out / "sha256.json").unlink()  # the checksums gone too: the logs' own metadata still tells
    settings = {k: v for k, v in settings.items() if k not in ("log_sha256", "seed_purpose")}
    (out / "settings.json").write_text(json.dumps(settings))
    res = runner.invoke(app, ["report", str(out)])
    assert res.exit_code == 2 and "log pid-sinusoid-1.parquet says seed" in " ".join(res.output.split())
    shutil.copy(other / "pid-sinusoid-1.parquet", out / "pid-sinusoid-1.parquet")
    # an extra log that no settings name
    shutil.copy(other / "nmpc-sinusoid-2.parquet", out / "nmpc-sinusoid-9.parquet")
    res = runner.invoke(app, ["report", str(other)])
    assert res.exit_code == 0
    res = runner.invoke(app, ["report", str(out)])
    assert res.exit_code == 2 and "nmpc-sinusoid-9.parquet is not part of this compare" in " ".join(res.output.split())
    # a damaged settings file
    (other / "settings.json").write_text('{"schema": "asvctl.compare/1", "controllers": 3}')
    res = runner.invoke(app, ["report", str(other)])
    assert res.exit_code == 2 and "settings.json is damaged" in " ".join(res.output.split())
    (other / "settings.json").write_text("{")
    res = runner.invoke(app, ["report", str(other)])
    assert res.exit_code == 2 and "settings.json is damaged (not valid JSON)" in " ".join(res.output.split())


def test_report_of_a_parent_folder_reports_every_compare_under_it(tmp_path):
    for name in ("a", "b"):
        assert runner.invoke(app, [*COMPARE[:3], "--duration", "1", "--repeats", "1", "--out",
                                   str(tmp_path / "out" / name)]).exit_code == 0
    res = runner.invoke(app, ["report", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "a" / "report.html").is_file() and (tmp_path / "out" / "b" / "report.html").is_file()


def _wait_for(path_glob, root: Path, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not list(root.glob(path_glob)):
        assert time.time() < deadline, f"{path_glob} never appeared"
        time.sleep(0.05)


@pytest.mark.parametrize("trial", range(3))
def test_kill_9_during_compare_leaves_the_folder_absent_or_complete(tmp_path, trial):
    rng = random.Random(trial)
    out = tmp_path / "cmp"
    proc = subprocess.Popen([*CLI, *COMPARE, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _wait_for(".cmp.partial-*/*.parquet", tmp_path)  # runs are being written
    time.sleep(rng.uniform(0.0, 1.5))
    proc.kill()
    proc.wait(timeout=30)
    if out.exists():  # it had finished: then it is complete
        load_compare(out)
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == (0 if out.exists() else 2)
    # the next compare into the same folder takes over the stale staging folder and succeeds
    assert _compare(out, "--force").exit_code == 0
    load_compare(out)
    assert not list(tmp_path.glob(".cmp.*"))


def test_sigint_during_compare_keeps_the_finished_repeats_and_says_so(tmp_path):
    out = tmp_path / "cmp"
    # nmpc included: Ctrl-C must get through while CasADi runs (asvctl.interrupts)
    cmd = [*CLI, "compare", "pid", "nmpc", "--duration", "3", "--repeats", "1000", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # pid of repeat 2 is written only after both runs of repeats 0 and 1 are in the summary rows
    _wait_for(".cmp.partial-*/pid-sinusoid-2.parquet", tmp_path)
    _wait_for(".cmp.partial-*/nmpc-sinusoid-5.parquet", tmp_path)  # and the NMPC is busy
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text  # kept what finished; the exit says it did not finish
    settings, summary, logs = load_compare(out)
    kept = settings["repeats"]
    assert settings["interrupted"] is True and 2 <= kept < 1000
    assert f"kept the {kept} of 1000 repeats" in " ".join(text.split())
    assert sorted(logs) == [(c, r) for c in ("nmpc", "pid") for r in range(kept)]
    assert len(summary[summary["repeat"] != "aggregate"]) == 2 * kept


def test_train_refuses_an_existing_run_folder_and_contradicting_resume_flags(tmp_path):
    run = tmp_path / "r"
    base = ["train", "--episodes", "2", "--eval-every", "2", "--out", str(run)]
    assert runner.invoke(app, base).exit_code == 0
    res = runner.invoke(app, base)
    assert res.exit_code == 2 and f"run folder {run} already holds a run; pass --resume" in " ".join(res.output.split())
    res = runner.invoke(app, ["train", "--episodes", "1", "--resume", str(run), "--reward", "simple"])
    assert res.exit_code == 2 and "--reward simple contradicts the run being resumed (reward = paper)" in " ".join(
        res.output.split())
    res = runner.invoke(app, ["train", "--episodes", "1", "--resume", str(run), "--train-freq", "1"])
    assert res.exit_code == 2 and "--train-freq 1 contradicts the run being resumed (train_freq = 4)" in " ".join(
        res.output.split())
    res = runner.invoke(app, ["train", "--episodes", "1", "--resume", str(run), "--seed", "0"])  # agrees: accepted
    assert res.exit_code == 0, res.output
    assert json.loads((run / "config.json").read_text())["episodes"] == 3  # the total
    old_policy = (run / "policy_last.pt").read_bytes()
    assert runner.invoke(app, [*base, "--force"]).exit_code == 0
    assert (run / "policy_last.pt").read_bytes() != old_policy
    assert list(pd.read_parquet(run / "learning_curve.parquet")["episode"]) == [1, 2]


def test_resume_continues_the_random_streams_and_the_totals(tmp_path):
    """2 episodes + resume 2 draws the same 4 episodes (trajectory, start, disturbances) as 4 in one go."""
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert runner.invoke(app, ["train", "--episodes", "4", "--eval-every", "2", "--out", str(whole)]).exit_code == 0
    assert runner.invoke(app, ["train", "--episodes", "2", "--eval-every", "2", "--out", str(split)]).exit_code == 0
    first = pd.read_parquet(split / "learning_curve.parquet")
    assert runner.invoke(app, ["train", "--episodes", "2", "--resume", str(split)]).exit_code == 0
    a = pd.read_parquet(whole / "learning_curve.parquet")
    b = pd.read_parquet(split / "learning_curve.parquet")
    assert list(b["episode"]) == [1, 2, 3, 4]
    assert list(a["episode_seed"]) == list(b["episode_seed"])  # not a replay of episodes 1-2
    assert len(set(b["episode_seed"])) == 4
    assert b["wall_s"].iloc[2] > first["wall_s"].iloc[-1]  # wall time keeps counting
    assert b["steps"].is_monotonic_increasing


def test_kill_9_during_train_leaves_a_resumable_folder(tmp_path, tiny_train):
    run = tmp_path / "r"
    proc = subprocess.Popen([*CLI, "train", *tiny_train, "--episodes", "100000", "--eval-every", "2",
                             "--out", str(run)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for("checkpoint.json", run, timeout=180)
    time.sleep(random.Random(1).uniform(0.0, 2.0))
    proc.kill()
    proc.wait(timeout=30)
    done = json.loads((run / "checkpoint.json").read_text())["episodes"]
    res = runner.invoke(app, ["train", "--episodes", "2", "--resume", str(run)])
    assert res.exit_code == 0, res.output
    curve = pd.read_parquet(run / "learning_curve.parquet")
    assert list(curve["episode"]) == list(range(1, done + 3))  # rows after the checkpoint were dropped, none doubled


def test_a_second_writer_of_a_compare_folder_is_refused(tmp_path):
    from asvctl.fileio import folder_lock

    out = tmp_path / "cmp"
    with folder_lock(out):  # another process's compare holds the folder
        res = subprocess.run([*CLI, *COMPARE, "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "is being written by another asvctl process" in res.stderr and not out.exists()


def test_a_stop_request_ends_training_between_steps_and_the_run_resumes(tmp_path):
    """train(stop=...) returns like Ctrl-C (interrupted, checkpoint and policy written); --resume finishes it."""
    from asvctl.rl.train import TrainConfig, train

    cfg = TrainConfig(episodes=4, eval_every=2, eval_duration=3.0, learning_starts=100)
    run = tmp_path / "r"
    after = []

    def stop() -> bool:  # asked a few steps into episode 3, after the checkpoint of episode 2
        if (run / "checkpoint.json").is_file():
            after.append(1)
        return len(after) > 5

    res = train(cfg, run, stop=stop)
    assert res.interrupted and res.episodes == 2 and len(after) == 6
    assert (run / "policy.pt").is_file() and json.loads((run / "checkpoint.json").read_text())["episodes"] == 2
    res = train(TrainConfig(**{**cfg.__dict__, "episodes": 2}), run, resume=True)
    assert not res.interrupted and res.episodes == 4
    assert list(pd.read_parquet(run / "learning_curve.parquet")["episode"]) == [1, 2, 3, 4]


def test_a_run_folder_from_before_the_speed_round_resumes_with_the_settings_it_was_trained_with(tmp_path):
    """config.json without train_freq / gradient_steps / fused_adam: those runs used 1, 1 and the plain Adam,
    so a resume keeps them (not today's defaults 4, 1, fused)."""
    run = tmp_path / "old"
    args = ["train", "--episodes", "2", "--eval-every", "2", "--train-freq", "1", "--no-fused-adam", "--threads",
            "1", "--out", str(run)]
    assert runner.invoke(app, args).exit_code == 0
    cfg = json.loads((run / "config.json").read_text())
    for key in ("train_freq", "gradient_steps", "fused_adam"):  # as an older asvctl wrote it
        del cfg[key]
    (run / "config.json").write_text(json.dumps(cfg))
    res = runner.invoke(app, ["train", "--episodes", "1", "--resume", str(run), "--train-freq", "4"])
    assert res.exit_code == 2 and "--train-freq 4 contradicts the run being resumed (train_freq = 1)" in " ".join(
        res.output.split())
    res = runner.invoke(app, ["train", "--episodes", "1", "--resume", str(run), "--threads", "1"])
    assert res.exit_code == 0, res.output
    cfg = json.loads((run / "config.json").read_text())
    assert (cfg["train_freq"], cfg["gradient_steps"], cfg["fused_adam"], cfg["episodes"]) == (1, 1, False, 3)


def test_a_resume_during_the_warm_up_continues_its_random_actions(tmp_path):
    """Before learning_starts the actions are the action space's own random draws: a resumed run continues that
    stream too, so 2 + 1 episodes are the 3 of one run, to the bit (found by a new user's trial, with 8 + 1)."""
    import pandas as pd

    from asvctl.rl.train import TrainConfig, train

    cfg = TrainConfig(episodes=3, eval_every=1, eval_duration=1.0, threads=1)
    train(cfg, tmp_path / "one")
    train(TrainConfig(**{**cfg.__dict__, "episodes": 2}), tmp_path / "two")
    train(TrainConfig(**{**cfg.__dict__, "episodes": 1}), tmp_path / "two", resume=True)
    a = pd.read_parquet(tmp_path / "one" / "learning_curve.parquet")
    b = pd.read_parquet(tmp_path / "two" / "learning_curve.parquet")
    cols = ["episode", "steps", "return", "length", "episode_seed", "eval_mean_error"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
