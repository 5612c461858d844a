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
  on the reporting seeds; ``--error-target``),
* the mean `paper` thrust over the tuned NMPC's (``--thrust-target`` times it: 0.99 leaves a 1 % margin),
* the calm-water error over 1.5 times the tuned NMPC's,
* the lag and river plants' errors over 1.1 times the best NMPC's there (``--lag-best``, ``--river-best``:
  by default the best of the NMPC grid of benchmarks/results/robust_front.json on the same seed),

so a score below 1 meets every target on these seeds. Optuna's TPE sampler, seeded. Writes
benchmarks/results/hybrid_search.json (or ``--json``): every trial, the best, and the command.

``--pool POLICY ...`` scores each trial over several training seeds of one recipe (their mean figures; the policy
is then not searched), ``--workers 2`` running them in parallel processes (the search stays sequential and seeded).
``--schedule`` adds the share's schedule on the disturbance estimate's wander (``blend_high``, ``wander_low``,
``wander_high``) to the space, ``wander_low`` from ``--wander-low-min``. ``--worst-trajectory`` takes the worst of
the three trajectories' error and thrust ratios instead of their means, and the lag and river references from the
best of the NMPC grid and the pooled policies alone (``drl``, behind the estimator each was trained behind) on the
same seed.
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


def _pooled_figures(job) -> dict:
    """One pooled policy's :func:`figures` in a worker process: ``job`` = (policy, base, share, gate, schedule,
    seed, repeats, folder); ``share`` None: the policy alone (``drl``), as it was trained (its own estimator)."""
    import torch

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", category=AsvctlWarning)
    policy, base, share, gate, schedule, seed, repeats, folder = job
    if share is None:
        c = make_controller("drl", policy=policy)
        c.name = "drl"
        return figures(c, seed, repeats, Path(folder), estimator=c.meta.get("estimator") or "none")
    c = BlendController(policy, base, share, make_controller, gate=gate, **schedule)
    c.name = "hybrid"
    return figures(c, seed, repeats, Path(folder))


def pool_mean(figs: list[dict]) -> dict:
    """The mean of several policies' figures, setting by setting."""
    return {k: tuple(float(np.mean([f[k][i] for f in figs])) for i in range(2)) for k in figs[0]}


def figures(controller, seed: int, repeats: int, tmp: Path, estimator: str = "ekf") -> dict:
    """Mean error and thrust of ``controller`` in every setting (the calm run once: it has no randomness)."""
    out = {}
    for traj, scenario, plant, key in SETTINGS:
        res = compare([controller], traj, scenario=scenario, plant=plant, seed=seed, estimator=estimator,
                      repeats=1 if key == "calm" else repeats, out_dir=tmp / key, force=True)
        row = res.summary.iloc[0]
        out[key] = (float(row["mean_error"]), float(row["mean_thrust"]))
    return out


def score(f: dict, ref: dict, lag_best: float, river_best: float, worst: bool = False,
          thrust_target: float = 1.0, error_target: float = 0.95) -> dict:
    combine = np.max if worst else np.mean
    error = combine([f[t][0] / ref[t][0] for t in NOMINAL])
    thrust = combine([f[t][1] / ref[t][1] for t in NOMINAL])
    parts = {"error": error / error_target, "thrust": thrust / thrust_target,
             "calm": f["calm"][0] / (1.5 * ref["calm"][0]), "lag": f["lag"][0] / (1.1 * lag_best),
             "river": f["river"][0] / (1.1 * river_best)}
    return {"score": float(max(parts.values())), "parts": {k: float(v) for k, v in parts.items()},
            "error_ratio": float(error), "thrust_ratio": float(thrust)}


def main() -> None:
    import optuna

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=2000001)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--policies", nargs="+", default=["default", "robust"])
    ap.add_argument("--pool", nargs="+", default=None, help="policy files scored together (training seeds)")
    ap.add_argument("--workers", type=int, default=1, help="processes for the pooled policies")
    ap.add_argument("--schedule", action="store_true", help="search the share's schedule on the wander too")
    ap.add_argument("--worst-trajectory", action="store_true",
                    help="score the worst trajectory, not the mean; lag/river against the policies alone too")
    ap.add_argument("--enqueue", type=json.loads, nargs="+", default=[], metavar="JSON",
                    help="the first trials' parameters, e.g. the last search's best (then TPE as usual; with "
                         "--trials their number, just these points)")
    ap.add_argument("--policy-input", default="trained", choices=["trained", "estimate", "measurement"],
                    help="what the blend's policy sees (hybrid's policy_input; the results from before it existed "
                         "were run with estimate)")
    ap.add_argument("--thrust-target", type=float, default=1.0,
                    help="the `paper` thrust ratio to the tuned NMPC a trial must stay under (0.99: a 1 %% margin)")
    ap.add_argument("--error-target", type=float, default=0.95,
                    help="the `paper` error ratio to the tuned NMPC a trial must stay under (0.95: a 5 %% margin)")
    ap.add_argument("--wander-low-min", type=float, default=0.5,
                    help="the least wander_low searched [N] (with --schedule; e.g. the largest `paper` wander that "
                         "benchmarks/hybrid_wander.py measured over many selection draws)")
    ap.add_argument("--lag-best", type=float, default=None)
    ap.add_argument("--river-best", type=float, default=None)
    ap.add_argument("--json", default="hybrid_search.json",
                    help="the result file: a bare name lies in benchmarks/results (the default overwrites the "
                         "committed one), a path where it says")
    args = ap.parse_args()
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.trials < 1 or args.repeats < 1:
        ap.error(f"--trials and --repeats must be >= 1, got {args.trials} and {args.repeats}")
    if not 0 <= args.wander_low_min < 10:  # NaN fails too
        ap.error(f"--wander-low-min must be a wander in [0, 10) N, got {args.wander_low_min:g}")
    for params in args.enqueue:
        if not isinstance(params, dict):
            ap.error(f"--enqueue takes JSON objects of a trial's parameters, got {json.dumps(params)}")
        if args.schedule and params.get("wander_low", args.wander_low_min) < args.wander_low_min:
            ap.error(f"--enqueue wander_low {params['wander_low']:g} is below --wander-low-min "
                     f"{args.wander_low_min:g}; lower the floor or the trial's wander_low")
    if not (0 < args.error_target <= 2 and 0 < args.thrust_target <= 2):
        ap.error(f"--error-target and --thrust-target must be in (0, 2], got {args.error_target:g} and "
                 f"{args.thrust_target:g}")
    for policy in args.pool or args.policies:  # a bad name before any run, in one line
        if policy != "none":
            try:
                make_controller("drl", policy=policy)
            except AsvctlError as exc:
                ap.error(f"--{'pool' if args.pool else 'policies'} {policy}: {exc}")
    warnings.filterwarnings("once", category=AsvctlWarning)  # a policy's estimator note once, not per run
    if args.lag_best is None or args.river_best is None:
        grid = json.loads((ROOT / "benchmarks" / "results" / "robust_front.json").read_text())["points"]
        nmpcs = [p for k, p in grid.items() if k.startswith("nmpc ") or k == "reference"]
        args.lag_best = args.lag_best or min(p["lag_error"] for p in nmpcs)
        args.river_best = args.river_best or min(p["river_error"] for p in nmpcs)
    t0 = time.time()
    trials = []
    pool = None
    if args.pool and args.workers > 1:
        import multiprocessing

        pool = multiprocessing.get_context("fork").Pool(args.workers)
    run_jobs = pool.map if pool else (lambda fn, jobs: [fn(j) for j in jobs])
    with tempfile.TemporaryDirectory() as tmp:
        ref = figures(make_controller(TUNED), args.seed, args.repeats, Path(tmp) / "reference")
        alone = None
        if args.pool and args.worst_trajectory:  # the pooled policies alone: the best controller there may be one
            alone = pool_mean(run_jobs(_pooled_figures, [(p, None, None, 0.0, {}, args.seed, args.repeats,
                                                          str(Path(tmp) / f"alone-{i}"))
                                                         for i, p in enumerate(args.pool)]))
            args.lag_best = min(args.lag_best, alone["lag"][0])
            args.river_best = min(args.river_best, alone["river"][0])
            print(f"the pooled policies alone: lag {1e3 * alone['lag'][0]:.1f} mm, river "
                  f"{1e3 * alone['river'][0]:.1f} mm", flush=True)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=args.seed % 2 ** 32))

        def objective(trial) -> float:
            policy = "pool" if args.pool else trial.suggest_categorical("policy", args.policies)
            schedule = {"policy_input": args.policy_input}
            if policy != "none":
                share = trial.suggest_float("blend", 0.02 if args.schedule else 0.03, 0.35)
                gate = trial.suggest_categorical("gate", [0.0, 0.1])
                if args.schedule:
                    low = trial.suggest_float("wander_low", args.wander_low_min, max(1.0, args.wander_low_min + 0.5))
                    schedule.update(share_high=trial.suggest_float("blend_high", 0.1, 1.0),
                                    wander=(low, low + trial.suggest_float("wander_span", 0.05, 1.0)))
            r_l1 = trial.suggest_float("r_l1", 0.15, 0.7)
            q_pos = trial.suggest_float("q_pos", 50.0, 200.0, log=True)
            r_rate = trial.suggest_float("r_rate", 0.05, 0.6, log=True)
            base = f"{TUNED},r_l1={r_l1:.4g},q_pos={q_pos:.4g},r_rate={r_rate:.4g}"
            folder = Path(tmp) / f"trial-{trial.number}"
            if policy == "pool":
                f = pool_mean(run_jobs(_pooled_figures, [(p, base, share, gate, schedule, args.seed, args.repeats,
                                                          str(folder / str(i))) for i, p in enumerate(args.pool)]))
            else:
                if policy == "none":  # the NMPC alone, sending the least total thrust as the blend does
                    c = make_controller(f"{base},allocation=least")
                else:
                    c = BlendController(policy, base, share, make_controller, gate=gate, **schedule)
                c.name = "hybrid" if policy != "none" else "nmpc"
                f = figures(c, args.seed, args.repeats, folder)
            s = score(f, ref, args.lag_best, args.river_best, args.worst_trajectory, args.thrust_target,
                      args.error_target)
            trials.append({"number": trial.number, "params": trial.params, "base": base, **s, "figures": f})
            print(f"trial {trial.number:3d}  score {s['score']:.3f}  " + "  ".join(
                f"{k} {v:.3f}" for k, v in s["parts"].items()) + f"  {trial.params}", flush=True)
            return s["score"]

        for params in args.enqueue:
            study.enqueue_trial(params)
        study.optimize(objective, n_trials=args.trials)
    if pool:
        pool.close()
    best = min(trials, key=lambda t: t["score"])
    out = {"command": shlex.join(["python", "benchmarks/hybrid_search.py", *sys.argv[1:]]), "seed": args.seed,
           "repeats": args.repeats, "estimator": "ekf", "reference": TUNED, "reference_figures": ref,
           "lag_best": args.lag_best, "river_best": args.river_best, "pool": args.pool, "pool_alone": alone,
           "trials": trials, "best": best,
           "wall_s": time.time() - t0}
    print(f"\nbest: trial {best['number']} score {best['score']:.3f} {best['params']}")
    write_result(args.json, out)


if __name__ == "__main__":
    main()
