"""The EKF in the loop: estimate error against the truth, and what it does to tracking and effort.

    python benchmarks/estimator.py [--seeds 1 2 3] [--trajectory sinusoid] [--scenario paper] [--noise STD]
        [--walk 0.5] [--controllers pid nmpc drl]

For pid, nmpc and drl (the shipped paper policy, trained without an estimator) on the
`paper` scenario: RMSE of the measurement and of the EKF estimate against the true state
(after the first 5 s), and mean error / E_ave with and without the EKF, same seeds. Also the
EKF's update time. Writes benchmarks/results/estimator.json.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _results import emit

from asvctl.controllers import make_controller

#: drl runs the paper policy (raw measurements; the default before the energy round), as these figures did
PAPER = {"drl": {"policy": "paper"}}
from asvctl.estimators import EKF
from asvctl.evaluate import metrics, run_tracking
from asvctl.logs import EST, MEAS, STATE
from asvctl.disturbances import load_scenario
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--trajectory", default="sinusoid")
    ap.add_argument("--scenario", default="paper", help="scenario name or file")
    ap.add_argument("--noise", type=float, default=None, help="measurement noise std in place of the scenario's")
    ap.add_argument("--walk", type=float, default=None, help="EKF disturbance walk (asvctl.estimators.DIST_WALK)")
    ap.add_argument("--controllers", nargs="+", default=["pid", "nmpc", "drl"])
    args = ap.parse_args()
    import torch

    import asvctl.estimators

    torch.set_num_threads(1)
    if args.walk is not None:
        asvctl.estimators.DIST_WALK = args.walk
    scenario = load_scenario(args.scenario)
    if args.noise is not None:
        scenario = scenario.with_noise(args.noise)
    traj = make_trajectory(args.trajectory)
    out: dict = {}
    e_meas, e_est = [], []
    for name in args.controllers:
        for est in ("none", "ekf"):
            ms = []
            for s in args.seeds:
                log = run_tracking(make_controller(name, **PAPER.get(name, {})), traj, scenario=scenario, seed=s, estimator=est)
                ms.append(metrics(log.data))
                if est == "ekf":  # the estimate's error against the truth, after the first 5 s
                    d = log.data.iloc[50:]
                    truth = d[STATE].to_numpy()
                    e_meas.append(np.sqrt(((d[MEAS].to_numpy() - truth) ** 2).mean(axis=0)))
                    e_est.append(np.sqrt(((d[EST].to_numpy() - truth) ** 2).mean(axis=0)))
            out[f"{name}_{est}_mean_error_m"] = float(np.mean([m.mean_error for m in ms]))
            out[f"{name}_{est}_e_ave_N"] = float(np.mean([m.e_ave for m in ms]))
    meas, est = np.mean(e_meas, axis=0), np.mean(e_est, axis=0)
    for i, c in enumerate(STATE):
        out[f"rmse_meas_{c}"] = float(meas[i])
        out[f"rmse_ekf_{c}"] = float(est[i])
    ekf = EKF()
    z = np.zeros(6)
    ekf.reset(VesselParams(), load_scenario("paper"), 0.1, z)
    f = np.full(4, 0.5)
    for _ in range(200):
        ekf.update(z, f)
    reps = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            ekf.update(z, f)
        reps.append((time.perf_counter() - t0) / 2000)
    out["ekf_update_us"] = float(np.median(reps) * 1e6)
    emit("estimator", out)


if __name__ == "__main__":
    main()
