"""Where the tracking error under `paper` comes from: each disturbance part alone (numbers for docs/hybrid.md).

    python benchmarks/error_budget.py [--repeats 10] [--seed 1] [--trajectory sinusoid]

Runs the tuned offset-free NMPC, the shipped policy (`drl`) and the shipped hybrid, every one behind the EKF,
under `paper` split into its parts: calm water (nothing), the measurement noise alone (0.02 on each of the six
components, no disturbance), the waves alone (no noise), wind + waves + current without the noise, and the
whole `paper`. Then the NMPC again under `paper` with the EKF's random walks halved and doubled (is the
noise part the estimator's tuning?). Common random numbers across controllers; reporting seed base 1 (the tune
used 2000001, the trainings their own held-out seeds). Writes benchmarks/results/error_budget.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from asvctl.disturbances import PAPER_NOISE, SCENARIOS, Scenario
from asvctl.evaluate import compare

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ["nmpc-offset-free:config=tuned", "drl", "hybrid:policy=hybrid"]  # the shipped residual


def parts() -> dict[str, Scenario]:
    paper = SCENARIOS["paper"]
    return {
        "calm": SCENARIOS["calm"],
        "noise only": Scenario("noise", noise_std=PAPER_NOISE),
        "waves only": Scenario("waves", waves=paper.waves),
        "wind + waves + current, no noise": Scenario("paper-no-noise", paper.wind, paper.waves, paper.current),
        "paper": paper,
    }


def estimate_error(folder: Path) -> float:
    """The EKF's own mean position error [m] over the tuned NMPC's runs in a compare folder (its logs)."""
    import numpy as np
    import pandas as pd

    errs = [np.hypot(d.x_est - d.x, d.y_est - d.y).mean()
            for d in (pd.read_parquet(f) for f in sorted(folder.glob("nmpc-offset-free_config_tuned-*.parquet")))]
    return float(np.mean(errs))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--trajectory", default="sinusoid")
    args = ap.parse_args()
    out: dict = {"repeats": args.repeats, "seed": args.seed, "trajectory": args.trajectory, "estimator": "ekf",
                 "parts": {}, "ekf_position_error": {}, "estimator_tuning": {}}
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, sc) in enumerate(parts().items()):
            res = compare(CONTROLLERS, args.trajectory, scenario=sc, repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / f"p{i}", estimator="ekf")
            s = res.summary.set_index("controller")
            out["parts"][name] = {c: {"mean_error": float(s.loc[c, "mean_error"]),
                                      "ci": [float(s.loc[c, "mean_error_ci_low"]), float(s.loc[c, "mean_error_ci_high"])],
                                      "mean_thrust": float(s.loc[c, "mean_thrust"])} for c in CONTROLLERS}
            out["ekf_position_error"][name] = estimate_error(Path(tmp) / f"p{i}")
        for j, spec in enumerate(["ekf", "ekf:dist_walk=0.25", "ekf:dist_walk=1.0", "ekf:vel_walk=0.005",
                                  "ekf:vel_walk=0.02"]):
            res = compare(CONTROLLERS[:1], args.trajectory, scenario="paper", repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / f"e{j}", estimator=spec)
            s = res.summary.set_index("controller").loc[CONTROLLERS[0]]
            out["estimator_tuning"][spec] = {"mean_error": float(s["mean_error"]),
                                             "ci": [float(s["mean_error_ci_low"]), float(s["mean_error_ci_high"])]}
    out["wall_s"] = time.time() - t0
    print(f"| part of `paper` ({args.trajectory}, {args.repeats} repeats) | " + " | ".join(CONTROLLERS)
          + " | the EKF's own position error |")
    print("| --- |" + " --- |" * (len(CONTROLLERS) + 1))
    for name, row in out["parts"].items():
        cells = [f"{1e3 * r['mean_error']:.1f} [{1e3 * r['ci'][0]:.1f}, {1e3 * r['ci'][1]:.1f}]" for r in row.values()]
        print(f"| {name} | " + " | ".join(cells) + f" | {1e3 * out['ekf_position_error'][name]:.1f} |")
    print("\n| estimator (tuned NMPC, `paper`) | mean error [mm] |\n| --- | --- |")
    for spec, r in out["estimator_tuning"].items():
        print(f"| `{spec}` | {1e3 * r['mean_error']:.1f} [{1e3 * r['ci'][0]:.1f}, {1e3 * r['ci'][1]:.1f}] |")
    path = ROOT / "benchmarks" / "results" / "error_budget.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {path} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
