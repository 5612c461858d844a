"""NMPC step time with the Gauss-Newton and the exact Hessian, alternated in one process.

    python benchmarks/nmpc_hessian.py [--reps 5]

Each repetition runs both (default sinusoid, 60 s, `paper`, seed 0, N = 40, compiled) one after
the other, so both meet the machine in the same state; prints each run's median and p99 compute
time, the median over runs and the per-run ratio. Writes benchmarks/results/nmpc_hessian.json.
"""

from __future__ import annotations

import argparse

import numpy as np
from _results import emit

from asvctl.controllers import make_controller
from asvctl.evaluate import metrics, run_tracking
from asvctl.trajectories import make_trajectory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    traj = make_trajectory("sinusoid")
    ctrls = {h: make_controller("nmpc", solver="sqp-rti", hessian=h) for h in ("gauss-newton", "exact")}
    for c in ctrls.values():  # build (or load) the compiled solvers before timing
        run_tracking(c, traj, scenario="paper", seed=0, duration=3)
    runs = {h: [] for h in ctrls}
    for _ in range(args.reps):
        for h, c in ctrls.items():
            m = metrics(run_tracking(c, traj, scenario="paper", seed=0).data, t_start=5.0)
            runs[h].append({"median_ms": m.compute_median_s * 1e3, "p99_ms": m.compute_p99_s * 1e3,
                            "mean_error_m": m.mean_error})
    out = {"reps": args.reps, "runs": runs}
    for h, rows in runs.items():
        med = [r["median_ms"] for r in rows]
        p99 = [r["p99_ms"] for r in rows]
        out[f"{h}_median_ms"], out[f"{h}_p99_ms"] = float(np.median(med)), float(np.median(p99))
        print(f"{h:<13} medians {np.round(med, 3)} p99 {np.round(p99, 3)} error {rows[0]['mean_error_m']:.5f} m")
    ratio = [g["median_ms"] / e["median_ms"] for g, e in zip(runs["gauss-newton"], runs["exact"])]
    out["ratio_gn_over_exact"] = float(np.median(ratio))
    print(f"per-run ratio GN / exact {np.round(ratio, 3)}, median {np.median(ratio):.3f} (targets: median <= 1 ms, "
          "p99 <= 2 ms)")
    emit("nmpc_hessian", out, ["gauss-newton_median_ms", "gauss-newton_p99_ms", "exact_median_ms", "exact_p99_ms",
                               "ratio_gn_over_exact"])


if __name__ == "__main__":
    main()
