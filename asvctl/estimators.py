"""State estimators between the measurement and every controller (docs/estimator.md).

A real vessel never feeds raw SLAM/IMU samples to its controller. Estimators are plug-ins like
controllers: a name maps to a settings dataclass and a factory in :data:`ESTIMATORS` (an
:class:`asvctl.registry.Registry`); installed packages add entries through the entry-point group
``asvctl.estimators``, ``package.module:Class`` works on the command line, and a spec sets
options (``ekf:noise_std=0.05``). The built-ins:

* ``none``: the measurement itself (the paper's setting);
* ``ekf``: an extended Kalman filter on the controller's *model* (not the plant), driven by the
  thrust the loop applied;
* ``ukf``: an unscented Kalman filter on the same model and state (sigma points through the same
  RK4 step instead of its Jacobian).

Both filters estimate ``x = [x, y, psi, u, v, r, d_u, d_v, d_r]``: the vessel state and a body-frame
disturbance force/moment (random walk) that absorbs the wind, the waves' slow part and the
current's drag, so the velocity estimate does not lag behind a steady push. With ``wave_freq`` set
(``ekf:wave_freq=0.8``) each of the three disturbance channels also carries a wave oscillator at that
frequency (two states each, fifteen in all): the disturbance is the walk plus the oscillator's force,
and :meth:`Estimator.forecast` runs the oscillators on over a controller's horizon (docs/estimator.md).
Prediction is the
CasADi RK4 step of the one model definition the NMPC uses (:func:`asvctl.model.casadi_rk4_step`);
all six state components are measured; the heading innovation is wrapped to (-pi, pi].

An estimator knows only what an estimator on a boat knows: its noise and disturbance settings are
its own (:class:`KalmanSettings`), never read from the simulated scenario. The defaults describe a
LiDAR-SLAM pose and velocity estimate (0.02 m, 0.02 rad, 0.02 m/s, 0.02 rad/s standard deviation,
the paper's measurement noise) and the disturbance level of the paper's conditions (waves, wind and
current on a 0.9 m hull: 1.71 N); measured by ``benchmarks/estimator.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .errors import InputError
from .model import VesselParams, wrap_angle
from .registry import Registry, subclass_entry

#: the disturbance force level of the defaults [N]: the paper scenario's wave force std, the wind's
#: mean side force and the current's drag on a 0.9 m hull (what the EKF derived from the scenario before)
PAPER_FORCE_LEVEL = 1.7056157459319683


class Estimator:
    """Maps each measurement (and the thrust applied over the last step) to the state a controller sees.

    Subclasses set ``name`` and implement :meth:`reset` and :meth:`update`; a ``Settings`` dataclass
    (if any) holds their options. ``disturbance`` is the body-frame force/moment estimate [N, N, N m]
    where the estimator has one (None otherwise): an offset-free controller may use it.
    """

    name = "estimator"
    #: whether :attr:`disturbance` is an estimate (a controller may then take it from here)
    has_disturbance = False

    def reset(self, model: VesselParams, dt: float, z0: np.ndarray) -> np.ndarray:
        """Start on the first measurement ``z0`` (shape (6,)); the estimate at step 0."""
        raise NotImplementedError

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        """The estimate at this step from its measurement ``z`` and the thrust applied since the last one."""
        raise NotImplementedError

    @property
    def disturbance(self) -> np.ndarray | None:
        return None

    def forecast(self, n: int) -> np.ndarray | None:
        """The disturbance estimate now and ``n - 1`` steps on under the estimator's own disturbance model,
        ``(3, n)`` (None where it keeps none): constant for a random walk, the oscillators run on with waves."""
        d = self.disturbance
        return None if d is None else np.repeat(np.asarray(d, dtype=float)[:, None], n, axis=1)

    def settings(self) -> dict[str, Any]:
        """Resolved settings, recorded in log metadata."""
        s = getattr(self, "_settings", None)
        return dataclasses.asdict(s) if s is not None else {}


class PassThrough(Estimator):
    """``none``: the measurement is the estimate (no copy: the loop's hot path)."""

    name = "none"

    def reset(self, model: VesselParams, dt: float, z0: np.ndarray) -> np.ndarray:
        return np.asarray(z0, dtype=float)

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        return np.asarray(z, dtype=float)


@dataclass(frozen=True)
class KalmanSettings:
    """Settings of the ``ekf`` and ``ukf`` estimators (what a boat's filter is tuned with).

    noise_std : measurement noise standard deviation of x, y, psi, u, v, r [m, m, rad, m/s, m/s, rad/s]
        (default: a LiDAR-SLAM pose and velocity estimate, the paper's 0.02 on each)
    force_level : the disturbance force scale [N]: the disturbance state walks ``dist_walk * force_level``
        per sqrt(second) (half that in yaw) and starts with a std of ``2 force_level``
        (default: the paper's waves, wind and current on a 0.9 m hull)
    dist_walk : the disturbance random walk per sqrt(second), as a fraction of ``force_level``
    vel_walk : velocity process noise per sqrt(second) (unmodelled dynamics) [m/s, m/s, rad/s]
    wave_freq : the waves' modal frequency [rad/s]; above 0 each disturbance channel (X, Y, N) gains a
        second-order wave oscillator beside its random walk (six more states), so the estimate can be
        forecast over a horizon (:meth:`Estimator.forecast`); 0 (default): no wave states
    wave_std : the oscillatory wave force's stationary standard deviation [N] (default: the paper's waves)
    wave_moment_std : the same for the yaw moment [N m]
    wave_damping : the oscillator's relative damping (the spectrum's width)
    """

    noise_std: tuple[float, ...] = (0.02,) * 6
    force_level: float = PAPER_FORCE_LEVEL
    dist_walk: float = 0.5
    vel_walk: tuple[float, ...] = (0.01, 0.01, 0.02)
    wave_freq: float = 0.0
    wave_std: float = 0.3
    wave_moment_std: float = 0.03
    wave_damping: float = 0.1

    def __post_init__(self):
        from . import checks

        for name, size in (("noise_std", 6), ("vel_walk", 3)):
            value = getattr(self, name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                value = (float(value),) * size  # ekf:noise_std=0.05: all six; ekf:vel_walk=0.005: all three
            if isinstance(value, str):  # a spec's word that is no number: nan, inf, a typo
                raise InputError(f"estimator setting {name} must be a finite number or {size} of them, got {value!r}")
            if not isinstance(value, (tuple, list)) or len(value) != size:
                raise InputError(f"estimator setting {name} must be {size} numbers (or one for all), got {value!r}")
            object.__setattr__(self, name, tuple(checks.number(f"estimator setting {name}", v, low=0.0, high=1e6)
                                                 for v in value))
        checks.number("estimator setting force_level", self.force_level, low=0.0, high=1e6)
        checks.number("estimator setting dist_walk", self.dist_walk, low=0.0, high=1e6)
        checks.number("estimator setting wave_freq", self.wave_freq, low=0.0, high=100.0)
        checks.number("estimator setting wave_std", self.wave_std, low=0.0, high=1e6)
        checks.number("estimator setting wave_moment_std", self.wave_moment_std, low=0.0, high=1e6)
        checks.number("estimator setting wave_damping", self.wave_damping, low=0.0, high=10.0)
        if self.wave_freq == 0:
            given = [f.name for f in fields(self) if f.name.startswith("wave_") and f.name != "wave_freq"
                     and getattr(self, f.name) != f.default]
            if given:
                raise InputError(f"estimator setting {given[0]} shapes the wave oscillator, which is off without "
                                 "wave_freq; set wave_freq too (the waves' modal frequency, e.g. wave_freq=0.8) or "
                                 f"drop {given[0]}")

    def wave_oscillator(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The wave oscillator ``s = (s1, s2)``, ``s1' = s2``, ``s2' = -w^2 s1 - 2 zeta w s2 + K w(t)`` (its force
        ``s2``), one step of ``dt`` exactly: the transition ``A`` (2, 2), the process noise of ``s2`` per channel
        (3,) and the stationary std of ``s1`` and ``s2`` per channel (3, 2)."""
        from scipy.linalg import expm

        w, z = self.wave_freq, self.wave_damping
        if w * dt >= math.pi:
            raise InputError(f"estimator setting wave_freq {w:g} rad/s is at or above the control step's Nyquist "
                             f"frequency (pi / dt = {math.pi / dt:.3g} rad/s); give the waves' modal frequency "
                             "(e.g. 0.8), below it")
        A = expm(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]) * dt)
        std = np.array([self.wave_std, self.wave_std, self.wave_moment_std])
        gain = std * math.sqrt(4 * z * w)  # K: the stationary std of s2 is `std` (the simulator's wave model)
        return A, gain * math.sqrt(dt), np.stack([std / w, std], axis=1)


class _Kalman(Estimator):
    """What the EKF and the UKF share: the nine-state model (fifteen with waves), its noise, the measurement update."""

    has_disturbance = True

    def __init__(self, settings: KalmanSettings | None = None):
        self._settings = settings or KalmanSettings()

    def reset(self, model: VesselParams, dt: float, z0: np.ndarray) -> np.ndarray:
        s = self._settings
        # the whole model: the command that acts on what is measured now is the one sent `delay` steps ago
        # (actuation plus measurement delay), through the thrust lag (its delivered thrust, driven open loop)
        from .model import CommandsInFlight

        self._inflight = CommandsInFlight(model, dt)
        std = np.asarray(s.noise_std, dtype=float)
        self._R = np.diag(np.maximum(std, 1e-4) ** 2)
        level = s.force_level
        walk = np.r_[np.zeros(3), s.vel_walk, s.dist_walk * level * np.array([1.0, 1.0, 0.5])] * math.sqrt(dt)
        p0 = np.r_[np.maximum(std, 1e-3) ** 2, (2.0 * level * np.ones(3)) ** 2]
        self._waves = s.wave_freq > 0
        if self._waves:  # per channel (s1, s2): no noise on s1, K sqrt(dt) on s2; starting at the stationary spread
            self._A, noise, spread = s.wave_oscillator(dt)
            walk = np.r_[walk, np.stack([np.zeros(3), noise], axis=1).ravel()]
            p0 = np.r_[p0, spread.ravel() ** 2]
            self._powers = np.zeros((0, 2))
        self._Q = np.diag(walk ** 2 + 1e-12)
        self._x = np.r_[np.asarray(z0, dtype=float), np.zeros(len(p0) - 6)]
        self._P = np.diag(p0)
        self._fn = self._function(model, dt)
        self._x[2] = wrap_angle(self._x[2])
        return self._x[:6].copy()

    _cache: dict = {}

    def _key(self, p: VesselParams, dt: float) -> tuple:
        waves = (self._settings.wave_freq, self._settings.wave_damping) if self._settings.wave_freq > 0 else None
        vessel = json.dumps(p.to_dict(), sort_keys=True, default=str)  # effects are lists: hashable as text
        return vessel, p.residual.digest if p.residual is not None else None, dt, waves

    def _function(self, p: VesselParams, dt: float):
        """CasADi ``(x, f4, a4) -> (x_next, dF/dx)`` of the whole model (:func:`asvctl.model.casadi_model_step`:
        quadratic drag, reverse efficiency, the lag's delivered thrust ``a`` at the step's start; the disturbance
        the walk plus, with waves, each oscillator's force), cached per vessel, step and wave frequency."""
        key = self._key(p, dt)
        if key not in self._cache:
            import casadi as ca

            from .model import casadi_model_step, model_vector, residual_hidden

            lag = p.thrust_lag > 0
            step = casadi_model_step(dt, lag, residual_hidden(p))
            n = 15 if key[-1] is not None else 9
            x, f, a = ca.SX.sym("x", n), ca.SX.sym("f", 4), ca.SX.sym("a", 4)
            full = ca.vertcat(x[:6], ca.DM.zeros(4), *([a] if lag else []))
            dist = x[6:9]
            rest = [x[6:9]]
            if n == 15:  # the oscillators (s1, s2) of X, Y, N in x[9:15]; their force s2 adds to the walk
                A = ca.DM(self._A)
                osc = ca.reshape(x[9:], 2, 3)
                dist = dist + osc[1, :].T
                rest.append(ca.vec(ca.mtimes(A, osc)))
            out = step(full, f, dist, ca.DM(model_vector(p, "all", dt)))
            nxt = ca.vertcat(out[:6], *rest)
            self._cache[key] = ca.Function("kalman_predict", [x, f, a], [nxt, ca.jacobian(nxt, x)])
        return self._cache[key]

    def _acting(self, f_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The command acting over the step just measured and the delivered thrust at its start."""
        delivered = self._inflight.delivered
        return self._inflight.sent(f_prev), delivered

    def _correct(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The measurement update of the predicted ``x``, ``P`` (all six states measured, H = [I 0])."""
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
        if self._waves:
            return self._x[6:9] + self._x[10::2]
        return self._x[6:].copy()

    def forecast(self, n: int) -> np.ndarray:
        """The walk held and the oscillators run on: ``d + s2(k)`` for k = 0 .. n-1, ``(3, n)``."""
        if not self._waves:
            return super().forecast(n)
        if len(self._powers) < n:  # row k: the force row of A^k, (0, 1) A^k
            rows, M = [], np.eye(2)
            for _ in range(n):
                rows.append(M[1].copy())
                M = self._A @ M
            self._powers = np.array(rows)
        osc = self._x[9:].reshape(3, 2)
        return self._x[6:9, None] + osc @ self._powers[:n].T


class EKF(_Kalman):
    """Extended Kalman filter on the controller's model with a body-frame disturbance state (see the module)."""

    name = "ekf"
    Settings = KalmanSettings

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        nxt, F = self._fn(self._x, *self._acting(f_prev))
        x = np.asarray(nxt).ravel()
        F = np.asarray(F)
        return self._correct(x, F @ self._P @ F.T + self._Q, z)


class UKF(_Kalman):
    """Unscented Kalman filter on the same model and state as the EKF (Julier's symmetric sigma points).

    The 2n sigma points of the nine-state (or fifteen-state) estimate go through the model's RK4 step; the heading's
    mean is a circular mean, its deviations wrapped. ``alpha = 1, beta = 0, kappa = 0`` (weights
    ``1/(2n)``, the centre point weight 0): spread at one standard deviation, all weights positive.
    """

    name = "ukf"
    Settings = KalmanSettings
    _maps: dict = {}

    def reset(self, model: VesselParams, dt: float, z0: np.ndarray) -> np.ndarray:
        out = super().reset(model, dt, z0)
        key = self._key(model, dt)
        if key not in self._maps:  # the step alone (no Jacobian), mapped over the 2n sigma points
            import casadi as ca

            x, f, a = ca.SX.sym("x", len(self._x)), ca.SX.sym("f", 4), ca.SX.sym("a", 4)
            nxt = self._fn(x, f, a)[0]
            self._maps[key] = ca.Function("ukf_step", [x, f, a], [nxt]).map(2 * len(self._x))
        self._points = self._maps[key]
        return out

    def update(self, z: np.ndarray, f_prev: np.ndarray) -> np.ndarray:
        n = len(self._x)
        f, a = self._acting(f_prev)
        try:
            root = np.linalg.cholesky(n * self._P)
        except np.linalg.LinAlgError:
            root = np.linalg.cholesky(n * self._P + 1e-12 * np.eye(n))
        sigma = np.concatenate([self._x + root.T, self._x - root.T])  # (2n, n): rows are points
        # the points through the model, one vectorised call (CasADi maps the step over the columns)
        moved = np.asarray(self._points(sigma.T, np.tile(f[:, None], (1, 2 * n)), np.tile(a[:, None], (1, 2 * n)))).T
        x = moved.mean(axis=0)
        x[2] = math.atan2(np.sin(moved[:, 2]).mean(), np.cos(moved[:, 2]).mean())
        dev = moved - x
        dev[:, 2] = wrap_angle(dev[:, 2])
        P = dev.T @ dev / (2 * n) + self._Q
        return self._correct(x, P, z)


ESTIMATORS = Registry("estimator", "asvctl.estimators",
                      subclass_entry(Estimator, "estimator", "asvctl.estimators.Estimator"))
ESTIMATORS.register("none", PassThrough, None, "the measurement itself (the paper's setting)")
ESTIMATORS.register("ekf", EKF, KalmanSettings, "extended Kalman filter with a disturbance state")
ESTIMATORS.register("ukf", UKF, KalmanSettings, "unscented Kalman filter on the same model and state")
#: the built-in names (CLI choices and help come from the registry)
ESTIMATOR_NAMES = tuple(ESTIMATORS.names())


def make_estimator(spec: str | Estimator | None = None, **options) -> Estimator:
    """An estimator by name or spec (``"ekf"``, ``"ukf:noise_std=0.05"``, ``"pkg.mod:Class"``); an object as it is."""
    if isinstance(spec, Estimator):
        if options:
            raise InputError("estimator options apply to an estimator given by name, not to an Estimator object")
        return spec
    if spec is None:
        spec = "none"
    if not isinstance(spec, str):
        raise InputError(f"estimator must be a name or an Estimator, got {type(spec).__name__}",
                         argument="estimator")
    est = ESTIMATORS.make(spec, **options)
    if not isinstance(est, Estimator):
        raise InputError(f"estimator '{spec}' built a {type(est).__name__}, not an asvctl Estimator",
                         argument="estimator")
    return est

