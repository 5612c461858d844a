"""Nonlinear MPC baseline with CasADi (docs/nmpc.md), and an offset-free variant.

Formulation (built once per run, solved through one CasADi ``Function``):

* decision variables stage-wise ``w = [x_0, u_0, x_1, u_1, ..., x_N]`` (6 + 4 per stage),
* multiple shooting with the RK4 step of :func:`asvctl.model.casadi_rk4_step` at dt = 0.1 s,
  so the prediction model is the simulator's own dynamics,
* ``|f_i| <= f_max`` as simple bounds,
* cost ``sum_k q_pos |p_k - p_d,k|^2 + q_psi 2 (1 - cos(psi_k - psi_d,k))
  + q_vel ((u_k - u_d,k)^2 + v_k^2) + q_r (r_k - r_d,k)^2 + r_thrust |f_k|^2 + r_rate |f_k - f_k-1|^2
  + r_l1 sum_i sqrt(f_i^2 + eps^2)`` (the last: the metric's own effort term, sum_i |f_i|, smoothed by
  ``L1_EPS`` so the Newton-type solvers see a smooth problem; 0 by default)
  with the stage terms on states weighted by ``q_terminal`` at k = N,
* warm start by shifting the last solution (primal and, for interior-point solvers, dual).

Solvers: ``rti`` (the default: one Gauss-Newton SQP step per control step, split into a preparation after
the thrust is sent and a feedback phase once the measurement arrives, :mod:`.rti`; without a C compiler it runs
as ``sqp-rti``), ``sqp-rti`` (``sqpmethod`` with one SQP iteration per control step, QP by HPIPM or ``qrqp``),
``fatrop`` (structure-exploiting interior point, stage-wise ordering detected automatically) and ``ipopt``
(the slow reference).

A failed or non-converged solve never stops a run: the previous plan shifted
by one step is applied and the status is logged.

Offset-free (``offset_free=True``): a body-frame force ``d`` enters the
prediction model (as ``tau_env``); it is updated each step from the one-step
prediction error of the velocities, ``d <- d + gain * M (nu_meas - nu_pred) / dt``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path


import numpy as np

from ..errors import InputError
from ..fileio import read_json_file
from ..interrupts import protected
from ..model import (CommandsInFlight, casadi_model_step, least_thrust, model_vector, residual_hidden,
                     saturate, wrap_angle)
from .base import ControlContext, Controller
from .layout import nlp_layout

SOLVERS = ("rti", "sqp-rti", "fatrop", "ipopt")
L1_EPS = 0.05  # [N]: sqrt(f^2 + eps^2) differs from |f| by at most eps, and by < 1 % of |f| above 0.35 N
NX, NS = 10, 14  # stage state (vessel state + previous thrust), stage size (state + thrust); without a lag
NX_PLAIN = NX
NX_LAG = 14  # with a thrust lag the stage state also holds the delivered thrust (4 actuator states)
MODEL_EFFECTS = ("all", "linear")
ALLOCATIONS = ("plan", "least")
_CHOICES = {"solver": SOLVERS, "allocation": ALLOCATIONS, "model_effects": MODEL_EFFECTS, "qpsol": ("hpipm", "qrqp"),
            "hessian": ("gauss-newton", "exact"), "disturbance_source": ("own", "estimator"),
            "compile": ("auto", "always", "never")}  # the words each string setting takes


@dataclass(frozen=True)
class NMPCSettings:
    """NMPC options (CLI: ``--nmpc-config FILE.json`` with any of these keys)."""

    horizon: int = 40  # steps of dt (40 = 4 s)
    solver: str = "rti"
    q_pos: float = 20.0
    q_psi: float = 2.0
    q_vel: float = 1.0
    q_r: float = 0.2
    r_thrust: float = 0.005
    r_rate: float = 0.05
    q_terminal: float = 5.0
    r_l1: float = 0.0  # weight of sum_i |f_i| (the mean thrust and E_ave's own term), smoothed by L1_EPS
    max_iter: int = 30  # interior-point iterations per step (fatrop / ipopt)
    tol: float = 1e-6
    qpsol: str = "hpipm"  # QP solver of sqp-rti: hpipm (Riccati, structure-exploiting) or qrqp (rti has its own)
    hessian: str = "gauss-newton"  # sqp-rti's Hessian: gauss-newton (2 J_r' J_r of the cost's residuals) | exact
    # (rti: always gauss-newton)
    compile: str = "auto"  # C-compile the NLP functions: auto (when a C compiler is found) | always | never
    offset_free: bool = False
    disturbance_gain: float = 0.05  # per-step gain of the disturbance estimator
    disturbance_max: float = 6.0  # clamp of each estimated force component [N, N, N m]
    # offset-free: "own" (the NMPC's one-step estimate above) or "estimator" (the loop's estimator's
    # disturbance state, e.g. --estimator ekf: one estimate, not two)
    disturbance_source: str = "own"
    # which of the vessel file's model the prediction uses: "all" (quadratic drag, reverse efficiency, thrust
    # lag as actuator states, the input delay compensated; not the dead band) or "linear" (M, D, B only)
    model_effects: str = "all"
    # what is sent: "plan" (the plan's own thrusts) or "least" (the same body force and moment with the least
    # sum_i |f_i|, asvctl.model.least_thrust: the four thrusters leave a line of allocations, and the rate and
    # quadratic terms keep the plan off its cheapest point; needs linear thrusters in the model)
    allocation: str = "plan"

    def __post_init__(self):
        from .. import checks

        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "int":
                object.__setattr__(self, f.name, checks.integer(f"NMPC setting {f.name}", value))
            elif f.type == "float":
                object.__setattr__(self, f.name, checks.number(f"NMPC setting {f.name}", value, low=0.0))
            elif f.type == "bool" and not isinstance(value, bool):
                raise InputError(f"NMPC setting {f.name} must be true or false, got {value!r}")
            elif f.type == "str" and (not isinstance(value, str) or value not in _CHOICES.get(f.name, (value,))):
                words = _CHOICES.get(f.name, ())  # every string setting takes one of a few words
                kind = (" or ".join(words) if len(words) == 2 else f"one of {', '.join(words)}") if words else "a string"
                raise InputError(f"NMPC setting {f.name} must be {kind}, got {value!r}")
        if self.horizon > 400:
            raise InputError(f"NMPC horizon must be at most 400 steps (40 s), got {self.horizon}")
        if self.max_iter < 1:
            raise InputError(f"NMPC setting max_iter must be at least 1, got {self.max_iter}")
        if self.tol <= 0:
            raise InputError(f"NMPC setting tol must be > 0, got {self.tol:g}")
        if self.q_pos <= 0:
            raise InputError(f"NMPC setting q_pos must be > 0 (the position error must cost something), got {self.q_pos:g}")
        if self.disturbance_gain > 1:
            raise InputError(f"NMPC setting disturbance_gain must be in [0, 1], got {self.disturbance_gain:g}")
        if self.horizon < 2:
            raise InputError(f"NMPC horizon must be at least 2 steps, got {self.horizon}")
        if self.solver == "rti" and self.r_thrust == 0 and self.r_rate == 0:
            raise InputError("NMPC solver rti needs r_thrust or r_rate above 0 (without either its QP has no unique "
                             "thrusts and the real-time iteration fails); set r_thrust (e.g. 0.005) or use solver "
                             "sqp-rti")
        if self.hessian == "exact" and self.solver == "rti":
            raise InputError("NMPC hessian exact needs solver sqp-rti (rti prepares a Gauss-Newton QP); set "
                             "solver to sqp-rti or drop hessian")

    @classmethod
    def from_file(cls, path: str | Path, **overrides) -> "NMPCSettings":
        from ..registry import SETTINGS_SCHEMA

        doc = read_json_file(path, "NMPC settings file")
        if isinstance(doc, dict) and doc.get("schema") == SETTINGS_SCHEMA:  # written by asvctl tune
            doc = doc.get("settings")
        if not isinstance(doc, dict):
            raise InputError(f"NMPC settings file {path}: must be a JSON object of settings")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - names)
        if unknown:
            raise InputError(f"NMPC settings file {path}: unknown keys {', '.join(unknown)} "
                             f"(allowed: {', '.join(sorted(names))})")
        return cls(**{**doc, **overrides})  # checked once, with the overrides (--solver sqp-rti beside hessian exact)


def _shift(v: np.ndarray, block: int) -> np.ndarray:
    """Drop the first ``block`` entries (rows) and repeat the last ``block`` at the end."""
    return np.concatenate([v[block:], v[-block:]])


FORMULATION_VERSION = "6"  # bump when _nlp changes, so cached compiled libraries are rebuilt


def _stage_functions(nx: int):
    """The cost of one stage and of the last state as sums of squared residuals, ``J = |R|^2`` (``2 (1 - cos e) =
    (2 sin(e / 2))^2``), for the Gauss-Newton Hessian ``2 J_R' J_R``: no second derivatives, positive
    semi-definite by construction. ``Function('stage_res', [x, u, r, wq])`` and ``Function('term_res', [x, r,
    wq])``; the NLP and the real-time iteration's preparation (:mod:`.rti`) share them."""
    import casadi as ca

    x, u, r = ca.SX.sym("x", nx), ca.SX.sym("u", 4), ca.SX.sym("r", 6)
    wq = ca.SX.sym("wq", 8)
    sq = ca.sqrt
    res = ca.vertcat(sq(wq[0]) * (x[0] - r[0]), sq(wq[0]) * (x[1] - r[1]), sq(wq[1]) * 2 * ca.sin((x[2] - r[2]) / 2),
                     sq(wq[2]) * (x[3] - r[3]), sq(wq[2]) * (x[4] - r[4]), sq(wq[3]) * (x[5] - r[5]))
    smooth_abs = ca.sqrt(u ** 2 + L1_EPS ** 2)
    stage_res = ca.Function("stage_res", [x, u, r, wq], [ca.vertcat(res, sq(wq[4]) * u, sq(wq[5]) * (u - x[6:10]),
                                                                     sq(wq[7]) * smooth_abs ** 0.5)])
    term_res = ca.Function("term_res", [x, r, wq], [sq(wq[6]) * res])
    return stage_res, term_res


def _nlp(N: int, dt: float, nx: int = NX, hidden: int = 0) -> dict:
    """The NMPC problem as an MX graph over mapped per-stage functions (compact generated code).

    Parameters ``p = [ref (6 x (N+1), stage-wise), d (3), dw (3 x N), vessel (MODEL_PARAMS), weights (8)]``
    (:func:`asvctl.controllers.layout.nlp_layout`; stage k's disturbance ``d + dw_k``); the
    vessel and the weights are parameters, so one compiled library serves every vessel and tuning.
    ``nx``: ``NX`` (no actuator states) or ``NX_LAG`` (the delivered thrust of a lagging actuator);
    ``hidden``: the hidden units of the vessel's residual model (0: none), whose weights then end the vessel
    parameters (:func:`asvctl.model.model_vector`).
    """
    import casadi as ca

    NX, NS = nx, nx + 4  # noqa: N806  (the stage sizes of this formulation)
    x, u, r = ca.SX.sym("x", NX), ca.SX.sym("u", 4), ca.SX.sym("r", 6)
    wq = ca.SX.sym("wq", 8)
    dyn = casadi_model_step(dt, nx == NX_LAG, hidden)
    track = (wq[0] * ((x[0] - r[0]) ** 2 + (x[1] - r[1]) ** 2) + wq[1] * 2 * (1 - ca.cos(x[2] - r[2]))
             + wq[2] * ((x[3] - r[3]) ** 2 + (x[4] - r[4]) ** 2) + wq[3] * (x[5] - r[5]) ** 2)
    smooth_abs = ca.sqrt(u ** 2 + L1_EPS ** 2)
    stage = ca.Function("stage", [x, u, r, wq], [track + wq[4] * ca.sumsqr(u) + wq[5] * ca.sumsqr(u - x[6:10])
                                                 + wq[7] * ca.sum1(smooth_abs)])
    term = ca.Function("term", [x, r, wq], [wq[6] * track])
    stage_res, term_res = _stage_functions(nx)
    lay = nlp_layout(N, nx, hidden)
    W, P, ref, dd, TH, WQ = (lay[k] for k in ("w", "p", "ref", "d", "th", "wq"))
    Xk, Uk, Xn, xN = lay["X"], lay["U"], lay["X_next"], lay["x_last"]
    # x_{k+1} - F(x_k, u_k): stage-wise gap constraints, stage k's disturbance d + dw_k
    g = Xn - dyn.map(N)(Xk, Uk, ca.repmat(dd, 1, N) + lay["dw"], TH)
    J = ca.sum2(stage.map(N)(Xk, Uk, ref[:, :N], WQ)) + term(xN, ref[:, N], WQ)
    # stage k's residuals depend on (x_k, u_k) only: the Hessian is block-diagonal, one 14 x 14 block per stage
    z = ca.vertcat(x, u)
    jz = ca.jacobian(stage_res(x, u, r, wq), z)
    block = ca.Function("gn_block", [x, u, r, wq], [2 * ca.mtimes(jz.T, jz)])
    jt = ca.jacobian(term_res(x, r, wq), x)
    last = ca.Function("gn_last", [x, r, wq], [2 * ca.mtimes(jt.T, jt)])
    blocks = ca.horzsplit(block.map(N)(Xk, Uk, ref[:, :N], WQ), NS)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    H = lam_f * ca.diagcat(*blocks, last(xN, ref[:, N], WQ))
    gn = ca.Function("nlp_hess_l", [W, P, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return {"x": W, "f": J, "g": ca.vec(g), "p": P, "gauss_newton": gn}


def _compiled_library(solver, tag: str, required: bool) -> Path | None:
    """The solver's NLP functions as C, compiled once and cached (see :mod:`asvctl.compiled`)."""
    from ..compiled import build_library

    def write(folder: Path) -> list[Path]:
        import casadi as ca

        # what solver.generate_dependencies() writes, but into ``folder`` (it writes into the working directory)
        cg = ca.CodeGenerator("nmpc_deps.c")
        cg.add(solver.oracle())
        for name in solver.get_function():
            cg.add(solver.get_function(name))
        cg.generate(str(folder) + "/")
        return [folder / "nmpc_deps.c"]

    return build_library(f"nmpc-{tag}", f"{FORMULATION_VERSION}|{tag}", write, required=required)


class NMPCController(Controller):
    """Nominal (or offset-free) NMPC; see the module docstring."""

    def __init__(self, settings: NMPCSettings | None = None):
        self.s = settings or NMPCSettings()
        self.name = "nmpc-offset-free" if self.s.offset_free else "nmpc"
        if not self.s.offset_free and self.s.disturbance_source != "own":
            raise InputError("NMPC setting disturbance_source=estimator needs the offset-free NMPC (the nominal nmpc "
                             "keeps no disturbance); use nmpc-offset-free:disturbance_source=estimator")
        self._built_for = None

    # -- problem --------------------------------------------------------------
    def _build(self, ctx: ControlContext, nx: int, hidden: int = 0) -> None:
        """Build (or load from the compile cache) the solver ``Function`` for this horizon, dt and stage size."""
        import casadi as ca

        s = self.s
        N = s.horizon
        NX, NS = nx, nx + 4  # noqa: N806
        self._rti = None
        if s.solver == "rti" and s.compile != "never":
            from .rti import RealTimeIteration

            try:
                self._rti = RealTimeIteration(N, ctx.dt, nx, hidden, s.compile, FORMULATION_VERSION,
                                              _stage_functions(nx), with_disturbance=s.offset_free)
            except InputError:
                if s.compile == "always":
                    raise
            if self._rti is not None:  # no NLP solver to build
                self.compiled = True
                self._nw, self._nx, self._ns = NS * N + NX, NX, NS
                self._built_for = (ctx.dt, s, nx, hidden)
                return
        nlp = _nlp(N, ctx.dt, nx, hidden)
        gauss_newton = nlp.pop("gauss_newton")
        ng = NX * N
        if s.solver == "ipopt":
            plugin = "ipopt"
            opts = {"ipopt": {"print_level": 0, "max_iter": s.max_iter, "tol": s.tol, "sb": "yes",
                              "warm_start_init_point": "yes", "mu_init": 1e-3}, "print_time": False}
        elif s.solver == "fatrop":
            plugin = "fatrop"
            opts = {"structure_detection": "auto", "equality": [True] * ng, "print_time": False,
                    "fatrop": {"print_level": 0, "max_iter": s.max_iter, "tol": s.tol, "mu_init": 1e-2}}
        else:
            plugin = "sqpmethod"
            if s.qpsol == "hpipm":
                qp_opts = {"N": N, "nx": [NX] * (N + 1), "nu": [4] * N + [0], "ng": [0] * (N + 1),
                           "error_on_fail": False,
                           # residual tolerances 1e-6 (HPIPM's 1e-8 by default): one real-time SQP
                           # step does not need more; about 8 % less time, tracking unchanged
                           "hpipm": {"mode": "speed_abs", "iter_max": 50, "res_g_max": 1e-6, "res_b_max": 1e-6,
                                     "res_d_max": 1e-6, "res_m_max": 1e-6}}
            else:
                qp_opts = {"print_iter": False, "print_header": False, "error_on_fail": False}
            opts = {"max_iter": 1, "qpsol": s.qpsol, "print_header": False, "print_iteration": False,
                    "print_status": False, "print_time": False, "hessian_approximation": "exact",
                    "error_on_fail": False, "qpsol_options": qp_opts}
            if s.hessian == "gauss-newton":
                opts["hess_lag"] = gauss_newton
        solver = ca.nlpsol("nmpc", plugin, nlp, opts)
        self.compiled = False
        if s.compile != "never":
            hess = f"-{s.hessian}" if plugin == "sqpmethod" else ""
            lag = "-lag" if nx == NX_LAG else ""
            res = f"-res{hidden}" if hidden else ""
            lib = _compiled_library(solver, f"{plugin}-{s.qpsol}{hess}-N{N}-dt{ctx.dt:g}{lag}{res}",
                                    required=s.compile == "always")
            if lib is not None:
                solver = ca.nlpsol("nmpc", plugin, str(lib), opts)
                self.compiled = True
        self._solver = solver
        self._nw = NS * N + NX
        self._nx, self._ns = NX, NS
        self._built_for = (ctx.dt, s, nx, hidden)
        # call through CasADi's buffer interface: inputs and outputs live in these NumPy arrays,
        # which saves the ~0.6 ms per step that converting them to and from DM costs
        nw, ng, npar = self._nw, NX * N, nlp["p"].numel()
        self._io_in = {"x0": np.zeros(nw), "p": np.zeros(npar), "lbx": np.zeros(nw), "ubx": np.zeros(nw),
                       "lbg": np.zeros(ng), "ubg": np.zeros(ng), "lam_x0": np.zeros(nw), "lam_g0": np.zeros(ng)}
        self._io_out = {solver.name_out(i): np.zeros(solver.nnz_out(i)) for i in range(solver.n_out())}
        self._buffer, self._trigger = solver.buffer()
        for i in range(solver.n_in()):
            self._buffer.set_arg(i, memoryview(self._io_in[solver.name_in(i)]))
        for i in range(solver.n_out()):
            self._buffer.set_res(i, memoryview(self._io_out[solver.name_out(i)]))

    def reset(self, ctx: ControlContext) -> None:
        super().reset(ctx)
        p = ctx.params
        full = self.s.model_effects == "all"
        nx = NX_LAG if full and p.thrust_lag > 0 else NX_PLAIN
        hidden = residual_hidden(p, self.s.model_effects)
        if self._built_for != (ctx.dt, self.s, nx, hidden):
            self._build(ctx, nx, hidden)
        N = self.s.horizon
        NX, NS = self._nx, self._ns  # noqa: N806
        if self._rti is not None:
            self._rti.active[:] = 0  # no bound assumed active at the start of a run (its bounds: each prepare)
        else:
            self._lbx, self._ubx = self._io_in["lbx"], self._io_in["ubx"]
            self._lbx[:] = -np.inf
            self._ubx[:] = np.inf
            for k in range(N):
                self._lbx[NS * k + NX:NS * (k + 1)] = -p.f_max
                self._ubx[NS * k + NX:NS * (k + 1)] = p.f_max
        s = self.s
        self._theta = model_vector(p, s.model_effects, ctx.dt)
        self._fixed = np.concatenate([self._theta, [s.q_pos, s.q_psi, s.q_vel, s.q_r, s.r_thrust, s.r_rate,
                                                    s.q_terminal, s.r_l1]])
        # the input delay (actuation plus measurement) and the lag: the commands sent but not yet acting on what
        # is measured, and the thrust delivered at the measured time (the prediction model's, too)
        self._inflight = CommandsInFlight(p if full else p.linear(), ctx.dt)
        self._w = None
        self._lam_x = np.zeros(self._nw)
        self._lam_g = np.zeros(NX * N)
        self._plan = np.zeros((N, 4))
        self._u_prev = np.zeros(4)
        self._d = np.zeros(3)
        self._no_dw = np.zeros((N, 3))  # a disturbance held over the horizon
        self._forecast = None  # the estimator's last forecast from stage 0's time on, (3, N + 2), when it has one
        self._last = None  # (state, delivered thrust, acting command) of the previous step, for the disturbance estimate
        self._psi = None  # the previous step's heading, unwrapped (continuous over the run)
        p = ctx.params
        self._m = np.array([p.m11, p.m22, p.m33])
        self._t_ref = np.arange(N + 1) * ctx.dt
        if s.offset_free and s.disturbance_source == "estimator" and ctx.disturbance is None:
            raise InputError("NMPC setting disturbance_source=estimator needs an estimator with a disturbance "
                             "estimate in the loop; pass --estimator ekf (or ukf)", argument="estimator")
        if s.allocation == "least" and not (p.reverse_efficiency == 1.0 and p.dead_band == 0.0):
            raise InputError("NMPC setting allocation=least needs linear thrusters, but the vessel has "
                             f"reverse_efficiency {p.reverse_efficiency:g} and dead_band {p.dead_band:g}; "
                             "drop allocation (or use allocation=plan)", argument="controller")
        self._least = s.allocation == "least"
        self._pending = None  # what the preparation after this step's thrust needs (the rti solver)
        self._pred = None  # the state the last command was predicted to reach (the rti solver's disturbance update)
        self._t_next = None  # the time the prepared QP is for
        self.status = ""

    # -- control --------------------------------------------------------------
    def _predicted(self, last) -> np.ndarray:
        """The state one step after ``last`` = (state, delivered thrust, acting command) under the NLP's own
        model and the disturbance estimate."""
        q_prev, a_prev, f_prev = last
        return self._inflight.step(q_prev, a_prev, f_prev, self._d)[0]

    def _correct_disturbance(self, q: np.ndarray, pred: np.ndarray) -> None:
        """``d <- d + gain M (nu_meas - nu_pred) / dt``, clamped."""
        force = self._m * (q[3:] - pred[3:6]) / self.ctx.dt
        lim = self.s.disturbance_max
        self._d = np.clip(self._d + self.s.disturbance_gain * force, -lim, lim)

    def _update_disturbance(self, q: np.ndarray) -> None:
        if self._last is not None:
            self._correct_disturbance(q, self._predicted(self._last))

    def _solve(self, w0: np.ndarray, params: np.ndarray):
        """One call of the solver; returns the primal/dual solution or None when it failed."""
        io = self._io_in
        io["x0"][:] = w0
        io["p"][:] = params
        io["lam_x0"][:] = self._lam_x
        io["lam_g0"][:] = self._lam_g
        with protected():  # CasADi would swallow a Ctrl-C raised inside the call
            self._trigger()
        sol = self._io_out
        stats = self._buffer.stats()
        status = str(stats.get("return_status", ""))
        w = sol["x"].copy()
        if self.s.solver in ("sqp-rti", "rti"):  # rti without a C compiler runs as sqp-rti
            # one SQP iteration by design: "maximum iterations" is the normal outcome
            ok = status.lower() in ("solve_succeeded", "maximum_iterations_exceeded") and bool(np.all(np.isfinite(w)))
        else:
            ok = bool(stats.get("success", False))
        self.status = "ok" if ok else (status or "failed")
        return (w, sol) if ok else None

    def _estimator_disturbance(self) -> None:
        """The estimator's disturbance where the next command acts (stage 0), and with a forecast the forecast
        from there on (``self._forecast``); both clamped to ``disturbance_max``."""
        lim, N, ctx = self.s.disturbance_max, self.s.horizon, self.ctx
        ahead = self._inflight.steps
        try:
            if ctx.forecast is not None:  # from now to one step past the horizon (the next preparation's)
                d = np.asarray(ctx.forecast(ahead + N + 2), dtype=float).reshape(3, ahead + N + 2)[:, ahead:]
            else:
                d = np.asarray(ctx.disturbance(), dtype=float).reshape(3, 1)
        except (TypeError, ValueError):
            from ..errors import PluginError

            raise PluginError("the estimator's disturbance estimate is not three numbers (X, Y, N) (or its "
                              "forecast not 3 rows); fix the estimator") from None
        d = np.clip(d, -lim, lim)
        self._d = d[:, 0].copy()
        if ctx.forecast is not None:
            self._forecast = d

    def _horizon_disturbance(self, shift: int) -> tuple[np.ndarray, np.ndarray]:
        """Stage 0's disturbance and each stage's less it, ``(d, dw (N, 3))``, for the plan that starts ``shift``
        steps after the last estimate (0: this step's, 1: the next step's, prepared now): from the estimator's
        forecast where it gives one, else the estimate held."""
        if self._forecast is None:
            return self._d, self._no_dw
        fc, N = self._forecast, self.s.horizon
        return fc[:, shift], (fc[:, shift:shift + N] - fc[:, shift:shift + 1]).T

    def _unwrapped(self, q: np.ndarray) -> np.ndarray:
        """The measurement arrives wrapped to [-pi, pi); the prediction (warm start, shooting gaps) needs a
        continuous heading, so it is unwrapped against the previous step's heading."""
        q = np.array(q, dtype=float)
        if self._psi is not None:
            q[2] = self._psi + wrap_angle(q[2] - self._psi)
        self._psi = q[2]
        return q

    def _start_state(self, q: np.ndarray) -> np.ndarray:
        """The plan starts where the next command acts: the state run through the commands in flight (the newest
        of which, or with none in flight the last command, is the previous thrust of stage 0)."""
        q0, a0 = self._inflight.ahead(q, self._d)
        return np.concatenate([q0, self._u_prev] + ([a0] if self._nx == NX_LAG else []))

    def _reference(self, t: float, x0: np.ndarray) -> np.ndarray:
        """The reference over the horizon from where the next command acts, its heading continuous along the
        horizon and on the vessel's branch at stage 0; (N+1, 6)."""
        ref = self.ctx.trajectory(t + self._inflight.steps * self.ctx.dt + self._t_ref)
        psi = ref[:, 2]
        steps = np.diff(psi)
        steps += np.pi
        np.mod(steps, 2 * np.pi, out=steps)
        steps -= np.pi  # each step wrapped to [-pi, pi): np.unwrap's result, at a third of its cost
        start = x0[2] + wrap_angle(float(psi[0] - x0[2]))
        psi[0] = start
        np.cumsum(steps, out=psi[1:])
        psi[1:] += start
        return ref

    def _warm_start(self, ref: np.ndarray) -> np.ndarray:
        """The shifted last solution, or on the first step the reference's states and no thrust."""
        if self._w is not None:
            return self._w
        w0 = np.zeros(self._nw)
        for k in range(self.s.horizon + 1):
            w0[self._ns * k:self._ns * k + 6] = ref[k]
        return w0

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        if self._rti is not None:
            return self._feedback(t, q)
        s, N = self.s, self.s.horizon
        NX, NS = self._nx, self._ns  # noqa: N806
        if s.offset_free and s.disturbance_source == "estimator":
            self._estimator_disturbance()
        elif s.offset_free:
            self._update_disturbance(q)
        q = self._unwrapped(q)
        inflight = self._inflight
        delivered = inflight.delivered
        x0 = self._start_state(q)
        ref = self._reference(t, x0)
        w0 = self._warm_start(ref)
        w0[:NX] = x0
        self._lbx[:NX] = x0
        self._ubx[:NX] = x0
        try:
            d, dw = self._horizon_disturbance(0)
            out = self._solve(w0, np.concatenate([ref.ravel(), d, dw.ravel(), self._fixed]))
        except RuntimeError as exc:
            self.status = f"error: {str(exc).splitlines()[0]}"[:80]
            out = None
        if out is not None:
            w, sol = out
            self._plan = w[:-NX].reshape(N, NS)[:, NX:].copy()
            # shift for the next warm start: drop stage 0, repeat the last stage
            self._w = _shift(w, NS)
            self._lam_x = _shift(sol["lam_x"], NS)
            self._lam_g = _shift(sol["lam_g"], NX)
        else:
            # keep going on the previous plan shifted by one step
            self._plan = _shift(self._plan, 1)
            if self._w is not None:
                self._w = _shift(self._w, NS)
        f = self._sent(self._plan[0])
        acting = inflight.sent(f)  # the command that acts over the step now measured
        self._u_prev = f
        self._last = (q, delivered, acting)
        return f

    def _sent(self, f: np.ndarray) -> np.ndarray:
        """The thrust sent for the plan's first command ``f``: saturated, and with ``allocation=least`` moved to
        the least total thrust with the same body force and moment (the prediction is unchanged)."""
        f = saturate(f, self.ctx.params.f_max)
        return least_thrust(f, self.ctx.params) if self._least else f

    # -- the real-time iteration's two phases (solver rti) ---------------------
    def _prepare_for(self, t: float, x0: np.ndarray, w: np.ndarray | None, shift: int) -> None:
        """Linearise along ``w`` (the shifted plan, or None on the first step) from the predicted start ``x0``
        for the step at ``t``, ``shift`` steps after the last disturbance estimate, and solve its QP there
        (:meth:`.rti.RealTimeIteration.prepare`)."""
        ref = self._reference(t, x0)
        wbar = self._warm_start(ref) if w is None else w
        wbar[:self._nx] = x0
        d, dw = self._horizon_disturbance(shift)
        self._wbar, self._d_bar = wbar, d.copy()
        self._t_next = t
        self._prep_code = self._rti.prepare(wbar, np.concatenate([ref.ravel(), d, dw.ravel(), self._fixed]),
                                            self.ctx.params.f_max)

    def _feedback(self, t: float, q: np.ndarray) -> np.ndarray:
        """The feedback phase: the disturbance estimate corrected by the measurement, the prepared QP solved for
        the measured start (and disturbance); the thrust."""
        s = self.s
        self.prepare()  # if the loop did not call it after the last thrust
        if s.offset_free and s.disturbance_source == "estimator":
            self._estimator_disturbance()
        elif s.offset_free and self._pred is not None:
            self._correct_disturbance(q, self._pred)
        q = self._unwrapped(q)
        inflight = self._inflight
        delivered = inflight.delivered
        x0 = self._start_state(q)
        if self._t_next is None or abs(t - self._t_next) > 0.25 * self.ctx.dt:  # first step, or a step missed
            self._prepare_for(t, x0, self._w, 0)
        nx = self._nx
        e = x0 - self._wbar[:nx]
        e[2] = wrap_angle(float(e[2]))
        if s.offset_free:
            e = np.concatenate([e, self._d - self._d_bar])
        code = self._rti.feedback(e) if self._prep_code != 0 else 0
        if code != 0 and not self._rti.sane():
            code = 0  # a non-finite or runaway step (a QP far outside what the linearisation holds for)
        if code != 0:
            f = self._wbar[nx:nx + 4] + self._rti.u[:4]
            self.status = "ok" if code > 0 else "max_iter"
        else:
            # the previous plan, one step on (no thrust before the first plan); the next step starts cold
            f = self._plan[1] if np.isfinite(self._plan[1]).all() else np.zeros(4)
            self.status = "failed"
        f = self._sent(f)
        acting = inflight.sent(f)
        self._pending = (t, code)
        self._u_prev = f
        self._last = (q, delivered, acting)
        return f

    def prepare(self) -> None:
        """The preparation phase, after the thrust has been sent: the new plan, the prediction the next
        disturbance correction needs, and the next step's QP linearised and solved for the predicted start (a
        no-op unless solver rti)."""
        if self._pending is None:
            return
        t, code = self._pending
        self._pending = None
        s, N, nx, ns = self.s, self.s.horizon, self._nx, self._ns
        if code != 0:
            w = self._rti.step(self._wbar)
            self._plan = np.clip(w[:-nx].reshape(N, ns)[:, nx:], -self.ctx.params.f_max, self.ctx.params.f_max)
            self._w = _shift(w, ns)
        else:  # a failed step: the plan shifted for the fallback, and the next QP prepared cold (from the reference)
            self._plan = _shift(self._plan, 1)
            self._w = None
            self._rti.active[:] = 0
        if s.offset_free and s.disturbance_source == "own":
            self._pred = self._predicted(self._last)  # with the command actually sent (after applied())
        if self._w is None:
            self._t_next = None
            return
        # the predicted start of the next step: the new plan's stage 1, with the thrust actually sent
        x_next = self._w[:nx].copy()
        x_next[6:10] = self._u_prev
        self._prepare_for(t + self.ctx.dt, x_next, self._w, 1)

    def applied(self, f: np.ndarray) -> None:
        """The thrust sent after all (a hybrid's base): the commands in flight, the disturbance estimate's
        prediction and the next step's rate term use it."""
        f = saturate(np.asarray(f, dtype=float), self.ctx.params.f_max)
        acting = self._inflight.resend(f)
        self._u_prev = f
        if self._last is not None:
            self._last = (self._last[0], self._last[1], acting)

    def settings(self) -> dict:
        out = asdict(self.s)
        if self.s.solver == "rti" and self._built_for is not None and getattr(self, "_rti", None) is None:
            out["solver_used"] = "sqp-rti (no C compiler, or compile never: rti needs its compiled kernel)"
        return out
