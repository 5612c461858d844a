"""``track`` and ``compare``: the library's front door for evaluation (docs/results.md).

Below this module nothing matches a controller's name: a policy given as ``policy=`` becomes each
policy-taking controller's ``policy`` setting here, once (:func:`policy_specs`), and the runs go
through :class:`asvctl.experiment.Experiment` and the closed loop of :mod:`asvctl.loop`; the
compare folder is written by :func:`asvctl.folders.write_compare`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from .controllers import ControlContext, Controller
from .disturbances import Scenario, load_scenario
from .errors import InputError, RunFailed
from .experiment import Arm, Experiment, repeat_seed, seed_purpose
from .folders import file_part, log_name
from .logs import Log
from .loop import run_tracking
from .metrics import INTERVAL_METRICS, SUMMARY_METRICS, Metrics, check_criterion, log_metrics, metrics, summarize, verdict
from .model import VesselParams
from .sim import DT
from .trajectories import Trajectory

__all__ = ["CompareInterrupted", "CompareManyResult", "CompareResult", "Metrics", "PolicyEntry", "TrackResult",
           "INTERVAL_METRICS", "SUMMARY_METRICS", "compare", "compare_many", "log_name", "metrics", "policy_specs",
           "repeat_seed", "resolve_policies", "resolve_vessels", "run_tracking", "summarize", "track"]


def resolve_vessels(plant=None, vessel=None) -> tuple[VesselParams, VesselParams]:
    """``(plant, model)`` from paths, :class:`VesselParams` or None.

    ``vessel`` is the model the controllers (and training) are given; ``plant`` the vessel
    that is simulated. Without ``plant`` the plant is the vessel; without either, the Roboat.
    """
    from .model import load_vessel

    model = vessel if isinstance(vessel, VesselParams) else load_vessel(vessel)
    if plant is None:
        return model, model
    return (plant if isinstance(plant, VesselParams) else load_vessel(plant)), model


def _vessel_file(v) -> str | None:
    return None if v is None or isinstance(v, VesselParams) else str(v)


@dataclass
class TrackResult:
    """One ``track`` run: the log (data and metadata), its metrics and where it was written (or None)."""

    log: Log
    metrics: Metrics
    out: Any
    tracks_reference: bool = True


def track(controller: str | Controller = "pid", trajectory: str | Trajectory = "sinusoid", *,
          scenario: str | Scenario = "calm", seed: int = 0, duration: float | None = None, plant=None, vessel=None,
          out=None, command: str | None = None, field_log: bool = False, estimator="none",
          **controller_options) -> TrackResult:
    """Run one controller on one reference trajectory (``asvctl track``); write the log to ``out`` if given.

    ``controller`` and ``trajectory`` are names, specs (``"sinusoid:amplitude=1.5"``,
    ``"pkg.mod:Class"``) or objects; ``controller_options`` go to :func:`make_controller`.
    ``vessel`` (a vessel file or :class:`VesselParams`) is the model the controller is given,
    ``plant`` the simulated vessel (the vessel when None). ``command`` is recorded in the log.
    ``field_log`` writes the log as a boat would (:func:`asvctl.logs.to_field_log`): measured
    states only, no disturbance columns; the returned log and metrics keep the true state.
    ``estimator`` (``none`` | ``ekf``) turns the measurements into the state the controller sees.
    """
    from . import checks
    from .controllers import make_controller
    from .estimators import make_estimator
    from .logs import write_log
    from .trajectories import make_trajectory

    make_estimator(estimator)
    checks.seed(seed)
    checks.duration(duration, DT)
    if out is not None:
        checks.output_file(out, "out")
    if isinstance(controller, Controller):
        if controller_options:
            raise InputError("controller options apply to a controller given by name, not to a Controller object")
        ctrl = controller
    else:
        ctrl = make_controller(controller, **controller_options)
    traj = make_trajectory(trajectory, seed=seed)
    from .trajectories import run_length

    run_length(traj, duration, DT)
    sc = load_scenario(scenario)
    plant_p, model_p = resolve_vessels(plant, vessel)
    log = run_tracking(ctrl, traj, plant=plant_p, model=model_p, scenario=sc, seed=seed, duration=duration,
                       estimator=estimator)
    log.meta.update(plant_file=_vessel_file(plant if plant is not None else vessel), vessel_file=_vessel_file(vessel))
    if command:
        log.meta["command"] = command
    if out is not None:
        from .logs import to_field_log

        written = to_field_log(log) if field_log else log
        write_log(out, written.data, written.meta)
    return TrackResult(log, log_metrics(log), out, getattr(ctrl, "tracks_reference", True))


# ---------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------

#: the controllers ``compare`` suggests (any registered name, spec or Controller object is accepted)
COMPARE_CONTROLLERS = ("drl", "nmpc", "nmpc-offset-free", "pid")


@dataclass
class CompareResult:
    """Per-run metrics (``runs``), their mean over repeats per controller (``summary``), and the output folder.

    ``interrupted`` is True when Ctrl-C stopped the runs; the folder then holds the
    ``repeats_done`` repeats that finished for every controller. (When none had finished,
    :class:`CompareInterrupted` is raised instead and nothing is kept.)
    """

    runs: pd.DataFrame
    summary: pd.DataFrame
    out_dir: Any
    settings: dict
    interrupted: bool = False
    repeats_done: int = 0
    differences: pd.DataFrame | None = None
    verdict: Any = None  # :class:`asvctl.metrics.Verdict` by settings["criterion"]; None for one controller


class CompareInterrupted(KeyboardInterrupt):
    """Ctrl-C before the first repeat completed: nothing was kept."""


def _label(item, ctrl: Controller) -> str:
    """What a compare table and folder call a controller: the spec as given, or the object's name."""
    if isinstance(item, str):
        return item
    name = getattr(ctrl, "name", "") or ""
    return name if name and name != Controller.name else type(ctrl).__name__


@dataclass(frozen=True)
class PolicyEntry:
    """One policy of a compare: its label, file, and the group whose seeds it pools with."""

    label: str
    path: str
    group: str


def resolve_policies(policy) -> list[PolicyEntry]:
    """The policies that ``policy`` names: a file, a shipped name, a run folder, a sweep folder, or a list of those.

    A run folder stands for its ``policy.pt`` (label: the folder's name); a sweep folder
    (``asvctl sweep``) for the policy of every finished run, grouped by the run's grid point
    without the seed (``drl[reward-paper]``). Plain files and run folders form one group, ``drl``:
    several of them are read as several training seeds of one policy.
    """
    from pathlib import Path

    from . import folders
    from .controllers.policy import SHIPPED

    items = [] if policy is None else list(policy) if isinstance(policy, (list, tuple)) else [policy]
    out: list[PolicyEntry] = []
    for item in items:
        text, path = str(item), Path(item)
        if text in SHIPPED and not path.exists():
            out.append(PolicyEntry(text, text, ""))
        elif folders.is_sweep_folder(path):
            found = folders.finished_policies(path)
            if not found:
                raise InputError(f"sweep folder {path} holds no finished run yet; run its sweep to the end first")
            out += [PolicyEntry(run_id, str(p), group) for run_id, p, group in found]
        elif path.is_dir():
            if not (path / folders.POLICY).is_file():
                raise InputError(f"{path} is a folder without {folders.POLICY}; give a policy file, a run folder or "
                                 "a sweep folder", cli_message=f"--policy {path} is a folder without "
                                 f"{folders.POLICY}; give a policy file, a run folder or a sweep folder")
            out.append(PolicyEntry(path.resolve().name, str(path / folders.POLICY), ""))
        else:
            label = path.parent.resolve().name if path.name == folders.POLICY else path.stem
            out.append(PolicyEntry(label, text, ""))
    seen: dict[str, int] = {}
    unique = []
    for e in out:  # the same label twice (two runs' policy.pt in same-named folders): number them
        n = seen.get(e.label, 0)
        seen[e.label] = n + 1
        unique.append(e if n == 0 else PolicyEntry(f"{e.label}.{n}", e.path, e.group))
    return unique


def takes_policy(spec: str) -> bool:
    """Whether the controller ``spec`` names has a ``policy`` setting (``drl``, and any plug-in with one)."""
    import dataclasses

    from .controllers import CONTROLLERS
    from .registry import parse_spec

    settings = CONTROLLERS.entry(parse_spec(spec)[0]).settings
    return settings is not None and any(f.name == "policy" for f in dataclasses.fields(settings))


@dataclass(frozen=True)
class ArmSpec:
    """A controller of a compare before it is built: the spec to build, its label and its pooling group."""

    spec: str
    label: str
    group: str
    options: dict = field(default_factory=dict)

    def build(self) -> Controller:
        from .controllers import make_controller
        from .registry import parse_spec

        if set(self.options) & set(parse_spec(self.spec)[1]):
            key = sorted(set(self.options) & set(parse_spec(self.spec)[1]))[0]
            raise InputError(f"{self.spec} sets {key} itself; drop --{key} or the setting", argument=key)
        return make_controller(self.spec, **self.options)


def policy_specs(controllers: list[str], policy=None) -> list[ArmSpec]:
    """The controllers with ``policy`` made each policy-taking controller's setting, once, here.

    One policy: ``drl`` runs as ``drl:policy=FILE`` under its own label (``drl``, or the spec as
    typed). Several (several files, run folders or a sweep folder): one controller per policy,
    labelled ``drl[<policy label>]`` and grouped for pooling by the policy's group.
    """
    entries = resolve_policies(policy)
    takers = [c for c in controllers if isinstance(c, str) and takes_policy(c)]
    if entries and not takers:
        raise InputError("policy applies to a controller with a policy setting (drl, hybrid); add one to the "
                         "controllers or drop policy", cli_message="--policy applies to a controller with a policy "
                                                                   "setting (drl, hybrid); add one to the controllers "
                                                                   "or drop --policy")
    # a residual hybrid policy (trained with --base) goes to hybrid only; a plain one to every taker (hybrid
    # blends it), except to hybrid when residual ones are given too: one design per hybrid
    residual = {e.path: _hybrid_policy(e.path) for e in entries} if any(_is_hybrid(c) for c in takers) else {}
    some_residual = any(residual.values())
    if some_residual and not all(residual.values()) and all(_is_hybrid(c) for c in takers):
        raise InputError("policy mixes residual hybrid policies (asvctl train --base) and plain ones; one hybrid pools "
                         "one design: give one kind, or add drl for the plain ones",
                         cli_message="--policy mixes residual hybrid policies (asvctl train --base) and plain ones; "
                                     "one hybrid pools one design: give one kind, or add drl for the plain ones")
    out = []
    for c in controllers:
        if isinstance(c, str) and _is_hybrid(c):  # the residual policies where any were given, else the plain ones
            mine = [e for e in entries if residual[e.path] == some_residual]
        else:
            mine = [e for e in entries if not residual.get(e.path, False)]
        if not (isinstance(c, str) and c in takers and mine):
            out.append(ArmSpec(c, c, c) if isinstance(c, str) else c)
            continue
        if len(mine) == 1:
            out.append(ArmSpec(c, c, c, {"policy": mine[0].path}))
            continue
        for e in mine:
            out.append(ArmSpec(c, f"{c}[{e.label}]", f"{c}[{e.group}]" if e.group else c, {"policy": e.path}))
    return out


def _is_hybrid(spec: str) -> bool:
    from .registry import parse_spec

    return parse_spec(spec)[0] == "hybrid"


def _hybrid_policy(path) -> bool:
    """Whether the policy at ``path`` (a file or a shipped name) is a hybrid's (its metadata names a base)."""
    from pathlib import Path

    from .controllers.policy import SHIPPED, shipped_policy_path
    from .policyfile import load_policy

    if not Path(path).exists() and str(path) in (*SHIPPED, "hybrid"):
        path = shipped_policy_path(str(path))
    return bool(load_policy(path)[1].get("hybrid"))


def compare(controllers: list, trajectory: str | Trajectory = "sinusoid", *, scenario: str | Scenario = "paper",
            repeats: int = 3, seed: int = 0, policy=None, vessel=None, plant=None, out_dir="out/compare",
            duration: float | None = None, force: bool = False, progress=None, command: str | None = None,
            estimator: str = "none", criterion: str = "mean_error") -> CompareResult:
    """Run ``controllers`` side by side on ``trajectory`` under common random numbers (``asvctl compare``).

    ``controllers`` are names, specs (``"pid:kp=[1,1,2]"``, ``"pkg.mod:Class"``) or
    :class:`Controller` objects; ``trajectory`` a name, spec or :class:`Trajectory`.
    ``vessel`` is the model every controller is given, ``plant`` the simulated vessel (the
    vessel when None); ``policy`` the policy of every controller with a policy setting (``drl``;
    or several: see :func:`resolve_policies` and :func:`policy_specs`); ``estimator`` (a name or
    spec: ``none``, ``ekf``, ``ukf``) the state estimator every controller sees the vessel through;
    ``criterion`` (a metric, lower is better) what the verdict ranks by (:func:`asvctl.metrics.verdict`).

    Writes ``<controller>-<trajectory>-<repeat>.parquet`` for every run, ``summary.parquet`` and
    ``summary.csv`` (one row per run, then one ``aggregate`` row per controller: the mean over
    repeats, with 95 % Student t intervals of the mean error, thrust, E_ave, thrust rate and power),
    ``differences.csv`` (each controller minus the first, paired by repeat, with 95 % t intervals; see
    :mod:`asvctl.stats`) and ``settings.json`` (:mod:`asvctl.folders`). The folder is a unit: it is
    built under a temporary name and moved to ``out_dir`` when complete; an existing non-empty
    ``out_dir`` is refused unless ``force`` (then replaced at the end), and a second writer of the
    same folder is refused. Ctrl-C keeps the repeats that finished for every controller (see
    :class:`CompareResult`). ``progress(row)`` is called after each run with its metrics and
    ``done``/``total`` counts.
    """
    from pathlib import Path

    from . import checks
    from .estimators import make_estimator
    from .fileio import staged_folder
    from .folders import write_compare, write_compare_log
    from .trajectories import make_trajectory

    if isinstance(controllers, (str, Controller)):
        controllers = [controllers]
    if not controllers:
        raise InputError("name at least one controller; use any of " + ", ".join(COMPARE_CONTROLLERS))
    checks.integer("repeats", repeats, low=1, high=1000)
    checks.seed(seed)
    checks.duration(duration, DT)
    check_criterion(criterion)
    est_name = make_estimator(estimator).name
    out = checks.output_folder(out_dir, "out_dir")
    sc = load_scenario(scenario)
    plant_p, model_p = resolve_vessels(plant, vessel)
    traj = make_trajectory(trajectory, seed=seed)
    from .trajectories import run_length

    run_length(traj, duration, DT)  # before any run: a trajectory's implied length is checked too
    traj_name = trajectory if isinstance(trajectory, str) else traj.family or type(traj).__name__

    arms: list[Arm] = []
    for item in policy_specs(list(controllers), policy):  # fail on a bad name or policy before any run
        if isinstance(item, Controller):
            arm = Arm(item, _label(item, item))
        elif isinstance(item, ArmSpec):
            arm = Arm(item.build(), item.label, item.group)
        else:
            raise InputError(f"controllers must be names or Controller objects, got {type(item).__name__}")
        if any(log_name(arm.label, "t", 0) == log_name(b.label, "t", 0) for b in arms):  # same label or file name
            raise InputError(f"each controller may be named once ('{arm.label}' twice)")
        arms.append(arm)
    from .loop import probe_source

    probe = probe_source(make_estimator(estimator))
    for arm in arms:  # and on a policy/vessel mismatch, or a controller that needs what the estimator lacks
        arm.controller.reset(ControlContext(model_p, traj, DT, seed, **probe))
    built = {a.label: a.controller for a in arms}
    paths = {a.label: str(c.path) for a in arms if (c := a.controller) is not None and getattr(c, "path", None)}
    settings = {"schema": "asvctl.compare/1", "controllers": list(built), "trajectory": traj.to_dict(),
                "trajectory_name": traj_name, "scenario": sc.to_dict(), "repeats": repeats, "seed": seed,
                "repeat_seeds": [repeat_seed(seed, r) for r in range(repeats)], "seed_purpose": seed_purpose(seed),
                "duration": duration,
                "plant": plant_p.to_dict(), "vessel": model_p.to_dict(),
                "plant_file": _vessel_file(plant if plant is not None else vessel), "vessel_file": _vessel_file(vessel),
                "policy": next(iter(paths.values())) if len(paths) == 1 else None,
                "policies": paths if len(paths) > 1 else None,
                "policy_controllers": list(paths),
                "groups": {a.label: a.group or a.label for a in arms},
                "controller_settings": {n: c.settings() for n, c in built.items()}, "command": command,
                "estimator": estimator if isinstance(estimator, str) else est_name, "criterion": criterion}
    experiment = Experiment.grid(arms, {traj_name: traj}, plants={"plant": plant_p}, repeats=repeats, seed=seed,
                                 model=model_p, scenario=sc, duration=duration, estimator=estimator)
    with staged_folder(out, replace=force) as stage:
        sums: dict[str, str] = {}

        def write(key, log) -> None:  # each log as its run finishes, with its checksum for report
            label, _, _, r = key
            log.meta.update(repeat=r, controller_label=label, plant_file=settings["plant_file"],
                            vessel_file=settings["vessel_file"])
            path, digest = write_compare_log(stage, label, traj_name, r, log)
            sums[path.name] = digest

        result = experiment.run(progress=progress, keep_logs=False, on_log=write, keep_on_error=True)
        runs = result.runs
        done = len(runs) // len(arms)
        failure = None
        if result.failed is not None:
            (label, _, _, r), exc = result.failed
            failure = f"{label} failed on repeat {r} ({type(exc).__name__}: {' '.join(str(exc).split())})"
        if result.interrupted:
            if done == 0:
                if failure:
                    raise RunFailed(f"{failure}; no repeat had finished for every controller, so nothing "
                                    "was written", failure) from result.failed[1]
                raise CompareInterrupted()
            if force and out.is_dir() and any(out.iterdir()):  # --force replaces only with a complete compare
                if failure:
                    raise RunFailed(f"{failure}; --force replaces a folder only with a complete compare, so "
                                    f"{out} was left as it was", failure) from result.failed[1]
                raise CompareInterrupted(f"interrupted after {done} of {repeats} repeats: --force replaces a "
                                         "folder only with a complete compare, so the new repeats were dropped")
            for arm in arms:  # the unfinished repeat
                (stage / log_name(arm.label, traj_name, done)).unlink(missing_ok=True)
                sums.pop(log_name(arm.label, traj_name, done), None)
            runs = runs[runs.repeat < done].reset_index(drop=True)
            settings.update(repeats=done, repeat_seeds=settings["repeat_seeds"][:done], interrupted=True,
                            repeats_asked=repeats, **({"failed": failure} if failure else {}))
        runs = runs.drop(columns=["trajectory", "plant"])
        agg, diffs = summarize(runs, seed)
        table = pd.concat([runs.astype({"repeat": str}), agg], ignore_index=True)
        settings["log_sha256"] = sums
        write_compare(stage, table, diffs, settings)
    if failure:  # after the folder is in place: what finished is kept
        kept = "the repeat that finished for every controller is" if done == 1 else \
            f"the {done} repeats that finished for every controller are"
        raise RunFailed(f"{failure}; {kept} in {out} "
                        "(settings.json says failed); fix the controller and rerun with --force", failure) \
            from result.failed[1]
    return CompareResult(runs, agg, Path(out), settings, result.interrupted, settings["repeats"], diffs,
                         verdict(runs, criterion))


@dataclass
class CompareManyResult:
    """One :class:`CompareResult` per trajectory, in ``out_dir/<trajectory>/``, and their aggregate rows."""

    results: dict[str, CompareResult]
    summary: pd.DataFrame
    out_dir: Any
    interrupted: bool = False


def compare_many(controllers: list, trajectories: list, *, out_dir="out/compare", force: bool = False,
                 progress=None, **kwargs) -> CompareManyResult:
    """:func:`compare` on each of several trajectories, one compare folder each under ``out_dir``.

    ``out_dir`` is a unit like a compare folder: built under a temporary name, moved into place
    when every trajectory is done (or when Ctrl-C stopped it: the finished trajectories and the
    repeats of the current one that finished are kept). ``out_dir/summary.csv`` holds the aggregate
    rows of all trajectories with a ``trajectory`` column; ``asvctl report out_dir`` reports each.
    """
    from . import checks
    from .fileio import atomic_output, staged_folder

    if isinstance(trajectories, (str, Trajectory)):
        trajectories = [trajectories]
    if not trajectories:
        raise InputError("name at least one trajectory", argument="trajectory")
    from .trajectories import make_trajectory

    for t in trajectories:  # every name checked before any run: a bad second one wastes no first compare
        make_trajectory(t, seed=kwargs.get("seed", 0))
    names = [t if isinstance(t, str) else type(t).__name__ for t in trajectories]
    folders = [file_part(n) for n in names]
    if len(set(folders)) != len(folders):
        raise InputError(f"each trajectory may be named once ({', '.join(names)})", argument="trajectory")
    out = checks.output_folder(out_dir, "out_dir")
    results: dict[str, CompareResult] = {}
    interrupted, failed = False, None
    with staged_folder(out, replace=force) as stage:
        for k, (traj, name, folder) in enumerate(zip(trajectories, names, folders)):
            def tagged(row, name=name, k=k):
                if progress:
                    progress({**row, "trajectory": name, "trajectory_index": k, "trajectories": len(names)})
            try:
                res = compare(controllers, traj, out_dir=stage / folder, progress=tagged, **kwargs)
            except CompareInterrupted:
                interrupted = True
                break
            except RunFailed as exc:  # the trajectories before it (and its own finished repeats) are kept
                if not results and not (stage / folder).is_dir():
                    raise
                failed, interrupted = exc, True
                break
            results[name] = res
            if res.interrupted:
                interrupted = True
                break
        if not results and failed is None:
            raise CompareInterrupted()
        if (interrupted or failed) and force and out.is_dir() and any(out.iterdir()):
            # --force replaces a folder only with a complete compare (as a single compare does)
            if failed is not None:
                raise RunFailed(f"{failed.what} on trajectory {name}; --force replaces a folder only with a complete "
                                f"compare, so {out} was left as it was", failed.what) from failed.__cause__
            raise CompareInterrupted(f"interrupted on trajectory {name}: --force replaces a folder only with a "
                                     f"complete compare, so {out} was left as it was")
        summary = pd.DataFrame()
        if results:  # (none when the first trajectory failed: its own folder holds what finished)
            summary = pd.concat([r.summary.assign(trajectory=n) for n, r in results.items()], ignore_index=True)
            summary.insert(0, "trajectory", summary.pop("trajectory"))
            with atomic_output(stage / "summary.csv") as tmp:
                summary.to_csv(tmp, index=False)
        if interrupted or failed is not None:  # what the folder lacks, and why, beside what it holds
            record = {"schema": "asvctl.incomplete/1", "trajectories": names,
                      "finished": [n for n, r in results.items() if not r.interrupted], "stopped_on": name,
                      "reason": failed.what if failed is not None else "interrupted (Ctrl-C)"}
            with atomic_output(stage / "incomplete.json") as tmp:
                tmp.write_text(json.dumps(record, indent=2) + "\n")
    if failed is not None:
        raise RunFailed(f"{failed.what} on trajectory {name}; the trajectories and repeats that finished are in "
                        f"{out} (rerun with --force once the controller is fixed)", failed.what) from failed.__cause__
    for (name, res), folder in zip(results.items(), folders):
        res.out_dir = out / folder
    return CompareManyResult(results, summary, out, interrupted)


