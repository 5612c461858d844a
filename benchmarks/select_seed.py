"""Pick the training seed to ship on validation repeats that neither training nor the target table uses.

    python benchmarks/select_seed.py SWEEP_DIR [--seed 100] [--estimator ekf] [--out sweeps/NAME-validation]

Runs `asvctl compare drl nmpc --policy SWEEP_DIR --trajectory sinusoid c-curve line --seed 100
--estimator ekf` (base seed 100: repeat seeds apart from the training's held-out seeds 9001-9003 and
from the target table's base seed 1), scores every policy on each trajectory by
`max(error / error_nmpc, E_ave / E_ave_nmpc)` and prints the worst score per policy; the lowest
worst score wins (below 1: better than the NMPC on both figures on every trajectory). Writes
the table as JSON beside the compare folders (`selection.json`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from asvctl.evaluate import compare_many
from asvctl.rl.train import margin_score

TRAJECTORIES = ("sinusoid", "c-curve", "line")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--estimator", default="ekf")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or args.sweep.with_name(args.sweep.name + "-validation")
    res = compare_many(["drl", "nmpc"], list(TRAJECTORIES), policy=[str(args.sweep)], seed=args.seed, repeats=3,
                       estimator=args.estimator, out_dir=out, force=True)
    table: dict[str, dict] = {}
    for traj, r in res.results.items():
        s = r.summary.set_index("controller")
        base = s.loc["nmpc"]
        for name, row in s.iterrows():
            if name == "nmpc" or row["repeat"] == "pooled":
                continue
            score = margin_score(row["mean_error"], row["e_ave"], base["mean_error"], base["e_ave"])
            table.setdefault(name, {})[traj] = {"mean_error": float(row["mean_error"]), "e_ave": float(row["e_ave"]),
                                                "score": float(score)}
    worst = {name: max(v["score"] for v in rows.values()) for name, rows in table.items()}
    pick = min(worst, key=worst.get)
    print("| policy | " + " | ".join(f"{t}: error [m] / E_ave [N] (score)" for t in TRAJECTORIES) + " | worst |")
    print("|---|" + "---|" * (len(TRAJECTORIES) + 1))
    for name, rows in table.items():
        cells = [f"{rows[t]['mean_error']:.4f} / {rows[t]['e_ave']:.3f} ({rows[t]['score']:.3f})" for t in TRAJECTORIES]
        print(f"| {name} | " + " | ".join(cells) + f" | {worst[name]:.3f} |")
    print(f"pick: {pick} (worst score {worst[pick]:.3f})")
    (out / "selection.json").write_text(json.dumps({"seed": args.seed, "estimator": args.estimator, "table": table,
                                                    "worst": worst, "pick": pick}, indent=2) + "\n")


if __name__ == "__main__":
    main()
