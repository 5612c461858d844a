"""The robustness study of docs/sim-to-real.md: controllers on plants their models do not describe.

    python benchmarks/sim_to_real.py [--seeds 3] [--quick]

For every plant: 600 s of excitation is logged as a boat would (field log: measured states, no
disturbance columns) under the `paper` disturbances, `asvctl.identify` fits it, and the model-based
controllers (nmpc, nmpc-offset-free, pid) are given that *identified* model. The policies are given
the nominal model (they only use its f_max): `drl` is the shipped paper policy (nominal training; the default before the energy round),
`drl-robust` the one trained with domain randomisation at the same step budget. Every controller
runs the same trajectories with the same disturbance draws (common random numbers).

Writes benchmarks/results/sim_to_real.json and prints the tables docs/sim-to-real.md quotes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path



from asvctl.controllers import make_controller
from asvctl.experiment import Arm, Experiment
from asvctl.loop import run_tracking
from asvctl.identify import identify
from asvctl.logs import to_field_log, write_log
from asvctl.model import VesselParams, read_vessel_file
from asvctl.trajectories import make_trajectory

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = VesselParams()


def plants() -> dict[str, tuple[VesselParams, str]]:
    river = read_vessel_file(ROOT / "examples" / "plants" / "river.json")[0]
    m, d = NOMINAL.theta[:3], NOMINAL.theta[3:]
    return {
        "nominal": (NOMINAL, "paper"),
        "M x1.3, D x0.7": (NOMINAL.with_theta([*(1.3 * m), *(0.7 * d)]), "paper"),
        "M x0.7, D x1.3": (NOMINAL.with_theta([*(0.7 * m), *(1.3 * d)]), "paper"),
        "lag 0.2 s": (replace(NOMINAL, thrust_lag=0.2), "paper"),
        "lag 0.4 s": (replace(NOMINAL, thrust_lag=0.4), "paper"),
        "river": (river, "paper"),
        "river, river scenario": (river, "river"),
    }


def identified_model(plant: VesselParams, scenario: str, work: Path, seed: int = 0) -> tuple[VesselParams, dict]:
    """The model a lab would get for this plant: 600 s of the multilevel excitation (steps at several speed levels,
    what separates a lag from a delay and linear from quadratic drag), logged as a boat would, identified; the
    whole identified model (drag, actuator, delay), which the model-based controllers use."""
    log = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("sinusoid"), plant=plant,
                       scenario=scenario, seed=seed, duration=600)
    path = work / f"exc-{abs(hash((plant, scenario))) % 10 ** 8}.parquet"
    field = to_field_log(log)
    write_log(path, field.data, field.meta)
    res = identify([path])
    err = {n: float(e / t - 1) for n, e, t in zip(("m11", "m22", "m33", "d11", "d22", "d33"), res.theta, plant.theta)}
    return res.params, {"relative_error": err, "model": res.model, "delay_steps": res.delay_steps,
                        "thrust_lag": res.params.thrust_lag, "nrmse": res.nrmse}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one trajectory, one seed, 20 s (a smoke test)")
    ap.add_argument("--robust", default=str(ROOT / "asvctl" / "data" / "robust-policy.pt"))
    args = ap.parse_args()
    trajectories = ["sinusoid"] if args.quick else ["sinusoid", "c-curve", "line"]
    seeds = 1 if args.quick else args.seeds
    duration = 20.0 if args.quick else None
    work = ROOT / "benchmarks" / "results" / "sim_to_real_logs"
    work.mkdir(parents=True, exist_ok=True)
    controllers = {"drl": ("drl", {"policy": "paper"}), "drl-robust": ("drl", {"policy": args.robust}),
                   "nmpc": ("nmpc", {}), "nmpc-offset-free": ("nmpc-offset-free", {}), "pid": ("pid", {})}
    if not Path(args.robust).is_file():
        print(f"no robust policy at {args.robust}: drl-robust left out", file=sys.stderr)
        controllers.pop("drl-robust")
    import torch

    torch.set_num_threads(1)
    rows, ident = [], {}
    t0 = time.time()
    for pname, (plant, scenario) in plants().items():
        model, info = identified_model(plant, "paper", work)
        ident[pname] = info
        print(f"{pname}: identified ({info['model']}, delay {info['delay_steps']}, lag {info['thrust_lag']:.2f} s): "
              + " ".join(f"{k} {100 * v:+.1f}%" for k, v in info["relative_error"].items()), flush=True)
        # one experiment per plant: each controller with its own model (the policies: the nominal one they
        # were trained on; the model-based ones: the identified one), base seed 1 (seeds training never saw)
        arms = [Arm(lambda sp=spec, o=opts: make_controller(sp, **o), cname,
                    model=NOMINAL if cname.startswith("drl") else model)
                for cname, (spec, opts) in controllers.items()]
        exp = Experiment.grid(arms, {t: make_trajectory(t) for t in trajectories}, plants={pname: plant},
                              repeats=seeds, seed=1, scenario=scenario, duration=duration)
        runs = exp.run(keep_logs=False).runs
        rows += runs.assign(scenario=scenario).drop(columns=["group", "seed"]).to_dict("records")
        print(f"  done in {time.time() - t0:.0f} s", flush=True)
    import pandas as pd

    df = pd.DataFrame(rows)
    table = df.groupby(["plant", "controller"], sort=False).agg(
        mean_error=("mean_error", "mean"), e_ave=("e_ave", "mean"), max_error=("max_error", "max"),
        left_corridor=("left_corridor", "sum"), runs=("mean_error", "size")).reset_index()
    print()
    print("| plant | " + " | ".join(controllers) + " |")
    print("| --- |" + " --- |" * len(controllers))
    for pname in plants():
        cells = []
        for c in controllers:
            row = table[(table.plant == pname) & (table.controller == c)].iloc[0]
            fail = f", {int(row.left_corridor)}/{int(row.runs)} left" if row.left_corridor else ""
            cells.append(f"{1000 * row.mean_error:.1f} mm / {row.e_ave:.2f} N{fail}")
        print(f"| {pname} | " + " | ".join(cells) + " |")
    out = ROOT / "benchmarks" / "results" / ("sim_to_real_quick.json" if args.quick else "sim_to_real.json")
    out.write_text(json.dumps({"trajectories": trajectories, "seeds": seeds, "duration": duration,
                               "identification": ident, "summary": table.to_dict(orient="records"), "runs": rows,
                               "wall_s": time.time() - t0}, indent=2, default=float) + "\n")
    print(f"\nwritten to {out}")


if __name__ == "__main__":
    main()
