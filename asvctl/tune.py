"""``asvctl tune CONTROLLER``: a controller's settings searched on selection seeds, on Ray Tune with Optuna.

A baseline gets the same care as the learner: its settings are chosen by a documented search, on
repeats that no report uses, for a declared criterion. One *trial* is one candidate setting: the
controller runs every trajectory x repeat of the tune (one :class:`asvctl.experiment.Experiment`,
common random numbers: every trial meets the same disturbances), and its score is the criterion of
the means over those runs:

* ``error`` (the mean tracking error), ``mean_thrust``, ``e_ave``, ``thrust_rate``, ``power``;
* ``balanced:REF`` (e.g. ``balanced:drl``): ``max(error / error_REF, thrust / thrust_REF)`` against a
  reference controller run once on the same cases; below 1 the candidate tracks better **and**
  spends less than the reference.

The search is Ray Tune's (a local Ray by default, ``--address`` for a cluster, as ``sweep`` has)
with Optuna's TPE sampler, seeded. Seeds: base seeds from 1 000 000 are selection seeds
(:data:`asvctl.experiment.SELECTION_SEED_BASE`); the tune's default is 2 000 001, apart from the
sweep's 1 000 001 and from every report's. The folder::

    TUNE/tune.json      the spec (controller, space, cases, criterion, seed), checked on a rerun
    TUNE/trials.csv     one row per finished trial: its settings, figures and score
    TUNE/best.json      the best settings (asvctl.settings/1): NAME:config=TUNE/best.json reads it
    TUNE/ray/           Ray Tune's experiment (what a rerun resumes from)

Rerunning the same command resumes: finished trials are kept, the rest run. With one CPU
(``--cpus 1``) the same seed gives the same trials; with several, the sampler sees the trials in
the order they finish.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .errors import InputError

SCHEMA = "asvctl.tune/1"
TUNE_SEED = 2_000_001
CRITERIA = ("error", "mean_thrust", "e_ave", "thrust_rate", "power")
#: the figure each criterion scores (a metric of asvctl.metrics)
CRITERION_METRIC = {"error": "mean_error", "mean_thrust": "mean_thrust", "e_ave": "e_ave",
                    "thrust_rate": "thrust_rate", "power": "power"}


@dataclass(frozen=True)
class Param:
    """One searched setting: ``name`` (``kp[0]`` for an element of a vector setting) in [low, high]."""

    name: str
    low: float
    high: float
    log: bool = False

    @property
    def setting(self) -> str:
        return self.name.split("[")[0]

    @property
    def index(self) -> int | None:
        return int(self.name.split("[")[1].rstrip("]")) if "[" in self.name else None

    def to_text(self) -> str:
        return f"{self.name}={self.low:g}:{self.high:g}" + (":log" if self.log else "")


#: what a search varies when no --space is given: the weights that trade tracking for effort
DEFAULT_SPACES = {
    "nmpc": ("q_pos=2:200:log", "q_psi=0.2:20:log", "q_vel=0.1:10:log", "r_thrust=0.0001:0.1:log",
             "r_rate=0.001:1:log", "r_l1=0:0.3"),
    "nmpc-offset-free": ("q_pos=2:200:log", "q_psi=0.2:20:log", "q_vel=0.1:10:log", "r_thrust=0.0001:0.1:log",
                         "r_rate=0.001:1:log", "r_l1=0:0.3", "disturbance_gain=0.01:0.5:log"),
    "pid": ("kp[0]=0.1:5:log", "kp[1]=0.1:5:log", "kp[2]=0.1:5:log", "ki[0]=0.001:1:log", "ki[1]=0.001:1:log",
            "ki[2]=0.001:1:log", "kv[0]=0.3:10:log", "kv[1]=0.3:10:log", "kv[2]=0.3:10:log"),
}


def parse_param(text: str) -> Param:
    """``NAME=LOW:HIGH`` or ``NAME=LOW:HIGH:log``."""
    name, eq, rng = text.partition("=")
    parts = rng.split(":")
    if not eq or not name or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise InputError(f"--space {text}: give NAME=LOW:HIGH or NAME=LOW:HIGH:log (e.g. q_pos=2:200:log)",
                         argument="space")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(f"--space {text}: LOW and HIGH must be numbers", argument="space") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise InputError(f"--space {text}: LOW and HIGH must be finite numbers", argument="space")
    if not low < high:
        raise InputError(f"--space {text}: the range is empty or inverted ({parts[0]} to {parts[1]}); give "
                         "LOW < HIGH", argument="space")
    log = len(parts) == 3
    if log and low <= 0:
        raise InputError(f"--space {text}: a log range must be above 0; drop ':log' or raise LOW", argument="space")
    return Param(name.strip(), low, high, log)


@dataclass(frozen=True)
class TuneSpec:
    """What ``asvctl tune`` searches and on which cases."""

    controller: str
    space: tuple[Param, ...] = ()
    trajectories: tuple[str, ...] = ("sinusoid",)
    scenario: str = "paper"
    repeats: int = 3
    seed: int = TUNE_SEED
    duration: float | None = None
    estimator: str = "none"
    criterion: str = "error"
    trials: int = 20
    plant: str | None = None
    vessel: str | None = None
    policy: str | None = None  # for a reference controller (balanced:drl) or a tuned one that takes a policy

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["space"] = [p.to_text() for p in self.space]
        return d

    @property
    def reference(self) -> str | None:
        if not self.criterion.startswith("balanced:"):
            return None
        return self.criterion.partition(":")[2] or None


def default_space(controller: str) -> tuple[Param, ...]:
    from .registry import parse_spec

    from .controllers import CONTROLLERS

    name = parse_spec(controller)[0]
    CONTROLLERS.entry(name)  # an unknown controller is named as such
    if name not in DEFAULT_SPACES:
        raise InputError(f"no default search space for '{name}'; give one with --space NAME=LOW:HIGH[:log] "
                         f"(defaults exist for {', '.join(DEFAULT_SPACES)})", argument="space")
    return tuple(parse_param(t) for t in DEFAULT_SPACES[name])


def candidate(spec: TuneSpec, values: dict[str, float]):
    """The controller of one trial: the spec's own settings, then the searched values over them."""
    from .controllers import CONTROLLERS
    from .registry import parse_spec

    name, fixed = parse_spec(spec.controller)
    entry = CONTROLLERS.entry(name)
    options = dict(fixed)
    base = entry.settings() if entry.settings is not None else None
    for p in spec.space:
        value = values[p.name]
        if p.index is None:
            options[p.setting] = value
        else:
            current = list(options.get(p.setting, getattr(base, p.setting)))
            current[p.index] = value
            options[p.setting] = current
    return CONTROLLERS.make(name, **_with_policy(name, options, spec.policy)), options


def _with_policy(name: str, options: dict, policy: str | None) -> dict:
    """``options`` with the tune's ``--policy`` for a controller whose settings take one."""
    from .controllers import CONTROLLERS

    settings = CONTROLLERS.entry(name).settings
    if policy is None or settings is None or "policy" not in settings.__dataclass_fields__:
        return options
    return {"policy": policy, **options}


def reference_controller(spec: TuneSpec):
    """The controller ``balanced:REF`` compares with (its policy from ``--policy`` when it takes one)."""
    from .controllers import make_controller
    from .registry import parse_spec

    name, options = parse_spec(spec.reference)
    return make_controller(name, **_with_policy(name, options, spec.policy))


def check(spec: TuneSpec) -> None:
    """Everything a tune needs, refused in one line before any trial runs."""
    from . import checks
    from .controllers import CONTROLLERS, ControlContext, make_controller
    from .disturbances import load_scenario
    from .estimators import make_estimator
    from .experiment import SELECTION_SEED_BASE
    from .model import load_vessel
    from .registry import parse_spec
    from .sim import DT
    from .trajectories import make_trajectory, run_length

    checks.integer("trials", spec.trials, low=1, high=100_000)
    checks.integer("repeats", spec.repeats, low=1, high=1000)
    checks.seed(spec.seed)
    if spec.seed < SELECTION_SEED_BASE:
        raise InputError(f"--seed {spec.seed} is a reporting seed; a tune chooses on selection seeds (from "
                         f"{SELECTION_SEED_BASE}), so that no report's repeats are the ones it chose on",
                         argument="seed")
    checks.duration(spec.duration, DT)
    if not spec.trajectories:
        raise InputError("name at least one trajectory", argument="trajectory")
    for t in spec.trajectories:
        run_length(make_trajectory(t, seed=spec.seed), spec.duration, DT)
    load_scenario(spec.scenario)
    make_estimator(spec.estimator)
    for f in (spec.plant, spec.vessel):
        if f is not None:
            load_vessel(f)
    if spec.criterion not in CRITERIA and not (spec.criterion.startswith("balanced:") and spec.reference):
        raise InputError(f"unknown criterion '{spec.criterion}'; use one of {', '.join(CRITERIA)} or "
                         "balanced:CONTROLLER (e.g. balanced:drl)", argument="criterion")
    if spec.reference is not None:
        reference_controller(spec)  # a name, settings and policy that build
    if not spec.space:
        raise InputError("the search space is empty; give --space NAME=LOW:HIGH[:log]", argument="space")
    name = parse_spec(spec.controller)[0]
    entry = CONTROLLERS.entry(name)
    if entry.settings is None:
        raise InputError(f"controller '{name}' has no settings to tune", argument="controller")
    make_controller(spec.controller)  # its fixed settings (NAME:key=value) are valid before any is searched
    fields_ = entry.settings.__dataclass_fields__
    base = entry.settings()
    seen = set()
    for p in spec.space:
        if p.name in seen:
            raise InputError(f"--space names {p.name} twice", argument="space")
        seen.add(p.name)
        if p.setting not in fields_:
            raise InputError(f"controller '{name}' has no setting '{p.setting}'; it takes "
                             f"{', '.join(fields_)}", argument="space")
        value = getattr(base, p.setting)
        if p.index is not None and not (isinstance(value, tuple) and 0 <= p.index < len(value)):
            raise InputError(f"--space {p.name}: {p.setting} is not a list with an element {p.index}",
                             argument="space")
        # a number by type where its default is not one: None (hybrid's blend) or "auto" (hybrid's gate)
        typed_number = value in (None, "auto") and "float" in str(fields_[p.setting].type)
        number = typed_number or (isinstance(value, (int, float)) and not isinstance(value, bool))
        if p.index is None and not number:
            hint = (f"name an element, e.g. {p.setting}[0]" if isinstance(value, tuple) else
                    "search a numeric setting")
            raise InputError(f"--space {p.name}: {p.setting} is not a number; {hint}", argument="space")
    from .estimators import make_estimator
    from .loop import probe_source
    from .model import VesselParams

    probe = probe_source(make_estimator(spec.estimator))
    for corner in ("low", "high"):  # both ends of every range build a valid controller
        ctrl, _ = candidate(spec, {p.name: getattr(p, corner) for p in spec.space})
        ctrl.reset(ControlContext(VesselParams(), make_trajectory(spec.trajectories[0]), DT, spec.seed, **probe))


def evaluate(spec: TuneSpec, controller, label: str = "candidate") -> dict[str, float]:
    """Mean figures of ``controller`` over the tune's trajectories x repeats (one experiment)."""
    import numpy as np

    from .disturbances import load_scenario
    from .evaluate import resolve_vessels
    from .experiment import Arm, Experiment
    from .trajectories import make_trajectory

    plant, model = resolve_vessels(spec.plant, spec.vessel)
    trajectories = {t: make_trajectory(t, seed=spec.seed) for t in spec.trajectories}
    exp = Experiment.grid([Arm(controller, label)], trajectories, plants={"plant": plant}, repeats=spec.repeats,
                          seed=spec.seed, model=model, scenario=load_scenario(spec.scenario), duration=spec.duration,
                          estimator=spec.estimator)
    runs = exp.run(keep_logs=False).runs
    return {k: float(np.mean(runs[k])) for k in ("mean_error", "mean_thrust", "e_ave", "thrust_rate", "power",
                                                 "max_error")}


def score(spec: TuneSpec, figures: dict[str, float], reference: dict[str, float] | None) -> float:
    if spec.reference is not None:
        return max(figures["mean_error"] / reference["mean_error"], figures["mean_thrust"] / reference["mean_thrust"])
    return figures[CRITERION_METRIC[spec.criterion]]


def trial(config: dict, spec_dict: dict, reference: dict | None) -> dict:
    """One trial: a Ray Tune function trainable's body (also callable directly)."""
    import torch

    torch.set_num_threads(1)
    spec = spec_from_dict(spec_dict)
    ctrl, _ = candidate(spec, config)
    figures = evaluate(spec, ctrl)
    return {**figures, "score": score(spec, figures, reference)}


def spec_from_dict(d: dict) -> TuneSpec:
    d = dict(d)
    d["space"] = tuple(parse_param(t) for t in d.get("space", ()))
    for k in ("trajectories",):
        d[k] = tuple(d[k])
    return TuneSpec(**d)


@dataclass
class TuneResult:
    out_dir: Path
    trials: Any  # DataFrame, one row per finished trial
    best: dict
    reference: dict | None = None
    interrupted: bool = False
    timing: dict = field(default_factory=dict)


def _prepare(out: Path, record: dict, force: bool) -> None:
    import shutil

    from .fileio import atomic_write_text

    spec_file = out / "tune.json"
    if spec_file.is_file() and not force:
        try:
            old = json.loads(spec_file.read_text())
        except ValueError:
            raise InputError(f"{out}/tune.json is not valid JSON; pass --force to start over") from None
        if old.get("spec") != record["spec"]:
            keys = sorted(k for k in set(old.get("spec", {})) | set(record["spec"])
                          if old.get("spec", {}).get(k) != record["spec"].get(k))
            if keys == ["trials"]:
                raise InputError(f"{out} holds a tune of {old['spec'].get('trials')} trials, not {record['spec'].get('trials')}: "
                                 "a tune's budget is fixed when it starts; rerun it with the same --trials to continue "
                                 "it, or pass --force to start over with the new budget", argument="out")
            raise InputError(f"{out} holds a different tune (its {', '.join(keys)} differ); rerun the same command "
                             "to continue it, pass --force to start over, or choose another --out", argument="out")
    elif out.exists() and any(out.iterdir()):
        if not force:
            raise InputError(f"{out} holds other files, not a tune; choose another --out or pass --force",
                             argument="out")
        shutil.rmtree(out)
    elif force and spec_file.is_file():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(spec_file, json.dumps(record, indent=2) + "\n")


def tune(spec: TuneSpec, out_dir: str | Path, *, address: str | None = None, cpus: int | None = None,
         force: bool = False, command: str | None = None, progress=None) -> TuneResult:
    """Search ``spec.controller``'s settings; see the module's docstring."""
    from . import checks
    from .fileio import folder_lock
    from .sweep import check_ray, connect_ray

    check(spec)
    check_ray(address, cpus)
    out = checks.output_folder(out_dir, "out_dir")
    record = json.loads(json.dumps({"schema": SCHEMA, "spec": spec.to_dict()}))  # as the file holds it
    with folder_lock(out):
        _prepare(out, record, force)
        if progress is not None:  # everything checked: the work starts
            progress({"phase": "start", "done": 0, "total": spec.trials})
        with open(out / "command.txt", "a") as fh:
            fh.write((command or "asvctl.tune.tune(...)") + "\n")
        reference = None
        if spec.reference is not None:  # the reference's figures, once, on the same cases
            ref_file = out / "reference.json"
            if ref_file.is_file():
                reference = json.loads(ref_file.read_text())
            else:
                from .fileio import atomic_write_text

                reference = evaluate(spec, reference_controller(spec), spec.reference)
                atomic_write_text(ref_file, json.dumps(reference, indent=2) + "\n")
        done = _finished(out, spec)
        if done is not None:  # a rerun of a finished tune: nothing to try, no Ray to start
            return done
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
        os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
        ray, watchdog = connect_ray(address, cpus)
        try:
            return _search(ray, spec, out, reference, progress)
        finally:
            ray.shutdown()
            from . import reaper

            reaper.stop(watchdog)


def _finished(out: Path, spec: TuneSpec) -> TuneResult | None:
    """The result of a tune whose every trial finished (read from its folder), None otherwise."""
    import pandas as pd

    try:
        trials = pd.read_csv(out / "trials.csv")
        best = json.loads((out / "best.json").read_text())
        timing = json.loads((out / "timing.json").read_text())
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return None
    if len(trials) < spec.trials or timing.get("errors"):
        return None
    reference = json.loads((out / "reference.json").read_text()) if (out / "reference.json").is_file() else None
    return TuneResult(out, trials, best, reference, False, timing)


def _search(ray, spec: TuneSpec, out: Path, reference, progress) -> TuneResult:
    import logging

    import pandas as pd
    from ray import tune as rt
    from ray.tune.search.optuna import OptunaSearch

    for name in ("ray.tune", "ray.train", "ray.air"):
        logging.getLogger(name).setLevel(logging.ERROR)
    t0 = time.time()
    space = {p.name: (rt.loguniform if p.log else rt.uniform)(p.low, p.high) for p in spec.space}
    spec_dict = spec.to_dict()

    def trainable(config):
        return trial(config, spec_dict, reference)

    trainable.__name__ = "asvctl_trial"
    cpus = int(ray.cluster_resources().get("CPU", 1))
    storage = str((out / "ray").resolve().parent)
    path = str((out / "ray").resolve())
    interrupted = False
    run = rt.with_resources(trainable, {"cpu": 1})
    if rt.Tuner.can_restore(path):
        tuner = rt.Tuner.restore(path, trainable=run, resume_unfinished=True, resume_errored=False,
                                 restart_errored=True)
    else:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=spec.seed % (2 ** 32))
        search = OptunaSearch(metric="score", mode="min", sampler=sampler)
        tuner = rt.Tuner(run, param_space=space,
                         tune_config=rt.TuneConfig(search_alg=search, num_samples=spec.trials, metric="score",
                                                   mode="min", max_concurrent_trials=max(1, cpus)),
                         run_config=rt.RunConfig(name="ray", storage_path=storage, verbose=0,
                                                 failure_config=rt.FailureConfig(max_failures=0)))
    try:
        grid = tuner.fit()
    except KeyboardInterrupt:
        interrupted = True
        grid = rt.Tuner.restore(path, trainable=run).get_results() if rt.Tuner.can_restore(path) else None
    rows = []
    errors = []
    if grid is not None:
        for res in grid:
            if res.error is not None:
                errors.append(str(res.error).splitlines()[0])
                continue
            m = res.metrics or {}
            if "score" not in m:
                continue
            number = re.match(r"asvctl_trial_[0-9a-f]+_(\d+)_", Path(str(res.path)).name)  # NAME_ID_N_settings
            rows.append({"trial": int(number.group(1)) if number else len(rows) + 1,
                         **{f"setting.{k}": v for k, v in (res.config or {}).items()},
                         **{k: m[k] for k in ("score", "mean_error", "mean_thrust", "e_ave", "thrust_rate", "power",
                                              "max_error") if k in m}})
    trials = pd.DataFrame(rows)
    if len(trials):
        trials = trials.sort_values("trial", kind="stable").reset_index(drop=True)  # Ray's order is not stable
    from .fileio import atomic_output, atomic_write_text

    with atomic_output(out / "trials.csv") as tmp:
        trials.to_csv(tmp, index=False)
    best: dict = {}
    if len(trials):
        row = trials.loc[trials.score.idxmin()]
        values = {k[len("setting."):]: float(row[k]) for k in trials.columns if k.startswith("setting.")}
        _, options = candidate(spec, values)
        from .registry import SETTINGS_SCHEMA, parse_spec

        name = parse_spec(spec.controller)[0]
        best = {"schema": SETTINGS_SCHEMA, "controller": name,
                "settings": {k: v for k, v in options.items() if k != "policy"},
                "provenance": {"command": (out / "command.txt").read_text().splitlines()[-1], "tune": spec.to_dict(),
                               "trials_finished": int(len(trials)), "score": float(row["score"]),
                               "figures": {k: float(row[k]) for k in ("mean_error", "mean_thrust", "e_ave",
                                                                       "thrust_rate", "power") if k in row},
                               "reference": reference, "criterion": spec.criterion,
                               "note": "chosen on selection seeds: report it with a base seed below 1000000"}}
        atomic_write_text(out / "best.json", json.dumps(best, indent=2) + "\n")
    session = {"wall_s": time.time() - t0, "cpus": cpus, "trials_finished": int(len(trials))}
    try:  # a rerun adds its session: the first run's cost is never overwritten
        sessions = json.loads((out / "timing.json").read_text()).get("sessions", [])
    except (OSError, ValueError, AttributeError):
        sessions = []
    sessions = [*sessions, session]
    timing = {"wall_s": sum(x["wall_s"] for x in sessions), "cpus": cpus, "trials": int(len(trials)),
              "errors": errors, "sessions": sessions,
              "note": "wall_s adds every session's; a rerun that finds every trial done adds a short one"}
    atomic_write_text(out / "timing.json", json.dumps(timing, indent=2) + "\n")
    if progress is not None:
        progress({"done": len(trials), "total": spec.trials})
    # Ray Tune takes Ctrl-C itself and ends the experiment early: fewer trials than asked is an interruption
    interrupted = interrupted or (len(trials) + len(errors) < spec.trials)
    return TuneResult(out, trials, best, reference, interrupted, timing)
