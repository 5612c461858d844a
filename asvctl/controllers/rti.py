"""The NMPC's real-time iteration split into a preparation and a feedback phase (docs/nmpc.md).

*Preparation* (after the thrust is sent, before the next measurement): the NLP of
:func:`asvctl.controllers.nmpc._nlp` is linearised along the shifted plan — the dynamics' Jacobians and gaps,
the Gauss-Newton Hessian and the gradient of every stage, one compiled CasADi call — and the resulting QP is
solved for the *predicted* next state by a Riccati recursion in an active-set loop (``riccati_qp.c``).

*Feedback* (the measurement has arrived): the QP depends on the measurement only through the initial state, so
with the preparation's factorisation one forward pass gives the exact QP solution for the new initial state
whenever the active bounds stay the same; when they change, the active-set loop goes on from there.

This is the same one Gauss-Newton SQP step per control step that ``sqp-rti`` takes with HPIPM, linearised at
the predicted state instead of the measured one (the initial-value embedding of Diehl et al. 2005): the
difference is second order in the prediction error.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ..errors import InputError
from .layout import nlp_layout

SOURCE = Path(__file__).with_name("riccati_qp.c")
MAX_ITER = 30  # active-set corrections per solve; each is one backward and one forward pass


def _kernel(required: bool):
    """The compiled Riccati kernel (cached), or None without a C compiler."""
    from ..compiled import c_library

    so = c_library("riccati-qp", SOURCE, required=required)
    if so is None:
        return None
    dp, ip, i = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int), ctypes.c_int
    so.rti_solve.argtypes = [i, i, i] + [dp] * 10 + [ip, dp, dp, dp, dp, i, i]  # dims, A..ub, e, active, work, x, u, mu
    so.rti_solve.restype = i
    so.rti_work_size.argtypes = [i, i, i]
    so.rti_work_size.restype = i
    return so


def _linearisation(N: int, dt: float, nx: int, hidden: int, with_disturbance: bool, residuals):
    """``Function('lin', [w, p], [A, B, c, H, g, HN, gN])`` of the NLP's stages along ``w`` (its layout and
    parameters are :func:`asvctl.controllers.nmpc._nlp`'s; ``residuals`` its cost's ``(stage_res, term_res)``).

    ``with_disturbance`` (the offset-free NMPC): the disturbance force is a state of the QP, constant over the
    horizon (``d_{k+1} = d_k``, its value along ``w`` the parameter's), so the feedback phase takes the
    measurement's new disturbance estimate as part of the initial state, exactly as the NLP would. Stage k's
    dynamics see ``d + dw_k`` (the parameter ``dw``: a forecast's known shape over the horizon).
    """
    import casadi as ca

    from ..model import casadi_model_step

    lay = nlp_layout(N, nx, hidden)
    nth = lay["nth"]
    x, u, r, wq = ca.SX.sym("x", nx), ca.SX.sym("u", 4), ca.SX.sym("r", 6), ca.SX.sym("wq", 8)
    d, dw, th = ca.SX.sym("d", 3), ca.SX.sym("dw", 3), ca.SX.sym("th", nth)
    dyn = casadi_model_step(dt, nx == 14, hidden)  # 14: the delivered thrust of a lagging actuator is in x
    stage_res, term_res = residuals
    xs = ca.vertcat(x, d) if with_disturbance else x  # the QP's state
    F = dyn(x, u, d + dw, th)
    Fs = ca.vertcat(F, d) if with_disturbance else F
    z = ca.vertcat(xs, u)
    res = stage_res(x, u, r, wq)
    jz = ca.jacobian(res, z)
    stage = ca.Function("lin_stage", [x, u, r, wq, d, dw, th], [Fs, ca.jacobian(Fs, xs), ca.jacobian(Fs, u),
                                                            2 * ca.mtimes(jz.T, jz), 2 * ca.mtimes(jz.T, res)])
    tres = term_res(x, r, wq)
    jt = ca.jacobian(tres, xs)
    term = ca.Function("lin_term", [x, r, wq, d], [2 * ca.mtimes(jt.T, jt), 2 * ca.mtimes(jt.T, tres)])
    W, P, ref, dd, TH, WQ = (lay[k] for k in ("w", "p", "ref", "d", "th", "wq"))
    Xk, Uk, Xn = lay["X"], lay["U"], lay["X_next"]
    if with_disturbance:
        Xn = ca.vertcat(Xn, ca.repmat(dd, 1, N))
    Fk, Ak, Bk, Hk, gk = stage.map(N)(Xk, Uk, ref[:, :N], WQ, dd, lay["dw"], TH)
    HN, gN = term(lay["x_last"], ref[:, N], WQ, dd)
    # dense outputs: the kernel reads every entry (the buffer interface writes only the structural nonzeros)
    return ca.Function("lin", [W, P], [ca.densify(v) for v in (Ak, Bk, Fk - Xn, Hk, gk, HN, gN)])


class RealTimeIteration:
    """The prepared QP of one NMPC and its two phases; see the module docstring."""

    def __init__(self, N: int, dt: float, nx: int, hidden: int, compile_mode: str, formulation: str, residuals,
                 with_disturbance: bool = False):
        import casadi as ca

        from ..compiled import build_library

        self.N, self.nx, self.nu = N, nx, 4
        nq = nx + 3 * with_disturbance  # the QP's state: the NLP's, and the disturbance force
        self.nq = nq
        self.so = _kernel(required=compile_mode == "always")
        if self.so is None:
            raise InputError("the NMPC solver rti needs a C compiler (cc or gcc) on PATH; install one "
                             "(apt-get install gcc) or use solver sqp-rti")
        fn = _linearisation(N, dt, nx, hidden, with_disturbance, residuals)
        tag = f"nmpc-lin-N{N}-dt{dt:g}-nx{nx}" + (f"-res{hidden}" if hidden else "") + ("-d" if with_disturbance else "")

        def write(folder: Path) -> list[Path]:
            cg = ca.CodeGenerator("nmpc_lin.c")
            cg.add(fn)
            cg.generate(str(folder) + "/")
            return [folder / "nmpc_lin.c"]

        import hashlib

        digest = hashlib.sha256(fn.serialize().encode()).hexdigest()  # the function itself, not a version number
        lib = build_library(tag, f"{formulation}|{tag}|{digest}", write, required=True)
        self._lin = ca.external("lin", str(lib))
        ns, nu = nx + 4, 4
        self._in = {"w": np.zeros(ns * N + nx), "p": np.zeros(fn.nnz_in(1))}
        nz = nq + nu
        shapes = {"A": N * nq * nq, "B": N * nq * nu, "c": N * nq, "H": N * nz * nz, "g": N * nz, "HN": nq * nq,
                  "gN": nq}
        self._out = {k: np.zeros(n) for k, n in shapes.items()}
        self._buffer, self._trigger = self._lin.buffer()
        self._buffer.set_arg(0, memoryview(self._in["w"]))
        self._buffer.set_arg(1, memoryview(self._in["p"]))
        for i, k in enumerate(shapes):
            self._buffer.set_res(i, memoryview(self._out[k]))
        self.lb, self.ub = np.zeros(N * nu), np.zeros(N * nu)
        self.active = np.zeros(N * nu, dtype=np.intc)
        self.work = np.zeros(self.so.rti_work_size(N, nq, nu))
        self.x, self.u, self.mu = np.zeros((N + 1) * nq), np.zeros(N * nu), np.zeros(N * nu)
        self.zero = np.zeros(nq)
        dp = ctypes.POINTER(ctypes.c_double)
        ptr = lambda a: a.ctypes.data_as(dp)  # noqa: E731  (the arrays live as long as self)
        o = self._out
        self._args = [N, nq, nu, ptr(o["A"]), ptr(o["B"]), ptr(o["c"]), ptr(o["H"]), ptr(o["g"]), ptr(o["HN"]),
                      ptr(o["gN"]), ptr(self.lb), ptr(self.ub)]
        self._tail = [self.active.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), ptr(self.work), ptr(self.x),
                      ptr(self.u), ptr(self.mu), MAX_ITER]
        self._e = np.zeros(nq)
        self._e_ptr = ptr(self._e)
        self._zero_ptr = ptr(self.zero)
        self._factorized = False

    def prepare(self, w: np.ndarray, params: np.ndarray, f_max: float) -> int:
        """Linearise along ``w`` (its stage 0 the predicted initial state) and solve the QP there; returns the
        kernel's code (iterations; <= 0: not solved)."""
        N, nx, ns = self.N, self.nx, self.nx + 4
        self._in["w"][:] = w
        self._in["p"][:] = params
        self._trigger()
        if not np.isfinite(self._out["c"]).all() or not np.isfinite(self._out["H"]).all():
            return 0
        u = w[:ns * N].reshape(N, ns)[:, nx:].ravel()
        np.subtract(-f_max, u, out=self.lb)
        np.subtract(f_max, u, out=self.ub)
        # the active set of the previous solution, one stage on
        self.active[:-4] = self.active[4:]
        code = self.so.rti_solve(*self._args, self._zero_ptr, *self._tail, 0)
        self._factorized = code > 0  # the recursion in ``work`` is the final active set's only when converged
        return code

    def feedback(self, e: np.ndarray) -> int:
        """The QP's solution for the initial deviation ``e`` (of the state and, with the disturbance, of the
        disturbance force) into ``x``, ``u``; returns the kernel's code."""
        self._e[:] = e
        return self.so.rti_solve(*self._args, self._e_ptr, *self._tail, int(self._factorized))

    def sane(self, limit: float = 1e3) -> bool:
        """The last solution is finite and no entry of its step exceeds ``limit`` (metres, radians, m/s,
        newtons: a QP whose linearisation no longer holds, e.g. a reference far beyond the vessel's thrust)."""
        return bool(np.abs(self.x).max() <= limit and np.abs(self.u).max() <= limit)  # a NaN's max fails it too

    def step(self, w: np.ndarray) -> np.ndarray:
        """``w`` plus the last solution's step, in ``w``'s stage-wise layout."""
        N, nx, ns, nq = self.N, self.nx, self.nx + 4, self.nq
        out = w.copy()
        stages = out[:ns * N].reshape(N, ns)
        dx = self.x.reshape(N + 1, nq)[:, :nx]
        stages[:, :nx] += dx[:N]
        stages[:, nx:] += self.u.reshape(N, 4)
        out[ns * N:] += dx[N]
        return out
