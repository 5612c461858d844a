"""Your own controller, run by asvctl without editing it (README: "Add your own controller").

    PYTHONPATH=examples asvctl compare pid my_controller:PDController --scenario calm --repeats 1
"""
from dataclasses import dataclass

import numpy as np

from asvctl.controllers import Controller
from asvctl.model import saturate, to_body, wrap_angle


class PDController(Controller):
    """Body-frame PD on position and heading, with the model's drag as feed-forward."""

    name = "pd"

    @dataclass(frozen=True)
    class Settings:  # its fields are settable as my_controller:PDController:kp=6
        kp: float = 4.0  # N/m
        kd: float = 10.0  # N s/m
        k_psi: float = 2.0  # N m/rad
        k_r: float = 2.0  # N m s/rad

    def __init__(self, settings=None):
        self.s = settings or self.Settings()

    def act(self, t, q):
        p, s, qd = self.ctx.params, self.s, self.ctx.trajectory(t)  # ctx.params: the model you are given
        ex, ey = to_body(q[2], qd[0] - q[0], qd[1] - q[1])
        ud, vd = to_body(q[2], qd[3] * np.cos(qd[2]), qd[3] * np.sin(qd[2]))
        tau = [p.d11 * ud + s.kp * ex + s.kd * (ud - q[3]), p.d22 * vd + s.kp * ey + s.kd * (vd - q[4]),
               s.k_psi * wrap_angle(qd[2] - q[2]) + s.k_r * (qd[5] - q[5])]
        return saturate(np.linalg.pinv(p.B) @ tau, p.f_max)

    def settings(self):
        return self.s.__dict__
