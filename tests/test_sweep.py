"""`asvctl sweep` on a real local Ray: the smoke grid, failures, resumption after a killed driver, bad input."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import ttest_1samp
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.evaluate import metrics
from asvctl.logs import read_log
from asvctl.sweep import SweepSpec, expand, parse_seeds

pytest.importorskip("ray")

runner = CliRunner()
#: tiny runs: two episodes, no gradient step before 100 env steps, 3 s evaluations
TINY = ["--episodes", "2", "--eval-every", "1", "--set", "eval_duration=3", "--set", "learning_starts=100",
        "--duration", "5", "--repeats", "2"]


def asvctl(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "asvctl", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, env={**os.environ, "COLUMNS": "100"})


def one_line_error(res) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in res.stderr + res.stdout
    assert len(lines) == 1, res.stderr
    return lines[0]


def test_seed_lists():
    assert parse_seeds(["0-4"]) == [0, 1, 2, 3, 4]
    assert parse_seeds(["0,2,7"]) == [0, 2, 7]
    assert parse_seeds(["1", "3-4"]) == [1, 3, 4]


def test_grid_expansion_names_runs_and_groups():
    runs = expand(SweepSpec({"episodes": 5}, {"seed": [0, 1], "reward": ["paper", "simple"]}))
    assert [r.run_id for r in runs] == ["reward-paper_seed-0", "reward-paper_seed-1", "reward-simple_seed-0",
                                        "reward-simple_seed-1"]
    assert [r.group for r in runs] == ["reward-paper", "reward-paper", "reward-simple", "reward-simple"]
    assert {r.config["episodes"] for r in runs} == {5}
    assert [r.config["reward"] for r in runs] == ["paper", "paper", "simple", "simple"]


def test_a_toml_file_gives_the_same_sweep_as_the_options(tmp_path):
    f = tmp_path / "ablation.toml"
    f.write_text('[train]\nepisodes = 600\n\n[grid]\nseed = [0, 1, 2, 3, 4]\nreward = ["paper", "simple"]\n\n'
                 '[evaluate]\ntrajectories = ["sinusoid", "c-curve", "line"]\nbaselines = ["nmpc"]\n')
    spec = SweepSpec.from_file(f)
    assert [r.run_id for r in expand(spec)] == [f"reward-{r}_seed-{s}" for r in ("paper", "simple") for s in range(5)]
    assert spec.evaluation.trajectories == ("sinusoid", "c-curve", "line")


@pytest.mark.parametrize("args, message", [
    (["--seeds", ","], "error: the grid is empty: axis 'seed' has no values"),
    (["--episodes", "2"], "error: the grid is empty: give --seeds, --reward, --scenario, --randomize or "
                          "--set FIELD=V1,V2"),
    (["--seeds", "0-1", "--set", "lr=0.1,0.2"], "error: unknown TrainConfig field 'lr' in the sweep's grid; fields: "),
    (["--seeds", "0-1", "--set", "lr=0.1"], "error: unknown TrainConfig field 'lr' in the sweep's train; fields: "),
    (["--seeds", "0-1", "--set", "batch_size=0,64"], "error: run batch_size-0_seed-0: --batch-size must be at least 1"),
    (["--seeds", "x"], "error: --seeds 'x' is not a seed list; write e.g. 0-4 or 0,2,7"),
    (["--seeds", "0", "--address", "127.0.0.1:1"], "error: cannot reach a Ray cluster at 127.0.0.1:1 (Connection "
                                                   "refused); start one there with `ray start --head`, or leave "
                                                   "--address out for a local Ray"),
    (["--seeds", "0", "--address", "nohost"], "error: --address 'nohost' is not HOST:PORT"),
    (["--seeds", "0", "-t", "spiral"], "error: unknown trajectory 'spiral'"),
    (["--seeds", "0", "--baseline", "lqr"], "error: unknown controller 'lqr'"),
    (["--seeds", "0", "--config", "missing.toml"], "error: --config missing.toml: sweep file does not exist"),
])
def test_bad_sweeps_are_one_line_and_start_nothing(tmp_path, args, message):
    import ray

    out = tmp_path / "sw"
    res = runner.invoke(app, ["sweep", "train", *args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(message), res.output
    assert not out.exists()  # nothing written
    assert not ray.is_initialized()  # nothing started


@pytest.fixture(scope="module")
def lab_cluster():
    """One cluster for this module's Ray tests on a worker: a Ray start less where both land on one worker
    (with ``--dist loadgroup`` they always do; the default ``--dist load`` measured faster overall)."""
    with ray_cluster() as address:
        yield address


@pytest.mark.xdist_group("ray-cluster")
def test_smoke_sweep_then_a_failing_run_is_recorded_and_the_others_finish(tmp_path, lab_cluster):
    """Long for a reason (about 30 s): the 2 x 2 smoke grid on a real local Ray beside another Ray, then a rerun."""
    import shutil

    out = tmp_path / "sw"
    args = ["sweep", "train", "--seeds", "0-1", "--reward", "paper", "simple", *TINY, "--baseline", "pid",
            "--out", str(out)]
    # another Ray on this machine (lab_cluster): without --address the sweep still starts its own
    t0 = time.time()
    res = asvctl(*args, cwd=tmp_path)
    elapsed = time.time() - t0
    assert res.returncode == 0, res.stderr
    assert elapsed < 180  # the 2 x 2 smoke target, Ray start-up included
    assert "differences (each group minus the first" in res.stdout and "Welch t, n = 4" in res.stdout
    assert json.loads((out / "sweep.json").read_text())["ray_address"].startswith("local")
    assert json.loads((out / "timing.json").read_text())["cpus"] == os.cpu_count()  # not the other Ray's 1 CPU
    runs = pd.read_csv(out / "runs.csv").set_index("run_id")
    assert set(runs.state) == {"done"} and len(runs) == 4
    stamps = {r: (out / "runs" / r / "policy.pt").stat().st_mtime_ns for r in runs.index}

    # the summary: pooled over 2 seeds x 2 repeats, checked against the logs and scipy directly
    summary = pd.read_csv(out / "summary.csv")
    pooled = summary[summary.repeat == "pooled"].set_index("controller")
    assert sorted(pooled.index) == ["drl[reward-paper]", "drl[reward-simple]"]
    folder = out / "eval" / "sinusoid"
    settings = json.loads((folder / "settings.json").read_text())
    for group in ("reward-paper", "reward-simple"):
        per_seed = []
        for seed in (0, 1):
            label = f"drl[{group}_seed-{seed}]"
            assert settings["groups"][label] == f"drl[{group}]"
            errs = [metrics(read_log(p).data).mean_error for p in sorted(folder.glob(f"drl_{group}_seed-{seed}-sinusoid-*.parquet"))]
            assert len(errs) == 2
            per_seed.append(np.mean(errs))
        row = pooled.loc[f"drl[{group}]"]
        assert row["members"] == 2
        assert row["mean_error"] == pytest.approx(np.mean(per_seed), rel=1e-12)
        ci = ttest_1samp(per_seed, 0.0).confidence_interval(0.95)  # over the 2 seeds' means
        assert (row["mean_error_ci_low"], row["mean_error_ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-9)
        assert row["ci_n"] == 2
    diffs = pd.read_csv(out / "differences.csv")
    assert set(zip(diffs.controller, diffs.minus)) == {("drl[reward-simple]", "drl[reward-paper]"),
                                                       ("pid", "drl[reward-paper]")}

    # faults from outside: one run folder deleted (trained again), one replaced by a file (cannot be written)
    shutil.rmtree(out / "runs" / "reward-simple_seed-0")
    shutil.rmtree(out / "runs" / "reward-simple_seed-1")
    (out / "runs" / "reward-simple_seed-1").write_text("in the way")
    res = asvctl(*args, "--address", lab_cluster, cwd=tmp_path)  # the rerun joins the cluster: no Ray start-up
    assert res.returncode == 1, res.stderr  # one run failed; the other still finished
    assert "failed: reward-simple_seed-1: InputError: " in res.stderr
    runs = pd.read_csv(out / "runs.csv").set_index("run_id")
    assert runs.state.to_dict() == {"reward-paper_seed-0": "done", "reward-paper_seed-1": "done",
                                    "reward-simple_seed-0": "done", "reward-simple_seed-1": "failed"}
    assert "is a file" in runs.loc["reward-simple_seed-1", "error"]

    for r in ("reward-paper_seed-0", "reward-paper_seed-1"):  # finished runs were not trained again
        assert (out / "runs" / r / "policy.pt").stat().st_mtime_ns == stamps[r]
        assert len((out / "runs" / r / "command.txt").read_text().splitlines()) == 1
    # the sweep's report: a caption per figure, each evaluation's own report linked, the failed run listed
    rep = runner.invoke(app, ["report", str(out)])
    assert rep.exit_code == 0, rep.output
    md = (out / "report.md").read_text()
    assert "(eval/sinusoid/report.html)" in md and (out / "eval" / "sinusoid" / "report.html").is_file()
    assert "*Evaluation sinusoid: mean error and effort per group" in md
    assert "| reward-simple_seed-1 | InputError: " in md and f"Ray: {lab_cluster}" in md


@contextlib.contextmanager
def ray_cluster():
    """A one-CPU Ray head started with `ray start`, as a lab's cluster would be; its address.

    `ray start --block` in a session of its own, stopped by killing that process group: `ray stop`
    would stop every Ray on the machine, a user's running sweep included.
    """
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray_bin = Path(sys.executable).with_name("ray")
    head = subprocess.Popen([str(ray_bin), "start", "--head", f"--port={port}", "--num-cpus=1",
                             "--include-dashboard=false", "--disable-usage-stats", "--block"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert head.poll() is None and time.time() < deadline, "ray start --head did not come up"
                time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:  # the whole group at once: a test cluster's graceful stop takes half a minute
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()


def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, state) from ps, independent of asvctl's own /proc reader."""
    out = subprocess.run(["ps", "-eo", "pid=,ppid=,stat="], capture_output=True, text=True, check=True).stdout
    return {int(p): (int(pp), st) for p, pp, st in (line.split()[:3] for line in out.splitlines() if line.strip())}


def process_tree(pid: int) -> set[int]:
    table = _processes()
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        for child, (pp, _) in table.items():
            if pp == parent and child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pids: set[int]) -> set[int]:
    table = _processes()
    return {p for p in pids if p in table and not table[p][1].startswith("Z")}


def test_the_watchdog_kills_what_a_killed_process_started(tmp_path):
    """kill -9 of a parent: its children (and theirs) are gone within seconds; a live parent's are left alone."""
    script = ("import subprocess, sys, time\n"
              "from asvctl import reaper\n"
              "w = reaper.start()\n"
              "kids = [subprocess.Popen(['sleep', '300']) for _ in range(2)]\n"
              "kids.append(subprocess.Popen([sys.executable, '-c', "
              "'import subprocess; subprocess.Popen([\"sleep\", \"300\"]).wait()']))\n"
              "print('up', flush=True)\n"
              "time.sleep(300)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert parent.stdout.readline().strip() == "up"
    deadline = time.time() + 10
    while time.time() < deadline and len(process_tree(parent.pid)) < 5:  # watchdog, 3 children, 1 grandchild
        time.sleep(0.1)
    tree = process_tree(parent.pid)
    assert len(tree) == 5, tree
    time.sleep(1.2)  # the parent lives: nothing is killed
    assert alive(tree) == tree
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 5
    while time.time() < deadline and alive(tree):
        time.sleep(0.1)
    assert not alive(tree), alive(tree)


SWEEP3 = ["sweep", "train", "--seeds", "0-2", "--episodes", "4", "--eval-every", "2", "--set", "eval_duration=2",
          "--set", "learning_starts=100", "--duration", "5", "--repeats", "1", "--baseline", "none"]


@pytest.mark.xdist_group("ray-cluster")
def test_killing_the_driver_and_rerunning_trains_no_run_twice(tmp_path, lab_cluster):
    """Long for a reason (about 25 s): three sweep drivers and a cluster, each a Ray start, and real training
    to a checkpoint between the faults."""
    out = tmp_path / "sw"
    # Ctrl-C first: the driver asks its runs to stop, which checkpoint, and says how to continue
    proc = subprocess.Popen([sys.executable, "-m", "asvctl", *SWEEP3, "--out", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not list((out / "runs").glob("*/checkpoint.json")):
        time.sleep(0.5)
    assert list((out / "runs").glob("*/checkpoint.json")), "no checkpoint in time"
    os.kill(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert f"interrupted: rerun the same command to continue {out}" in stdout and "Traceback" not in stderr
    for run in (out / "runs").iterdir():  # every run is finished or resumable, none marked done half-way
        marker = run / "sweep-run.json"
        if marker.is_file():
            assert json.loads(marker.read_text())["state"] == "done", marker.read_text()
            assert pd.read_parquet(run / "learning_curve.parquet").episode.max() == 4

    # then kill -9 in the middle of the continued sweep
    proc = subprocess.Popen([sys.executable, "-m", "asvctl", *SWEEP3, "--out", str(out)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not list((out / "runs").glob("*/sweep-run.json")):
        time.sleep(0.5)
    finished = [p.parent.name for p in (out / "runs").glob("*/sweep-run.json")]
    assert finished, "no run finished in time"
    stamps = {r: (out / "runs" / r / "policy.pt").stat().st_mtime_ns for r in finished}
    starts = {r: (out / "runs" / r / "command.txt").read_text() for r in finished}
    deadline = time.time() + 60  # a run may have been done already: wait for the local Ray to be up
    while time.time() < deadline and len(ray_processes := process_tree(proc.pid)) < 4:
        time.sleep(0.25)
    assert len(ray_processes) >= 4, ray_processes  # the local Ray's GCS, raylet, workers and the watchdog
    os.kill(proc.pid, signal.SIGKILL)  # the driver only
    proc.wait()
    deadline = time.time() + 10  # its watchdog takes the local Ray down within seconds, not Ray's 60-120 s
    while time.time() < deadline and alive(ray_processes):
        time.sleep(0.25)
    assert not alive(ray_processes), alive(ray_processes)
    # the rerun joins a running cluster: --address
    res = asvctl(*SWEEP3, "--out", str(out), "--address", lab_cluster, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "timing.json").read_text())["cpus"] == 1  # the cluster's size, not this machine's
    runs = pd.read_csv(out / "runs.csv").set_index("run_id")
    assert set(runs.state) == {"done"} and len(runs) == 3
    for r in runs.index:
        run = out / "runs" / r
        curve = pd.read_parquet(run / "learning_curve.parquet")
        assert list(curve.episode) == list(range(1, 5))  # every episode once, none past the target
        record = json.loads((run / "sweep-run.json").read_text())
        assert record["episodes"] == 4
        if r in finished:  # done before the kill: untouched by the rerun
            assert (run / "policy.pt").stat().st_mtime_ns == stamps[r]
            assert (run / "command.txt").read_text() == starts[r]  # not started again




def test_a_run_trained_outside_the_sweep_is_adopted_and_a_different_one_refused(tmp_path):
    from asvctl.rl.train import TrainConfig, train
    from asvctl.sweep import train_run

    run = expand(SweepSpec({"episodes": 2, "eval_every": 1, "eval_duration": 3.0, "learning_starts": 100},
                           {"seed": [0]}))[0]
    folder = tmp_path / "runs" / run.run_id
    train(TrainConfig(**{**TrainConfig.from_dict(run.config).__dict__}), folder)  # e.g. `asvctl train --out ...`
    rep = runner.invoke(app, ["report", str(folder)])  # a training run folder: its learning curve
    assert rep.exit_code == 0 and "run report written to" in rep.output
    page = (folder / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 1 and "2 episodes" in page and "&quot;seed&quot;" not in page
    assert (folder / "learning.png").is_file() and not (folder / "learning.svg").exists()
    before = (folder / "policy.pt").stat().st_mtime_ns
    record = train_run(run.config, str(folder), "asvctl sweep train ...")
    assert record["state"] == "done" and record["adopted"] and record["episodes"] == 2
    assert (folder / "policy.pt").stat().st_mtime_ns == before  # not trained again
    other = {**run.config, "reward": "simple"}
    (folder / "sweep-run.json").unlink()
    record = train_run(other, str(folder), "asvctl sweep train ...")
    assert record["state"] == "failed"
    assert record["error"] == (f"InputError: {folder} holds a run with reward = 'paper', the sweep asks for "
                               "'simple'; delete the run folder or use another sweep folder")


def test_a_rerun_may_grow_the_grid_but_not_change_its_runs(tmp_path):
    from asvctl.errors import InputError
    from asvctl.sweep import _prepare_folder

    def record(spec):
        return {"schema": "asvctl.sweep/1", "spec": spec.to_dict(),
                "runs": [{"run_id": r.run_id, "group": r.group, "config": r.config} for r in expand(spec)]}

    out = tmp_path / "sw"
    five = record(SweepSpec({"episodes": 5}, {"seed": [0, 1, 2, 3, 4]}))
    _prepare_folder(out, five, force=False)
    ten = record(SweepSpec({"episodes": 5}, {"seed": list(range(10))}))
    _prepare_folder(out, ten, force=False)  # more seeds: accepted, sweep.json now names ten runs
    assert len(json.loads((out / "sweep.json").read_text())["runs"]) == 10
    longer = record(SweepSpec({"episodes": 50}, {"seed": list(range(10))}))
    with pytest.raises(InputError, match="holds a different sweep"):
        _prepare_folder(out, longer, force=False)  # the same runs with another budget: refused
    fewer_but_changed = record(SweepSpec({"episodes": 5}, {"seed": [0], "reward": ["simple"]}))
    with pytest.raises(InputError, match="holds a different sweep"):
        _prepare_folder(out, fewer_but_changed, force=False)


def test_a_sweep_run_looks_for_the_stop_file_at_most_twice_a_second(tmp_path):
    """The stop check runs before every training step; the file is looked up only every 0.5 s."""
    from asvctl.sweep import STOP_FILE, _asked_to_stop

    stop_file = tmp_path / STOP_FILE
    asked = _asked_to_stop(stop_file)
    assert asked() is False  # looked up: no file
    stop_file.touch()
    assert asked() is False  # within 0.5 s of the last look: not looked up again
    time.sleep(0.6)
    assert asked() is True
