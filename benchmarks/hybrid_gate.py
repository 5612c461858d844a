"""The hybrid's gate (``hybrid:gate=G``: the correction times min(1, |d| / G)) on the shipped hybrid policy.

    python benchmarks/hybrid_gate.py [--repeats 10] [--seed 1] [--gate 0.1]

The tuned offset-free NMPC (the hybrid's base), the shipped hybrid and the gated one, every controller behind
the EKF, reporting seed base 1: the three trajectories under `paper`, the sinusoid in calm water and under the
measurement noise alone, and on the two mismatched plants (lag 0.4 s under `paper`, the river plant under
`river`). One policy (the shipped seed), so these are that policy's numbers, not a recipe's. Writes
benchmarks/results/hybrid_gate.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from asvctl.disturbances import PAPER_NOISE, Scenario
from asvctl.evaluate import compare

ROOT = Path(__file__).resolve().parents[1]
PLANTS = ROOT / "examples" / "plants"
SETTINGS = [("sinusoid", "paper", None), ("c-curve", "paper", None), ("line", "paper", None),
            ("sinusoid", "calm", None), ("sinusoid", "noise only", None),
            ("sinusoid", "paper", PLANTS / "lag04.json"), ("sinusoid", "river", PLANTS / "river.json")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--gate", type=float, default=0.1)
    args = ap.parse_args()
    controllers = ["nmpc-offset-free:config=tuned", "hybrid:policy=hybrid", f"hybrid:policy=hybrid,gate={args.gate:g}"]
    out: dict = {"repeats": args.repeats, "seed": args.seed, "gate": args.gate, "estimator": "ekf", "settings": {}}
    t0 = time.time()
    print("| setting | " + " | ".join(controllers) + " |\n| --- |" + " --- |" * len(controllers))
    with tempfile.TemporaryDirectory() as tmp:
        for i, (traj, scenario, plant) in enumerate(SETTINGS):
            sc = Scenario("noise", noise_std=PAPER_NOISE) if scenario == "noise only" else scenario
            res = compare(controllers, traj, scenario=sc, plant=plant, repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / f"s{i}", estimator="ekf")
            s = res.summary.set_index("controller")
            key = f"{traj}/{scenario}" + (f"/{plant.stem}-plant" if plant else "")
            out["settings"][key] = {c: {k: float(s.loc[c, k]) for k in ("mean_error", "mean_error_ci_low",
                                                                         "mean_error_ci_high", "mean_thrust")}
                                    for c in controllers}
            cells = [f"{1e3 * r['mean_error']:.1f} [{1e3 * r['mean_error_ci_low']:.1f}, "
                     f"{1e3 * r['mean_error_ci_high']:.1f}] / {r['mean_thrust']:.2f}" for r in out["settings"][key].values()]
            print(f"| {key} | " + " | ".join(cells) + " |", flush=True)
    out["wall_s"] = time.time() - t0
    path = ROOT / "benchmarks" / "results" / "hybrid_gate.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {path} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
