"""Markdown tables of a sweep folder's summary and differences (what docs/results.md quotes).

    python benchmarks/sweep_table.py sweeps/ablation
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd


def main(folder: str) -> None:
    folder = Path(folder)
    s = pd.read_csv(folder / "summary.csv")
    pooled = set(s.group[s.repeat == "pooled"])
    shown = s[(s.repeat == "pooled") | ~s.group.isin(pooled)]
    print("| trajectory | controller | seeds | mean error [m] (95 % CI) | E_ave [N] (95 % CI) |")
    print("| --- | --- | --- | --- | --- |")
    for r in shown.itertuples():
        print(f"| {r.evaluation} | {r.controller} | {int(r.members)} | {r.mean_error:.4f} "
              f"[{r.mean_error_ci_low:.4f}, {r.mean_error_ci_high:.4f}] | {r.e_ave:.3f} "
              f"[{r.e_ave_ci_low:.3f}, {r.e_ave_ci_high:.3f}] |")
    print()
    d = pd.read_csv(folder / "differences.csv")
    print("| trajectory | difference | metric | mean (95 % CI) | excludes 0 |")
    print("| --- | --- | --- | --- | --- |")
    for r in d.itertuples():
        unit = "m" if r.metric == "mean_error" else "N"
        print(f"| {r.evaluation} | {r.controller} - {r.minus} | {r.metric} | {r.mean_difference:+.4f} "
              f"[{r.ci_low:+.4f}, {r.ci_high:+.4f}] {unit} | {'yes' if r.excludes_zero else 'no'} |")
    runs = pd.read_csv(folder / "runs.csv")
    print()
    print("| run | state | episodes | steps | wall [s] | best held-out error [m] |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in runs.itertuples():
        print(f"| {r.run_id} | {r.state} | {r.episodes} | {r.steps} | {r.wall_s:.0f} | {r.best_eval_error:.4f} |")


if __name__ == "__main__":
    main(sys.argv[1])
