"""The EKF's wave oscillators and the NMPC that takes their forecast (numbers for docs/estimator.md, docs/hybrid.md).

    python benchmarks/wave_forecast.py [--repeats 10] [--seed 1]

Part 1, the estimate alone: under the `paper` waves (no wind, no current), with and without the `paper`
measurement noise, each estimator's wave-force estimate now and its forecast 2 s (20 steps) ahead against the
force the simulator applied then, RMS over X and Y [N], four seeds of a drifting vessel (a slow sinusoidal
thrust), after the first 20 s.

Part 2, what the offset-free NMPC makes of it: the three trajectories under `paper`, every controller behind its
estimator, 10 repeats from reporting seed base 1 (the tunes selected on 2000001): the shipped tuned NMPC (its own
slow disturbance estimate), the same weights fed the EKF's disturbance (`disturbance_source=estimator`) with
and without the wave states (and with them and a slower walk), and the NMPC tuned with that source (``--tuned FILE``, the settings file of
``asvctl tune``; the command is in docs/hybrid.md). Writes benchmarks/results/wave_forecast.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from asvctl.disturbances import PAPER_NOISE, SCENARIOS, Scenario
from asvctl.evaluate import compare
from asvctl.loop import Loop
from asvctl.model import VesselParams

ROOT = Path(__file__).resolve().parents[1]
ESTIMATORS = ["ekf", "ekf:wave_freq=0.8", "ekf:wave_freq=0.8,dist_walk=0.02"]
STEPS = 20


def forecast_errors(estimator: str, noise: bool, seeds=range(4), n: int = 1000) -> dict[str, float]:
    waves = SCENARIOS["paper"].waves
    sc = Scenario("waves", waves=waves, noise_std=PAPER_NOISE) if noise else Scenario("waves", waves=waves)
    now_e, ahead_e, held_e, size = [], [], [], []
    for seed in seeds:
        loop = Loop(VesselParams(), scenario=sc, estimator=estimator)
        loop.reset(np.zeros(6), seed)
        force, now, ahead = [], [], []
        for k in range(n):
            loop.step(np.full(4, 0.3 * np.sin(0.05 * k)))
            force.append(loop.tau_env[:2].copy())
            now.append(loop.estimator.disturbance[:2])
            ahead.append(loop.estimator.forecast(STEPS + 1)[:2, STEPS])
        force, now, ahead = (np.array(v)[200:] for v in (force, now, ahead))
        rms = lambda a: float(np.sqrt((a ** 2).sum(axis=1).mean()))  # noqa: E731
        size.append(rms(force))
        now_e.append(rms(now - force))
        ahead_e.append(rms(ahead[:-STEPS] - force[STEPS:]))
        held_e.append(rms(now[:-STEPS] - force[STEPS:]))
    return {"wave_force": float(np.mean(size)), "now": float(np.mean(now_e)),
            "forecast_2s": float(np.mean(ahead_e)), "held_2s": float(np.mean(held_e))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tuned", help="settings file of the NMPC tuned with disturbance_source=estimator")
    args = ap.parse_args()
    t0 = time.time()
    out: dict = {"repeats": args.repeats, "seed": args.seed, "estimate": {}, "tracking": {}}
    for noise in (False, True):
        for est in ESTIMATORS:
            out["estimate"][f"{est} | {'noise' if noise else 'no noise'}"] = forecast_errors(est, noise)
    arms = [("nmpc-offset-free:config=tuned", "ekf"),
            ("nmpc-offset-free:config=tuned,disturbance_source=estimator", "ekf"),
            ("nmpc-offset-free:config=tuned,disturbance_source=estimator", "ekf:wave_freq=0.8"),
            ("nmpc-offset-free:config=tuned,disturbance_source=estimator", "ekf:wave_freq=0.8,dist_walk=0.02")]
    if args.tuned:
        arms += [(f"nmpc-offset-free:config={args.tuned}", "ekf"),
                 (f"nmpc-offset-free:config={args.tuned}", "ekf:wave_freq=0.8")]
    with tempfile.TemporaryDirectory() as tmp:
        for traj in ("sinusoid", "c-curve", "line"):
            for i, (ctrl, est) in enumerate(arms):
                res = compare([ctrl], traj, scenario="paper", repeats=args.repeats, seed=args.seed,
                              out_dir=Path(tmp) / f"{traj}-{i}", estimator=est)
                r = res.summary.iloc[0]
                key = f"{ctrl.replace(str(args.tuned), 'TUNED') if args.tuned else ctrl} | {est}"
                out["tracking"].setdefault(key, {})[traj] = {
                    "mean_error": float(r["mean_error"]),
                    "ci": [float(r["mean_error_ci_low"]), float(r["mean_error_ci_high"])],
                    "mean_thrust": float(r["mean_thrust"])}
    out["wall_s"] = time.time() - t0
    print("| estimator | wave force [N] | estimate now | forecast 2 s ahead | estimate held 2 s |")
    print("| --- | --- | --- | --- | --- |")
    for k, r in out["estimate"].items():
        print(f"| {k} | {r['wave_force']:.3f} | {r['now']:.3f} | {r['forecast_2s']:.3f} | {r['held_2s']:.3f} |")
    print("\n| controller | estimator | sinusoid [mm] / thrust [N] | c-curve | line |")
    print("| --- | --- | --- | --- | --- |")
    for k, rows in out["tracking"].items():
        ctrl, est = k.split(" | ")
        cells = [f"{1e3 * r['mean_error']:.1f} [{1e3 * r['ci'][0]:.1f}, {1e3 * r['ci'][1]:.1f}] / "
                 f"{r['mean_thrust']:.2f}" for r in rows.values()]
        print(f"| `{ctrl}` | `{est}` | " + " | ".join(cells) + " |")
    path = ROOT / "benchmarks" / "results" / "wave_forecast.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {path} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
