"""Statistics of the `paper` scenario over 60 s runs (documented in docs/simulator.md).

    python benchmarks/scenario_stats.py [--seeds 20]

Prints a table and writes benchmarks/results/scenario.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from asvctl.controllers import make_controller
from asvctl.disturbances import SCENARIOS, wind_force
from asvctl.evaluate import metrics, run_tracking
from asvctl.trajectories import make_trajectory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    sc = SCENARIOS["paper"]
    traj = make_trajectory("sinusoid")
    calm = metrics(run_tracking(make_controller("pid"), traj, scenario="calm").data)
    rows = []
    for seed in range(args.seeds):
        log = run_tracking(make_controller("pid"), traj, scenario=sc, seed=seed, duration=60)
        d = log.data
        m = metrics(d)
        env = sc.make(1, seed)
        wave_peak = 0.0
        for _ in range(600):  # the wave process itself for a vessel at rest heading 0
            wave_peak = max(wave_peak, abs(float(env.wave_force()[0][0])))
            env.advance(0.1, np.zeros((6, 1)))
        rows.append({
            "seed": seed, "peak_wave_force_N": wave_peak,
            "peak_env_force_N": float(np.hypot(d.tau_env_x, d.tau_env_y).max()),
            "max_current_m_s": float(np.hypot(d.current_u, d.current_v).max()),
            "mean_current_m_s": float(np.hypot(d.current_u, d.current_v).mean()),
            "e_ave_ratio": m.e_ave / calm.e_ave, "effort_ratio": (m.e_ave / calm.e_ave) ** 2,
            "mean_error_m": m.mean_error,
        })
    beta = np.linspace(-np.pi, np.pi, 721)
    X, Y, N = wind_force(0.0, 0.0, 0.0, sc.wind.speed, beta)
    summary = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k != "seed"}
    summary.update({
        "max_peak_wave_force_N": max(r["peak_wave_force_N"] for r in rows),
        "max_current_over_all_runs_m_s": max(r["max_current_m_s"] for r in rows),
        "wind_speed_m_s": sc.wind.speed, "wind_max_X_N": float(np.abs(X).max()),
        "wind_max_Y_N": float(np.abs(Y).max()), "wind_max_N_Nm": float(np.abs(N).max()),
        "calm_e_ave_N": calm.e_ave, "seeds": args.seeds,
    })
    print(f"{'figure':<34}{'value':>12}")
    for k, v in summary.items():
        print(f"{k:<34}{v:>12.4f}")
    out = Path(__file__).parent / "results" / "scenario.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
