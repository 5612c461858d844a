"""How far the EKF's disturbance estimate wanders in each setting: what the default hybrid's share schedule reads.

    python benchmarks/hybrid_wander.py [--policy robust] [--share 0.04 0.3] [--repeats 3] [--seed 2000001]
        [--base SPEC] [--json hybrid_wander.json]

The blend (``hybrid`` with a plain policy, the gate on, no schedule: its share fixed at each ``--share``) on
``--base`` (by default the hybrid's own, ``nmpc-offset-free:config=hybrid-base``) runs behind the EKF in the
settings of benchmarks/robust_front.py (the three trajectories under `paper`, the sinusoid in calm water, on the
0.4 s thrust-lag plant and on the river plant), on the selection seed (the tune's 2000001; no reporting seed).
Every step the wander of the estimate (:class:`asvctl.controllers.hybrid.Wander`, the product's own) is recorded;
the table gives its 5th, 50th and 95th percentiles and its largest value after the first 15 s, and the largest in
the first 15 s. A schedule that starts above the largest `paper` value and below the smallest lag and river values
tells them apart. Writes benchmarks/results/hybrid_wander.json (or ``--json``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from _results import write_result
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import DEFAULT_BLEND_BASE, BlendController, Wander
from asvctl.errors import AsvctlError, AsvctlWarning
from asvctl.evaluate import compare
from robust_front import SETTINGS

SETTLED_S = 15.0


class Recorded(BlendController):
    """The blend, recording the wander of the disturbance estimate it is given at every step."""

    runs: list = []

    def reset(self, ctx):
        super().reset(ctx)
        self._watch = Wander(ctx.dt)
        Recorded.runs.append([])

    def act(self, t, q):
        Recorded.runs[-1].append((t, self._watch.update(self.ctx.disturbance())))
        return super().act(t, q)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="robust")
    ap.add_argument("--share", type=float, nargs="+", default=[0.04, 0.3])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base", default=DEFAULT_BLEND_BASE, help="the blend's NMPC (default: the hybrid's default base)")
    ap.add_argument("--seed", type=int, default=2000001)
    ap.add_argument("--json", default="hybrid_wander.json",
                    help="the result file: a bare name lies in benchmarks/results, a path where it says")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    if any(not 0 <= w <= 1 for w in args.share):
        ap.error(f"--share values must be in [0, 1], got {args.share}")
    for option, check in (("--base", lambda: make_controller(args.base)),
                          ("--policy", lambda: make_controller("drl", policy=args.policy))):
        try:  # a bad name in one line, before any output
            check()
        except AsvctlError as exc:
            ap.error(f"{option}: {exc}")
    warnings.filterwarnings("ignore", category=AsvctlWarning)
    t0 = time.time()
    rows = {}
    print("| setting | share | error [mm] | wander p5 / p50 / p95 / max [N] | max in the first 15 s [N] |")
    print("| --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for traj, scenario, plant, key in SETTINGS:
            for w in args.share:
                Recorded.runs = []
                c = Recorded(args.policy, args.base, w, make_controller, gate=0.1)
                c.name = f"blend w={w:g}"
                res = compare([c], traj, scenario=scenario, plant=plant, seed=args.seed, estimator="ekf",
                              repeats=1 if key == "calm" else args.repeats, out_dir=Path(tmp) / f"{key}-{w}",
                              force=True)
                runs = [np.array(r) for r in Recorded.runs if r]  # (the checks' probe resets run no step)
                late = np.concatenate([r[r[:, 0] > SETTLED_S, 1] for r in runs])
                early = max(float(r[r[:, 0] <= SETTLED_S, 1].max()) for r in runs)
                q = [float(np.percentile(late, p)) for p in (5, 50, 95)] + [float(late.max())]
                err = float(res.summary.iloc[0]["mean_error"])
                rows[f"{key}/{w:g}"] = {"setting": key, "share": w, "mean_error": err, "p5": q[0], "p50": q[1],
                                        "p95": q[2], "max": q[3], "early_max": early}
                print(f"| {key} | {w:g} | {1e3 * err:.1f} | {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} / {q[3]:.2f} | "
                      f"{early:.2f} |", flush=True)
    out = {"command": shlex.join(["python", "benchmarks/hybrid_wander.py", *sys.argv[1:]]), "seed": args.seed,
           "repeats": args.repeats, "policy": args.policy, "base": args.base, "rows": rows, "wall_s": time.time() - t0}
    write_result(args.json, out)


if __name__ == "__main__":
    main()
