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
from .model import VesselParams, wrap_angle
from .sim import DT, Simulator
from .trajectories import Trajectory


@dataclass(frozen=True)
class Metrics:
    """Tracking figures of one run.

    mean_error : mean of e_p(t) = |p - p_d| [m] (the paper's average tracking error)
    rmse : sqrt(mean e_p^2) [m]
    heading_rmse : sqrt(mean wrap(psi - psi_d)^2) [rad]
    e_ave : sqrt(mean_t sum_i |f_i|) [N] (the paper's energy figure)
    compute_median_s, compute_p99_s : controller time per step [s]
    """

    mean_error: float
    rmse: float
    heading_rmse: float
    e_ave: float
    compute_median_s: float
    compute_p99_s: float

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
                   float(np.sqrt(np.abs(f).sum(1).mean())), float(np.median(ct)), float(np.percentile(ct, 99)))


def run_tracking(controller: Controller, trajectory: Trajectory, *, params: VesselParams | None = None,
                 scenario: Scenario | str = "calm", seed: int = 0, duration: float | None = None,
                 controller_params: VesselParams | None = None, dt: float = DT) -> Log:
    """Simulate ``controller`` tracking ``trajectory`` and return the log.

    Parameters
    ----------
    controller : Controller
    trajectory : Trajectory
    params : VesselParams
        The simulated ("true") vessel; Roboat defaults when None.
    scenario : Scenario or name
    seed : int
        Seeds the disturbances and noise (and the controller's own randomness).
    duration : float
        Seconds to simulate; the trajectory's default when None.
    controller_params : VesselParams
        The model the controller is given; ``params`` when None.

    Notes
    -----
    The run starts on the reference at rest with the reference heading. Row k
    holds the state at ``t_k``, the thrust applied over ``[t_k, t_k + dt)``
    (after saturation) and the wind/wave force and current of that step.
    """
    from . import checks

    params = params or VesselParams()
    scenario = load_scenario(scenario)
    checks.seed(seed)
    duration = trajectory.default_duration if duration is None else checks.duration(duration, dt)
    steps = int(round(duration / dt))
    t = np.arange(steps) * dt
    ref = trajectory(t)
    q0 = np.array([ref[0, 0], ref[0, 1], ref[0, 2], 0.0, 0.0, 0.0])
    sim = Simulator(params, scenario, n=1, dt=dt)
    sim.reset(q0, seed)
    controller.reset(ControlContext(controller_params or params, trajectory, dt, seed))
    states = np.empty((steps, 6))
    meas = np.empty((steps, 6))
    thrust = np.empty((steps, 4))
    env = np.empty((steps, 5))
    ctime = np.empty(steps)
    status: list[str] = []
    fm = params.f_max
    for k in range(steps):
        states[k] = sim.state[0]
        meas[k] = sim.measure()[0]
        tic = time.perf_counter()
        f = controller.act(float(t[k]), meas[k])
        ctime[k] = time.perf_counter() - tic
        status.append(controller.status)
        thrust[k] = np.clip(f, -fm, fm)
        sim.step(thrust[k])
        env[k, :3] = sim.tau_env[0]
        env[k, 3:] = sim.current_body[0]
    cols: dict[str, Any] = {"t": t}
    cols.update(zip(STATE, states.T))
    cols.update(zip(THRUST, thrust.T))
    cols.update(zip(REF, ref.T))
    if any(scenario.noise_std):
        cols.update(zip(MEAS, meas.T))
    cols.update(zip(ENV, env.T))
    cols["compute_time_s"] = ctime
    if any(status):
        cols["solver_status"] = status
    meta = make_meta(controller={"name": controller.name, "settings": controller.settings()},
                     trajectory=trajectory.to_dict(), scenario=scenario.to_dict(), seed=int(seed),
                     vessel=params.to_dict(), duration=duration, dt=dt)
    return Log(pd.DataFrame(cols), meta)


# ---------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------

COMPARE_CONTROLLERS = ("drl", "nmpc", "nmpc-offset-free", "pid")
COMPARE_TRAJECTORIES = ("sinusoid", "c-curve", "line")
SUMMARY_METRICS = ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s", "compute_p99_s")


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


class CompareInterrupted(KeyboardInterrupt):
    """Ctrl-C before the first repeat completed: nothing was kept."""


def repeat_seed(seed: int, repeat: int) -> int:
    """The disturbance/noise seed of one repeat; every controller of the repeat gets the same one."""
    return int(np.random.SeedSequence([seed, repeat]).generate_state(1)[0])


def log_name(controller: str, trajectory: str, repeat: int) -> str:
    """File name of one run's log in a compare folder."""
    return f"{controller}-{trajectory}-{repeat}.parquet"


def compare(controllers: list[str], trajectory: str = "sinusoid", *, scenario: str = "paper", repeats: int = 3,
            seed: int = 0, policy=None, vessel=None, out_dir="out/compare", duration: float | None = None,
            force: bool = False, progress=None) -> CompareResult:
    """Run ``controllers`` side by side on ``trajectory`` under common random numbers.

    Writes ``<controller>-<trajectory>-<repeat>.parquet`` for every run, ``summary.parquet`` and
    ``summary.csv`` (one row per run, then one ``aggregate`` row per controller: the mean over
    repeats) and ``settings.json``. The folder is a unit: it is built under a temporary name and
    moved to ``out_dir`` when complete; an existing non-empty ``out_dir`` is refused unless
    ``force`` (then replaced at the end), and a second writer of the same folder is refused.
    Ctrl-C keeps the repeats that finished for every controller (see :class:`CompareResult`).
    """
    import json
    from pathlib import Path

    from . import checks
    from .controllers import make_controller
    from .errors import InputError
    from .fileio import atomic_output, staged_folder
    from .logs import write_log
    from .model import load_vessel
    from .trajectories import make_trajectory

    if not controllers:
        raise InputError("name at least one controller; use any of " + ", ".join(COMPARE_CONTROLLERS))
    bad = [c for c in controllers if c not in COMPARE_CONTROLLERS]
    if bad:
        raise InputError(f"unknown controller '{bad[0]}'; use any of {', '.join(COMPARE_CONTROLLERS)}")
    if len(set(controllers)) != len(controllers):
        raise InputError("each controller may be named once")
    if trajectory not in COMPARE_TRAJECTORIES:
        raise InputError(f"unknown trajectory '{trajectory}'; use one of {', '.join(COMPARE_TRAJECTORIES)}")
    checks.integer("--repeats", repeats, low=1, high=1000)
    checks.seed(seed)
    checks.duration(duration, DT)
    if policy is not None and "drl" not in controllers:
        raise InputError("--policy applies to the drl controller; add drl to the controllers or drop --policy")
    out = checks.output_folder(out_dir)
    sc = load_scenario(scenario)
    params = load_vessel(vessel)
    traj = make_trajectory(trajectory)

    def build(name):
        return make_controller(name, policy=policy) if name == "drl" else make_controller(name)

    built = {name: build(name) for name in controllers}  # fail on a bad policy before any run
    for ctrl in built.values():  # and on a policy/vessel mismatch
        ctrl.reset(ControlContext(params, traj, DT, seed))
    settings = {"schema": "asvctl.compare/1", "controllers": list(controllers), "trajectory": traj.to_dict(),
                "trajectory_name": trajectory, "scenario": sc.to_dict(), "repeats": repeats, "seed": seed,
                "repeat_seeds": [repeat_seed(seed, r) for r in range(repeats)], "vessel": params.to_dict(),
                "vessel_file": None if vessel is None else str(vessel),
                "policy": str(getattr(built.get("drl"), "path", "")) or None,
                "controller_settings": {n: c.settings() for n, c in built.items()}}
    rows: list[dict] = []
    interrupted = False
    with staged_folder(out, replace=force) as stage:
        try:
            for r in range(repeats):
                s = repeat_seed(seed, r)
                for name, ctrl in built.items():
                    log = run_tracking(ctrl, traj, params=params, scenario=sc, seed=s, duration=duration)
                    log.meta["repeat"] = r
                    write_log(stage / log_name(name, trajectory, r), log.data, log.meta)
                    rows.append({"controller": name, "repeat": r, "seed": s, **metrics(log.data).as_dict()})
                    if progress:
                        progress(rows[-1])
        except KeyboardInterrupt:
            interrupted = True
            done = len(rows) // len(built)
            if done == 0:
                raise CompareInterrupted() from None
            for name in built:  # the unfinished repeat
                (stage / log_name(name, trajectory, done)).unlink(missing_ok=True)
            rows = rows[:done * len(built)]
            settings.update(repeats=done, repeat_seeds=settings["repeat_seeds"][:done], interrupted=True,
                            repeats_asked=repeats)
        runs = pd.DataFrame(rows)
        agg = runs.groupby("controller", sort=False)[list(SUMMARY_METRICS)].mean().reset_index()
        agg.insert(1, "repeat", "aggregate")
        agg.insert(2, "seed", -1)
        table = pd.concat([runs.astype({"repeat": str}), agg], ignore_index=True)
        for name, writer in (("summary.parquet", lambda p: table.to_parquet(p, index=False)),
                             ("summary.csv", lambda p: table.to_csv(p, index=False)),
                             ("settings.json", lambda p: p.write_text(json.dumps(settings, indent=2, default=str)))):
            with atomic_output(stage / name) as tmp:
                writer(tmp)
    return CompareResult(runs, agg, Path(out), settings, interrupted, settings["repeats"])
