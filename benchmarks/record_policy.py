"""Copy a trained policy into asvctl/data and record how it was made and how it scores.

    python benchmarks/record_policy.py RUN_DIR NAME   # e.g. runs/paper-seed0 default-policy

Evaluation: `asvctl compare drl --policy asvctl/data/NAME.pt --trajectory sinusoid --scenario paper
--repeats 3 --seed 1` (repeat seeds that training never used). Writes asvctl/data/NAME.pt and NAME.json.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import pandas as pd

from asvctl.evaluate import compare
from asvctl.policyfile import load_policy

DATA = Path(__file__).resolve().parents[1] / "asvctl" / "data"


def main(run: Path, name: str) -> None:
    dst = DATA / f"{name}.pt"
    shutil.copy(run / "policy.pt", dst)
    _, meta = load_policy(dst)
    curve = pd.read_parquet(run / "learning_curve.parquet")
    with tempfile.TemporaryDirectory() as tmp:
        res = compare(["drl"], "sinusoid", scenario="paper", repeats=3, seed=1, policy=dst, out_dir=tmp)
    agg = res.summary.set_index("controller").loc["drl"]
    record = {
        "policy": dst.name,
        "command": (run / "command.txt").read_text().strip().splitlines()[0],
        "seed": meta["seed"], "reward": meta["reward"]["kind"], "scenario": meta["scenario"]["name"],
        "obs_noise": meta["obs_noise"],
        "episodes_trained": int(curve["episode"].max()), "steps_trained": int(curve["steps"].max()),
        "wall_time_s": float(curve["wall_s"].max()),
        "selected_checkpoint": {k: meta.get(k) for k in ("episodes", "steps", "eval_mean_error", "eval_e_ave")},
        "evaluation_command": (f"asvctl compare drl --policy asvctl/data/{dst.name} --trajectory sinusoid "
                               "--scenario paper --repeats 3 --seed 1"),
        "evaluation": {k: float(agg[k]) for k in ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s")},
        "evaluation_runs": [{k: (float(v) if isinstance(v, float) else v) for k, v in r.items()}
                            for r in res.runs.to_dict("records")],
        "learning_curve_evals": curve.dropna()[["episode", "steps", "wall_s", "eval_mean_error", "eval_e_ave"]]
        .to_dict("records"),
    }
    (DATA / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({k: record[k] for k in ("policy", "command", "episodes_trained", "wall_time_s", "evaluation")},
                     indent=2))


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2])
