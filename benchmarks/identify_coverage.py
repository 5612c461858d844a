"""Do the identification intervals cover the truth? And how close does it get on the `river` plant?

    python benchmarks/identify_coverage.py [--datasets 20] [--duration 600]

1. Coverage: ``--datasets`` excitation runs of the nominal Roboat under the `paper` disturbances
   (wind, waves, current, LiDAR-SLAM-like noise), each logged as a boat would (measured states, no
   disturbance columns), identified with the defaults; the share of the 95 % intervals
   (estimate ± t(G-1) standard errors, G the segments) that hold the true value, per parameter and overall. The
   previous version's intervals (plain least squares, no bias force) are measured beside it.
2. Accuracy: the `river` plant (quadratic drag, lag, reverse efficiency, dead band, delays) under
   `paper`, 600 s, three seeds: the relative error of every M and D estimate.

Writes benchmarks/results/identify_coverage.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from asvctl.controllers import make_controller
from asvctl.evaluate import run_tracking
from asvctl.identify import THETA_NAMES, identify
from asvctl.logs import to_field_log, write_log
from asvctl.model import VesselParams, read_vessel_file
from asvctl.trajectories import make_trajectory

ROOT = Path(__file__).resolve().parents[1]


def field_log(plant, seed, duration, folder) -> Path:
    log = run_tracking(make_controller("excitation"), make_trajectory("sinusoid"), plant=plant, scenario="paper",
                       seed=seed, duration=duration)
    path = Path(folder) / f"exc-{seed}.parquet"
    field = to_field_log(log)
    write_log(path, field.data, field.meta)
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--duration", type=float, default=600.0)
    args = ap.parse_args()
    truth = VesselParams()
    t0 = time.time()
    cover, cover_old, errors = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.datasets):
            path = field_log(truth, 100 + seed, args.duration, tmp)
            res = identify([path])
            old = identify([path], bias=False, model="linear", max_delay=0)
            cover.append(np.abs(res.theta - truth.theta) <= res.interval_factor * res.stderr)
            cover_old.append(np.abs(old.theta - truth.theta) <= old.interval_factor * old.stderr)
            errors.append(res.theta / truth.theta - 1)
            print(f"dataset {seed}: error % " + " ".join(f"{100 * e:+.1f}" for e in errors[-1])
                  + f"  covered {int(cover[-1].sum())}/6 (without bias model {int(cover_old[-1].sum())}/6)",
                  flush=True)
        river = read_vessel_file(ROOT / "examples" / "plants" / "river.json")[0]
        river_rows = []
        for seed in range(3):
            path = field_log(river, 200 + seed, 600.0, tmp)
            res = identify([path])
            err = res.theta / river.theta - 1
            river_rows.append({"seed": seed, "relative_error": dict(zip(THETA_NAMES, map(float, err))),
                               "relative_se": dict(zip(THETA_NAMES, map(float, res.stderr / river.theta))),
                               "model": res.model, "delay_steps": res.delay_steps,
                               "extra": {k: v[0] for k, v in res.extra.items()}})
            print(f"river {seed}: {res.model}, delay {res.delay_steps}: error % "
                  + " ".join(f"{n} {100 * e:+.1f}" for n, e in zip(THETA_NAMES, err)), flush=True)
    cover, cover_old = np.array(cover), np.array(cover_old)
    out = {"datasets": args.datasets, "duration_s": args.duration,
           "coverage_overall": float(cover.mean()), "coverage_per_parameter": dict(zip(THETA_NAMES, cover.mean(0))),
           "coverage_without_bias_model": float(cover_old.mean()),
           "rmse_relative_error": dict(zip(THETA_NAMES, np.sqrt((np.array(errors) ** 2).mean(0)))),
           "river": river_rows,
           "river_max_abs_error": float(max(abs(v) for r in river_rows for v in r["relative_error"].values())),
           "wall_s": time.time() - t0}
    print(json.dumps({k: v for k, v in out.items() if k != "river"}, indent=1, default=float))
    path = ROOT / "benchmarks" / "results" / "identify_coverage.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
