"""The estimators in the loop: estimate error against the truth, and what it does to tracking and effort.

    python benchmarks/estimator.py [--seeds 1 2 3] [--trajectory sinusoid] [--scenario paper] [--noise STD]
        [--estimators ekf ukf] [--walk 0.5] [--controllers pid nmpc drl]

For pid, nmpc and drl (the shipped paper policy, trained without an estimator) on the `paper`
scenario: RMSE of the measurement and of each estimate against the true state (after the first
5 s), and mean error / E_ave with no estimator and with each, same seeds (one
:class:`asvctl.experiment.Experiment` per estimator: common random numbers). Also each filter's
update time. ``--walk`` sets the filters' ``dist_walk`` setting (``ekf:dist_walk=W``). Writes
benchmarks/results/estimator.json.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _results import emit

from asvctl.controllers import make_controller
from asvctl.disturbances import load_scenario
from asvctl.estimators import make_estimator
from asvctl.experiment import Arm, Case, Experiment
from asvctl.logs import EST, MEAS, STATE
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory

#: drl runs the paper policy (raw measurements; the default before the energy round), as these figures did
PAPER = {"drl": {"policy": "paper"}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--trajectory", default="sinusoid")
    ap.add_argument("--scenario", default="paper", help="scenario name or file")
    ap.add_argument("--noise", type=float, default=None, help="measurement noise std in place of the scenario's")
    ap.add_argument("--estimators", nargs="+", default=["ekf", "ukf"])
    ap.add_argument("--walk", type=float, default=None, help="the filters' dist_walk setting")
    ap.add_argument("--controllers", nargs="+", default=["pid", "nmpc", "drl"])
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    scenario = load_scenario(args.scenario)
    if args.noise is not None:
        scenario = scenario.with_noise(args.noise)
    traj = make_trajectory(args.trajectory)
    arms = [Arm(lambda n=name: make_controller(n, **PAPER.get(n, {})), name) for name in args.controllers]
    cases = [Case(traj, args.trajectory, VesselParams(), s, repeat=i) for i, s in enumerate(args.seeds)]
    out: dict = {}
    specs = ["none"] + [e if args.walk is None else f"{e}:dist_walk={args.walk}" for e in args.estimators]
    for spec in specs:
        res = Experiment(arms, cases, scenario=scenario, estimator=spec).run()
        name = spec.split(":")[0]
        for ctrl, rows in res.runs.groupby("controller", sort=False):
            out[f"{ctrl}_{name}_mean_error_m"] = float(rows.mean_error.mean())
            out[f"{ctrl}_{name}_e_ave_N"] = float(rows.e_ave.mean())
        if spec == "none":
            continue
        e_meas, e_est = [], []
        for log in res.logs.values():  # the estimate's error against the truth, after the first 5 s
            d = log.data.iloc[50:]
            truth = d[STATE].to_numpy()
            e_meas.append(np.sqrt(((d[MEAS].to_numpy() - truth) ** 2).mean(axis=0)))
            e_est.append(np.sqrt(((d[EST].to_numpy() - truth) ** 2).mean(axis=0)))
        meas, est = np.mean(e_meas, axis=0), np.mean(e_est, axis=0)
        for i, c in enumerate(STATE):
            out[f"rmse_meas_{c}"] = float(meas[i])
            out[f"rmse_{name}_{c}"] = float(est[i])
        f, z = np.full(4, 0.5), np.zeros(6)
        filt = make_estimator(spec)
        filt.reset(VesselParams(), 0.1, z)
        for _ in range(200):
            filt.update(z, f)
        reps = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(1000):
                filt.update(z, f)
            reps.append((time.perf_counter() - t0) / 1000)
        out[f"{name}_update_us"] = float(np.median(reps) * 1e6)
    emit("estimator", out)


if __name__ == "__main__":
    main()
