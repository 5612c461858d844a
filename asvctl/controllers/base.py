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
    forecast : callable or None
        ``forecast(n)`` is that estimate now and ``n - 1`` steps on, ``(3, n)``, under the estimator's own
        disturbance model (constant for a random walk; the wave oscillators run on with
        ``ekf:wave_freq=...``); None where ``disturbance`` is None. A predictive controller may use it over
        its horizon.
    measurement : callable or None
        ``measurement()`` is the raw measurement of this step, the one the estimator was given (shape (6,));
        None where the loop offers none. A controller made of parts may give a part the measurement it was
        trained on (the ``hybrid`` blend's policy, trained on the raw measurements, behind the EKF).
    """

    params: VesselParams
    trajectory: Trajectory
    dt: float
    seed: int = 0
    disturbance: Callable[[], Any] | None = None
    forecast: Callable[[int], Any] | None = None
    measurement: Callable[[], Any] | None = None


class Controller:
    """Base class: ``reset(ctx)`` once per run, then ``act(t, q)`` every control step (and ``prepare()`` once
    its thrust is sent).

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

    def applied(self, f: np.ndarray) -> None:
        """Told, after ``act``, the thrust actually sent when it differs from what ``act`` returned (a hybrid
        controller adds its correction to its base's command). A controller that keeps what it sent (a
        disturbance estimate, the commands in flight) replaces it; by default nothing."""

    def prepare(self) -> None:
        """Called after the thrust of ``act`` has been sent: work for the next step that needs no new
        measurement (the NMPC's real-time iteration prepares its next QP here). A loop that never calls it
        loses only time: the controller then prepares at the start of its next ``act``. By default nothing."""

    def settings(self) -> dict[str, Any]:
        """Resolved settings, recorded in log metadata."""
        return {}

