"""The NMPC's feedback time with the estimator's disturbance and its wave forecast (target <= 0.15 ms).

    python benchmarks/forecast_feedback.py [--runs 3] [--duration 40]

The tuned offset-free NMPC (solver rti) behind the EKF on the sinusoid under `paper`: with its own
disturbance estimate (the default), fed the EKF's (``disturbance_source=estimator``: a held forecast over
the horizon) and fed the EKF's wave forecast (``ekf:wave_freq=0.8``). The three alternate run by run (seed =
run index) so that load affects them alike. Per run the median of ``feedback_time_s`` (measurement to
thrust); the table gives the median over runs. Writes benchmarks/results/forecast_feedback.json.
"""

from __future__ import annotations

import argparse

import numpy as np
from _results import emit

from asvctl.controllers import make_controller
from asvctl.loop import run_tracking
from asvctl.trajectories import make_trajectory

ARMS = {"own estimate": ("nmpc-offset-free:config=tuned", "ekf"),
        "estimator's": ("nmpc-offset-free:config=tuned,disturbance_source=estimator", "ekf"),
        "estimator's wave forecast": ("nmpc-offset-free:config=tuned,disturbance_source=estimator",
                                      "ekf:wave_freq=0.8")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=40.0)
    args = ap.parse_args()
    feedback: dict[str, list[float]] = {k: [] for k in ARMS}
    for seed in range(args.runs):
        for name, (spec, est) in ARMS.items():
            log = run_tracking(make_controller(spec), make_trajectory("sinusoid"), scenario="paper", seed=seed,
                               duration=args.duration, estimator=est)
            feedback[name].append(float(np.median(log.data.feedback_time_s)))
    results = {f"feedback ms, {k}": 1e3 * float(np.median(v)) for k, v in feedback.items()}
    results.update({"runs": args.runs, "duration_s": args.duration, "target_ms": 0.15,
                    "per_run_ms": {k: [1e3 * x for x in v] for k, v in feedback.items()}})
    emit("forecast_feedback", results, [k for k in results if k.startswith("feedback")])


if __name__ == "__main__":
    main()
