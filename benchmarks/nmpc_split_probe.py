"""What splitting the NMPC's real-time iteration through CasADi's conic interface would cost (issue: speed, third round).

    python benchmarks/nmpc_split_probe.py [--calls 300]

A probe, not a solver: the NMPC's own problem (``asvctl.controllers.nmpc._nlp``, horizon 40, no lag) is
linearised once (Gauss-Newton Hessian, gradient, constraint Jacobian and gaps: the *preparation*, one
MX function, not compiled), and the prepared QP is solved by HPIPM through ``casadi.conic`` with the
same options and the buffer interface the NMPC uses (the *feedback*: only the initial-state bounds
would change with a new measurement). Medians over ``--calls`` calls, beside the target of 0.15 ms for
the feedback. Writes benchmarks/results/nmpc_split_probe.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def median_ms(fn, calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    import casadi as ca

    from asvctl.controllers.nmpc import NMPCSettings, _nlp
    from asvctl.model import VesselParams, model_vector

    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=300)
    args = ap.parse_args()
    N, nx, ns = 40, 10, 14
    nlp = _nlp(N, 0.1, nx)
    W, P, g = nlp["x"], nlp["p"], nlp["g"]
    H = nlp["gauss_newton"](W, P, 1.0, ca.MX.zeros(g.numel()))
    A = ca.jacobian(g, W)
    prep = ca.Function("prep", [W, P], [H, ca.gradient(nlp["f"], W), A, g])
    qp = ca.conic("qp", "hpipm", {"h": H.sparsity(), "a": A.sparsity()},
                  {"N": N, "nx": [nx] * (N + 1), "nu": [4] * N + [0], "ng": [0] * (N + 1), "error_on_fail": False,
                   "hpipm": {"mode": "speed_abs", "iter_max": 50, "res_g_max": 1e-6, "res_b_max": 1e-6,
                             "res_d_max": 1e-6, "res_m_max": 1e-6}})
    s = NMPCSettings()
    w = np.zeros(W.numel())
    p = np.zeros(P.numel())
    t = np.arange(N + 1) * 0.1
    ref = np.zeros((N + 1, 6))
    ref[:, 0], ref[:, 1] = 0.3 * t, 0.5 * np.sin(t)  # a sinusoid ahead of a vessel at rest
    fixed = np.concatenate([model_vector(VesselParams()), [s.q_pos, s.q_psi, s.q_vel, s.q_r, s.r_thrust, s.r_rate,
                                                           s.q_terminal, s.r_l1]])
    p[:6 * (N + 1)] = ref.ravel()
    p[-len(fixed):] = fixed
    ins = {qp.name_in(i): np.zeros(qp.nnz_in(i)) for i in range(qp.n_in())}
    outs = {qp.name_out(i): np.zeros(qp.nnz_out(i)) for i in range(qp.n_out())}
    buf, trigger = qp.buffer()
    for i in range(qp.n_in()):
        buf.set_arg(i, memoryview(ins[qp.name_in(i)]))
    for i in range(qp.n_out()):
        buf.set_res(i, memoryview(outs[qp.name_out(i)]))
    Hv, gv, Av, gaps = prep(w, p)
    ins["h"][:] = np.asarray(Hv.nonzeros())
    ins["g"][:] = np.asarray(gv).ravel()
    ins["a"][:] = np.asarray(Av.nonzeros())
    ins["lba"][:] = ins["uba"][:] = -np.asarray(gaps).ravel()
    lb, ub = np.full(w.size, -np.inf), np.full(w.size, np.inf)
    for k in range(N):
        lb[ns * k + nx:ns * (k + 1)], ub[ns * k + nx:ns * (k + 1)] = -6.0, 6.0
    lb[:nx] = ub[:nx] = 0.0  # the measured state: the vessel at rest at the origin
    ins["lbx"][:], ins["ubx"][:] = lb - w, ub - w
    trigger()
    u0 = outs["x"][nx:nx + 4].copy()
    out = {"calls": args.calls, "preparation_ms": median_ms(lambda: prep(w, p), max(20, args.calls // 5)),
           "feedback_qp_ms": median_ms(trigger, args.calls), "feedback_target_ms": 0.15,
           "first_thrust": u0.tolist()}
    print("| phase | median [ms] | target |\n| --- | --- | --- |")
    print(f"| preparation (MX function: Hessian, gradient, Jacobian, gaps) | {out['preparation_ms']:.3f} | |")
    print(f"| feedback (HPIPM through casadi.conic, buffer interface) | {out['feedback_qp_ms']:.3f} | 0.15 |")
    path = ROOT / "benchmarks" / "results" / "nmpc_split_probe.json"
    path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
