"""The paper's simulation table reproduced by asvctl (numbers for docs/results.md).

    python benchmarks/paper_table.py [--repeats 3] [--seed 1]

* ablation: the shipped full-reward `paper` policy (raw measurements, paper weights) vs the simple-reward policy, default sinusoid, `paper`;
* DRL vs NMPC (and nmpc-offset-free, pid) under `paper` on sinusoid, c-curve and line.

Every row of one trajectory faces the same disturbance and noise draws (common
random numbers: the same base seed gives the same repeat seeds). Writes
benchmarks/results/paper_table.json and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from asvctl.controllers.policy import default_policy_path
from asvctl.evaluate import compare

DATA = Path(default_policy_path()).parent
SIMPLE = DATA / "simple-policy.pt"
PAPER = DATA / "paper-policy.pt"  # the full-reward policy of the paper table (the default until the energy round)


def _agg(res, name):
    row = res.summary.set_index("controller").loc[name]
    return {k: float(row[k]) for k in ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    out: dict = {"repeats": args.repeats, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:
        full = compare(["drl"], "sinusoid", repeats=args.repeats, seed=args.seed, policy=PAPER,
                       out_dir=Path(tmp) / "full")
        simple = compare(["drl"], "sinusoid", repeats=args.repeats, seed=args.seed, policy=SIMPLE,
                         out_dir=Path(tmp) / "simple")
        out["ablation"] = {"full": _agg(full, "drl"), "simple": _agg(simple, "drl"),
                           "full_runs": full.runs.to_dict("records"), "simple_runs": simple.runs.to_dict("records")}
        out["controllers"] = {}
        for traj in ("sinusoid", "c-curve", "line"):
            res = compare(["drl", "nmpc", "nmpc-offset-free", "pid"], traj, repeats=args.repeats, seed=args.seed,
                          policy=PAPER, out_dir=Path(tmp) / traj)
            out["controllers"][traj] = {c: _agg(res, c) for c in ("drl", "nmpc", "nmpc-offset-free", "pid")}
    a = out["ablation"]
    print("| policy | mean error [m] | RMSE [m] | E_ave [N] |\n|---|---|---|---|")
    for k in ("full", "simple"):
        print(f"| {k} | {a[k]['mean_error']:.4f} | {a[k]['rmse']:.4f} | {a[k]['e_ave']:.3f} |")
    print(f"full vs simple: error {100 * (1 - a['full']['mean_error'] / a['simple']['mean_error']):.1f}% lower, "
          f"E_ave {100 * (1 - a['full']['e_ave'] / a['simple']['e_ave']):.1f}% lower")
    print("\n| trajectory | controller | mean error [m] | RMSE [m] | heading RMSE [rad] | E_ave [N] | compute median [ms] |")
    print("|---|---|---|---|---|---|---|")
    for traj, rows in out["controllers"].items():
        for c, m in rows.items():
            print(f"| {traj} | {c} | {m['mean_error']:.4f} | {m['rmse']:.4f} | {m['heading_rmse']:.4f} | "
                  f"{m['e_ave']:.3f} | {1e3 * m['compute_median_s']:.3f} |")
    path = Path(__file__).parent / "results" / "paper_table.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
