"""Pick the blend's share and its base's thrust weight on selection seeds (numbers for docs/hybrid.md).

    python benchmarks/hybrid_blend_select.py [--r-l1 0.176 0.25 0.3 0.35 0.4 0.5] [--share 0 0.075 0.1 ...]
        [--base SPEC] [--reference SPEC] [--extra SPEC ...] [--json NAME]

The blend (``hybrid`` with a plain policy: ``least_thrust((1 - w) f_nmpc + w f_drl)``) with the shipped
``drl`` policy, on the tuned offset-free NMPC with its L1 thrust weight ``r_l1`` set to each value, for each
share ``w``: the three trajectories under `paper`, 3 repeats from the selection seed 2000001 (the tune's; no
reporting seed), every controller behind the EKF. Each point is scored against the tuned NMPC on the same
draws: its error and thrust ratios and their max (the tune's ``balanced`` criterion). The rule the defaults
follow: the lowest balanced score (it beats the tuned NMPC on both by the widest margin). ``--base``: the NMPC
the blend's base starts from (default the tuned preset), ``--reference``: the controller the ratios are to
(default the base), ``--extra``: controllers scored beside the blends (e.g. NMPCs alone with other weights: the
MPC's own front). Writes benchmarks/results/hybrid_blend_select.json (or ``--json``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _results import write_result
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import BlendController
from asvctl.evaluate import compare

ROOT = Path(__file__).resolve().parents[1]
TUNED = "nmpc-offset-free:config=tuned"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--r-l1", type=float, nargs="+", default=[0.176, 0.25, 0.3, 0.35, 0.4, 0.5])
    ap.add_argument("--share", type=float, nargs="+", default=[0.0, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2000001)
    ap.add_argument("--base", default=TUNED)
    ap.add_argument("--reference", default=None)
    ap.add_argument("--extra", nargs="*", default=[])
    ap.add_argument("--json", default="hybrid_blend_select.json")
    args = ap.parse_args()
    reference = args.reference or args.base
    t0 = time.time()
    figures: dict[str, list] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for traj in ("sinusoid", "c-curve", "line"):
            arms = [make_controller(reference)]
            arms[0].name = "reference"
            for l1 in args.r_l1:
                for w in args.share:
                    c = BlendController("default", f"{args.base},r_l1={l1}", w, make_controller)
                    c.name = f"r_l1={l1:g} share={w:g}"
                    arms.append(c)
            for spec in args.extra:
                c = make_controller(spec)
                c.name = spec
                arms.append(c)
            res = compare(arms, traj, scenario="paper", repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / traj, estimator="ekf")
            for _, row in res.summary.iterrows():
                figures.setdefault(row["controller"], []).append((row["mean_error"], row["mean_thrust"]))
    ref = np.mean(figures["reference"], axis=0)
    points = {}
    for label, rows in figures.items():
        error, thrust = np.mean(rows, axis=0)
        points[label] = {"mean_error": float(error), "mean_thrust": float(thrust), "error_ratio": float(error / ref[0]),
                         "thrust_ratio": float(thrust / ref[1]), "score": float(max(error / ref[0], thrust / ref[1]))}
    best = min((k for k in points if k != "reference"), key=lambda k: points[k]["score"])
    out = {"command": shlex.join(["python", "benchmarks/hybrid_blend_select.py", *sys.argv[1:]]),
           "seed": args.seed, "repeats": args.repeats, "estimator": "ekf", "policy": "default", "base": args.base,
           "reference": reference, "points": points, "best": best, "wall_s": time.time() - t0}
    print("| setting | mean error [mm] | mean thrust [N] | error ratio | thrust ratio | score |")
    print("| --- | --- | --- | --- | --- | --- |")
    for k, r in points.items():
        mark = " **(best)**" if k == best else ""
        print(f"| {k}{mark} | {1e3 * r['mean_error']:.2f} | {r['mean_thrust']:.3f} | {r['error_ratio']:.3f} | "
              f"{r['thrust_ratio']:.3f} | {r['score']:.3f} |")
    write_result(args.json, out)


if __name__ == "__main__":
    main()
