"""How often the default hybrid's share schedule opens under `paper`: the runs it opens in and for how long.

    python benchmarks/hybrid_schedule_open.py [--policy robust] [--wander LOW HIGH] [--bases 2000001:3 1:10 7:10]
        [--json hybrid_schedule_open.json]

The default ``hybrid`` (the blend of ``--policy`` on its default base, gated, its share scheduled on the wander of
the EKF's disturbance estimate from ``--wander`` LOW to HIGH [N]; by default the shipped bounds) runs the three
trajectories under `paper` behind the EKF, for each base seed ``BASE:REPEATS``. Every step's wander is recorded
(the product's own :class:`asvctl.controllers.hybrid.Wander`, as the blend reads it); a step is "open" when the
wander is above LOW, where the share starts to rise. The table gives, per base and trajectory, the runs in which
the schedule opened, the share of their steps it was open, and the largest wander. Under `paper` (a model that is
right) a well-placed LOW keeps it shut. Writes benchmarks/results/hybrid_schedule_open.json (or ``--json``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
import warnings

import numpy as np

from _results import write_result
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import (DEFAULT_BLEND_BASE, DEFAULT_BLEND_HIGH, DEFAULT_GATE, DEFAULT_SHARE,
                                       DEFAULT_WANDER)
from asvctl.errors import AsvctlError, AsvctlWarning
from asvctl.evaluate import compare
from hybrid_wander import Recorded  # the blend, recording the wander its schedule reads (the same filter, same input)

TRAJECTORIES = ("sinusoid", "c-curve", "line")


def _base_repeats(text: str) -> tuple[int, int]:
    base, _, repeats = text.partition(":")
    try:
        pair = int(base), int(repeats or 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a base seed is BASE:REPEATS, e.g. 1:10, got {text!r}") from None
    if pair[1] < 1:
        raise argparse.ArgumentTypeError(f"repeats must be >= 1, got {text!r}")
    return pair


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="robust")
    ap.add_argument("--wander", type=float, nargs=2, default=list(DEFAULT_WANDER), metavar=("LOW", "HIGH"))
    ap.add_argument("--bases", type=_base_repeats, nargs="+", default=[(2000001, 3), (1, 10), (7, 10)],
                    metavar="BASE:REPEATS")
    ap.add_argument("--json", default="hybrid_schedule_open.json",
                    help="the result file: a bare name lies in benchmarks/results, a path where it says")
    args = ap.parse_args()
    low, high = args.wander
    if not 0 <= low < high:
        ap.error(f"--wander needs 0 <= LOW < HIGH, got {low:g} {high:g}")
    try:
        make_controller("drl", policy=args.policy)
    except AsvctlError as exc:
        ap.error(f"--policy: {exc}")
    warnings.filterwarnings("ignore", category=AsvctlWarning)
    t0 = time.time()
    rows = {}
    print("| base | trajectory | runs open | steps open in those runs | largest wander [N] |")
    print("| --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for base, repeats in args.bases:
            for traj in TRAJECTORIES:
                Recorded.runs = []
                c = Recorded(args.policy, DEFAULT_BLEND_BASE, DEFAULT_SHARE, make_controller, gate=DEFAULT_GATE,
                             share_high=DEFAULT_BLEND_HIGH, wander=(low, high))
                c.name = "hybrid"
                compare([c], traj, scenario="paper", seed=base, estimator="ekf", repeats=repeats,
                        out_dir=f"{tmp}/{base}-{traj}", force=True)
                runs = [np.asarray(r)[:, 1] for r in Recorded.runs if r]  # (the checks' probe resets run no step)
                opened = [r for r in runs if (r > low).any()]
                frac = float(np.mean([np.mean(r > low) for r in opened])) if opened else 0.0
                largest = float(max(r.max() for r in runs))
                rows[f"{base}/{traj}"] = {"base": base, "trajectory": traj, "runs": len(runs),
                                          "runs_open": len(opened), "open_fraction": frac, "max_wander": largest}
                print(f"| {base} | {traj} | {len(opened)} of {len(runs)} | {100 * frac:.0f} % | {largest:.3f} |",
                      flush=True)
    out = {"command": shlex.join(["python", "benchmarks/hybrid_schedule_open.py", *sys.argv[1:]]),
           "policy": args.policy, "wander": [low, high], "base": DEFAULT_BLEND_BASE, "rows": rows,
           "wall_s": time.time() - t0}
    write_result(args.json, out)


if __name__ == "__main__":
    main()
