"""The speed targets of issue 13, each figure printed beside its target.

    python benchmarks/speed_targets.py [--quick]

* ``env_step_paper_us``: one ``TrackingEnv.step`` under ``paper`` (simulator with wind, waves,
  current and noise, reward, observation; zero action), the reset at an episode's end excluded;
  ``env_reset_us`` is that reset, and ``env_step_in_300_step_episode_us`` the step with a reset
  spread over a training episode's 300 steps.
* ``sim_calm_single_us``, ``sim_calm_batch_steps_per_s`` (1024 vessels), ``sim_paper_single_us``,
  ``sim_paper_batch_steps_per_s`` (1024 vessels): the simulator alone.
* ``policy_step_us``: one ``drl`` controller step (reference, observation, network, clipping).
* ``nmpc_median_ms``, ``nmpc_p99_ms``: the default NMPC (N = 40) over 60 s of the sinusoid under
  ``paper`` (skipped with ``--quick``).

Every time is the median of 7 repeats. Writes benchmarks/results/speed_targets.json.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import emit, median_time

from asvctl.disturbances import SCENARIOS
from asvctl.rl.env import TrackingEnv
from asvctl.sim import Simulator

#: metric -> (target, "max" (at most) | "min" (at least))
TARGETS = {
    "env_step_paper_us": (40.0, "max"),
    "env_step_in_300_step_episode_us": (40.0, "max"),
    "sim_calm_single_us": (20.0, "max"),
    "sim_calm_batch_steps_per_s": (5e6, "min"),
    "policy_step_us": (20.0, "max"),
    "nmpc_median_ms": (1.0, "max"),
    "nmpc_p99_ms": (2.0, "max"),
}


def env_times(reps: int = 7, steps: int = 3000) -> dict[str, float]:
    env = TrackingEnv()
    env.reset(seed=0)
    a = np.zeros(4, np.float32)
    step_us, reset_us = [], []
    for _ in range(reps):
        in_steps = in_resets = 0.0
        n_resets = 0
        for _ in range(steps):
            tic = time.perf_counter()
            _, _, term, trunc, _ = env.step(a)
            in_steps += time.perf_counter() - tic
            if term or trunc:
                tic = time.perf_counter()
                env.reset()
                in_resets += time.perf_counter() - tic
                n_resets += 1
        step_us.append(in_steps / steps * 1e6)
        reset_us.append(in_resets / max(n_resets, 1) * 1e6)
    step, reset = float(np.median(step_us)), float(np.median(reset_us))
    return {"env_step_paper_us": step, "env_reset_us": reset, "env_step_in_300_step_episode_us": step + reset / 300}


def sim_times() -> dict[str, float]:
    f = np.array([3.0, 2.0, 0.5, -0.5])
    out = {}
    for name in ("calm", "paper"):
        one = Simulator(scenario=SCENARIOS[name])
        one.reset(np.zeros(6))
        out[f"sim_{name}_single_us"] = median_time(lambda: one.step(f), reps=7, inner=5000) * 1e6
        batch = Simulator(scenario=SCENARIOS[name], n=1024)
        batch.reset(np.zeros(6))
        F = np.tile(f, (1024, 1))
        out[f"sim_{name}_batch_steps_per_s"] = 1024 / median_time(lambda: batch.step(F), reps=7, inner=100)
    return out


def policy_time() -> dict[str, float]:
    from bench_drl import policy_step_us

    from asvctl.controllers.policy import default_policy_path

    return {"policy_step_us": policy_step_us(default_policy_path())}


def nmpc_times() -> dict[str, float]:
    from asvctl.controllers import make_controller
    from asvctl.evaluate import metrics, run_tracking
    from asvctl.trajectories import make_trajectory

    m = metrics(run_tracking(make_controller("nmpc"), make_trajectory("sinusoid"), scenario="paper", seed=0).data,
                t_start=5.0)
    return {"nmpc_median_ms": m.compute_median_s * 1e3, "nmpc_p99_ms": m.compute_p99_s * 1e3,
            "nmpc_mean_error_m": m.mean_error}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the NMPC run")
    args = ap.parse_args()
    res = {**env_times(), **sim_times(), **policy_time(), **({} if args.quick else nmpc_times())}
    print(f"{'metric':<34}{'value':>12}{'target':>12}  met")
    for k, v in res.items():
        target, kind = TARGETS.get(k, (None, ""))
        met = "" if target is None else ("yes" if (v <= target if kind == "max" else v >= target) else "NO")
        shown = "" if target is None else f"{'<=' if kind == 'max' else '>='}{target:g}"
        print(f"{k:<34}{v:>12.4g}{shown:>12}  {met}")
    res["targets"] = {k: {"target": t, "kind": kind} for k, (t, kind) in TARGETS.items()}
    emit("speed_targets", res, [])


if __name__ == "__main__":
    main()
