"""Closed-loop simulator of one vessel or a batch of vessels.

The control input is held over a control period ``dt`` (0.1 s, 10 Hz); the
vessel is integrated with RK4 on ``substeps`` internal substeps. Wind and wave
forces are evaluated at the start of each control step and held over it
(zero-order hold, like the control); the current enters through the relative
velocity at every RK4 stage.

``DEFAULT_SUBSTEPS = 1`` comes from the convergence test in
``benchmarks/bench_sim.py --convergence`` (also asserted in
``tests/test_sim.py``): over a 60 s run of the default sinusoid under the
``pid`` controller, one RK4 step per 0.1 s stays within 0.01 mm of a
solution with 64 substeps; see ``docs/simulator.md``.
"""

from __future__ import annotations

import math

import numpy as np

from .disturbances import SCENARIOS, Environment, Scenario
from .model import VesselParams, rk4, thrust_to_tau

DT = 0.1
DEFAULT_SUBSTEPS = 1


class Simulator:
    """Simulate ``n`` vessels with the same parameters under one scenario.

    Parameters
    ----------
    params : VesselParams
    scenario : Scenario
        Disturbances and measurement noise; ``calm`` by default.
    n : int
        Number of vessels stepped together (each with its own disturbance draws).
    dt : float
        Control period [s].
    substeps : int
        RK4 substeps per control period.

    Notes
    -----
    States are ``(n, 6)`` arrays ``[x, y, psi, u, v, r]``, thrusts ``(n, 4)``.
    One vessel in calm water takes a pure-Python float path (no NumPy
    overhead); everything else runs NumPy over the batch. Both evaluate the
    same :func:`asvctl.model.rk4`.
    """

    def __init__(self, params: VesselParams | None = None, scenario: Scenario | None = None, n: int = 1,
                 dt: float = DT, substeps: int = DEFAULT_SUBSTEPS):
        self.params = params or VesselParams()
        self.scenario = scenario or SCENARIOS["calm"]
        self.n = int(n)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.t = 0.0
        self.env: Environment | None = None
        self._q = np.zeros((6, self.n))
        self._qs: list[float] | None = None  # float path state
        self._f_act = np.zeros((4, self.n))
        self.tau_env = np.zeros((self.n, 3))
        self.current_body = np.zeros((self.n, 2))

    # -- state -------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """True states, shape (n, 6) (a copy)."""
        if self._qs is not None:
            return np.array([self._qs])
        return self._q.T.copy()

    def reset(self, q0: np.ndarray, seed: int | np.random.SeedSequence | None = 0) -> None:
        """Start at ``q0`` (shape (6,) or (n, 6)) at t = 0 with disturbances seeded by ``seed``."""
        q0 = np.broadcast_to(np.asarray(q0, dtype=float), (self.n, 6))
        self.t = 0.0
        self._q = q0.T.copy()
        self._f_act = np.zeros((4, self.n))
        self.env = self.scenario.make(self.n, seed)
        fast = self.n == 1 and self.scenario.is_calm and self.params.thrust_lag == 0
        self._qs = [float(v) for v in self._q[:, 0]] if fast else None
        self.tau_env = np.zeros((self.n, 3))
        self.current_body = np.zeros((self.n, 2))

    def measure(self) -> np.ndarray:
        """The state the controllers see (true state plus the scenario's measurement noise), (n, 6)."""
        if self._qs is not None and not any(self.scenario.noise_std):
            return np.array([self._qs])
        q = self._q if self._qs is None else np.array(self._qs)[:, None]
        return self.env.measure(q).T

    # -- stepping ----------------------------------------------------------
    def step(self, f: np.ndarray) -> None:
        """Apply thrusts ``f`` ((4,) or (n, 4), saturated at ±f_max) for one control period."""
        p = self.params
        fm = p.f_max
        if self._qs is not None:
            f1, f2, f3, f4 = [fm if x > fm else -fm if x < -fm else x for x in np.ravel(f).tolist()]
            tau = thrust_to_tau(f1, f2, f3, f4, p)
            q, h = self._qs, self.dt / self.substeps
            for _ in range(self.substeps):
                q = rk4(q, h, tau, tau, tau, None, p, math)
            self._qs = q
            self.t += self.dt
            return
        f = np.clip(np.broadcast_to(np.asarray(f, dtype=float), (self.n, 4)).T, -fm, fm)
        q = self._q
        calm = self.scenario.is_calm
        if calm:
            tau_env, current = (0.0, 0.0, 0.0), None
        else:
            tau_env, cur = self.env.forces(q)
            c, s = np.cos(q[2]), np.sin(q[2])
            self.tau_env = tau_env.T.copy()
            self.current_body = np.stack([c * cur[0] + s * cur[1], -s * cur[0] + c * cur[1]], axis=1)
            current = (cur[0], cur[1]) if self.scenario.current.enabled else None
        h = self.dt / self.substeps
        x = [q[i] for i in range(6)]
        lag = p.thrust_lag
        f0 = self._f_act
        for j in range(self.substeps):
            if lag > 0:
                # exact first-order response to the held command, sampled at the RK4 stage times
                stages = [f + (f0 - f) * math.exp(-(j * h + off) / lag) for off in (0.0, 0.5 * h, h)]
            else:
                stages = [f, f, f]
            taus = []
            for fs in stages:
                tb = thrust_to_tau(fs[0], fs[1], fs[2], fs[3], p)
                taus.append(tb if calm else [tb[i] + tau_env[i] for i in range(3)])
            x = rk4(x, h, taus[0], taus[1], taus[2], current, p, np)
        self._f_act = f + (f0 - f) * math.exp(-self.dt / lag) if lag > 0 else f
        q_old = self._q
        self._q = np.array(x)
        if not calm:
            self.env.advance(self.dt, q_old)
        self.t += self.dt


def rollout(sim: Simulator, q0: np.ndarray, thrusts: np.ndarray, seed: int = 0) -> np.ndarray:
    """Open-loop run: states before each step and after the last, shape (steps + 1, n, 6).

    ``thrusts`` has shape (steps, 4) or (steps, n, 4).
    """
    sim.reset(q0, seed)
    out = [sim.state]
    for f in thrusts:
        sim.step(f)
        out.append(sim.state)
    return np.stack(out)
