"""The policy's observation, shared by the training environment and the ``drl`` controller.

It sits below both ``asvctl.controllers`` and ``asvctl.rl`` (neither imports the other for it).

One frame (14 numbers) at time t, from the *measured* state and the reference::

    e_xb, e_yb      position error p_d - p rotated into the body frame [m]
    sin_epsi, cos_epsi   heading error psi_d - psi
    u, v, r         body velocities [m/s, m/s, rad/s]
    u_d, v_d, r_d   reference velocities
    a1..a4          previous action (thrust / f_max, in [-1, 1])

The observation stacks the last ``history`` frames (newest first) and, with
``integral=True``, appends a leaky integral of the inertial position error
(time constant ``integral_tau`` s) rotated into the body frame (2 numbers,
m s): the integral action a steady current needs. With ``base=True`` (a hybrid
policy, :mod:`asvctl.controllers.hybrid`) it ends with the base controller's
thrusts of this step, ``b1..b4`` (thrust / f_max).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .model import to_body

FRAME = ("e_xb", "e_yb", "sin_epsi", "cos_epsi", "u", "v", "r", "u_d", "v_d", "r_d", "a1", "a2", "a3", "a4")


@dataclass(frozen=True)
class ObsConfig:
    history: int = 2
    integral: bool = True
    integral_tau: float = 20.0
    base: bool = False

    @property
    def size(self) -> int:
        return self.history * len(FRAME) + (2 if self.integral else 0) + (4 if self.base else 0)

    def bounds(self) -> np.ndarray:
        """Bounds ``high`` of each value (the space is ``[-high, high]``): exact for sin, cos and the
        actions; for errors and velocities generous physical bounds (errors beyond 1 m end a training
        episode; a small vessel moves well below 10 m/s); the integral: the error bound times its
        time constant."""
        frame = [10.0, 10.0, 1.0, 1.0] + [50.0] * 6 + [1.0] * 4
        high = (frame * self.history + ([10.0 * self.integral_tau] * 2 if self.integral else [])
                + ([1.0] * 4 if self.base else []))
        return np.array(high, dtype=np.float32)

    def layout(self) -> list[str]:
        names = [f"{n}[t-{k}]" for k in range(self.history) for n in FRAME]
        return names + (["i_xb", "i_yb"] if self.integral else []) + (["b1", "b2", "b3", "b4"] if self.base else [])

    def to_dict(self) -> dict:
        d = asdict(self)
        if not self.base:  # the layout of every policy before the hybrid: its file stays as it was
            del d["base"]
        return {**d, "layout": self.layout()}


class ObservationBuilder:
    """Builds observations step by step; ``reset`` at the start of a run."""

    def __init__(self, cfg: ObsConfig, dt: float):
        self.cfg = cfg
        self.dt = dt
        n = len(FRAME)
        self._out = np.zeros(cfg.size, dtype=np.float32)  # frames newest first, then the integral
        self._n = n
        self._ix = self._iy = 0.0
        self._leak = math.exp(-dt / cfg.integral_tau)

    def _write_frame(self, q, qd, a_prev) -> None:
        x, y, psi, u, v, r = q.tolist() if isinstance(q, np.ndarray) else q  # Python floats: faster scalar math
        xd, yd, psid, ud, vd, rd = qd.tolist() if isinstance(qd, np.ndarray) else qd
        a = a_prev.tolist() if isinstance(a_prev, np.ndarray) else a_prev
        exb, eyb = to_body(psi, xd - x, yd - y)
        de = psid - psi
        self._out[:self._n] = (exb, eyb, math.sin(de), math.cos(de), u, v, r, ud, vd, rd, a[0], a[1], a[2], a[3])

    def reset(self, q: np.ndarray, qd: np.ndarray, base=None) -> np.ndarray:
        """First observation of a run (history filled with the first frame, no previous action); ``base``: the
        base controller's thrusts / f_max (``cfg.base``)."""
        self._ix = self._iy = 0.0
        self._write_frame(q, qd, (0.0, 0.0, 0.0, 0.0))
        n, H = self._n, self.cfg.history
        for k in range(1, H):
            self._out[k * n:(k + 1) * n] = self._out[:n]
        return self._output(q, base)

    def __call__(self, q: np.ndarray, qd: np.ndarray, a_prev: np.ndarray, base=None) -> np.ndarray:
        """Observation after a step: measured state ``q``, reference ``qd``, previous action in [-1, 1]."""
        n, H = self._n, self.cfg.history
        if H > 1:
            self._out[n:H * n] = self._out[:(H - 1) * n]
        self._write_frame(q, qd, a_prev)
        if self.cfg.integral:
            self._ix = self._leak * self._ix + self.dt * (qd[0] - q[0])
            self._iy = self._leak * self._iy + self.dt * (qd[1] - q[1])
        return self._output(q, base)

    def _output(self, q, base=None) -> np.ndarray:
        end = len(self._out)
        if self.cfg.base:
            if base is None:
                raise ValueError("this observation ends with the base controller's thrusts: pass base=")
            self._out[end - 4:] = base
            end -= 4
        if self.cfg.integral:
            self._out[end - 2], self._out[end - 1] = to_body(q[2], self._ix, self._iy)
        return self._out.copy()


class BatchObservations:
    """:class:`ObservationBuilder` for ``n`` rows at once, a batched training environment's: the same numbers,
    row by row (tested against it through the environments, ``tests/test_vecenv.py``); a change to one is a
    change to both."""

    def __init__(self, cfg: ObsConfig, dt: float, n: int):
        if cfg.base:
            from .errors import InputError

            raise InputError("the batched environment has no base controller; train a hybrid with --n-envs 1")
        self.cfg, self.dt, self.n = cfg, dt, n
        self._nf = len(FRAME)
        self.out = np.zeros((n, cfg.size), dtype=np.float32)
        self._integral = np.zeros((n, 2))
        self._leak = math.exp(-dt / cfg.integral_tau)

    def _frame(self, q, qd, a_prev) -> np.ndarray:
        exb, eyb = to_body(q[:, 2], qd[:, 0] - q[:, 0], qd[:, 1] - q[:, 1], np)
        de = qd[:, 2] - q[:, 2]
        return np.column_stack([exb, eyb, np.sin(de), np.cos(de), q[:, 3:6], qd[:, 3:6], a_prev])

    def restart(self, rows: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        """Rows ``rows`` start a run: history filled with the first frame, no previous action, no integral."""
        frame = self._frame(q, qd, np.zeros((len(rows), 4)))
        self.out[rows, :self.cfg.history * self._nf] = np.tile(frame, self.cfg.history)
        self._integral[rows] = 0.0
        self._write_integral(rows, q)

    def step(self, q: np.ndarray, qd: np.ndarray, a_prev: np.ndarray) -> None:
        """Every row after a step: measured states ``q (n, 6)``, references ``qd``, previous actions in [-1, 1]."""
        nf, H = self._nf, self.cfg.history
        if H > 1:
            self.out[:, nf:H * nf] = self.out[:, :(H - 1) * nf]
        self.out[:, :nf] = self._frame(q, qd, a_prev)
        if self.cfg.integral:
            self._integral = self._leak * self._integral + self.dt * (qd[:, :2] - q[:, :2])
        self._write_integral(slice(None), q)

    def _write_integral(self, rows, q) -> None:
        if self.cfg.integral:
            ix, iy = self._integral[rows, 0], self._integral[rows, 1]
            self.out[rows, -2], self.out[rows, -1] = to_body(q[:, 2], ix, iy, np)
