"""Simulator benchmark and RK4 substep convergence test.

    python benchmarks/bench_sim.py

Prints a table and writes benchmarks/results/sim.json with
``single_step_us`` (median wall time of one calm closed-loop step of one
vessel, controller excluded), ``batched_vessel_steps_per_s`` (1024 vessels,
calm) and the substep convergence errors over a 60 s pid run.
"""

from __future__ import annotations

import platform

import numpy as np
from _results import emit, median_time

from asvctl.controllers import make_controller
from asvctl.evaluate import run_tracking
from asvctl.sim import DEFAULT_SUBSTEPS, Simulator, rollout
from asvctl.trajectories import make_trajectory


def convergence() -> dict[str, float]:
    traj = make_trajectory("sinusoid")
    f = run_tracking(make_controller("pid"), traj, duration=60).data[["f1", "f2", "f3", "f4"]].to_numpy()
    q0 = np.array([0, 0, traj(0.0)[2], 0, 0, 0])
    fine = rollout(Simulator(substeps=64), q0, f)[:, 0]
    errs = {}
    for k in (1, 2, 4, 8):
        q = rollout(Simulator(substeps=k), q0, f)[:, 0]
        errs[f"substeps_{k}_max_pos_err_m"] = float(np.hypot(*(fine[:, :2] - q[:, :2]).T).max())
    return errs


def main() -> None:
    f = np.array([3.0, 2.0, 0.5, -0.5])
    single = Simulator()
    single.reset(np.zeros(6))
    single_s = median_time(lambda: single.step(f), reps=7, inner=5000)
    n = 1024
    batch = Simulator(n=n)
    batch.reset(np.zeros(6))
    F = np.tile(f, (n, 1))
    batch_s = median_time(lambda: batch.step(F), reps=7, inner=100)
    fallback = Simulator(n=n, backend="numpy")  # what a machine without a C compiler gets
    fallback.reset(np.zeros(6))
    fallback_s = median_time(lambda: fallback.step(F), reps=7, inner=50)
    from asvctl.disturbances import SCENARIOS

    paper = Simulator(scenario=SCENARIOS["paper"])
    paper.reset(np.zeros(6))
    paper_s = median_time(lambda: paper.step(f), reps=7, inner=1000)
    res = {
        "single_step_us": single_s * 1e6,
        "batched_vessel_steps_per_s": n / batch_s,
        "batched_step_us_1024": batch_s * 1e6,
        "batched_numpy_fallback_vessel_steps_per_s": n / fallback_s,
        "single_step_paper_scenario_us": paper_s * 1e6,
        "default_substeps": DEFAULT_SUBSTEPS,
        **convergence(),
        "python": platform.python_version(), "machine": platform.machine(),
    }
    emit("sim", res)


if __name__ == "__main__":
    main()
