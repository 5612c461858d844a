"""The closed loop, once: plant → measurement → estimator → controller → actuator (docs/simulator.md).

:class:`Loop` is one vessel's loop without its controller: ``reset`` starts the plant and returns
the first estimate, ``step(command)`` sends one thrust command through the actuator and the plant
for one control period and returns the next estimate. :func:`run_tracking` puts a
:class:`~asvctl.controllers.Controller` in the controller's place and records a log; the Gymnasium
environment (:class:`asvctl.rl.env.TrackingEnv`) puts the agent's action there. Nothing else
steps a plant for a controller.

One meaning for each quantity of the loop:

* ``dt``: the loop's control period, given once (the controller's :class:`ControlContext`, the
  observation builder and the plant all take it from here);
* the *thrust* of a step: the command saturated at the plant's ``f_max`` (what the thrusters are
  asked for; the plant's own actuator effects then act on it). It is what the log records, what
  drives the estimator's prediction, and what the reward's previous-thrust term compares with;
* ``f_max`` a controller scales with: its *model's* (what it was told); the plant's own limit is
  applied here, by the actuator.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pandas as pd

from .controllers import ControlContext, Controller
from .disturbances import Scenario, load_scenario
from .errors import AsvctlError, InputError, PluginError
from .registry import label
from .estimators import Estimator, make_estimator
from .logs import ENV, EST, MEAS, REF, STATE, THRUST, Log, make_meta
from .model import VesselParams, saturate
from .sim import DT, Simulator
from .trajectories import Trajectory


class Loop:
    """One vessel's closed loop with an empty controller seat.

    Parameters
    ----------
    plant : VesselParams
        The simulated ("true") vessel.
    model : VesselParams
        What the estimator (and the controller in the seat) is given; the plant when None.
    scenario : Scenario
        Disturbances and measurement noise.
    estimator : name, spec or :class:`asvctl.estimators.Estimator`
    dt : float
        Control period [s].
    """

    def __init__(self, plant: VesselParams, model: VesselParams | None = None, scenario: Scenario | None = None,
                 estimator: str | Estimator | None = "none", dt: float = DT):
        self.plant = plant
        self.model = model or plant
        self.scenario = load_scenario(scenario if scenario is not None else "calm")
        self.estimator = make_estimator(estimator)
        self.dt = float(dt)
        self.sim = Simulator(plant, self.scenario, n=1, dt=self.dt)
        self.thrust = np.zeros(4)
        self.measurement = np.zeros(6)
        self.estimate = np.zeros(6)

    def reset(self, q0: np.ndarray, seed) -> np.ndarray:
        """Start the plant at ``q0`` (disturbances and noise seeded by ``seed``); the first estimate."""
        self.sim.reset(q0, seed)
        self.thrust = np.zeros(4)
        self.measurement = self.sim.measure()[0]
        self.estimate = _checked(self.estimator, self.estimator.reset(self.model, self.dt, self.measurement))
        return self.estimate

    def step(self, command: np.ndarray, within_limits: bool = False) -> np.ndarray:
        """Apply ``command`` [N] for one control period; the estimate at the next step.

        ``within_limits``: the caller knows ``|command| <= the plant's f_max`` (the env's scaled action on a
        plant at least as strong as the model), so the saturation, a no-op then, is skipped on the hot path.
        """
        self.thrust = command if within_limits else saturate(command, self.plant.f_max)
        self.sim.step(self.thrust)
        self.measurement = self.sim.measure()[0]
        est = self.estimator.update(self.measurement, self.thrust)
        if type(est) is not np.ndarray or est.shape != (6,) or est.dtype != np.float64:
            est = _checked(self.estimator, est)  # a plug-in's estimate: made a float array, or refused
        self.estimate = est
        return est

    @property
    def state(self) -> np.ndarray:
        """The plant's true state now, shape (6,) (a copy)."""
        return self.sim.state[0]

    @property
    def tau_env(self) -> np.ndarray:
        """Wind + wave force of the last step (valid until the next step)."""
        return self.sim.tau_env[0]

    @property
    def current_body(self) -> np.ndarray:
        """Body-frame current of the last step (valid until the next step)."""
        return self.sim.current_body[0]


class BatchLoop:
    """``n`` vessels' loops stepped together, each with an empty controller seat and no estimator: a batched
    training environment's (:class:`asvctl.rl.vecenv.BatchTrackingEnv`). One batched simulator step moves
    them all; :meth:`restart` starts one vessel's next run while the others go on.

    The model is the plant (commands within ``f_max`` reach it unsaturated, as :meth:`Loop.step` with
    ``within_limits``); the measurement is the scenario's noisy state.
    """

    def __init__(self, plant: VesselParams, scenario: Scenario, n: int, dt: float = DT):
        self.plant, self.scenario, self.dt = plant, load_scenario(scenario), float(dt)
        self.sim = Simulator(plant, self.scenario, n=n, dt=self.dt)

    def reset(self, q0: np.ndarray, seed) -> np.ndarray:
        """Start every vessel (``q0`` of shape (n, 6)); the per-step draws seeded by ``seed``. The measurements."""
        self.sim.reset(q0, seed)
        return self.sim.measure()

    def restart(self, i: int, q0: np.ndarray, seed: int) -> None:
        """Start vessel ``i`` again at ``q0`` with its disturbances drawn from ``seed`` (:meth:`Simulator.restart`)."""
        self.sim.restart(i, q0, seed)

    def step(self, commands: np.ndarray) -> None:
        """Apply ``commands (n, 4)`` [N, within f_max] for one control period (then read :attr:`state`, :meth:`measure`)."""
        self.sim.step(commands)

    def measure(self) -> np.ndarray:
        """What each vessel's controller would see now, ``(n, 6)``."""
        return self.sim.measure()

    @property
    def state(self) -> np.ndarray:
        """The plants' true states, ``(n, 6)`` (a copy)."""
        return self.sim.state


def _checked(estimator, est) -> np.ndarray:
    """An estimate as six floats, or a one-line error naming the estimator that gave something else."""
    name = label(estimator)
    try:
        out = np.asarray(est)
        if out.dtype.kind not in "iuf":
            raise TypeError(out.dtype)
        out = out.astype(float)
    except (TypeError, ValueError):
        raise PluginError(f"the estimator '{name}' returned {type(est).__name__} {str(est)[:40]!r}, not the 6 states "
                          "x, y, psi, u, v, r as real numbers; fix the plug-in") from None
    if out.shape != (6,):
        raise PluginError(f"the estimator '{name}' returned shape {out.shape}, not the 6 states x, y, psi, u, v, r; "
                          "fix the plug-in")
    return out


def run_tracking(controller: Controller, trajectory: Trajectory, *, plant: VesselParams | None = None,
                 model: VesselParams | None = None, scenario: Scenario | str = "calm", seed: int = 0,
                 duration: float | None = None, dt: float = DT, estimator="none") -> Log:
    """Simulate ``controller`` tracking ``trajectory`` in the :class:`Loop` and return the log.

    Parameters
    ----------
    controller : Controller
    trajectory : Trajectory
    plant : VesselParams
        The simulated ("true") vessel; Roboat defaults when None.
    model : VesselParams
        The model the controller (and the estimator) is given; the plant when None.
    scenario : Scenario or name
    seed : int
        Seeds the disturbances and noise (and the controller's own randomness).
    duration : float
        Seconds to simulate; the trajectory's default when None.
    dt : float
        Control period [s].
    estimator : name, spec or :class:`asvctl.estimators.Estimator`
        What turns each measurement into the state the controller sees (on the *model*);
        with one other than ``none``, the log gets ``*_est`` columns.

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
    from .trajectories import run_length

    duration = run_length(trajectory, duration, dt)
    steps = int(round(duration / dt))
    t = np.arange(steps) * dt
    ref = trajectory(t)
    q0 = np.array([ref[0, 0], ref[0, 1], ref[0, 2], 0.0, 0.0, 0.0])
    loop = Loop(plant, model, scenario, estimator, dt)
    est = loop.estimator
    check_trained_estimator(controller, est.name)
    states = np.empty((steps, 6))
    meas = np.empty((steps, 6))
    seens = np.empty((steps, 6))
    thrust = np.empty((steps, 4))
    env = np.empty((steps, 5))
    ctime = np.empty((steps, 2))  # the whole step, and its feedback (measurement to thrust)
    status: list[str] = []
    try:
        seen = loop.reset(q0, seed)
        controller.reset(ControlContext(model, trajectory, dt, seed, measurement=lambda: loop.measurement,
                                        **disturbance_source(est)))
        _run(loop, controller, t, steps, states, meas, seens, thrust, env, ctime, status, seen, dt)
    except (AsvctlError, KeyboardInterrupt):
        raise
    except (Exception, SystemExit) as exc:  # a plug-in's own exception is the plug-in's error, in one line
        blame = blame_plugin(exc, [("controller", controller), ("estimator", est), *(("plant effect", e) for e in
                                                                                loop.sim.plugins)])
        if blame is None:
            raise
        raise blame from None
    return _log(loop, controller, trajectory, scenario, seed, duration, dt, plant, model, t, ref, states, meas,
                seens, thrust, env, ctime, status)


def _run(loop, controller, t, steps, states, meas, seens, thrust, env, ctime, status, seen, dt) -> None:
    """The loop of :func:`run_tracking`, writing into its arrays."""
    prepare = getattr(controller, "prepare", None)  # a plug-in controller need not have it
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run is one error below, not NumPy warnings
        for k in range(steps):
            states[k] = loop.state
            if not math.isfinite(states[k].sum() + seen.sum()):  # one test per step; which one, only when it fails
                if not np.isfinite(states[k]).all():
                    raise SimulationDiverged(k, dt, controller)
                raise PluginError(f"the estimator '{loop.estimator.name}' gave a non-finite estimate at step {k}; "
                                  "fix the estimator (or its settings)")
            meas[k] = loop.measurement
            seens[k] = seen
            tic = time.perf_counter()
            f = controller.act(float(t[k]), seen)
            feedback = time.perf_counter() - tic
            if k == 0 and np.shape(f) != (4,):
                raise PluginError(f"the controller '{label(controller)}' returned shape "
                                  f"{np.shape(f)}, not the 4 thrusts f1..f4; fix the controller")
            status.append(controller.status)
            seen = loop.step(f) if k + 1 < steps else _last_step(loop, f)
            tic = time.perf_counter()
            if prepare is not None:  # the thrust is sent: what needs no new measurement (an NMPC's next QP)
                prepare()
            ctime[k] = feedback + time.perf_counter() - tic, feedback
            thrust[k] = loop.thrust
            env[k, :3] = loop.tau_env
            env[k, 3:] = loop.current_body


def _log(loop, controller, trajectory, scenario, seed, duration, dt, plant, model, t, ref, states, meas, seens, thrust,
         env, ctime, status) -> Log:
    """The log of a finished run: columns and metadata."""
    est = loop.estimator
    cols: dict[str, Any] = {"t": t}
    cols.update(zip(STATE, states.T))
    cols.update(zip(THRUST, thrust.T))
    cols.update(zip(REF, ref.T))
    if any(scenario.noise_std) or plant.measurement_delay:
        cols.update(zip(MEAS, meas.T))
    if est.name != "none":
        cols.update(zip(EST, seens.T))
    cols.update(zip(ENV, env.T))
    cols["compute_time_s"] = ctime[:, 0]
    cols["feedback_time_s"] = ctime[:, 1]
    if any(status):
        cols["solver_status"] = status
    meta = make_meta(controller={"name": controller.name, "settings": controller.settings()},
                     trajectory=trajectory.to_dict(), scenario=scenario.to_dict(), seed=int(seed),
                     plant=plant.to_dict(), vessel=model.to_dict(), duration=duration, dt=dt, estimator=est.name)
    if est.settings():
        meta["estimator_settings"] = est.settings()
    meta["simulator"] = {"backend": loop.sim.backend, "reason": loop.sim.backend_reason}
    return Log(pd.DataFrame(cols), meta)


class SimulationDiverged(InputError):
    """The plant's state became infinite or NaN: the run's settings, not asvctl, are at fault (one line)."""

    def __init__(self, step: int, dt: float, controller):
        name = label(controller)
        super().__init__(f"the simulation diverged at t = {step * dt:.1f} s (step {step}): the state became "
                         f"infinite under the {name} controller; likely causes: its gains (too high for this "
                         "vessel), the plant's parameters (masses or drag near zero, a huge lag), or a scenario far "
                         "beyond the vessel's thrust; check them and run again")


def disturbance_source(est: Estimator) -> dict:
    """What a controller's context offers of the estimator's disturbance estimate and its forecast (the
    :class:`ControlContext` fields ``disturbance`` and ``forecast``; None where it keeps none)."""
    if not est.has_disturbance:
        return {"disturbance": None, "forecast": None}
    return {"disturbance": lambda: est.disturbance, "forecast": est.forecast}


def probe_source(est: Estimator) -> dict:
    """:func:`disturbance_source` for a check before any run (a controller's ``reset`` refusing what the
    estimator lacks): zeros of the right shapes where ``est`` keeps a disturbance estimate; the loop's raw
    measurement always."""
    measurement = {"measurement": lambda: np.zeros(6)}
    if not est.has_disturbance:
        return measurement
    return {"disturbance": lambda: np.zeros(3), "forecast": lambda n: np.zeros((3, n)), **measurement}


def blame_plugin(exc: Exception, parts: list) -> PluginError | None:
    """A one-line error naming the plug-in (not asvctl's own code) whose file raised ``exc``; None otherwise."""
    import os
    import sys
    import traceback

    files = {}
    for kind, obj in parts:
        module = type(obj).__module__
        if module.split(".")[0] == "asvctl":
            continue
        path = getattr(sys.modules.get(module), "__file__", None)
        if path:
            files[os.path.realpath(path)] = (kind, label(obj))
    for frame in reversed(traceback.extract_tb(exc.__traceback__)):
        hit = files.get(os.path.realpath(frame.filename))
        if hit:
            kind, name = hit
            first = (f"SystemExit({exc.code!r}) (a plug-in must not end the program)" if isinstance(exc, SystemExit)
                     else f"{type(exc).__name__}: {exc}".splitlines()[0])
            return PluginError(f"the {kind} '{name}' raised {first} (in {frame.name}, {os.path.basename(frame.filename)} "
                               f"line {frame.lineno}); fix the plug-in")
    return None


def _last_step(loop: Loop, command: np.ndarray) -> None:
    """The run's last step: the plant moves, nobody measures it any more."""
    loop.thrust = saturate(command, loop.plant.f_max)
    loop.sim.step(loop.thrust)


def check_trained_estimator(controller, estimator: str) -> None:
    """Refuse a hybrid that reads the disturbance estimate in a run without one (its "auto" settings are turned
    off there, with a warning); warn when a policy runs behind another estimator than it was trained behind (a
    drift it never saw; the blend gives a policy trained on the raw measurements those)."""
    import warnings

    from .errors import AsvctlWarning

    reads = []  # the hybrid's settings that read the estimate in this run
    if hasattr(controller, "estimate_needs"):
        from .controllers.hybrid import check_estimate

        check_estimate(controller, estimator != "none")
        drops = getattr(controller, "estimate_drops", list)()
        if estimator == "none" and drops:
            warnings.warn(f"hybrid runs without a disturbance estimate, so its {' and '.join(drops)} (left at auto) "
                          f"{'are' if len(drops) > 1 else 'is'} off; run with --estimator ekf, as docs/hybrid.md "
                          "measures it", AsvctlWarning, stacklevel=3)
        reads = controller.estimate_needs()
    meta = getattr(controller, "meta", None) or {}
    if not meta:
        return
    trained = meta.get("estimator") or "none"  # a policy from before estimators saw the raw measurements
    policy_sees = getattr(controller, "policy_estimator", None)  # a blend may give its policy the raw measurements
    sees = policy_sees(estimator) if policy_sees else estimator
    if trained != sees:

        def seen(name: str) -> str:
            return "the raw measurements" if name == "none" else f"the {name} estimate"

        path = getattr(controller, "path", "the policy")
        fix = f"pass --estimator {trained} to run it as trained"
        if policy_sees is not None and trained == "none":
            fix = "drop policy_input=estimate to give it the raw measurements it was trained on"
        elif reads and trained == "none":  # a gated residual needs the estimate, and gives it to its policy
            fix = "the gate needs an estimate, so the hybrid gives its policy the estimator's"
        warnings.warn(f"{path} was trained on {seen(trained)} but this run gives it {seen(sees)}; {fix}",
                      AsvctlWarning, stacklevel=3)
