"""The one small interface every controller implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..model import VesselParams
from ..trajectories import Trajectory


@dataclass(frozen=True)
class ControlContext:
    """What a controller may know about a run before it starts.

    Attributes
    ----------
    params : VesselParams
        The vessel model the controller designs with (its *belief*; the
        simulator may use another).
    trajectory : Trajectory
        The reference; ``trajectory(t)`` gives q_d(t), shape (6,).
    dt : float
        Control period [s] (the simulator's; there is no default, so no controller assumes 0.1 s).
    seed : int
        Seed for any randomness the controller itself uses.
    disturbance : callable or None
        ``disturbance()`` is the loop's estimator's body-frame disturbance estimate now [N, N, N m]
        (None when the estimator keeps none, e.g. ``none``); None when the loop has no estimator. An
        offset-free controller may use it instead of estimating its own (one estimate, not two).
    """

    params: VesselParams
    trajectory: Trajectory
    dt: float
    seed: int = 0
    disturbance: Callable[[], Any] | None = None


class Controller:
    """Base class: ``reset(ctx)`` once per run, then ``act(t, q)`` every control step.

    ``act`` gets the *measured* state ``q = [x, y, psi, u, v, r]`` (shape (6,))
    and returns four thrusts [N]; the simulator saturates them. After each
    call, ``status`` holds a short string for the log (NMPC solver status;
    empty for others).
    """

    name: str = "controller"
    status: str = ""
    #: False for a controller that follows no reference (excitation): no tracking figures are shown for it
    tracks_reference: bool = True

    def reset(self, ctx: ControlContext) -> None:
        self.ctx = ctx

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        """Resolved settings, recorded in log metadata."""
        return {}


class DelayPredictor:
    """The state a command computed now will start to act on: the measured state run through the model over
    the commands still in flight (the vessel file's ``actuation_delay + measurement_delay``), with the thrust
    lag's delivered thrust carried open loop (:func:`asvctl.model.casadi_model_step`). ``steps`` is 0 and
    ``ahead`` the identity for a vessel without a delay."""

    def __init__(self, params, dt: float):
        self.steps = params.actuation_delay + params.measurement_delay
        self._lag = params.thrust_lag > 0
        self._queue = [np.zeros(4)] * self.steps
        self._act = np.zeros(4)
        self._step = None
        if self.steps or self._lag:
            from ..model import casadi_model_step, model_vector

            self._step = casadi_model_step(dt, self._lag)
            self._theta = model_vector(params, "all", dt)

    def _advance(self, q: np.ndarray, act: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.concatenate([q, np.zeros(4)] + ([act] if self._lag else []))
        out = np.asarray(self._step(x, f, np.zeros(3), self._theta)).ravel()
        return out[:6], (out[10:14] if self._lag else f)

    def ahead(self, q: np.ndarray) -> np.ndarray:
        """The measured state ``q`` moved through the commands in flight."""
        q, act = np.asarray(q, dtype=float), self._act
        for f in self._queue:
            q, act = self._advance(q, act, f)
        return q

    def sent(self, q: np.ndarray, f: np.ndarray) -> None:
        """Record the command just sent (``q``: the state measured when it was computed)."""
        acting = self._queue[0] if self._queue else np.asarray(f, dtype=float)
        if self._queue:
            self._queue = self._queue[1:] + [np.asarray(f, dtype=float)]
        if self._lag:
            self._act = self._advance(np.asarray(q, dtype=float), self._act, acting)[1]
