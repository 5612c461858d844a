"""The shipped robust policy's targets (issue: sim-to-real), measured beside the paper policy and the NMPC.

    python benchmarks/robust_policy.py [POLICY ...]

Sinusoid, `paper` disturbances, three repeats (base seed 1: seeds training never saw), mean error:
on the nominal plant, with 0.4 s thrust lag, and on the `river` plant; the NMPC on the river plant
is given the model identified from a 600 s field log of that plant (as in benchmarks/sim_to_real.py).
Writes benchmarks/results/robust_policy.json.
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from asvctl.controllers import make_controller
from asvctl.experiment import Arm, Experiment
from asvctl.model import VesselParams, read_vessel_file
from asvctl.trajectories import make_trajectory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def mean_error(spec, plant, model, **opts):
    """Mean error and E_ave over three repeats (base seed 1), one :class:`asvctl.experiment.Experiment`."""
    arm = Arm(lambda: make_controller(spec, **opts), spec, model=model)
    res = Experiment.grid([arm], {"sinusoid": make_trajectory("sinusoid")}, plants={"plant": plant}, repeats=3,
                          seed=1, scenario="paper").run(keep_logs=False)
    return float(np.mean(res.runs.mean_error.to_list())), float(np.mean(res.runs.e_ave.to_list()))


def main() -> None:
    import torch

    from sim_to_real import identified_model

    torch.set_num_threads(1)
    nominal = VesselParams()
    river = read_vessel_file(ROOT / "examples" / "plants" / "river.json")[0]
    plants = {"nominal": nominal, "lag 0.4 s": replace(nominal, thrust_lag=0.4), "river": river}
    policies = sys.argv[1:] or ["paper", str(ROOT / "asvctl" / "data" / "robust-policy.pt")]
    out = {}
    for pol in policies:
        out[pol] = {name: mean_error("drl", p, nominal, policy=pol) for name, p in plants.items()}
        print(pol, {k: f"{1000 * v[0]:.1f} mm / {v[1]:.2f} N" for k, v in out[pol].items()}, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        river_model, info = identified_model(river, "paper", Path(tmp))
    out["nmpc (identified model)"] = {"river": mean_error("nmpc", river, river_model),
                                      "nominal": mean_error("nmpc", nominal, nominal),
                                      "lag 0.4 s": mean_error("nmpc", plants["lag 0.4 s"], nominal)}
    print("nmpc", {k: f"{1000 * v[0]:.1f} mm / {v[1]:.2f} N" for k, v in out["nmpc (identified model)"].items()})
    path = ROOT / "benchmarks" / "results" / "robust_policy.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
