"""Search the blend's settings against all of the hybrid issue's targets at once, on selection seeds only.

    python benchmarks/hybrid_search.py [--trials 60] [--seed 2000001] [--policies default robust] [--json NAME]

A trial is a blend (``hybrid`` with a plain policy) on the tuned offset-free NMPC with some of its weights
changed: the policy (``--policies``), its share ``blend``, the gate, and the base's ``r_l1``, ``q_pos`` and
``r_rate``. ``--policies none``: the same search for the NMPC alone (with ``allocation=least``, as the blend
reallocates), the same budget: does the MPC need the policy to meet the targets? Every trial runs, behind
the EKF, on the selection seed (the tune's 2000001; 3 repeats; no reporting seed): the three trajectories
under `paper`, the sinusoid in calm water, on the 0.4 s thrust-lag plant under `paper` and on the river
plant under `river` (the settings of benchmarks/robust_front.py). Its score is the issue's done-when as one
number, the largest of

* the mean `paper` error over 0.95 times the tuned NMPC's (a 5 % margin, what an interval excluding 0 needs
  on the reporting seeds),
* the mean `paper` thrust over the tuned NMPC's,
* the calm-water error over 1.5 times the tuned NMPC's,
* the lag and river plants' errors over 1.1 times the best NMPC's there (``--lag-best``, ``--river-best``:
  by default the best of the NMPC grid of benchmarks/results/robust_front.json on the same seed),

so a score below 1 meets every target on these seeds. Optuna's TPE sampler, seeded. Writes
benchmarks/results/hybrid_search.json (or ``--json``): every trial, the best, and the command.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from _results import write_result
from robust_front import NOMINAL, SETTINGS, TUNED  # the same settings as the fronts
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import BlendController
from asvctl.errors import AsvctlError, AsvctlWarning
from asvctl.evaluate import compare

ROOT = Path(__file__).resolve().parents[1]


def figures(controller, seed: int, repeats: int, tmp: Path) -> dict:
    """Mean error and thrust of ``controller`` in every setting (the calm run once: it has no randomness)."""
    out = {}
    for traj, scenario, plant, key in SETTINGS:
        res = compare([controller], traj, scenario=scenario, plant=plant, seed=seed, estimator="ekf",
                      repeats=1 if key == "calm" else repeats, out_dir=tmp / key, force=True)
        row = res.summary.iloc[0]
        out[key] = (float(row["mean_error"]), float(row["mean_thrust"]))
    return out


def score(f: dict, ref: dict, lag_best: float, river_best: float) -> dict:
    error = np.mean([f[t][0] / ref[t][0] for t in NOMINAL])
    thrust = np.mean([f[t][1] / ref[t][1] for t in NOMINAL])
    parts = {"error": error / 0.95, "thrust": thrust, "calm": f["calm"][0] / (1.5 * ref["calm"][0]),
             "lag": f["lag"][0] / (1.1 * lag_best), "river": f["river"][0] / (1.1 * river_best)}
    return {"score": float(max(parts.values())), "parts": {k: float(v) for k, v in parts.items()},
            "error_ratio": float(error), "thrust_ratio": float(thrust)}


def main() -> None:
    import optuna

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=2000001)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--policies", nargs="+", default=["default", "robust"])
    ap.add_argument("--lag-best", type=float, default=None)
    ap.add_argument("--river-best", type=float, default=None)
    ap.add_argument("--json", default="hybrid_search.json",
                    help="the result file: a bare name lies in benchmarks/results (the default overwrites the "
                         "committed one), a path where it says")
    args = ap.parse_args()
    for policy in args.policies:  # a bad name before any run, in one line
        if policy != "none":
            try:
                make_controller("drl", policy=policy)
            except AsvctlError as exc:
                ap.error(f"--policies {policy}: {exc}")
    warnings.filterwarnings("once", category=AsvctlWarning)  # a policy's estimator note once, not per run
    if args.lag_best is None or args.river_best is None:
        grid = json.loads((ROOT / "benchmarks" / "results" / "robust_front.json").read_text())["points"]
        nmpcs = [p for k, p in grid.items() if k.startswith("nmpc ") or k == "reference"]
        args.lag_best = args.lag_best or min(p["lag_error"] for p in nmpcs)
        args.river_best = args.river_best or min(p["river_error"] for p in nmpcs)
    t0 = time.time()
    trials = []
    with tempfile.TemporaryDirectory() as tmp:
        ref = figures(make_controller(TUNED), args.seed, args.repeats, Path(tmp) / "reference")
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=args.seed % 2 ** 32))

        def objective(trial) -> float:
            policy = trial.suggest_categorical("policy", args.policies)
            if policy != "none":
                share = trial.suggest_float("blend", 0.03, 0.35)
                gate = trial.suggest_categorical("gate", [0.0, 0.1])
            r_l1 = trial.suggest_float("r_l1", 0.15, 0.7)
            q_pos = trial.suggest_float("q_pos", 50.0, 200.0, log=True)
            r_rate = trial.suggest_float("r_rate", 0.05, 0.6, log=True)
            base = f"{TUNED},r_l1={r_l1:.4g},q_pos={q_pos:.4g},r_rate={r_rate:.4g}"
            if policy == "none":  # the NMPC alone, sending the least total thrust as the blend does
                c = make_controller(f"{base},allocation=least")
            else:
                c = BlendController(policy, base, share, make_controller, gate=gate)
            c.name = "hybrid" if policy != "none" else "nmpc"
            f = figures(c, args.seed, args.repeats, Path(tmp) / f"trial-{trial.number}")
            s = score(f, ref, args.lag_best, args.river_best)
            trials.append({"number": trial.number, "params": trial.params, "base": base, **s, "figures": f})
            print(f"trial {trial.number:3d}  score {s['score']:.3f}  " + "  ".join(
                f"{k} {v:.3f}" for k, v in s["parts"].items()) + f"  {trial.params}", flush=True)
            return s["score"]

        study.optimize(objective, n_trials=args.trials)
    best = min(trials, key=lambda t: t["score"])
    out = {"command": shlex.join(["python", "benchmarks/hybrid_search.py", *sys.argv[1:]]), "seed": args.seed,
           "repeats": args.repeats, "estimator": "ekf", "reference": TUNED, "reference_figures": ref,
           "lag_best": args.lag_best, "river_best": args.river_best, "trials": trials, "best": best,
           "wall_s": time.time() - t0}
    print(f"\nbest: trial {best['number']} score {best['score']:.3f} {best['params']}")
    write_result(args.json, out)


if __name__ == "__main__":
    main()
