"""Vessel parameters, the 3-DOF dynamics, and the vessel file.

The dynamics are written **once**, as scalar arithmetic on state components,
and evaluated with whichever math namespace fits the caller:

* ``math`` on Python floats (the fast single-vessel simulator path),
* ``numpy`` on arrays of shape ``(n,)`` (batched simulation),
* ``casadi`` on ``SX``/``MX`` symbols (the NMPC prediction model).

Model (docs/conventions.md), with ``q = [x, y, psi, u, v, r]`` and thrust ``f = [f1..f4]``::

    eta_dot = R(psi) nu
    M nu_dot + C(nu) nu_r + D nu_r = B f + tau_env,   nu_r = nu - nu_c

where ``nu_c`` is the current velocity in the body frame (no yaw component).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import VesselFileError
from .fileio import atomic_write_text, read_json_file

VESSEL_SCHEMA = "asvctl.vessel/1"
STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
THRUST_NAMES = ("f1", "f2", "f3", "f4")


#: the range of each plant effect (the vessel file's check, and the clamp of a randomisation's ``around``):
#: the dead band is also at most the vessel's f_max, and the reverse efficiency above 0 (open there)
EFFECT_LIMITS = {"thrust_lag": (0.0, 10.0), "dq11": (0.0, 1e3), "dq22": (0.0, 1e3), "dq33": (0.0, 1e3),
                 "dead_band": (0.0, math.inf), "reverse_efficiency": (0.0, 1.0), "actuation_delay": (0, 50),
                 "measurement_delay": (0, 50)}


@dataclass(frozen=True)
class VesselParams:
    """Rigid-body, hydrodynamic and actuator parameters of a 4-thruster vessel.

    Defaults are the paper's identified MIT quarter-scale Roboat.

    Attributes
    ----------
    m11, m22, m33 : float
        Diagonal of the mass + added-mass matrix M [kg, kg, kg m^2].
    d11, d22, d33 : float
        Diagonal of the linear drag matrix D [kg/s, kg/s, kg m^2/s].
    a, b : float
        Lever arms of the left/right and bow/stern thruster pairs [m]; enter B.
    f_max : float
        Per-thruster saturation |f_i| <= f_max [N].
    thrust_lag : float
        Time constant of a first-order thruster lag [s]; 0 means ideal thrusters.
    dq11, dq22, dq33 : float
        Quadratic drag ``-dq |nu_r| nu_r`` per axis [kg/m, kg/m, kg m^2] (plant only; 0: linear drag).
    reverse_efficiency : float
        Thrust delivered when a thruster runs in reverse, as a fraction of the command (plant only; 1: symmetric).
    dead_band : float
        Commands with ``|f| < dead_band`` [N] produce no thrust (plant only).
    actuation_delay, measurement_delay : int
        Control steps between a command and its thrust, and between a state and its measurement (plant only).
    effects : tuple of str
        Specs of plug-in plant effects (:mod:`asvctl.effects`: ``"pkg.mod:Class:key=value"``), simulated in
        the order given after the built-in ones (plant only).
    residual : asvctl.residual.ResidualModel or None
        A learned residual force ``g(u_r, v_r, r)`` added to the model's (``asvctl identify --residual mlp``);
        the vessel file names its JSON file. The NMPC and the Kalman filters predict with it too.
    length, beam, mass : float
        Hull length [m], beam [m] and dry mass [kg] (documentation; the wind model uses its own areas).
    """

    m11: float = 12.0
    m22: float = 24.0
    m33: float = 1.5
    d11: float = 6.0
    d22: float = 8.0
    d33: float = 1.35
    a: float = 0.45
    b: float = 0.90
    f_max: float = 6.0
    thrust_lag: float = 0.0
    length: float = 0.90
    beam: float = 0.45
    mass: float = 15.0
    dq11: float = 0.0
    dq22: float = 0.0
    dq33: float = 0.0
    reverse_efficiency: float = 1.0
    dead_band: float = 0.0
    actuation_delay: int = 0
    measurement_delay: int = 0
    effects: tuple[str, ...] = ()
    residual: Any = None

    def __post_init__(self) -> None:
        if self.residual is not None:
            from .residual import ResidualModel

            if not isinstance(self.residual, ResidualModel):
                raise VesselFileError(f"vessel parameter residual must be a residual model (asvctl.residual), "
                                      f"got {type(self.residual).__name__}")
        if isinstance(self.effects, list):
            object.__setattr__(self, "effects", tuple(self.effects))
        if not isinstance(self.effects, tuple) or not all(isinstance(e, str) and e.strip() for e in self.effects):
            raise VesselFileError(f"vessel parameter effects must be a list of plant-effect specs (strings), "
                                  f"got {self.effects!r}")
        for name in ("m11", "m22", "m33", "d11", "d22", "d33", "a", "b", "f_max", "length", "beam", "mass"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise VesselFileError(f"vessel parameter {name} must be a positive finite number, got {value!r}")
        for name, unit in (("thrust_lag", " s"), ("dq11", ""), ("dq22", ""), ("dq33", ""), ("dead_band", " N")):
            low, high = EFFECT_LIMITS[name]
            high = min(high, self.f_max) if name == "dead_band" else high
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (low <= value <= high):
                raise VesselFileError(f"vessel parameter {name} must be in [{low:g}, {high:g}]{unit}, got {value!r}")
        r = self.reverse_efficiency
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 < r <= 1:
            raise VesselFileError(f"vessel parameter reverse_efficiency must be in (0, 1], got {r!r}")
        for name in ("actuation_delay", "measurement_delay"):
            value = getattr(self, name)
            if isinstance(value, float) and value.is_integer():
                object.__setattr__(self, name, int(value))
                value = int(value)
            low, high = EFFECT_LIMITS[name]
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise VesselFileError(f"vessel parameter {name} must be a whole number of control steps in "
                                      f"[{low}, {high}], got {value!r}")

    #: the plant effects beyond the linear model (docs/conventions.md) and their neutral values
    EFFECTS = {"thrust_lag": 0.0, "dq11": 0.0, "dq22": 0.0, "dq33": 0.0, "reverse_efficiency": 1.0, "dead_band": 0.0,
               "actuation_delay": 0, "measurement_delay": 0, "effects": (), "residual": None}

    @property
    def is_linear(self) -> bool:
        """True when the vessel is exactly the linear model (no lag, quadratic drag, asymmetry, dead band or delay)."""
        return all(getattr(self, k) == v for k, v in self.EFFECTS.items())

    @property
    def has_quadratic_drag(self) -> bool:
        return bool(self.dq11 or self.dq22 or self.dq33)

    def linear(self) -> "VesselParams":
        """The linear model of this vessel: the same M, D, B and f_max without the plant-only effects."""
        return replace(self, **self.EFFECTS)

    @property
    def theta(self) -> np.ndarray:
        """The identifiable parameters ``(m11, m22, m33, d11, d22, d33)``, shape (6,)."""
        return np.array([self.m11, self.m22, self.m33, self.d11, self.d22, self.d33])

    def with_theta(self, theta: Sequence[float]) -> "VesselParams":
        """Copy with ``(m11, m22, m33, d11, d22, d33)`` replaced."""
        keys = ("m11", "m22", "m33", "d11", "d22", "d33")
        return replace(self, **{k: float(v) for k, v in zip(keys, theta)})

    @property
    def B(self) -> np.ndarray:
        """Thrust configuration matrix, shape (3, 4): ``tau = B @ f``."""
        a2, b2 = self.a / 2, self.b / 2
        return np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [a2, -a2, b2, -b2]])

    @property
    def M(self) -> np.ndarray:
        return np.diag([self.m11, self.m22, self.m33])

    @property
    def D(self) -> np.ndarray:
        return np.diag([self.d11, self.d22, self.d33])

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a dict (``effects`` as a list, left out when there are none)."""
        d = asdict(replace(self, residual=None))
        if self.residual is not None:
            d["residual"] = self.residual.path
        else:
            del d["residual"]
        if d["effects"]:
            d["effects"] = list(d["effects"])
        else:
            del d["effects"]
        return d


# ---------------------------------------------------------------------------
# Dynamics, written once
# ---------------------------------------------------------------------------

def thrust_to_tau(f1, f2, f3, f4, p: VesselParams):
    """Body-frame force/moment ``(X, Y, N)`` of the four thrusters (``B @ f``)."""
    return f1 + f2, f3 + f4, 0.5 * p.a * (f1 - f2) + 0.5 * p.b * (f3 - f4)


def body_rhs(nu, tau, current_body, p: VesselParams, ops=math):
    """Body-frame accelerations ``(u_dot, v_dot, r_dot)`` from ``M nu_dot = tau - C(nu) nu_r - D nu_r``.

    ``nu = (u, v, r)``; ``current_body = (u_c, v_c)`` is the current in the body
    frame (``None`` for still water); the current has no yaw rate, so r_r = r.
    """
    u, v, r = nu[0], nu[1], nu[2]
    if current_body is None:
        ur, vr = u, v
    else:
        ur, vr = u - current_body[0], v - current_body[1]
    X, Y, N = tau[0], tau[1], tau[2]
    dx, dy, dn = p.d11 * ur, p.d22 * vr, p.d33 * r
    if getattr(p, "dq11", 0.0) or getattr(p, "dq22", 0.0) or getattr(p, "dq33", 0.0):  # plant-only quadratic drag
        absf = ops.fabs if hasattr(ops, "fabs") else abs
        dx, dy, dn = dx + p.dq11 * absf(ur) * ur, dy + p.dq22 * absf(vr) * vr, dn + p.dq33 * absf(r) * r
    if getattr(p, "residual", None) is not None:  # the learned residual force (asvctl.residual)
        if ops is np or ops is math:
            gx, gy, gn = p.residual.force(ur, vr, r)
        else:
            from .residual import casadi_force

            gx, gy, gn = casadi_force(ur, vr, r, ops.DM(p.residual.vector()), p.residual.hidden)
        dx, dy, dn = dx - gx, dy - gy, dn - gn
    return ((X + p.m22 * v * r - dx) / p.m11,
            (Y - p.m11 * u * r - dy) / p.m22,
            (N - (p.m22 * v * ur - p.m11 * u * vr) - dn) / p.m33)


def rhs(q, tau, current, p: VesselParams, ops=math):
    """Time derivative of ``q`` for any math namespace.

    Parameters
    ----------
    q : sequence of 6
        ``(x, y, psi, u, v, r)``; each entry a float, an array of shape (n,) or a CasADi symbol.
    tau : sequence of 3
        Total body-frame force ``(X, Y, N)`` [N, N, N m]: thrust plus wind and waves.
    current : sequence of 2 or None
        Inertial current velocity ``(c_x, c_y)`` [m/s]; ``None`` for still water.
    p : VesselParams
    ops : module
        Namespace providing ``cos`` and ``sin`` (``math``, ``numpy`` or ``casadi``).

    Returns
    -------
    tuple of 6
        ``(x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot)``.
    """
    psi, u, v, r = q[2], q[3], q[4], q[5]
    c, s = ops.cos(psi), ops.sin(psi)
    cb = None if current is None else to_body(psi, current[0], current[1], ops)
    acc = body_rhs((u, v, r), tau, cb, p, ops)
    return (c * u - s * v, s * u + c * v, r, *acc)


def rk4(q, h, tau0, tau_mid, tau_end, current, p: VesselParams, ops=math, deriv=rhs):
    """One classical RK4 step of ``deriv`` (default :func:`rhs`) over ``h`` seconds.

    ``tau0``, ``tau_mid`` and ``tau_end`` are the forces at the start, middle and
    end of the step (identical for ideal thrusters; they differ under thrust lag).
    ``deriv(q, tau, current, p, ops)`` may also be :func:`body_rhs` (velocities only).
    """
    k1 = deriv(q, tau0, current, p, ops)
    h2 = 0.5 * h
    k2 = deriv([qi + h2 * ki for qi, ki in zip(q, k1)], tau_mid, current, p, ops)
    k3 = deriv([qi + h2 * ki for qi, ki in zip(q, k2)], tau_mid, current, p, ops)
    k4 = deriv([qi + h * ki for qi, ki in zip(q, k3)], tau_end, current, p, ops)
    h6 = h / 6.0
    return [qi + h6 * (a + 2.0 * (b + c) + d) for qi, a, b, c, d in zip(q, k1, k2, k3, k4)]


def dynamics(q: np.ndarray, f: np.ndarray, p: VesselParams, tau_env: np.ndarray | None = None,
             current: np.ndarray | None = None) -> np.ndarray:
    """NumPy dynamics batched over leading axes.

    Parameters
    ----------
    q : array (..., 6)
    f : array (..., 4)
        Thrusts [N] (not saturated here).
    tau_env : array (..., 3), optional
        Wind + wave force in the body frame.
    current : array (..., 2), optional
        Inertial current velocity.

    Returns
    -------
    array (..., 6)
    """
    q = np.asarray(q, dtype=float)
    f = np.asarray(f, dtype=float)
    tau = list(thrust_to_tau(f[..., 0], f[..., 1], f[..., 2], f[..., 3], p))
    if tau_env is not None:
        tau = [tau[i] + tau_env[..., i] for i in range(3)]
    cur = None if current is None else (current[..., 0], current[..., 1])
    out = rhs([q[..., i] for i in range(6)], tau, cur, p, np)
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def casadi_dynamics(p: VesselParams):
    """CasADi ``Function('asv_rhs', [q(6), f(4), tau_env(3), current(2)], [q_dot(6)])``."""
    import casadi as ca

    q = ca.SX.sym("q", 6)
    f = ca.SX.sym("f", 4)
    tau_env = ca.SX.sym("tau_env", 3)
    cur = ca.SX.sym("current", 2)
    tau = thrust_to_tau(f[0], f[1], f[2], f[3], p)
    tau = [tau[i] + tau_env[i] for i in range(3)]
    out = rhs([q[i] for i in range(6)], tau, [cur[0], cur[1]], p, ca)
    return ca.Function("asv_rhs", [q, f, tau_env, cur], [ca.vertcat(*out)])


#: order of the vessel parameters when they are CasADi inputs (see ``parametric=True``)
CASADI_PARAM_NAMES = ("m11", "m22", "m33", "d11", "d22", "d33", "a", "b")


def casadi_params_vector(p: VesselParams) -> np.ndarray:
    """``p`` as the numeric vector a ``parametric`` CasADi function takes."""
    return np.array([getattr(p, k) for k in CASADI_PARAM_NAMES])


def casadi_rk4_step(p: VesselParams | None, dt: float, substeps: int = 1, parametric: bool = False):
    """CasADi ``Function('asv_step', [q, f, tau_env, current(, vessel)], [q_next])``: RK4 over ``dt``.

    With ``parametric=True`` the vessel parameters are a fifth input (``CASADI_PARAM_NAMES``
    order) instead of constants, so one compiled function serves every vessel.
    """
    import casadi as ca
    from types import SimpleNamespace

    q = ca.SX.sym("q", 6)
    f = ca.SX.sym("f", 4)
    tau_env = ca.SX.sym("tau_env", 3)
    cur = ca.SX.sym("current", 2)
    inputs = [q, f, tau_env, cur]
    if parametric:
        theta = ca.SX.sym("vessel", len(CASADI_PARAM_NAMES))
        p = SimpleNamespace(**{k: theta[i] for i, k in enumerate(CASADI_PARAM_NAMES)})
        inputs.append(theta)
    tau = thrust_to_tau(f[0], f[1], f[2], f[3], p)
    tau = [tau[i] + tau_env[i] for i in range(3)]
    x = [q[i] for i in range(6)]
    for _ in range(substeps):
        x = rk4(x, dt / substeps, tau, tau, tau, [cur[0], cur[1]], p, ca)
    return ca.Function("asv_step", inputs, [ca.vertcat(*x)])


#: the parameters of :func:`casadi_model_step`: the simulator's eight, then the effects the prediction model uses
MODEL_PARAMS = ("m11", "m22", "m33", "d11", "d22", "d33", "a", "b", "dq11", "dq22", "dq33", "reverse_efficiency",
                "lag_half", "lag_on")
SMOOTH_V = 0.01  # [m/s, rad/s]: |x| ~ x tanh(x / eps) in the predicted quadratic drag (a smooth problem;
SMOOTH_F = 0.05  # [N]: and in the reverse efficiency: exact to 1e-8 beyond 10 eps, 0 at 0)


def model_vector(p: VesselParams, effects: str = "all", dt: float = 0.1) -> np.ndarray:
    """The parameters (``MODEL_PARAMS``) of :func:`casadi_model_step` for ``p``; ``effects="linear"``: its linear
    part only. The lag enters as ``e^(-dt / 2 lag)`` and a switch (0 for ideal thrusters)."""
    if effects == "linear":
        p = p.linear()
    lag = p.thrust_lag
    half = math.exp(-0.5 * dt / lag) if lag > 0 else 0.0
    base = [*casadi_params_vector(p), p.dq11, p.dq22, p.dq33, p.reverse_efficiency, half, 1.0 if lag > 0 else 0.0]
    return np.concatenate([base, p.residual.vector() if p.residual is not None else []])


def residual_hidden(p: VesselParams, effects: str = "all") -> int:
    """The hidden units of ``p``'s residual model as the model-based parts predict with it (0: none)."""
    return p.residual.hidden if effects == "all" and p.residual is not None else 0


def casadi_model_step(dt: float, lag: bool, hidden: int = 0):
    """``Function('dyn', [x, u, d, th], [x_next])``: one RK4 step of the whole model over ``dt``, as the
    model-based parts predict with it (the NMPC, the Kalman filters); ``th`` is :func:`model_vector`, which
    ends with the residual model's vector when ``hidden`` (its hidden units, :func:`residual_hidden`) is not 0.

    The state is ``[q (6), previous command (4)]`` and, with ``lag``, the delivered thrust ``a (4)``;
    ``d`` a body-frame disturbance force. The command passes the reverse efficiency ``e`` (smoothed: ``g(u) = (1+e)/2 u + (1-e)/2
    u tanh(u / eps)``), then the first-order lag as in the simulator: ``f(t) = g + (a - g)
    e^(-t/lag)`` at the RK4 stage times; the drag has its quadratic part (``dq |x| x``, smoothed).
    """
    import casadi as ca
    from types import SimpleNamespace

    from .residual import casadi_force, vector_size

    nx = 14 if lag else 10
    nth = len(MODEL_PARAMS) + (vector_size(hidden) if hidden else 0)
    x, u, d, th = ca.SX.sym("x", nx), ca.SX.sym("u", 4), ca.SX.sym("d", 3), ca.SX.sym("th", nth)
    res_vec = th[len(MODEL_PARAMS):] if hidden else None
    p = SimpleNamespace(**{k: th[i] for i, k in enumerate(MODEL_PARAMS)})
    e = p.reverse_efficiency
    g = 0.5 * (1 + e) * u + 0.5 * (1 - e) * u * ca.tanh(u / SMOOTH_F)  # |u| ~ u tanh(u / eps)
    if lag:
        a = x[10:14]
        forces = (g + (a - g) * p.lag_on, g + (a - g) * p.lag_half, g + (a - g) * p.lag_half ** 2)
    else:
        forces = (g, g, g)
    taus = []
    for f in forces:
        tb = thrust_to_tau(f[0], f[1], f[2], f[3], p)
        taus.append([tb[i] + d[i] for i in range(3)])

    def deriv(q, tau, _current, pp, ops):
        psi, uu, vv, rr = q[2], q[3], q[4], q[5]
        c, s = ops.cos(psi), ops.sin(psi)
        dx = pp.d11 * uu + pp.dq11 * uu * uu * ops.tanh(uu / SMOOTH_V)  # |x| x ~ x^2 tanh(x / eps)
        dy = pp.d22 * vv + pp.dq22 * vv * vv * ops.tanh(vv / SMOOTH_V)
        dn = pp.d33 * rr + pp.dq33 * rr * rr * ops.tanh(rr / SMOOTH_V)
        if hidden:
            gx, gy, gn = casadi_force(uu, vv, rr, res_vec, hidden)
            dx, dy, dn = dx - gx, dy - gy, dn - gn
        return (c * uu - s * vv, s * uu + c * vv, rr,
                (tau[0] + pp.m22 * vv * rr - dx) / pp.m11,
                (tau[1] - pp.m11 * uu * rr - dy) / pp.m22,
                (tau[2] - (pp.m22 * vv * uu - pp.m11 * uu * vv) - dn) / pp.m33)

    q_next = rk4([x[i] for i in range(6)], dt, taus[0], taus[1], taus[2], None, p, ca, deriv=deriv)
    out = [ca.vertcat(*q_next), u] + ([forces[2]] if lag else [])
    return ca.Function("dyn", [x, u, d, th], [ca.vertcat(*out)])


class CommandsInFlight:
    """What a model-based part knows of its actuator between steps: the commands sent that do not yet act on
    what it measures (the vessel's ``actuation_delay + measurement_delay``) and, with a thrust lag, the thrust
    the lag delivers at the measured time (driven open loop). The NMPC, pid and the Kalman filters share it.

    ``sent(f)`` records a command and returns the one that acts over the step now measured (``f`` itself
    without a delay); ``step`` and ``ahead`` run :func:`casadi_model_step` (built on first use).
    """

    def __init__(self, p: VesselParams, dt: float):
        from collections import deque

        self.steps = p.actuation_delay + p.measurement_delay
        self.lag = p.thrust_lag > 0
        self.delivered = np.zeros(4)
        self._queue = deque([np.zeros(4)] * self.steps)
        self._p, self._dt, self._fn = p, dt, None
        self._zero = np.zeros(3)

    def sent(self, f: np.ndarray) -> np.ndarray:
        f = np.asarray(f, dtype=float)
        acting = f
        popped = None
        if self.steps:
            self._queue.append(f)
            acting = popped = self._queue.popleft()
        self._undo = (self.delivered, popped)
        if self.lag:
            self.delivered = self.step(np.zeros(6), self.delivered, acting)[1]
        return acting

    def resend(self, f: np.ndarray) -> np.ndarray:
        """Replace the command of the last :meth:`sent` by ``f`` (what was sent after all: a hybrid controller adds
        its correction to its base's command); returns the command that acts over the step now measured."""
        delivered, popped = self._undo
        self.delivered = delivered
        if self.steps:
            self._queue.pop()
            self._queue.appendleft(popped)
        return self.sent(f)

    def step(self, q: np.ndarray, delivered: np.ndarray, f: np.ndarray, d: np.ndarray | None = None):
        """``(q, delivered)`` one step later under command ``f`` and body-frame disturbance ``d``."""
        if self._fn is None:
            self._fn = casadi_model_step(self._dt, self.lag, residual_hidden(self._p))
            theta = model_vector(self._p, "all", self._dt)
            nx = 14 if self.lag else 10
            # called through CasADi's buffer interface (these arrays in and out): a plain call converts each
            # argument to a DM and back, about ten times the model step's own cost
            self._args = [np.zeros(nx), np.zeros(4), np.zeros(3), np.asarray(theta, dtype=float)]
            self._res = np.zeros(nx)
            self._buffer, self._trigger = self._fn.buffer()
            for i, a in enumerate(self._args):
                self._buffer.set_arg(i, memoryview(a))
            self._buffer.set_res(0, memoryview(self._res))
        x, u, dist = self._args[:3]
        x[:6] = q
        if self.lag:
            x[10:14] = delivered
        u[:] = f
        dist[:] = 0.0 if d is None else d
        self._trigger()
        out = self._res
        return out[:6].copy(), (out[10:14].copy() if self.lag else delivered)

    def ahead(self, q: np.ndarray, d: np.ndarray | None = None):
        """The measured state ``q`` (and the delivered thrust) run through the commands in flight."""
        q, a = np.asarray(q, dtype=float), self.delivered
        for f in self._queue:
            q, a = self.step(q, a, f, d)
        return q, a


def kinetic_energy(q: np.ndarray, p: VesselParams) -> np.ndarray:
    """``0.5 nu^T M nu`` for q of shape (..., 6) [J]."""
    q = np.asarray(q)
    return 0.5 * (p.m11 * q[..., 3] ** 2 + p.m22 * q[..., 4] ** 2 + p.m33 * q[..., 5] ** 2)


def wrap_angle(a):
    """Wrap angles to [-pi, pi): a float stays a float (the hot loops), anything else becomes an array."""
    if isinstance(a, float):
        return (a + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def to_body(psi, x, y, ops=math):
    """Rotate the inertial vector ``(x, y)`` into the body frame of heading ``psi``: ``R(psi)^T [x, y]``.

    ``ops`` is the math namespace (``math``, ``numpy`` or ``casadi``), as in :func:`rhs`.
    """
    c, s = ops.cos(psi), ops.sin(psi)
    return c * x + s * y, -s * x + c * y


def actuate(f, p: VesselParams):
    """Thrust a plant's thrusters deliver for saturated commands ``f``: dead band, then reverse efficiency."""
    f = np.asarray(f, dtype=float)
    if p.dead_band > 0:
        f = np.where(np.abs(f) < p.dead_band, 0.0, f)
    if p.reverse_efficiency != 1.0:
        f = np.where(f < 0, p.reverse_efficiency * f, f)
    return f


def saturate(f, f_max: float, out: np.ndarray | None = None):
    """Clip every thrust to ``[-f_max, f_max]`` (the actuator limit the simulator applies).

    A float stays a float (the single-vessel hot loop); anything else becomes an array, written into
    ``out`` when given (broadcast to its shape).
    """
    if isinstance(f, float) and out is None:
        return f_max if f > f_max else -f_max if f < -f_max else f
    return np.minimum(np.maximum(f, -f_max), f_max, out=out)  # np.clip's values, without its ~2 us of Python wrapper


def least_thrust(f: np.ndarray, p: VesselParams) -> np.ndarray:
    """The thrusts with the same body force and moment as ``f`` (``B f``) and the least ``sum |f_i|`` within
    ``+-f_max``.

    Four thrusters give three forces: the commands that produce one ``(X, Y, N)`` form the line
    ``f + s n``, ``n = (b, -b, -a, a)`` (the yaw moment from the stern pair or from the bow pair). Along it
    ``sum |f_i + s n_i|`` is convex and piecewise linear, least at the weighted median of the kinks
    ``-f_i / n_i`` (weights ``|n_i|``), clipped to the interval where every thrust is within its limit.
    ``f`` must be within the limits (saturated): then ``s = 0`` is in that interval. Plain Python over the
    four numbers: it runs in every control step of the controllers that reallocate.
    """
    b, a, fmax = p.b, p.a, p.f_max
    n = (b, -b, -a, a)
    g = f.tolist() if isinstance(f, np.ndarray) else [float(x) for x in f]
    kinks = sorted([(-g[0] / b, b), (g[1] / b, b), (g[2] / a, a), (-g[3] / a, a)])  # (-f_i / n_i, |n_i|)
    acc, s = 0.0, kinks[-1][0]
    for k, weight in kinks:  # the weighted median: the first kink where the weights reach half their sum, a + b
        acc += weight
        if acc >= a + b:
            s = k
            break
    low, high = -math.inf, math.inf  # where every thrust stays within +-f_max
    for gi, ni in zip(g, n):
        u, v = (-fmax - gi) / ni, (fmax - gi) / ni
        low, high = max(low, min(u, v)), min(high, max(u, v))
    s = min(max(s, low), high)
    return np.array([g[0] + s * b, g[1] - s * b, g[2] - s * a, g[3] + s * a])


def smooth_action(a, a_prev, alpha: float):
    """First-order filter on a command: ``alpha a_prev + (1 - alpha) a`` (``alpha`` in [0, 1)).

    At 10 Hz, ``alpha`` 0.5 keeps 1/3 of a step-to-step alternation (the Nyquist frequency) and
    passes slow changes with a time constant of ``-dt / ln(alpha)`` (0.14 s).
    """
    return alpha * a_prev + (1.0 - alpha) * a


# ---------------------------------------------------------------------------
# Vessel file
# ---------------------------------------------------------------------------

_PARAM_KEYS = tuple(fl.name for fl in fields(VesselParams))
_NUMBER_KEYS = tuple(k for k in _PARAM_KEYS if k not in ("effects", "residual"))
_REQUIRED_KEYS = ("m11", "m22", "m33", "d11", "d22", "d33", "a", "b", "f_max")


def vessel_to_json(p: VesselParams, identification: dict[str, Any] | None = None,
                   folder: str | os.PathLike | None = None) -> str:
    """The vessel file's text; a residual model's file is named relative to ``folder`` (the vessel file's)
    when it lies there."""
    doc: dict[str, Any] = {"schema": VESSEL_SCHEMA, **p.to_dict()}
    if p.residual is not None and folder is not None:
        where = Path(p.residual.path).resolve()
        doc["residual"] = where.name if where.parent == Path(folder).resolve() else str(where)
    if identification is not None:
        doc["identification"] = identification
    return json.dumps(doc, indent=2, sort_keys=False) + "\n"


def save_vessel(path: str | os.PathLike, p: VesselParams, identification: dict[str, Any] | None = None) -> None:
    """Write a vessel file (schema ``asvctl.vessel/1``) atomically (a residual model's file must exist already)."""
    atomic_write_text(path, vessel_to_json(p, identification, Path(path).parent))


def read_vessel_file(path: str | os.PathLike) -> tuple[VesselParams, dict[str, Any] | None]:
    """Read and validate a vessel file; returns the parameters and the optional identification block."""
    path = Path(path)
    doc = read_json_file(path, "vessel file", VesselFileError,
                         "; pass a file written by `asvctl identify`, or none for the Roboat defaults")
    if not isinstance(doc, dict) or doc.get("schema") != VESSEL_SCHEMA:
        raise VesselFileError(f"vessel file {path} lacks \"schema\": \"{VESSEL_SCHEMA}\"; is it a vessel file?")
    missing = [k for k in _REQUIRED_KEYS if k not in doc]
    if missing:
        raise VesselFileError(f"vessel file {path} is missing {', '.join(missing)}")
    unknown = [k for k in doc if k not in _PARAM_KEYS and k not in ("schema", "identification")]
    if unknown:
        raise VesselFileError(f"vessel file {path} has unknown keys {', '.join(unknown)}")
    bad = [k for k in _NUMBER_KEYS if k in doc and (isinstance(doc[k], bool) or not isinstance(doc[k], (int, float)))]
    if bad:
        shown = "; ".join(f"{k} must be a number, got {doc[k]!r}" for k in bad)
        raise VesselFileError(f"vessel file {path}: {shown}")
    effects = doc.get("effects", [])
    if not isinstance(effects, list) or not all(isinstance(e, str) for e in effects):
        raise VesselFileError(f"vessel file {path}: effects must be a list of plant-effect specs (strings)")
    effects = [_beside(path, e) for e in effects]
    residual = None
    if doc.get("residual") is not None:  # null: no residual model
        name = doc["residual"]
        if not isinstance(name, str) or not name.strip():
            raise VesselFileError(f"vessel file {path}: residual must name a residual model file (a string), "
                                  f"got {name!r}")
        from .residual import read as read_residual

        where = Path(name) if Path(name).is_absolute() else path.parent / name
        residual = read_residual(where)
    try:
        params = VesselParams(**{k: float(doc[k]) for k in _NUMBER_KEYS if k in doc}, effects=tuple(effects),
                              residual=residual)
    except VesselFileError as exc:
        raise VesselFileError(f"vessel file {path}: {exc}") from None
    return params, doc.get("identification")


def _beside(vessel_file: Path, spec: str) -> str:
    """An effect spec whose ``file.py`` is relative, made relative to the vessel file's folder (so a vessel file
    works from any working folder)."""
    module, sep, rest = spec.partition(":")
    if module.endswith(".py") and not Path(module).is_absolute():
        return str(Path(vessel_file).parent / module) + sep + rest
    return spec


def load_vessel(path: str | os.PathLike | None) -> VesselParams:
    """Vessel parameters from ``path``, or the Roboat defaults when ``path`` is None."""
    if path is None:
        return VesselParams()
    return read_vessel_file(path)[0]
