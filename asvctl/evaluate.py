"""Closed-loop tracking runs and their metrics (SPEC §10)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from .controllers import ControlContext, Controller
from .disturbances import Scenario, load_scenario
from .logs import ENV, EST, MEAS, REF, STATE, THRUST, Log, make_meta
from .errors import InputError
from .model import VesselParams, saturate, wrap_angle
from .sim import DT, Simulator
from .trajectories import Trajectory


#: the corridor a run must stay in (the training episodes end beyond it too)
CORRIDOR_M = 1.0


@dataclass(frozen=True)
class Metrics:
    """Tracking figures of one run.

    mean_error : mean of e_p(t) = |p - p_d| [m] (the paper's average tracking error)
    rmse : sqrt(mean e_p^2) [m]
    heading_rmse : sqrt(mean wrap(psi - psi_d)^2) [rad]
    e_ave : sqrt(mean_t sum_i |f_i|) [N] (the paper's energy figure)
    compute_median_s, compute_p99_s : controller time per step [s]
    max_error : max of e_p(t) [m]
    frac_beyond_half_m : fraction of the time with e_p > 0.5 m
    left_corridor : 1.0 when the run left the 1 m corridor (e_p > 1 m at some time), else 0.0
        (a float, so the mean over runs is the failure rate)
    """

    mean_error: float
    rmse: float
    heading_rmse: float
    e_ave: float
    compute_median_s: float
    compute_p99_s: float
    max_error: float = 0.0
    frac_beyond_half_m: float = 0.0
    left_corridor: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def metrics(df: pd.DataFrame, t_start: float = 0.0) -> Metrics:
    """Metrics of a tracking log (rows with ``t >= t_start``)."""
    d = df[df["t"] >= t_start - 1e-9]
    ep = np.hypot(d["x"] - d["x_ref"], d["y"] - d["y_ref"]).to_numpy()
    eh = wrap_angle((d["psi"] - d["psi_ref"]).to_numpy())
    f = d[THRUST].to_numpy()
    ct = d["compute_time_s"].to_numpy() if "compute_time_s" in d else np.zeros(len(d))
    return Metrics(float(ep.mean()), float(np.sqrt((ep ** 2).mean())), float(np.sqrt((eh ** 2).mean())),
                   float(np.sqrt(np.abs(f).sum(1).mean())), float(np.median(ct)), float(np.percentile(ct, 99)),
                   float(ep.max()), float((ep > 0.5).mean()), float(ep.max() > CORRIDOR_M))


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


def run_tracking(controller: Controller, trajectory: Trajectory, *, plant: VesselParams | None = None,
                 model: VesselParams | None = None, scenario: Scenario | str = "calm", seed: int = 0,
                 duration: float | None = None, dt: float = DT, estimator="none") -> Log:
    """Simulate ``controller`` tracking ``trajectory`` and return the log.

    Parameters
    ----------
    controller : Controller
    trajectory : Trajectory
    plant : VesselParams
        The simulated ("true") vessel; Roboat defaults when None.
    model : VesselParams
        The model the controller is given; the plant when None.
    scenario : Scenario or name
    seed : int
        Seeds the disturbances and noise (and the controller's own randomness).
    duration : float
        Seconds to simulate; the trajectory's default when None.
    dt : float
        Control period [s].
    estimator : ``"none"``, ``"ekf"`` or an :class:`asvctl.estimators.Estimator`
        What turns each measurement into the state the controller sees (on the *model*);
        with one, the log gets ``*_est`` columns.

    Notes
    -----
    The run starts on the reference at rest with the reference heading. Row k
    holds the state at ``t_k``, the thrust applied over ``[t_k, t_k + dt)``
    (after saturation at the plant's f_max) and the wind/wave force and current
    of that step. The metadata records the plant and the model.
    """
    from . import checks

    plant = plant or VesselParams()
    model = model or plant
    scenario = load_scenario(scenario)
    checks.seed(seed)
    duration = trajectory.default_duration if duration is None else checks.duration(duration, dt)
    steps = int(round(duration / dt))
    t = np.arange(steps) * dt
    ref = trajectory(t)
    q0 = np.array([ref[0, 0], ref[0, 1], ref[0, 2], 0.0, 0.0, 0.0])
    from .estimators import make_estimator

    est = make_estimator(estimator)
    _check_trained_estimator(controller, est.name)
    sim = Simulator(plant, scenario, n=1, dt=dt)
    sim.reset(q0, seed)
    controller.reset(ControlContext(model, trajectory, dt, seed))
    states = np.empty((steps, 6))
    meas = np.empty((steps, 6))
    seen = np.empty((steps, 6))
    thrust = np.empty((steps, 4))
    env = np.empty((steps, 5))
    ctime = np.empty(steps)
    status: list[str] = []
    for k in range(steps):
        states[k] = sim.state[0]
        meas[k] = sim.measure()[0]
        seen[k] = est.reset(model, scenario, dt, meas[k]) if k == 0 else est.update(meas[k], thrust[k - 1])
        tic = time.perf_counter()
        f = controller.act(float(t[k]), seen[k])
        ctime[k] = time.perf_counter() - tic
        status.append(controller.status)
        thrust[k] = saturate(f, plant.f_max)
        sim.step(thrust[k])
        env[k, :3] = sim.tau_env[0]
        env[k, 3:] = sim.current_body[0]
    cols: dict[str, Any] = {"t": t}
    cols.update(zip(STATE, states.T))
    cols.update(zip(THRUST, thrust.T))
    cols.update(zip(REF, ref.T))
    if any(scenario.noise_std) or plant.measurement_delay:
        cols.update(zip(MEAS, meas.T))
    if est.name != "none":
        cols.update(zip(EST, seen.T))
    cols.update(zip(ENV, env.T))
    cols["compute_time_s"] = ctime
    if any(status):
        cols["solver_status"] = status
    meta = make_meta(controller={"name": controller.name, "settings": controller.settings()},
                     trajectory=trajectory.to_dict(), scenario=scenario.to_dict(), seed=int(seed),
                     plant=plant.to_dict(), vessel=model.to_dict(), duration=duration, dt=dt, estimator=est.name)
    return Log(pd.DataFrame(cols), meta)


def _check_trained_estimator(controller, estimator: str) -> None:
    """Warn when a policy runs behind another estimator than it was trained behind (a drift it never saw)."""
    trained = (getattr(controller, "meta", None) or {}).get("estimator")
    if trained is not None and trained != estimator:
        import warnings

        from .errors import AsvctlWarning

        def seen(name: str) -> str:
            return "the raw measurements" if name == "none" else f"the {name} estimate"

        path = getattr(controller, "path", "the policy")
        warnings.warn(f"{path} was trained on {seen(trained)} but this run gives it {seen(estimator)}; "
                      f"pass --estimator {trained} to run it as trained", AsvctlWarning, stacklevel=3)


@dataclass
class TrackResult:
    """One ``track`` run: the log (data and metadata), its metrics and where it was written (or None)."""

    log: Log
    metrics: Metrics
    out: Any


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
    return TrackResult(log, metrics(log.data), out)


# ---------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------

#: the controllers ``compare`` suggests (any registered name, spec or Controller object is accepted)
COMPARE_CONTROLLERS = ("drl", "nmpc", "nmpc-offset-free", "pid")
SUMMARY_METRICS = ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s", "compute_p99_s", "max_error",
                   "frac_beyond_half_m", "left_corridor")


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


class CompareInterrupted(KeyboardInterrupt):
    """Ctrl-C before the first repeat completed: nothing was kept."""


def repeat_seed(seed: int, repeat: int) -> int:
    """The disturbance/noise seed of one repeat; every controller of the repeat gets the same one."""
    return int(np.random.SeedSequence([seed, repeat]).generate_state(1)[0])


def _file_part(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).strip("_") or "x"


def log_name(controller: str, trajectory: str, repeat: int) -> str:
    """File name of one run's log in a compare folder (labels and specs made file-name safe)."""
    return f"{_file_part(controller)}-{_file_part(trajectory)}-{repeat}.parquet"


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

    from .controllers.policy import SHIPPED

    items = [] if policy is None else list(policy) if isinstance(policy, (list, tuple)) else [policy]
    out: list[PolicyEntry] = []
    for item in items:
        text, path = str(item), Path(item)
        if text in SHIPPED and not path.exists():
            out.append(PolicyEntry(text, text, "drl"))
        elif (path / "sweep.json").is_file():
            from .sweep import finished_policies

            found = finished_policies(path)
            if not found:
                raise InputError(f"sweep folder {path} holds no finished run yet; run its sweep to the end first")
            out += [PolicyEntry(run_id, str(p), f"drl[{group}]" if group else "drl") for run_id, p, group in found]
        elif path.is_dir():
            if not (path / "policy.pt").is_file():
                raise InputError(f"{path} is a folder without policy.pt; give a policy file, a run folder or a "
                                 "sweep folder", cli_message=f"--policy {path} is a folder without policy.pt; give "
                                                             "a policy file, a run folder or a sweep folder")
            out.append(PolicyEntry(path.resolve().name, str(path / "policy.pt"), "drl"))
        else:
            label = path.parent.resolve().name if path.name == "policy.pt" else path.stem
            out.append(PolicyEntry(label, text, "drl"))
    seen: dict[str, int] = {}
    unique = []
    for e in out:  # the same label twice (two runs' policy.pt in same-named folders): number them
        n = seen.get(e.label, 0)
        seen[e.label] = n + 1
        unique.append(e if n == 0 else PolicyEntry(f"{e.label}.{n}", e.path, e.group))
    return unique


def compare(controllers: list, trajectory: str | Trajectory = "sinusoid", *, scenario: str | Scenario = "paper",
            repeats: int = 3, seed: int = 0, policy=None, vessel=None, plant=None, out_dir="out/compare",
            duration: float | None = None, force: bool = False, progress=None, command: str | None = None,
            estimator: str = "none") -> CompareResult:
    """Run ``controllers`` side by side on ``trajectory`` under common random numbers (``asvctl compare``).

    ``controllers`` are names, specs (``"pid:kp=[1,1,2]"``, ``"pkg.mod:Class"``) or
    :class:`Controller` objects; ``trajectory`` a name, spec or :class:`Trajectory`.
    ``vessel`` is the model every controller is given, ``plant`` the simulated vessel (the
    vessel when None); ``policy`` the drl controller's policy file (or several: see :func:`resolve_policies`);
    ``estimator`` (``none`` | ``ekf``) the state estimator every controller sees the vessel through.

    Writes ``<controller>-<trajectory>-<repeat>.parquet`` for every run, ``summary.parquet`` and
    ``summary.csv`` (one row per run, then one ``aggregate`` row per controller: the mean over
    repeats, with 95 % bootstrap intervals of the mean error and E_ave), ``differences.csv``
    (each controller minus the first, paired by repeat, with 95 % bootstrap intervals; see
    :mod:`asvctl.stats`) and ``settings.json``. The folder is a unit: it is built under a temporary name and
    moved to ``out_dir`` when complete; an existing non-empty ``out_dir`` is refused unless
    ``force`` (then replaced at the end), and a second writer of the same folder is refused.
    Ctrl-C keeps the repeats that finished for every controller (see :class:`CompareResult`).
    ``progress(row)`` is called after each run with its metrics and ``done``/``total`` counts.
    """
    import json
    from pathlib import Path

    from . import checks
    from .controllers import make_controller
    from .fileio import atomic_output, staged_folder
    from .logs import write_log
    from .trajectories import make_trajectory

    if isinstance(controllers, (str, Controller)):
        controllers = [controllers]
    if not controllers:
        raise InputError("name at least one controller; use any of " + ", ".join(COMPARE_CONTROLLERS))
    checks.integer("repeats", repeats, low=1, high=1000)
    checks.seed(seed)
    checks.duration(duration, DT)
    from .estimators import make_estimator

    make_estimator(estimator)
    if policy is not None and "drl" not in controllers:
        raise InputError("policy applies to the drl controller; add drl to the controllers or drop policy",
                         cli_message="--policy applies to the drl controller; add drl to the controllers "
                                     "or drop --policy")
    out = checks.output_folder(out_dir, "out_dir")
    sc = load_scenario(scenario)
    plant_p, model_p = resolve_vessels(plant, vessel)
    traj = make_trajectory(trajectory)
    traj_name = trajectory if isinstance(trajectory, str) else traj.family or type(traj).__name__

    entries = resolve_policies(policy)
    built: dict[str, Controller] = {}
    groups: dict[str, str] = {}  # controller label -> the group whose seeds it pools with
    for item in controllers:  # fail on a bad name or policy before any run
        if isinstance(item, Controller):
            made = [(_label(item, item), item, None)]
        elif item == "drl" and len(entries) > 1:  # several policies: one controller each
            made = [(f"drl[{e.label}]", make_controller("drl", policy=e.path), e.group) for e in entries]
        elif isinstance(item, str):
            ctrl = make_controller(item, policy=entries[0].path if entries else None) if item == "drl" \
                else make_controller(item)
            made = [(_label(item, ctrl), ctrl, None)]
        else:
            raise InputError(f"controllers must be names or Controller objects, got {type(item).__name__}")
        for label, ctrl, group in made:
            if any(log_name(label, "t", 0) == log_name(b, "t", 0) for b in built):  # same label, or same file name
                raise InputError(f"each controller may be named once ('{label}' twice)")
            built[label] = ctrl
            groups[label] = group or label
    for ctrl in built.values():  # and on a policy/vessel mismatch
        ctrl.reset(ControlContext(model_p, traj, DT, seed))
    settings = {"schema": "asvctl.compare/1", "controllers": list(built), "trajectory": traj.to_dict(),
                "trajectory_name": traj_name, "scenario": sc.to_dict(), "repeats": repeats, "seed": seed,
                "repeat_seeds": [repeat_seed(seed, r) for r in range(repeats)],
                "plant": plant_p.to_dict(), "vessel": model_p.to_dict(),
                "plant_file": _vessel_file(plant if plant is not None else vessel), "vessel_file": _vessel_file(vessel),
                "policy": str(getattr(built.get("drl"), "path", "")) or None,
                "policies": {n: str(getattr(c, "path", "")) for n, c in built.items() if n.startswith("drl[")} or None,
                "groups": groups,
                "controller_settings": {n: c.settings() for n, c in built.items()}, "command": command,
                "estimator": estimator}
    rows: list[dict] = []
    interrupted = False
    total = repeats * len(built)
    with staged_folder(out, replace=force) as stage:
        try:
            for r in range(repeats):
                s = repeat_seed(seed, r)
                for name, ctrl in built.items():
                    log = run_tracking(ctrl, traj, plant=plant_p, model=model_p, scenario=sc, seed=s,
                                       duration=duration, estimator=estimator)
                    log.meta.update(repeat=r, controller_label=name, plant_file=settings["plant_file"],
                                    vessel_file=settings["vessel_file"])
                    write_log(stage / log_name(name, traj_name, r), log.data, log.meta)
                    rows.append({"controller": name, "group": groups[name], "repeat": r, "seed": s,
                                 **metrics(log.data).as_dict()})
                    if progress:
                        progress({**rows[-1], "done": len(rows), "total": total})
        except KeyboardInterrupt:
            interrupted = True
            done = len(rows) // len(built)
            if done == 0:
                raise CompareInterrupted() from None
            for name in built:  # the unfinished repeat
                (stage / log_name(name, traj_name, done)).unlink(missing_ok=True)
            rows = rows[:done * len(built)]
            settings.update(repeats=done, repeat_seeds=settings["repeat_seeds"][:done], interrupted=True,
                            repeats_asked=repeats)
        runs = pd.DataFrame(rows)
        agg, diffs = summarize(runs, seed)
        table = pd.concat([runs.astype({"repeat": str}), agg], ignore_index=True)
        for name, writer in (("summary.parquet", lambda p: table.to_parquet(p, index=False)),
                             ("summary.csv", lambda p: table.to_csv(p, index=False)),
                             ("differences.csv", lambda p: diffs.to_csv(p, index=False)),
                             ("settings.json", lambda p: p.write_text(json.dumps(settings, indent=2, default=str)))):
            with atomic_output(stage / name) as tmp:
                writer(tmp)
    return CompareResult(runs, agg, Path(out), settings, interrupted, settings["repeats"], diffs)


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
    names = [t if isinstance(t, str) else type(t).__name__ for t in trajectories]
    folders = [_file_part(n) for n in names]
    if len(set(folders)) != len(folders):
        raise InputError(f"each trajectory may be named once ({', '.join(names)})", argument="trajectory")
    out = checks.output_folder(out_dir, "out_dir")
    results: dict[str, CompareResult] = {}
    interrupted = False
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
            results[name] = res
            if res.interrupted:
                interrupted = True
                break
        if not results:
            raise CompareInterrupted()
        rows = [r.summary.assign(trajectory=n) for n, r in results.items()]
        summary = pd.concat(rows, ignore_index=True)
        summary.insert(0, "trajectory", summary.pop("trajectory"))
        with atomic_output(stage / "summary.csv") as tmp:
            summary.to_csv(tmp, index=False)
    for (name, res), folder in zip(results.items(), folders):
        res.out_dir = out / folder
    return CompareManyResult(results, summary, out, interrupted)


#: the metrics whose means carry an interval in compare summaries
INTERVAL_METRICS = ("mean_error", "e_ave")


def group_samples(runs: pd.DataFrame, group: str, key: str) -> np.ndarray:
    """``key`` of every run of ``group``: one row per member controller (training seed), one column per repeat."""
    members = runs[runs.group == group]
    table = members.pivot_table(index="controller", columns="repeat", values=key, sort=False)
    return table.to_numpy(dtype=float)


def summarize(runs: pd.DataFrame, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Aggregate rows and the differences table of a compare's per-run rows (see :func:`compare`).

    One ``aggregate`` row per controller (mean over repeats, interval over repeats); one ``pooled``
    row per group of several controllers (the policies of several training seeds: mean over
    seeds x repeats, interval over the seeds' means, see :func:`asvctl.stats.pooled_interval`).
    Differences: every group minus the first, paired by repeat (:func:`asvctl.stats.group_difference`).
    """
    from .stats import group_difference, mean_interval, pooled_interval

    if "group" not in runs:
        runs = runs.assign(group=runs.controller)
    metrics_ = list(SUMMARY_METRICS)
    agg = runs.groupby("controller", sort=False)[metrics_].mean().reset_index()
    agg.insert(1, "group", [runs.loc[runs.controller == c, "group"].iloc[0] for c in agg.controller])
    agg.insert(2, "repeat", "aggregate")
    agg.insert(3, "seed", -1)
    agg.insert(4, "members", 1)
    for key in INTERVAL_METRICS:
        cis = [mean_interval(runs.loc[runs.controller == c, key], seed) for c in agg.controller]
        agg[f"{key}_ci_low"] = [ci.low for ci in cis]
        agg[f"{key}_ci_high"] = [ci.high for ci in cis]
    order = list(dict.fromkeys(runs.group))
    pooled = []
    for g in order:
        members = runs.loc[runs.group == g, "controller"].unique()
        if len(members) < 2:
            continue
        row = {"controller": g, "group": g, "repeat": "pooled", "seed": -1, "members": len(members),
               **runs.loc[runs.group == g, metrics_].mean().to_dict()}
        for key in INTERVAL_METRICS:
            ci = pooled_interval(group_samples(runs, g, key), seed)
            row[f"{key}_ci_low"], row[f"{key}_ci_high"] = ci.low, ci.high
        pooled.append(row)
    if pooled:
        agg = pd.concat([agg, pd.DataFrame(pooled)], ignore_index=True)
    rows = []
    first = order[0]
    for g in order[1:]:
        for key in INTERVAL_METRICS:
            a, b = group_samples(runs, g, key), group_samples(runs, first, key)
            d = group_difference(a, b, seed)
            rows.append({"controller": g, "minus": first, "metric": key, "mean_difference": d.mean,
                         "ci_low": d.low, "ci_high": d.high, "excludes_zero": d.excludes_zero,
                         "repeats": a.shape[1], "seeds": max(a.shape[0], b.shape[0])})
    cols = ["controller", "minus", "metric", "mean_difference", "ci_low", "ci_high", "excludes_zero", "repeats",
            "seeds"]
    return agg, pd.DataFrame(rows, columns=cols)
