"""NMPC solve time, chosen solver vs IPOPT on the same problem, and tracking under `paper`.

    python benchmarks/bench_nmpc.py

Each configuration runs the default sinusoid (60 s, `paper` scenario, seed 0) in
closed loop; `compute_time_s` (the whole step: reference, solve, warm-start
shift; for rti its feedback and preparation) gives median and p99, `feedback_time_s` the feedback. Writes benchmarks/results/nmpc.json.
"""

from __future__ import annotations


import numpy as np
from _results import emit

from asvctl.controllers import make_controller
from asvctl.evaluate import metrics, run_tracking
from asvctl.trajectories import make_trajectory

CONFIGS = {
    "rti (default)": {},
    "sqp-rti/hpipm": {"solver": "sqp-rti"},
    "sqp-rti/hpipm, exact Hessian": {"solver": "sqp-rti", "hessian": "exact"},
    "sqp-rti/qrqp": {"solver": "sqp-rti", "qpsol": "qrqp"},
    "fatrop": {"solver": "fatrop"},
    "ipopt": {"solver": "ipopt"},
    "not compiled (rti runs as sqp-rti)": {"compile": "never"},
}
TIMED = "sqp-rti/hpipm"  # CasADi's own timers: where sqpmethod's time goes


def main() -> None:
    traj = make_trajectory("sinusoid")
    rows = {}
    for name, kw in CONFIGS.items():
        ctrl = make_controller("nmpc", **kw)
        log = run_tracking(ctrl, traj, scenario="paper", seed=0)
        m = metrics(log.data, t_start=5.0)
        rows[name] = {"median_ms": m.compute_median_s * 1e3, "p99_ms": m.compute_p99_s * 1e3,
                      "feedback_median_ms": float(np.median(log.data.feedback_time_s)) * 1e3,
                      "mean_error_m": m.mean_error, "compiled": getattr(ctrl, "compiled", False)}
        if name == TIMED:  # where the default's time goes: CasADi's own timers, mean per step over the run
            stats = ctrl._buffer.stats()
            rows[name]["timers_ms_per_step"] = {k[7:]: v * 1e3 / len(log.data) for k, v in stats.items()
                                                if k.startswith("t_wall_") and v > 0}
    paper = {}
    for name in ("nmpc", "nmpc-offset-free"):
        ms = [metrics(run_tracking(make_controller(name), traj, scenario="paper", seed=s).data) for s in (0, 1, 2)]
        paper[name] = {"mean_error_m": [m.mean_error for m in ms], "rmse_m": [m.rmse for m in ms],
                       "e_ave_N": [m.e_ave for m in ms]}
    d = rows["rti (default)"]
    out = {"median_ms": d["median_ms"], "p99_ms": d["p99_ms"], "feedback_median_ms": d["feedback_median_ms"], "ipopt_median_ms": rows["ipopt"]["median_ms"],
           "horizon": 40, "configs": rows, "paper_scenario_3_seeds": paper}
    print(f"{'configuration':<36}{'median ms':>10}{'p99 ms':>10}{'feedback':>10}{'mean err m':>12}{'compiled':>10}")
    for name, r in rows.items():
        print(f"{name:<36}{r['median_ms']:>10.3f}{r['p99_ms']:>10.3f}{r['feedback_median_ms']:>10.3f}"
              f"{r['mean_error_m']:>12.5f}{r['compiled']!s:>10}")
    print(f"{TIMED}, CasADi timers per step [ms]:",
          {k: round(v, 3) for k, v in rows[TIMED]["timers_ms_per_step"].items()})
    for name, r in paper.items():
        print(f"paper scenario {name}: mean error {np.round(r['mean_error_m'], 4)} m, E_ave {np.round(r['e_ave_N'], 3)} N")
    emit("nmpc", out, ("median_ms", "p99_ms", "ipopt_median_ms", "horizon"))


if __name__ == "__main__":
    main()
