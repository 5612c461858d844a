"""Closed-loop tracking runs and their metrics (SPEC §10)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from .controllers import ControlContext, Controller
from .disturbances import Scenario, load_scenario
from .logs import ENV, MEAS, REF, STATE, THRUST, Log, make_meta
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
                 duration: float | None = None, dt: float = DT) -> Log:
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
    sim = Simulator(plant, scenario, n=1, dt=dt)
    sim.reset(q0, seed)
    controller.reset(ControlContext(model, trajectory, dt, seed))
    states = np.empty((steps, 6))
    meas = np.empty((steps, 6))
    thrust = np.empty((steps, 4))
    env = np.empty((steps, 5))
    ctime = np.empty(steps)
    status: list[str] = []
    for k in range(steps):
        states[k] = sim.state[0]
        meas[k] = sim.measure()[0]
        tic = time.perf_counter()
        f = controller.act(float(t[k]), meas[k])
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
    cols.update(zip(ENV, env.T))
    cols["compute_time_s"] = ctime
    if any(status):
        cols["solver_status"] = status
    meta = make_meta(controller={"name": controller.name, "settings": controller.settings()},
                     trajectory=trajectory.to_dict(), scenario=scenario.to_dict(), seed=int(seed),
                     plant=plant.to_dict(), vessel=model.to_dict(), duration=duration, dt=dt)
    return Log(pd.DataFrame(cols), meta)


@dataclass
class TrackResult:
    """One ``track`` run: the log (data and metadata), its metrics and where it was written (or None)."""

    log: Log
    metrics: Metrics
    out: Any


def track(controller: str | Controller = "pid", trajectory: str | Trajectory = "sinusoid", *,
          scenario: str | Scenario = "calm", seed: int = 0, duration: float | None = None, plant=None, vessel=None,
          out=None, command: str | None = None, field_log: bool = False, **controller_options) -> TrackResult:
    """Run one controller on one reference trajectory (``asvctl track``); write the log to ``out`` if given.

    ``controller`` and ``trajectory`` are names, specs (``"sinusoid:amplitude=1.5"``,
    ``"pkg.mod:Class"``) or objects; ``controller_options`` go to :func:`make_controller`.
    ``vessel`` (a vessel file or :class:`VesselParams`) is the model the controller is given,
    ``plant`` the simulated vessel (the vessel when None). ``command`` is recorded in the log.
    ``field_log`` writes the log as a boat would (:func:`asvctl.logs.to_field_log`): measured
    states only, no disturbance columns; the returned log and metrics keep the true state.
    """
    from . import checks
    from .controllers import make_controller
    from .logs import write_log
    from .trajectories import make_trajectory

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
    log = run_tracking(ctrl, traj, plant=plant_p, model=model_p, scenario=sc, seed=seed, duration=duration)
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


def compare(controllers: list, trajectory: str | Trajectory = "sinusoid", *, scenario: str | Scenario = "paper",
            repeats: int = 3, seed: int = 0, policy=None, vessel=None, plant=None, out_dir="out/compare",
            duration: float | None = None, force: bool = False, progress=None, command: str | None = None
            ) -> CompareResult:
    """Run ``controllers`` side by side on ``trajectory`` under common random numbers (``asvctl compare``).

    ``controllers`` are names, specs (``"pid:kp=[1,1,2]"``, ``"pkg.mod:Class"``) or
    :class:`Controller` objects; ``trajectory`` a name, spec or :class:`Trajectory`.
    ``vessel`` is the model every controller is given, ``plant`` the simulated vessel (the
    vessel when None); ``policy`` the drl controller's policy file.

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
    if policy is not None and "drl" not in controllers:
        raise InputError("policy applies to the drl controller; add drl to the controllers or drop policy",
                         cli_message="--policy applies to the drl controller; add drl to the controllers "
                                     "or drop --policy")
    out = checks.output_folder(out_dir, "out_dir")
    sc = load_scenario(scenario)
    plant_p, model_p = resolve_vessels(plant, vessel)
    traj = make_trajectory(trajectory)
    traj_name = trajectory if isinstance(trajectory, str) else traj.family or type(traj).__name__

    built: dict[str, Controller] = {}
    for item in controllers:  # fail on a bad name or policy before any run
        if isinstance(item, Controller):
            ctrl = item
        elif isinstance(item, str):
            ctrl = make_controller(item, policy=None if policy is None else str(policy)) if item == "drl" \
                else make_controller(item)
        else:
            raise InputError(f"controllers must be names or Controller objects, got {type(item).__name__}")
        label = _label(item, ctrl)
        if any(log_name(label, "t", 0) == log_name(b, "t", 0) for b in built):  # same label, or same file name
            raise InputError(f"each controller may be named once ('{label}' twice)")
        built[label] = ctrl
    for ctrl in built.values():  # and on a policy/vessel mismatch
        ctrl.reset(ControlContext(model_p, traj, DT, seed))
    settings = {"schema": "asvctl.compare/1", "controllers": list(built), "trajectory": traj.to_dict(),
                "trajectory_name": traj_name, "scenario": sc.to_dict(), "repeats": repeats, "seed": seed,
                "repeat_seeds": [repeat_seed(seed, r) for r in range(repeats)],
                "plant": plant_p.to_dict(), "vessel": model_p.to_dict(),
                "plant_file": _vessel_file(plant if plant is not None else vessel), "vessel_file": _vessel_file(vessel),
                "policy": str(getattr(built.get("drl"), "path", "")) or None,
                "controller_settings": {n: c.settings() for n, c in built.items()}, "command": command}
    rows: list[dict] = []
    interrupted = False
    total = repeats * len(built)
    with staged_folder(out, replace=force) as stage:
        try:
            for r in range(repeats):
                s = repeat_seed(seed, r)
                for name, ctrl in built.items():
                    log = run_tracking(ctrl, traj, plant=plant_p, model=model_p, scenario=sc, seed=s,
                                       duration=duration)
                    log.meta.update(repeat=r, controller_label=name, plant_file=settings["plant_file"],
                                    vessel_file=settings["vessel_file"])
                    write_log(stage / log_name(name, traj_name, r), log.data, log.meta)
                    rows.append({"controller": name, "repeat": r, "seed": s, **metrics(log.data).as_dict()})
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
        agg = runs.groupby("controller", sort=False)[list(SUMMARY_METRICS)].mean().reset_index()
        agg.insert(1, "repeat", "aggregate")
        agg.insert(2, "seed", -1)
        agg, diffs = _intervals(runs, agg, seed)
        table = pd.concat([runs.astype({"repeat": str}), agg], ignore_index=True)
        for name, writer in (("summary.parquet", lambda p: table.to_parquet(p, index=False)),
                             ("summary.csv", lambda p: table.to_csv(p, index=False)),
                             ("differences.csv", lambda p: diffs.to_csv(p, index=False)),
                             ("settings.json", lambda p: p.write_text(json.dumps(settings, indent=2, default=str)))):
            with atomic_output(stage / name) as tmp:
                writer(tmp)
    return CompareResult(runs, agg, Path(out), settings, interrupted, settings["repeats"], diffs)


#: the metrics whose means carry an interval in compare summaries
INTERVAL_METRICS = ("mean_error", "e_ave")


def _intervals(runs: pd.DataFrame, agg: pd.DataFrame, seed: int):
    """Bootstrap intervals of the per-controller means, and of each controller's paired difference to the first."""
    from .stats import mean_interval, paired_difference

    agg = agg.copy()
    for key in INTERVAL_METRICS:
        cis = [mean_interval(runs.loc[runs.controller == c, key], seed) for c in agg.controller]
        agg[f"{key}_ci_low"] = [ci.low for ci in cis]
        agg[f"{key}_ci_high"] = [ci.high for ci in cis]
    first = agg.controller.iloc[0]
    base = runs[runs.controller == first].set_index("repeat")
    rows = []
    for c in agg.controller.iloc[1:]:
        other = runs[runs.controller == c].set_index("repeat").loc[base.index]
        for key in INTERVAL_METRICS:
            d = paired_difference(other[key], base[key], seed)
            rows.append({"controller": c, "minus": first, "metric": key, "mean_difference": d.mean,
                         "ci_low": d.low, "ci_high": d.high, "excludes_zero": d.excludes_zero,
                         "repeats": len(base)})
    cols = ["controller", "minus", "metric", "mean_difference", "ci_low", "ci_high", "excludes_zero", "repeats"]
    return agg, pd.DataFrame(rows, columns=cols)
