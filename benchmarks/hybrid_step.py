"""What one step of the default hybrid costs, against its two parts alone (the issue's real-time budget).

    python benchmarks/hybrid_step.py [--runs 3] [--duration 60] [--json hybrid_step.json]

`hybrid` (the defaults), its base `nmpc-offset-free:config=hybrid-base` and its policy `drl:policy=robust`
each track the sinusoid under `paper` behind the EKF, the arms alternating, ``--runs`` times each. Every
run's log holds each step's feedback time (measurement to thrust: the controller's ``act``) and its whole
step (with the NMPC's preparation of the next step). The table gives the median over the runs of each run's
median and 99th percentile [ms], and the budget: the base's plus the policy's medians. One more run of
`hybrid` times its parts inside its step (each wrapped in a timer here, so the sum runs above the plain step):
the base's and the policy's steps, the base told the thrust sent, the reallocation, the wander and the gate
[µs a step]. Writes benchmarks/results/hybrid_step.json (or ``--json``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings

import numpy as np

from _results import write_result
from asvctl.controllers import make_controller
from asvctl.errors import AsvctlWarning
from asvctl.loop import run_tracking
from asvctl.trajectories import make_trajectory

ARMS = ("hybrid", "nmpc-offset-free:config=hybrid-base", "drl:policy=robust")


def parts(duration: float) -> dict:
    """The mean time [µs a step] of each part of one `hybrid` run's steps, each part timed where it is called."""
    from asvctl.controllers import hybrid as h

    spent: dict = {}

    def timed(key, fn):
        def run(*args):
            tic = time.perf_counter()
            out = fn(*args)
            spent[key] = spent.get(key, 0.0) + time.perf_counter() - tic
            return out
        return run

    c = make_controller("hybrid")
    reset = c.reset

    def timed_reset(ctx):
        reset(ctx)
        c.base.act, c.policy.act = timed("base step", c.base.act), timed("policy step", c.policy.act)
        c.base.applied = timed("base told the thrust", c.base.applied)
        if c._wander is not None:
            c._wander.update = timed("wander", c._wander.update)

    c.reset = timed_reset
    saved = h.least_thrust, h._gate_factor
    h.least_thrust, h._gate_factor = timed("reallocation", h.least_thrust), timed("gate", h._gate_factor)
    try:
        log = run_tracking(c, make_trajectory("sinusoid"), scenario="paper", seed=0, duration=duration,
                           estimator="ekf")
    finally:
        h.least_thrust, h._gate_factor = saved
    return {k: 1e6 * v / len(log.data) for k, v in spent.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--json", default="hybrid_step.json",
                    help="the result file: a bare name lies in benchmarks/results, a path where it says")
    args = ap.parse_args()
    if args.runs < 1 or not 1 <= args.duration <= 600:
        ap.error(f"--runs must be >= 1 and --duration in [1, 600] s, got {args.runs} and {args.duration:g}")
    warnings.filterwarnings("ignore", category=AsvctlWarning)
    import torch

    torch.set_num_threads(1)
    traj = make_trajectory("sinusoid")
    times: dict = {a: {"feedback": [], "feedback_p99": [], "step": [], "step_p99": []} for a in ARMS}
    t0 = time.time()
    for r in range(args.runs):
        for arm in ARMS:  # alternating, so a slow spell of the machine falls on every arm
            log = run_tracking(make_controller(arm), traj, scenario="paper", seed=r, duration=args.duration,
                               estimator="ekf")
            fb, st = (1e3 * log.data[c].to_numpy() for c in ("feedback_time_s", "compute_time_s"))
            for key, x in (("feedback", fb), ("step", st)):
                times[arm][key].append(float(np.median(x)))
                times[arm][f"{key}_p99"].append(float(np.percentile(x, 99)))
    rows = {a: {k: float(np.median(v)) for k, v in t.items()} for a, t in times.items()}
    budget = {k: rows[ARMS[1]][k] + rows[ARMS[2]][k] for k in ("feedback", "step")}
    print("| controller | feedback median [ms] | feedback p99 | whole step median | whole step p99 |")
    print("| --- | --- | --- | --- | --- |")
    for a, r in rows.items():
        print(f"| {a} | {r['feedback']:.3f} | {r['feedback_p99']:.3f} | {r['step']:.3f} | {r['step_p99']:.3f} |")
    print(f"| base + policy (the budget) | {budget['feedback']:.3f} | | {budget['step']:.3f} | |")
    inside = parts(args.duration)
    print("\n| part of the hybrid's step | µs a step |\n| --- | --- |")
    for k, v in inside.items():
        print(f"| {k} | {v:.1f} |")
    out = {"command": shlex.join(["python", "benchmarks/hybrid_step.py", *sys.argv[1:]]), "runs": args.runs,
           "duration_s": args.duration, "rows": rows, "runs_raw": times, "budget": budget, "parts_us": inside,
           "hybrid_over_budget": {k: rows["hybrid"][k] / budget[k] for k in budget}, "wall_s": time.time() - t0}
    write_result(args.json, out)


if __name__ == "__main__":
    main()
