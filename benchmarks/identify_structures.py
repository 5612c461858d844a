"""Do identification's intervals cover the truth, and does its poor-fit warning fire on wrong structures only?

A table of plants with known truth, each identified from a multilevel excitation log under calm water
(with measurement noise) and under `paper`, with the right structure (the default: the actuator
identified) and with a wrong one (the actuator assumed ideal, or linear drag forced on a boat with
quadratic drag). Per run: the share of m11..d33 whose 95 % interval holds the truth, and whether the
poor-fit warning fired. Prints a table and writes JSON:

    python benchmarks/identify_structures.py [--seeds 2] [--first-seed 500] [--duration 300]
                                             [--json benchmarks/results/identify_structures.json]

Seeds ``first-seed .. first-seed + seeds - 1``: 500-503 were the ones looked at while choosing the
identification's rules (the structure spread's 5 %, the actuator's adequacy check); 504 on report.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from asvctl.controllers import make_controller
from asvctl.errors import IdentificationError
from asvctl.identify import identify
from asvctl.logs import to_field_log, write_log
from asvctl.loop import run_tracking
from asvctl.model import VesselParams, load_vessel
from asvctl.trajectories import make_trajectory

ROOT = Path(__file__).resolve().parents[1]
PLANTS = {
    "roboat": VesselParams(),
    "laggy": load_vessel(ROOT / "examples" / "plants" / "laggy.json"),
    "sluggish": load_vessel(ROOT / "examples" / "plants" / "sluggish.json"),
    "quadratic": VesselParams(dq11=8.0, dq22=20.0, dq33=0.45),
}
#: (plant, identify options, is the structure right?)
CASES = [("roboat", {}, True), ("laggy", {}, True), ("sluggish", {}, True), ("quadratic", {}, True),
         ("laggy", {"actuator": False, "max_delay": 0}, False), ("sluggish", {"actuator": False, "max_delay": 0}, False),
         ("quadratic", {"model": "linear"}, False)]


def run(seeds: int, duration: float, first_seed: int = 500) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in ("noise", "paper"):
            for plant_name, options, right in CASES:
                plant = PLANTS[plant_name]
                for seed in range(seeds):
                    log = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"),
                                       plant=plant, scenario=_scenario(scenario), seed=first_seed + seed,
                                       duration=duration)
                    field = to_field_log(log)
                    path = write_log(Path(tmp) / f"{plant_name}-{scenario}-{seed}.parquet", field.data, field.meta)
                    t0 = time.perf_counter()
                    row = {"plant": plant_name, "scenario": scenario, "seed": first_seed + seed, "options": options,
                           "right_structure": right}
                    try:
                        res = identify([path], **options)
                    except IdentificationError as exc:  # refused: as good as a warning, no intervals
                        row.update(coverage=float("nan"), covered=[], warned=True, refused=str(exc),
                                   worst_nrmse_after_noise=float("nan"), seconds=time.perf_counter() - t0)
                        rows.append(row)
                        print(f"{scenario:6s} {plant_name:10s} {str(options):45s} refused: {exc}", flush=True)
                        continue
                    covered = np.abs(res.theta - plant.theta) <= res.interval_factor * res.stderr
                    row.update(coverage=float(np.mean(covered)), covered=covered.tolist(),
                               warned=any(n.startswith("warning: poor held-out fit") for n in res.notes),
                               worst_nrmse_after_noise=max(res.nrmse_after_noise.values()),
                               seconds=time.perf_counter() - t0)
                    rows.append(row)
                    print(f"{scenario:6s} {plant_name:10s} {str(options):45s} coverage {rows[-1]['coverage']:.2f} "
                          f"warned {rows[-1]['warned']}  ({rows[-1]['seconds']:.1f} s)", flush=True)
    return rows


def _scenario(name: str):
    from asvctl.disturbances import Scenario, load_scenario

    if name == "noise":  # calm water, the paper's measurement noise
        return Scenario(name="noise", noise_std=load_scenario("paper").noise_std)
    return load_scenario(name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=500)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "identify_structures.json"))
    args = ap.parse_args()
    rows = run(args.seeds, args.duration, args.first_seed)
    right = [r for r in rows if r["right_structure"]]
    wrong = [r for r in rows if not r["right_structure"]]
    summary = {
        "coverage_right_structures": float(np.nanmean([r["coverage"] for r in right])),
        "coverage_wrong_structures": float(np.nanmean([r["coverage"] for r in wrong])),
        "warning_quiet_on_right": float(np.mean([not r["warned"] for r in right])),
        "warning_fires_on_wrong": float(np.mean([r["warned"] for r in wrong])),
        "separation": float(np.mean([r["warned"] != r["right_structure"] for r in rows])),
    }
    print("\n| scenario | plant | structure | coverage of M, D (95 %) | poor-fit warning |")
    print("| --- | --- | --- | --- | --- |")
    for scenario in ("noise", "paper"):
        for plant_name, options, ok in CASES:
            sel = [r for r in rows if r["scenario"] == scenario and r["plant"] == plant_name and r["options"] == options]
            what = "right" if ok else "wrong: " + ", ".join(f"{k}={v}" for k, v in options.items())
            refused = sum("refused" in r for r in sel)
            cov = [r["coverage"] for r in sel if "refused" not in r]
            print(f"| {scenario} | {plant_name} | {what} | {np.mean(cov) if cov else float('nan'):.2f} | "
                  f"{sum(r['warned'] for r in sel)}/{len(sel)}{f' ({refused} refused)' if refused else ''} |")
    print("\n" + "\n".join(f"{k}: {v:.3f}" for k, v in summary.items()))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"command": f"python benchmarks/identify_structures.py --seeds {args.seeds} "
                                                      f"--first-seed {args.first_seed} --duration {args.duration:g}",
                                           "summary": summary,
                                           "runs": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
