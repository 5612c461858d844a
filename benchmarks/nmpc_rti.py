"""The NMPC's split real-time iteration (solver rti) against today's sqp-rti: feedback, whole step, tracking.

    python benchmarks/nmpc_rti.py [--runs 5] [--duration 60]

Two vessels: the Roboat (vessel state and previous thrust, 10 states per stage) and a boat whose model has
the thrust lag's actuator states, one step of delay and quadratic drag (the model-of-the-boat round: 14
states, the offset-free disturbance making it 17 in rti's QP), each model equal to its plant. For each, the
nominal and the offset-free NMPC run the default sinusoid under `paper` (seed = run index) with both
solvers, alternating solver by solver within a run so that load affects both alike. Per run: the median of
`feedback_time_s` (measurement to thrust), the median and p99 of `compute_time_s` (the whole step), the mean
error after 5 s and E_ave; the table gives medians over runs beside the targets (feedback <= 0.15 ms, step
<= 0.5 ms median and <= 1 ms p99) and the tracking ratio rti / sqp-rti. Writes benchmarks/results/nmpc_rti.json.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from _results import emit

from asvctl.controllers import make_controller
from asvctl.evaluate import metrics, run_tracking
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory

VESSELS = {
    "roboat": VesselParams(),
    "lag 0.4 s, delay 1, quadratic drag": replace(VesselParams(), thrust_lag=0.4, actuation_delay=1, dq11=2.0,
                                                  dq22=3.0, reverse_efficiency=0.7),
}
SOLVERS = ("rti", "sqp-rti")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    traj = make_trajectory("sinusoid")
    raw: dict = {}
    for vessel, p in VESSELS.items():
        for name in ("nmpc", "nmpc-offset-free"):
            ctrls = {s: make_controller(name, solver=s) for s in SOLVERS}
            for s in SOLVERS:  # build / load the compiled code before timing
                run_tracking(ctrls[s], traj, scenario="paper", seed=0, duration=2, plant=p, model=p)
            rows = raw.setdefault(f"{vessel} / {name}", {s: [] for s in SOLVERS})
            for run in range(args.runs):
                for s in (SOLVERS if run % 2 == 0 else SOLVERS[::-1]):
                    log = run_tracking(ctrls[s], traj, scenario="paper", seed=run, duration=args.duration, plant=p,
                                       model=p).data
                    m = metrics(log, t_start=5.0)
                    rows[s].append({"feedback_ms": 1e3 * float(np.median(log.feedback_time_s)),
                                    "step_ms": 1e3 * m.compute_median_s, "p99_ms": 1e3 * m.compute_p99_s,
                                    "mean_error_m": m.mean_error, "e_ave_N": m.e_ave,
                                    "ok": float((log.solver_status == "ok").mean())})
    summary = {}
    print(f"{'vessel / controller':<48}{'solver':>9}{'feedback':>10}{'step':>8}{'p99':>8}{'error':>10}"
          f"{'err ratio':>11}{'E ratio':>9}")
    for key, rows in raw.items():
        med = {s: {k: float(np.median([r[k] for r in rows[s]])) for k in rows[s][0]} for s in SOLVERS}
        ratio = [a["mean_error_m"] / b["mean_error_m"] for a, b in zip(rows["rti"], rows["sqp-rti"])]
        e_ratio = [a["e_ave_N"] / b["e_ave_N"] for a, b in zip(rows["rti"], rows["sqp-rti"])]
        summary[key] = {"median": med, "error_ratio_runs": ratio, "e_ave_ratio_runs": e_ratio}
        for s in SOLVERS:
            r = med[s]
            extra = (f"{np.median(ratio):>11.4f}{np.median(e_ratio):>9.4f}" if s == "rti" else "")
            print(f"{key:<48}{s:>9}{r['feedback_ms']:>10.3f}{r['step_ms']:>8.3f}{r['p99_ms']:>8.3f}"
                  f"{r['mean_error_m']:>10.5f}{extra}")
    worst = {k: max(v["median"]["rti"][k] for v in summary.values()) for k in ("feedback_ms", "step_ms", "p99_ms")}
    out = {"runs": args.runs, "duration_s": args.duration, "targets_ms": {"feedback": 0.15, "step": 0.5, "p99": 1.0},
           "worst_rti_feedback_ms": worst["feedback_ms"], "worst_rti_step_ms": worst["step_ms"],
           "worst_rti_p99_ms": worst["p99_ms"], "cases": summary, "raw": raw}
    emit("nmpc_rti", out, ("worst_rti_feedback_ms", "worst_rti_step_ms", "worst_rti_p99_ms"))


if __name__ == "__main__":
    main()
