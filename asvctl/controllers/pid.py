"""A model-based feedback tracking controller (the simple baseline).

Outer loop: the desired body velocity is the reference velocity plus a PI
correction of the position and heading errors (both in the body frame).
Inner loop: the body force is ``D nu* + Dq |nu*| nu* + C(nu) nu + M K_v (nu* - nu)``
(drag and Coriolis feed-forward, proportional velocity feedback), allocated to
the thrusters through the pseudo-inverse of B (a reverse command divided by the reverse
efficiency). With an input delay in the vessel file it acts on the state the command will
meet (the measured state run through the model over the commands in flight, a Smith
predictor) against the reference of that time. When a thrust would saturate,
all four are scaled down together so the force direction is kept, and the
integrators freeze (anti-windup).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..model import CommandsInFlight, to_body, wrap_angle
from .base import ControlContext, Controller


@dataclass(frozen=True)
class PIDGains:
    """Gains of :class:`PIDController` (per axis surge, sway, yaw)."""

    kp: tuple[float, float, float] = (0.8, 0.8, 1.5)  # 1/s: position/heading error -> velocity
    ki: tuple[float, float, float] = (0.1, 0.1, 0.1)  # 1/s^2
    kv: tuple[float, float, float] = (2.0, 2.0, 3.0)  # 1/s: velocity error -> acceleration
    i_max: float = 0.5  # clamp of each integral state [m or rad * s]

    def __post_init__(self):
        from .. import checks
        from ..errors import InputError

        for name in ("kp", "ki", "kv"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or len(value) != 3:
                raise InputError(f"pid setting {name} must be three numbers (surge, sway, yaw), got "
                                 f"{checks.short_repr(value)}; e.g. pid:{name}=[1,1,2]")
            object.__setattr__(self, name, tuple(checks.number(f"pid setting {name}", v, low=0.0, high=1e6)
                                                 for v in value))
        object.__setattr__(self, "i_max", checks.number("pid setting i_max", self.i_max, low=0.0, high=1e6))


class PIDController(Controller):
    name = "pid"

    def __init__(self, gains: PIDGains | None = None):
        self.gains = gains or PIDGains()

    def reset(self, ctx: ControlContext) -> None:
        super().reset(ctx)
        p = ctx.params
        self._B_pinv = np.linalg.pinv(p.B)
        self._m = np.array([p.m11, p.m22, p.m33])
        self._d = np.array([p.d11, p.d22, p.d33])
        self._kp, self._ki, self._kv = (np.asarray(g, float) for g in (self.gains.kp, self.gains.ki, self.gains.kv))
        self._integral = np.zeros(3)
        self._dq = np.array([p.dq11, p.dq22, p.dq33])
        # the delay: act on the state the command will meet, against the reference of that time (a Smith
        # predictor on the model); the reverse efficiency: a reverse command asks for 1/e of the thrust
        self._inflight = CommandsInFlight(p, ctx.dt)
        self._reverse = p.reverse_efficiency

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        p, dt = self.ctx.params, self.ctx.dt
        steps = self._inflight.steps
        if steps:
            q = self._inflight.ahead(q)[0]
        qd = self.ctx.trajectory(t + steps * dt)
        psi, nu = q[2], q[3:6]
        err = np.array([*to_body(psi, qd[0] - q[0], qd[1] - q[1]), wrap_angle(qd[2] - psi)])
        dpsi = qd[2] - psi
        nu_ref = np.array([qd[3] * np.cos(dpsi), qd[3] * np.sin(dpsi), qd[5]])
        nu_star = nu_ref + self._kp * err + self._ki * self._integral
        u, v, r = nu
        coriolis = np.array([-p.m22 * v * r, p.m11 * u * r, (p.m22 - p.m11) * u * v])
        tau = self._d * nu_star + self._dq * np.abs(nu_star) * nu_star + coriolis + self._m * self._kv * (nu_star - nu)
        f = self._B_pinv @ tau
        if self._reverse != 1.0:
            f = np.where(f < 0, f / self._reverse, f)
        peak = np.max(np.abs(f))
        if peak > p.f_max:
            f *= p.f_max / peak
        else:
            self._integral = np.clip(self._integral + err * dt, -self.gains.i_max, self.gains.i_max)
        self._inflight.sent(f)
        return f

    def settings(self) -> dict:
        return asdict(self.gains)
