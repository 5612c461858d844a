"""Identification time for one hour of 10 Hz logs.

    python benchmarks/bench_identify.py [--repeats 3]

Writes benchmarks/results/identify.json with ``seconds_per_hour_of_data``
(median over repeats, simulation-error method, measurement noise on u, v, r).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import emit

from asvctl.controllers import make_controller
from asvctl.disturbances import Scenario
from asvctl.evaluate import run_tracking
from asvctl.identify import identify
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sc = Scenario(name="noise", noise_std=(0, 0, 0, 0.02, 0.02, 0.01))
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k in range(6):  # six 10-minute logs = one hour
            d = run_tracking(make_controller("excitation"), make_trajectory("sinusoid"), scenario=sc, seed=k,
                             duration=600).data
            for c in "uvr":
                d[c] = d[f"{c}_meas"]
            p = Path(tmp) / f"log{k}.parquet"
            d[["t", "u", "v", "r", "f1", "f2", "f3", "f4"]].to_parquet(p, index=False)
            paths.append(p)
        times, errs = [], []
        for _ in range(args.repeats):
            tic = time.perf_counter()
            res = identify(paths)
            times.append(time.perf_counter() - tic)
            errs.append(float(np.abs(res.theta / VesselParams().theta - 1).max()))
    out = {"seconds_per_hour_of_data": float(np.median(times)), "runs_s": times,
           "max_relative_error": float(np.median(errs)), "rows": 36000}
    emit("identify", out, ("seconds_per_hour_of_data", "max_relative_error", "rows"))


if __name__ == "__main__":
    main()
