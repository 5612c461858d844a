"""State estimators between the measurement and every controller (SPEC §13 "the loop with an estimator").

A real vessel never feeds raw SLAM/IMU samples to its controller. ``none`` passes the measurement
through (the paper's setting); ``ekf`` is an extended Kalman filter on the controller's *model*
(not the plant) driven by the thrust actually commanded:

* state ``x = [x, y, psi, u, v, r, d_u, d_v, d_r]``: the vessel state and a body-frame
  disturbance force/moment (random walk), which absorbs the wind, the waves' slow part and the
  current's drag, so the velocity estimate does not lag behind a steady push;
* prediction: the same CasADi RK4 step of the one model definition that the NMPC uses
  (:func:`asvctl.model.casadi_rk4_step`), its Jacobian by CasADi's automatic differentiation;
* update: all six state components measured, noise covariance from the scenario's ``noise_std``,
  heading innovation wrapped to (-pi, pi].

Tuning (from the scenario): measurement noise ``R = diag(noise_std^2)``; disturbance random walk
per step ``sigma_d = DIST_WALK * (force_std + wind force + 0.05)`` scaled by sqrt(dt); a small
model-error floor on the velocities. Measured by ``benchmarks/estimator.py``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .model import VesselParams, wrap_angle

ESTIMATORS = ("none", "ekf")
#: the disturbance random walk per sqrt(second), as a fraction of the scenario's force level
DIST_WALK = 0.5
#: velocity process noise floor per sqrt(second) (unmodelled dynamics) [m/s, m/s, rad/s]
VEL_WALK = (0.01, 0.01, 0.02)


class Estimator:
    """Maps each measurement (and the thrust applied over the last step) to the state a controller sees."""

    name = "none"

    def reset(self, model: VesselParams, scenario, dt: float, z0: np.ndarray) -> np.ndarray:
        return np.asarray(z0, dtype=float)

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        """The estimate at this step from its measurement ``z`` and the thrust applied since the last one.

        ``none`` hands the measurement on as it is (no copy: the loop's hot path).
        """
        return np.asarray(z, dtype=float)

    @property
    def disturbance(self) -> np.ndarray | None:
        return None


class EKF(Estimator):
    """Extended Kalman filter on the controller's model with a body-frame disturbance state (see the module)."""

    name = "ekf"
    _cache: dict = {}

    def reset(self, model: VesselParams, scenario, dt: float, z0: np.ndarray) -> np.ndarray:
        self._fn = self._function(model.linear(), dt)
        std = np.asarray(scenario.noise_std, dtype=float)
        self._R = np.diag(np.maximum(std, 1e-4) ** 2)
        level = self._force_level(scenario)
        walk = np.r_[np.zeros(3), VEL_WALK, DIST_WALK * level * np.array([1.0, 1.0, 0.5])]
        self._Q = np.diag((walk * math.sqrt(dt)) ** 2 + 1e-12)
        self._x = np.r_[np.asarray(z0, dtype=float), np.zeros(3)]
        self._P = np.diag(np.r_[np.maximum(std, 1e-3) ** 2, (2.0 * level * np.ones(3)) ** 2])
        self._x[2] = wrap_angle(self._x[2])
        return self._x[:6].copy()

    @staticmethod
    def _force_level(scenario) -> float:
        """The scenario's disturbance force scale [N]: waves' force std, the wind's mean force, a floor."""
        waves = scenario.waves.force_std if scenario.waves.enabled else 0.0
        wind = 0.5 * 1.225 * 0.3 * scenario.wind.speed ** 2 * 0.2  # rho/2 C A V^2 for a 0.9 m hull's side
        current = 6.0 * (scenario.current.steady or scenario.current.v_max) if scenario.current.enabled else 0.0
        return float(waves + wind + current + 0.05)

    @classmethod
    def _function(cls, p: VesselParams, dt: float):
        """CasADi ``(x9, f4) -> (x9_next, dF/dx)`` of the model (cached per vessel and step)."""
        key = (tuple(p.to_dict().items()), dt)
        if key not in cls._cache:
            import casadi as ca

            from .model import casadi_rk4_step

            step = casadi_rk4_step(p, dt)
            x = ca.SX.sym("x", 9)
            f = ca.SX.sym("f", 4)
            q_next = step(x[:6], f, x[6:], ca.DM.zeros(2))
            nxt = ca.vertcat(q_next, x[6:])
            cls._cache[key] = ca.Function("ekf_predict", [x, f], [nxt, ca.jacobian(nxt, x)])
        return cls._cache[key]

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        nxt, F = self._fn(self._x, np.asarray(f_prev, dtype=float))
        x = np.asarray(nxt).ravel()
        F = np.asarray(F)
        P = F @ self._P @ F.T + self._Q
        y = np.asarray(z, dtype=float) - x[:6]
        y[2] = wrap_angle(y[2])
        S = P[:6, :6] + self._R
        K = np.linalg.solve(S, P[:6, :]).T  # P H' S^-1 with H = [I 0]
        x = x + K @ y
        P = P - K @ P[:6, :]
        self._P = 0.5 * (P + P.T)
        x[2] = wrap_angle(x[2])
        self._x = x
        return x[:6].copy()

    @property
    def disturbance(self) -> np.ndarray:
        return self._x[6:].copy()


def make_estimator(name: str | Estimator | None) -> Estimator:
    """``none`` (the measurement itself) or ``ekf``; an :class:`Estimator` object as it is."""
    if isinstance(name, Estimator):
        return name
    if name in (None, "none"):
        return Estimator()
    if name == "ekf":
        return EKF()
    raise InputError(f"unknown estimator '{name}'; use one of {', '.join(ESTIMATORS)}", argument="estimator")
