"""``asvctl sweep``: a grid of training runs on Ray, then every policy evaluated with ``compare``.

The engine is Ray *core* (one remote task per training run, ``num_cpus`` = the run's torch
threads), not Ray Tune: a run here is a complete ``asvctl train`` with its own run folder,
checkpoints and ``--resume``, so the scheduling, the folder layout and the resumption are ours,
and Tune's trial folders, experiment state and searchers would be a second copy of each. With no
address a local Ray starts on this machine (one run per core); ``address`` joins an existing
cluster unchanged (every node must have asvctl installed and see the sweep folder at the same path).

Sweep folder (a unit that a rerun of the same sweep completes)::

    SWEEP/sweep.json              schema asvctl.sweep/1: the spec and the run ids (a rerun must match)
    SWEEP/command.txt             every command that ran on the folder
    SWEEP/versions.json           package versions of the driver
    SWEEP/runs/<run-id>/          an ``asvctl train`` run folder, e.g. runs/reward-paper_seed-0
    SWEEP/runs/<run-id>/sweep-run.json   written when the run ends: done or failed (with the error)
    SWEEP/eval/<trajectory>[@<plant>]/   a compare folder: every finished policy and the baselines
    SWEEP/runs.csv                one row per run: state, episodes, steps, wall time, error
    SWEEP/summary.csv             per evaluation and group: mean and 95 % interval across seeds x repeats
    SWEEP/differences.csv         per evaluation: each group minus the first, with its interval
    SWEEP/timing.json             wall time of this driver and the runs' own wall times

A rerun skips finished runs, resumes interrupted ones from their checkpoint (``train --resume``)
and retries failed ones; a killed driver loses at most the episodes since the last checkpoint of
the runs in flight. A rerun may grow the grid (``--seeds 0-9`` after ``--seeds 0-4``, another axis
value): the runs it shares with the folder must be unchanged.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable

from .errors import AsvctlError, InputError

from . import folders, reaper
from .folders import RUN_MARKER, STOP_FILE, finished_policies, run_state

SCHEMA = folders.SWEEP_SCHEMA
#: the grid axes that name a file: a run id shows the file's stem
FILE_AXES = ("scenario", "vessel", "plant", "randomize")


@dataclass(frozen=True)
class Evaluation:
    """How every policy of a sweep is evaluated: ``compare`` on each trajectory x plant."""

    trajectories: tuple[str, ...] = ("sinusoid",)
    plants: tuple[str | None, ...] = (None,)
    scenario: str = "paper"
    repeats: int = 3
    seed: int = 1_000_001  # a selection seed (asvctl.experiment.SELECTION_SEED_BASE): never the reports' repeats
    baselines: tuple[str, ...] = ("nmpc",)
    duration: float | None = None
    estimator: str = "none"

    def items(self) -> list[tuple[str, str | None, str]]:
        """(trajectory, plant, folder name) of every evaluation."""

        out = []
        for p in self.plants:
            for t in self.trajectories:
                out.append((t, p, folders.file_part(t) + ("" if p is None else "@" + folders.file_part(Path(p).stem))))
        return out


@dataclass(frozen=True)
class SweepSpec:
    """A grid of training runs: ``base`` TrainConfig fields, ``grid`` axes (field -> values), and the evaluation."""

    base: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    evaluation: Evaluation = Evaluation()

    def to_dict(self) -> dict[str, Any]:
        return {"train": dict(self.base), "grid": {k: list(v) for k, v in self.grid.items()},
                "evaluate": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.evaluation).items()}}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "the sweep") -> "SweepSpec":
        if not isinstance(d, dict):
            raise InputError(f"{where} must be a table with [train], [grid] and [evaluate]")
        unknown = sorted(set(d) - {"train", "grid", "evaluate", "schema"})
        if unknown:
            raise InputError(f"{where}: unknown section '{unknown[0]}'; use train, grid and evaluate")
        ev = d.get("evaluate") or {}
        names = {f.name for f in fields(Evaluation)}
        ev = {("trajectories" if k == "trajectory" else k): v for k, v in ev.items()}
        bad = sorted(set(ev) - names)
        if bad:
            raise InputError(f"{where}: unknown evaluate setting '{bad[0]}'; use {', '.join(sorted(names))}")
        ev = {k: tuple(v) if isinstance(v, list) else v for k, v in ev.items()}
        return cls(dict(d.get("train") or {}), dict(d.get("grid") or {}), Evaluation(**ev))

    @classmethod
    def from_file(cls, path: str | Path) -> "SweepSpec":
        """A sweep from a TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON file."""
        from .fileio import read_table_file

        data = read_table_file(path, "sweep")
        return cls.from_dict(data, str(path))


@dataclass(frozen=True)
class Run:
    """One training run of a sweep."""

    run_id: str
    group: str  # the run id without the seed: the runs that pool as seeds of one setting
    config: dict  # TrainConfig.to_dict()


#: the most runs one sweep may have (a grid beyond it is a typo, not a study)
MAX_RUNS = 10_000


def parse_seeds(values) -> list[int]:
    """Seeds from ``0-4``, ``0,2,7`` or several such values (their range is checked with the run's config)."""
    out: list[int] = []
    for v in values:
        for part in filter(None, (p.strip() for p in str(v).split(","))):
            lo, dash, hi = part.partition("-")
            try:
                first, last = int(lo), int(hi) if dash else int(lo)
            except ValueError:
                first, last = 0, -1
            if last < first:
                raise InputError(f"seeds '{v}' is not a seed list; write e.g. 0-4 or 0,2,7", argument="seeds")
            if last - first + len(out) >= MAX_RUNS:
                raise InputError(f"seeds '{v}' names {last - first + 1 + len(out)} runs; a sweep has at most "
                                 f"{MAX_RUNS}", argument="seeds")
            out += range(first, last + 1)
    return out


def _value_id(axis: str, value) -> str:

    if value is None:
        return "none"
    if axis in FILE_AXES and isinstance(value, str) and value.endswith(".json"):
        return folders.file_part(Path(value).stem)
    if isinstance(value, (list, tuple)):
        return "x".join(folders.file_part(str(v)) for v in value)
    return folders.file_part(str(value))


def expand(spec: SweepSpec) -> list[Run]:
    """Every run of the grid (the product of the axes, seed varying fastest), each config validated."""
    import itertools

    from .rl.train import TrainConfig

    names = [f.name for f in fields(TrainConfig)]
    for where, keys in (("train", spec.base), ("grid", spec.grid)):
        bad = [k for k in keys if k not in names]
        if bad:
            raise InputError(f"unknown TrainConfig field '{bad[0]}' in the sweep's {where}; fields: "
                             + ", ".join(names), argument="set")
    if not spec.grid:
        raise InputError("the grid is empty: give at least one axis (seeds, rewards, scenarios or FIELD=V1,V2)",
                         argument="grid", cli_message="the grid is empty: give --seeds, --reward, --scenario, "
                                                      "--randomize or --set FIELD=V1,V2")
    for axis, values in spec.grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise InputError(f"the grid is empty: axis '{axis}' has no values", argument="grid")
        ids = [_value_id(axis, v) for v in values]
        if len(set(ids)) != len(ids):
            raise InputError(f"axis '{axis}' names a value twice ({', '.join(ids)}); give each value once",
                             argument="grid")
    both = sorted(set(spec.base) & set(spec.grid))
    if both:
        raise InputError(f"'{both[0]}' is both a fixed setting and a grid axis; give it once", argument="grid")
    axes = [a for a in spec.grid if a != "seed"] + (["seed"] if "seed" in spec.grid else [])
    runs = []
    for combo in itertools.product(*(spec.grid[a] for a in axes)):
        point = dict(zip(axes, combo))
        run_id = "_".join(f"{a}-{_value_id(a, v)}" for a, v in point.items())
        group = "_".join(f"{a}-{_value_id(a, v)}" for a, v in point.items() if a != "seed")
        settings = {"threads": 1, **spec.base, **point}  # one run per core unless threads is set
        if "randomize" in settings:
            settings["randomize"] = _randomization(settings["randomize"], settings.get("vessel"))
        if "net" in settings and isinstance(settings["net"], list):
            settings["net"] = tuple(settings["net"])
        try:
            cfg = TrainConfig(**settings)
        except InputError as exc:
            raise InputError(f"run {run_id}: {exc}", cli_message=f"run {run_id}: {exc.for_cli()}") from None
        except TypeError as exc:
            raise InputError(f"run {run_id}: {exc}") from None
        runs.append(Run(run_id, group, cfg.to_dict()))
    _check_files(runs)
    return runs


def _randomization(value, vessel) -> dict | None:
    from .randomize import load_randomization

    if value is None or value == "none":
        return None
    spec = load_randomization(value, vessel)
    return spec.to_dict() if spec is not None else None


def _check_files(runs: list[Run]) -> None:
    """Every scenario and vessel file the runs name loads (before anything starts)."""
    from .disturbances import load_scenario
    from .model import load_vessel

    for run in runs:
        c = run.config
        load_scenario(c["scenario"]), load_vessel(c["vessel"]), load_vessel(c["plant"])


def check_evaluation(ev: Evaluation) -> None:
    """The evaluation's names and files exist (before anything starts)."""
    from . import checks
    from .controllers import make_controller
    from .disturbances import load_scenario
    from .estimators import make_estimator
    from .model import load_vessel
    from .trajectories import make_trajectory

    if not ev.trajectories:
        raise InputError("name at least one evaluation trajectory", argument="trajectory")
    checks.integer("repeats", ev.repeats, low=1, high=1000)
    checks.seed(ev.seed, "eval_seed")
    from .sim import DT

    checks.duration(ev.duration, DT)
    make_estimator(ev.estimator)
    load_scenario(ev.scenario)
    for t in ev.trajectories:
        make_trajectory(t)
    for p in ev.plants:
        load_vessel(p)
    from .evaluate import takes_policy

    for b in ev.baselines:
        if takes_policy(b):  # the sweep's policies take that seat; a baseline needs no policy file
            raise InputError(f"{b} is what the sweep trains; name other baselines (nmpc, pid, ...)",
                             argument="baseline")
        make_controller(b)


def check_ray(address: str | None, cpus: int | None) -> None:
    """``--address`` and ``--cpus`` of a command that runs on Ray (sweep, tune), checked before any work."""
    from . import checks

    if cpus is not None:
        checks.integer("cpus", cpus, low=1, high=4096)
        if address is not None:
            raise InputError("cpus sets the size of a local Ray; a cluster at address brings its own",
                             argument="cpus", cli_message="--cpus sets the size of a local Ray; drop it with --address")
    check_address(address)


def check_address(address: str | None, timeout: float = 3.0) -> None:
    """Refuse an unreachable Ray address at once (``ray.init`` would wait for a minute or more)."""
    import socket

    if address is None or address in ("auto", "local"):
        return
    text = address.split("://", 1)[1] if "://" in address else address
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise InputError(f"address '{address}' is not HOST:PORT (e.g. 10.0.0.5:6379 or ray://10.0.0.5:10001); "
                         "leave --address out for a local Ray", argument="address")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise InputError(f"cannot reach a Ray cluster at {address} ({exc.strerror or exc}); start one there with "
                         "`ray start --head`, or leave --address out for a local Ray", argument="address") from None


# ---------------------------------------------------------------- the folder

def _only_its_runs(out: Path, record: dict) -> bool:
    """A folder holding nothing but ``runs/<run-id>/`` folders of this sweep (trained outside it: adopted)."""
    ids = {r["run_id"] for r in record["runs"]}
    return ({p.name for p in out.iterdir()} == {folders.RUNS_DIR}
            and all(p.is_dir() and p.name in ids for p in (out / folders.RUNS_DIR).iterdir()))


def _grows(old: dict, new: dict) -> bool:
    """Whether ``new`` keeps every run of ``old`` unchanged and adds runs (more seeds, another axis value).

    The evaluation settings may change too: evaluation folders are redone when they differ.
    """
    before = {r["run_id"]: r["config"] for r in old.get("runs", [])}
    after = {r["run_id"]: r["config"] for r in new["runs"]}
    return (old.get("spec", {}).get("train") == new["spec"]["train"]
            and all(after.get(k) == cfg for k, cfg in before.items()))


def _prepare_folder(out: Path, record: dict, force: bool) -> None:
    """Refuse a folder that holds something else; with ``force`` start it over."""
    import shutil

    from .fileio import atomic_write_text

    if out.exists() and not out.is_dir():
        raise InputError(f"{out} is a file; give a folder for the sweep", argument="out")
    if out.is_dir() and any(out.iterdir()):
        if force:
            shutil.rmtree(out)
        elif not (out / folders.SWEEP).is_file() and not _only_its_runs(out, record):
            raise InputError(f"{out} holds other files, not a sweep; choose another folder", argument="out",
                             cli_message=f"{out} holds other files, not a sweep; choose another --out or pass --force")
        elif (out / folders.SWEEP).is_file():
            old = folders.read_sweep(out)
            if old.get("spec") != record["spec"] and not _grows(old, record):
                keys = sorted(k for k in set(old.get("spec", {})) | set(record["spec"])
                              if old.get("spec", {}).get(k) != record["spec"].get(k))
                raise InputError(f"{out} holds a different sweep (its {', '.join(keys)} differ); rerun the same "
                                 "sweep to continue it, or choose another folder",
                                 cli_message=f"{out} holds a different sweep (its {', '.join(keys)} differ); rerun "
                                             "the same command to continue it, pass --force to start over, or "
                                             "choose another --out")
    (out / folders.RUNS_DIR).mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / folders.SWEEP, json.dumps(record, indent=2) + "\n")


# ---------------------------------------------------------------- the work (runs in Ray workers)

def train_run(config: dict, run_dir: str, command: str) -> dict:
    """Train (or continue) one run of a sweep and mark its folder done or failed; a Ray task's body."""
    import socket
    import traceback

    from .rl.train import TrainConfig, train

    run_dir = Path(run_dir)
    cfg = TrainConfig.from_dict(config)
    stop_file = run_dir.parent.parent / STOP_FILE
    stop = _asked_to_stop(stop_file)
    started = time.time()
    if stop_file.exists():  # queued when the driver was stopped
        return {"state": "interrupted"}
    try:
        state, done = run_state(run_dir)
        if state == "failed":  # retried: from its checkpoint when it has one
            (run_dir / RUN_MARKER).unlink()
            state, done = run_state(run_dir)
        if state == "resume":
            _same_config(run_dir, config)
        if state == "resume" and done >= cfg.episodes and (run_dir / folders.POLICY).is_file():
            # trained to the end outside this sweep (or killed after its last checkpoint): adopted as it is
            counters = json.loads((run_dir / folders.CHECKPOINT).read_text())
            from .policyfile import load_policy

            # the held-out error of the policy the run chose (None when no evaluation happened)
            chosen = load_policy(run_dir / folders.POLICY)[1].get("eval_mean_error")
            record = {"state": "done", "episodes": done, "steps": counters.get("steps"),
                      "wall_s": counters.get("wall_s"), "session_wall_s": 0.0, "best_eval_error": chosen,
                      "resumed_from_episode": done,
                      "adopted": True}
        else:
            if state == "resume":
                res = train(replace(cfg, episodes=cfg.episodes - done), run_dir, resume=True, command=command,
                            stop=stop)
            else:
                res = train(cfg, run_dir, force=True, command=command, stop=stop)
            if res.interrupted:
                return {"state": "interrupted"}
            record = {"state": "done", "episodes": res.episodes, "steps": res.steps, "wall_s": res.wall_s,
                      "session_wall_s": time.time() - started, "best_eval_error": res.best_eval_error,
                      "resumed_from_episode": done if state == "resume" else 0}
    except KeyboardInterrupt:
        return {"state": "interrupted"}
    except Exception as exc:  # recorded with the run: one failing run does not stop the others
        record = {"state": "failed", "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
                  "traceback": traceback.format_exc(), "session_wall_s": time.time() - started}
    record.update(host=socket.gethostname(), pid=os.getpid(), finished_at=time.time())
    _mark(run_dir, record)
    return record


def _asked_to_stop(stop_file: Path, every_s: float = 0.5) -> Callable[[], bool]:
    """``train(stop=...)`` for a sweep run: whether the driver wrote its stop file, looked up at most every
    ``every_s`` seconds (the check runs before every step; on a cluster the folder may be a network share)."""
    last = [-math.inf]

    def asked() -> bool:
        now = time.monotonic()
        if now - last[0] < every_s:
            return False
        last[0] = now
        return stop_file.exists()

    return asked


def _same_config(run_dir: Path, config: dict) -> None:
    """A run folder the sweep continues must hold the run the sweep asks for."""
    from .rl.train import RESUME_FREE, TrainConfig

    try:  # fields added to TrainConfig after the run was written take the values runs used then
        have = TrainConfig.from_run(json.loads((run_dir / folders.CONFIG).read_text())).to_dict()
    except (OSError, ValueError, TypeError):
        return  # no readable config yet: train's own resume check decides
    diff = sorted(k for k in config if k not in RESUME_FREE and have.get(k) != config[k])
    if diff:
        k = diff[0]
        raise InputError(f"{run_dir} holds a run with {k} = {have.get(k)!r}, the sweep asks for {config[k]!r}; "
                         "delete the run folder or use another sweep folder")


def evaluate_item(sweep_dir: str, trajectory: str, plant: str | None, name: str, ev: dict, command: str) -> dict:
    """Compare every finished policy of the sweep and the baselines on one trajectory and plant; a Ray task's body."""
    import torch

    from .evaluate import compare

    torch.set_num_threads(1)
    out = Path(sweep_dir) / folders.EVAL_DIR / name
    # the sweep's own policies take drl's seat
    res = compare(["drl", *ev["baselines"]], trajectory, scenario=ev["scenario"], repeats=ev["repeats"],
                  seed=ev["seed"], policy=Path(sweep_dir), plant=plant, out_dir=out, duration=ev["duration"],
                  force=True, command=command, estimator=ev.get("estimator", "none"))
    return {"evaluation": name, "controllers": len(res.settings["controllers"])}


# ---------------------------------------------------------------- the driver

@dataclass
class SweepResult:
    out_dir: Path
    runs: Any  # DataFrame: one row per run
    summary: Any  # DataFrame: per evaluation and group
    differences: Any
    timing: dict
    interrupted: bool = False
    eval_errors: list = field(default_factory=list)  # one line per evaluation that failed

    @property
    def failed(self) -> list[str]:
        return list(self.runs.loc[self.runs.state == "failed", "run_id"])


def connect_ray(address: str | None, cpus: int | None):
    """Start a local Ray (``address`` None, with a watchdog that takes it down if the driver is killed) or join
    one; (ray, watchdog process or None)."""
    import logging

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise InputError("asvctl sweep needs Ray: pip install 'asvctl[ray]'") from None
    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING, "include_dashboard": False}
    if address is None:  # a new local instance, even when another Ray runs on this machine
        kwargs.update(address="local", num_cpus=cpus or os.cpu_count() or 1)
    else:
        kwargs["address"] = address
    # a local Ray's processes are this driver's children: a kill -9 of the driver must not leave them running
    watchdog = reaper.start() if address is None else None
    try:
        ray.init(**kwargs)
    except Exception as exc:  # ConnectionError and Ray's own errors for a cluster that is not there
        reaper.stop(watchdog)
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"cannot start or join Ray ({first}); check --address, or leave it out for a local Ray",
                         argument="address") from None
    return ray, watchdog


def sweep(spec: SweepSpec, out_dir: str | Path, *, address: str | None = None, cpus: int | None = None,
          force: bool = False, progress: Callable[[dict], None] | None = None, command: str | None = None
          ) -> SweepResult:
    """Run every training run of ``spec`` on Ray, then evaluate every policy; see the module's docstring."""
    from . import checks
    from .fileio import folder_lock
    from .rl.train import versions

    runs = expand(spec)
    check_evaluation(spec.evaluation)
    check_ray(address, cpus)
    out = checks.output_folder(out_dir, "out_dir")
    record = {"schema": SCHEMA, "spec": spec.to_dict(),
              "runs": [{"run_id": r.run_id, "group": r.group, "config": r.config} for r in runs],
              "ray_address": address or "local (started by the driver)"}  # the latest session's
    with folder_lock(out):
        _prepare_folder(out, record, force)
        from .fileio import atomic_write_text

        with open(out / folders.COMMAND, "a") as fh:
            fh.write((command or "asvctl.sweep.sweep(...)") + "\n")
        atomic_write_text(out / folders.VERSIONS, json.dumps(versions(), indent=2) + "\n")
        ray, watchdog = connect_ray(address, cpus)
        try:
            return _drive(ray, spec, runs, out, progress, command or "asvctl sweep")
        finally:
            ray.shutdown()
            reaper.stop(watchdog)


def _drive(ray, spec: SweepSpec, runs: list[Run], out: Path, progress, command: str) -> SweepResult:
    import pandas as pd

    t0 = time.time()
    (out / STOP_FILE).unlink(missing_ok=True)  # left by a driver killed while stopping
    states = {r.run_id: run_state(out / folders.RUNS_DIR / r.run_id)[0] for r in runs}
    todo = [r for r in runs if states[r.run_id] != "done"]
    for r in todo:  # a failed run of an earlier session is retried: not failed until it fails again
        states[r.run_id] = "pending"
    cpus = int(ray.cluster_resources().get("CPU", 1))
    results: dict[str, dict] = {}
    task = ray.remote(max_retries=0)(train_run)
    pending = {}
    for r in todo:
        threads = int(r.config.get("threads", 1))
        ref = task.options(num_cpus=threads).remote(r.config, str(out / folders.RUNS_DIR / r.run_id),
                                                    f"{command}  # run {r.run_id}")
        pending[ref] = r
    slots = max(1, cpus // max(1, min((int(r.config.get("threads", 1)) for r in todo), default=1)))
    walls: list[float] = []
    interrupted = False

    def report_progress(phase: str) -> None:
        if progress is None:
            return
        done = sum(1 for s in states.values() if s == "done")
        failed = sum(1 for s in states.values() if s == "failed")
        running = min(len(pending), slots)
        eta = (math.ceil(len(pending) / slots) * (sum(walls) / len(walls))) if walls and pending else None
        progress({"phase": phase, "total": len(runs), "done": done, "failed": failed, "running": running,
                  "queued": len(pending) - running, "eta_s": eta, "elapsed_s": time.time() - t0})

    report_progress("train")
    try:
        while pending:
            try:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
            except ray.exceptions.RayError as exc:  # the local raylet or the cluster went away
                raise AsvctlError(f"Ray stopped under the sweep ({type(exc).__name__}); the finished runs are "
                                  "kept: rerun the same command to continue") from None
            for ref in ready:
                r = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as exc:  # the worker died (killed, out of memory): recorded like a failure
                    res = {"state": "failed", "error": f"worker lost: {type(exc).__name__}".splitlines()[0]}
                    _mark(out / folders.RUNS_DIR / r.run_id, res)
                results[r.run_id] = res
                states[r.run_id] = res.get("state", "failed") if res.get("state") != "interrupted" else "resume"
                if res.get("state") == "done" and not res.get("adopted"):  # adopted runs took no time here
                    walls.append(float(res.get("session_wall_s", 0.0)))
            report_progress("train")
    except KeyboardInterrupt:
        interrupted = True
        # asked, not forced: each run stops between two steps and checkpoints (a KeyboardInterrupt sent
        # into a worker could land inside a checkpoint being written); queued runs return at once
        (out / STOP_FILE).touch()
        try:
            _, late = ray.wait(list(pending), num_returns=len(pending), timeout=120)
            for ref in late:  # a run that did not stop in time: interrupted the hard way
                ray.cancel(ref)
            ray.wait(late, num_returns=len(late), timeout=30)
        except Exception:
            pass
        (out / STOP_FILE).unlink(missing_ok=True)
    train_wall = time.time() - t0
    done_runs = [r for r in runs if states[r.run_id] == "done"]
    eval_errors: list[str] = []
    if not interrupted and done_runs:
        report_progress("evaluate")
        ev = asdict(spec.evaluation)
        evaluate = ray.remote(max_retries=0, num_cpus=1)(evaluate_item)
        finished = {str(path) for _, path, _ in finished_policies(out)}
        refs = [evaluate.remote(str(out), t, p, name, ev, f"{command}  # evaluation {name}")
                for t, p, name in spec.evaluation.items() if not _evaluated(out / folders.EVAL_DIR / name, finished, ev)]
        try:
            for ref in refs:
                try:
                    ray.get(ref)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # one evaluation failing does not lose the others
                    cause = getattr(exc, "cause", None) or exc
                    eval_errors.append(f"{type(cause).__name__}: {cause}".splitlines()[0])
        except KeyboardInterrupt:
            interrupted = True
            for ref in refs:
                ray.cancel(ref)
    table = _runs_table(out, runs, results)
    summary, differences = collect(out) if not interrupted and done_runs else (pd.DataFrame(), pd.DataFrame())
    this = [r for r in results.values() if r.get("state") == "done" and not r.get("adopted")]
    timing = {"wall_s": time.time() - t0, "train_wall_s": train_wall, "cpus": cpus,
              "runs_trained_now": len(this),
              "sum_run_wall_s": sum(float(r.get("session_wall_s", 0.0)) for r in this),
              "note": "sum_run_wall_s adds the wall time each run took in this driver's session, measured while "
                      "the runs shared the machine; train_wall_s / sum_run_wall_s is the parallel speed-up's inverse"}
    from .fileio import atomic_output, atomic_write_text

    atomic_write_text(out / folders.TIMING, json.dumps(timing, indent=2) + "\n")
    with atomic_output(out / folders.RUNS_CSV) as tmp:
        table.to_csv(tmp, index=False)
    return SweepResult(out, table, summary, differences, timing, interrupted, eval_errors)


def _evaluated(folder: Path, policies: set[str], ev: dict) -> bool:
    """Whether ``folder`` is a complete evaluation of exactly these policies with these settings."""
    try:
        settings = json.loads((folder / folders.SETTINGS).read_text())
    except (OSError, ValueError):
        return False
    had = set((settings.get("policies") or {}).values()) or {settings.get("policy")}
    with_policy = set(settings.get("policy_controllers") or [])
    return (had == policies and settings.get("repeats") == ev["repeats"] and settings.get("seed") == ev["seed"]
            and settings.get("estimator", "none") == ev.get("estimator", "none")
            and [c for c in settings.get("controllers", []) if c not in with_policy] == list(ev["baselines"]))


def _mark(run_dir: Path, record: dict) -> None:
    """Write the run's end record into its folder (not when the folder cannot hold it: the driver keeps it)."""
    from .fileio import atomic_write_text

    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / RUN_MARKER, json.dumps(record, indent=2, default=str) + "\n")
    except OSError:
        pass


def _runs_table(out: Path, runs: list[Run], results: dict[str, dict]):
    """One row per run; this session's result where the run's folder could not record it."""
    import pandas as pd

    rows = []
    for r in runs:
        run_dir = out / folders.RUNS_DIR / r.run_id
        state, done = run_state(run_dir)
        rec = folders.read_marker(run_dir)
        if not (run_dir / RUN_MARKER).is_file() and results.get(r.run_id, {}).get("state") == "failed":
            rec, state = results[r.run_id], "failed"
        rows.append({"run_id": r.run_id, "group": r.group, "seed": r.config["seed"],
                     "state": "interrupted" if state == "resume" else state,
                     "episodes": rec.get("episodes", done), "steps": rec.get("steps"), "wall_s": rec.get("wall_s"),
                     "best_eval_error": rec.get("best_eval_error"), "error": rec.get("error")})
    return pd.DataFrame(rows)


def collect(out: str | Path):
    """The sweep's summary and differences from its evaluation folders (written to summary.csv/differences.csv)."""
    import pandas as pd

    from .fileio import atomic_output

    out = Path(out)
    sums, diffs = [], []
    for folder in sorted((out / folders.EVAL_DIR).iterdir()) if (out / folders.EVAL_DIR).is_dir() else []:
        if folder.name.startswith("."):
            continue
        s, d = folders.read_summaries(folder)
        if s is None:
            continue
        s.insert(0, "evaluation", folder.name)
        sums.append(s)
        if d is not None:
            d.insert(0, "evaluation", folder.name)
            diffs.append(d)
    summary = pd.concat(sums, ignore_index=True) if sums else pd.DataFrame()
    differences = pd.concat(diffs, ignore_index=True) if diffs else pd.DataFrame()
    for name, table in ((folders.SUMMARY_CSV, summary), (folders.DIFFERENCES, differences)):
        with atomic_output(out / name) as tmp:
            table.to_csv(tmp, index=False)
    return summary, differences
