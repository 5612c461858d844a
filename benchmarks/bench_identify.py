"""Identification time for one hour of 10 Hz logs.

    python benchmarks/bench_identify.py [--repeats 3] [--skip-recovery]

Writes benchmarks/results/identify.json with ``seconds_per_hour_of_data`` (median over repeats,
simulation-error method, measurement noise on u, v, r: six 600 s excitation logs) and
``field_seconds_per_hour`` (six 600 s ``--field-log`` logs of the multilevel excitation under
``paper``, written by ``asvctl track``: the issue's "one hour of paper field log"), each the whole
``identify`` including its intervals.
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


def excitation_log(path: Path, true: VesselParams, noise: bool, seed: int, duration: float = 600) -> Path:
    """A real-vessel-like log (t, u, v, r, f1..f4) from the excitation controller; noisy u, v, r on request."""
    sc = Scenario(name="noise", noise_std=(0, 0, 0, 0.02, 0.02, 0.01) if noise else (0.0,) * 6)
    d = run_tracking(make_controller("excitation"), make_trajectory("sinusoid"), plant=true, scenario=sc,
                     seed=seed, duration=duration).data
    if noise:
        for c in "uvr":
            d[c] = d[f"{c}_meas"]
    d[["t", "u", "v", "r", "f1", "f2", "f3", "f4"]].to_parquet(path, index=False)
    return path


def recovery(tmp: Path) -> dict[str, float]:
    """Worst relative parameter error, stage 1 alone and both stages, 10 min of data, seed 0."""
    out = {}
    vessels = {"roboat": VesselParams(),
               "heavy": VesselParams(m11=24, m22=48, m33=3.0, d11=18, d22=24, d33=4.05)}  # 2x masses, 3x drag
    for name, true in vessels.items():
        for noise in (False, True):
            res = identify([excitation_log(tmp / "r.parquet", true, noise, seed=0)])
            tag = f"{name}_{'noisy' if noise else 'clean'}"
            out[f"{tag}_worst_err_pct"] = 100 * float(np.abs(res.theta / true.theta - 1).max())
            out[f"{tag}_stage1_worst_err_pct"] = 100 * float(np.abs(res.theta_equation / true.theta - 1).max())
    return out


def field_log(path: Path, seed: int) -> Path:
    """A 600 s field log (measured states, thrust; what a boat records) under ``paper``, by ``asvctl track``."""
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("asvctl")
    subprocess.run([str(exe), "track", "--controller", "excitation:signal=multilevel", "--scenario", "paper",
                    "--duration", "600", "--field-log", "--seed", str(seed), "--out", str(path)], check=True,
                   capture_output=True)
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-recovery", action="store_true", help="time only (no recovery table)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        # six 10-minute noisy logs = one hour
        paths = [excitation_log(Path(tmp) / f"log{k}.parquet", VesselParams(), True, seed=k) for k in range(6)]
        times, errs = [], []
        for _ in range(args.repeats):
            tic = time.perf_counter()
            res = identify(paths)
            times.append(time.perf_counter() - tic)
            errs.append(float(np.abs(res.theta / VesselParams().theta - 1).max()))
        field = [field_log(Path(tmp) / f"field{k}.parquet", seed=k + 1) for k in range(6)]
        field_times = []
        for _ in range(args.repeats):
            tic = time.perf_counter()
            identify(field)
            field_times.append(time.perf_counter() - tic)
        rec = {} if args.skip_recovery else recovery(Path(tmp))
    out = {"seconds_per_hour_of_data": float(np.median(times)), "runs_s": times,
           "field_seconds_per_hour": float(np.median(field_times)), "field_runs_s": field_times,
           "max_relative_error": float(np.median(errs)), "rows": 36000, **rec}
    emit("identify", out, ["seconds_per_hour_of_data", "field_seconds_per_hour", "max_relative_error", "rows", *rec])


if __name__ == "__main__":
    main()
