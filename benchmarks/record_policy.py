"""Copy a trained policy into asvctl/data and record how it was made and how it scores.

    python benchmarks/record_policy.py RUN_DIR NAME [--target] [--selection FILE]   # e.g. runs/paper-seed0 paper-policy

A hybrid policy (trained with ``--base``) is evaluated as ``hybrid``, any other as ``drl``.

Evaluation: `asvctl compare drl --policy asvctl/data/NAME.pt --trajectory sinusoid --scenario paper
--repeats 3 --seed 1 [--estimator E]` (repeat seeds that training never used; E the estimator the
policy was trained behind). ``--target`` adds the energy round's target (issue 14): `asvctl compare
drl nmpc` on sinusoid, c-curve and line with the same estimator for both, and whether the policy's
mean error and E_ave are at or below the NMPC's on all three. ``--selection FILE`` embeds the
``selection.json`` of ``benchmarks/select_seed.py`` (how the training seed was picked). Writes
asvctl/data/NAME.pt and NAME.json.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import pandas as pd

from asvctl.evaluate import compare
from asvctl.policyfile import load_policy

DATA = Path(__file__).resolve().parents[1] / "asvctl" / "data"
TARGET_TRAJECTORIES = ("sinusoid", "c-curve", "line")


def target(policy: Path, estimator: str) -> dict:
    """DRL vs nominal NMPC on the three trajectories (3 repeats, base seed 1, ``paper``), one estimator."""
    out = {"command": (f"asvctl compare drl nmpc --policy asvctl/data/{policy.name} --trajectory "
                       f"{' '.join(TARGET_TRAJECTORIES)} --scenario paper --repeats 3 --seed 1 --estimator {estimator}"),
           "trajectories": {}}
    for traj in TARGET_TRAJECTORIES:
        with tempfile.TemporaryDirectory() as tmp:
            res = compare(["drl", "nmpc"], traj, scenario="paper", repeats=3, seed=1, policy=policy, out_dir=tmp,
                          estimator=estimator)
        agg = res.summary.set_index("controller")
        row = {c: {k: float(agg.loc[c, k]) for k in ("mean_error", "e_ave")} for c in ("drl", "nmpc")}
        row["met"] = bool(row["drl"]["mean_error"] <= row["nmpc"]["mean_error"]
                          and row["drl"]["e_ave"] <= row["nmpc"]["e_ave"])
        out["trajectories"][traj] = row
        print(traj, json.dumps(row), flush=True)
    out["met"] = all(r["met"] for r in out["trajectories"].values())
    return out


def main(run: Path, name: str, with_target: bool = False, selection: Path | None = None) -> None:
    dst = DATA / f"{name}.pt"
    shutil.copy(run / "policy.pt", dst)
    _, meta = load_policy(dst)
    estimator = meta.get("estimator") or "none"
    controller = "hybrid" if meta.get("hybrid") else "drl"  # a policy trained with --base runs as hybrid
    curve = pd.read_parquet(run / "learning_curve.parquet")
    with tempfile.TemporaryDirectory() as tmp:
        res = compare([controller], "sinusoid", scenario="paper", repeats=3, seed=1, policy=dst, out_dir=tmp,
                      estimator=estimator)
    agg = res.summary.set_index("controller").loc[controller]
    record = {
        "policy": dst.name,
        "command": (run / "command.txt").read_text().strip().splitlines()[0],
        "seed": meta["seed"], "reward": meta["reward"]["kind"], "scenario": meta["scenario"]["name"],
        "obs_noise": meta["obs_noise"], "estimator": estimator, "reward_constants": meta["reward"],
        "select": meta.get("select", "error"), "select_baseline": meta.get("select_baseline"),
        "episodes_trained": int(curve["episode"].max()), "steps_trained": int(curve["steps"].max()),
        "wall_time_s": float(curve["wall_s"].max()),
        "selected_checkpoint": {k: meta.get(k) for k in ("episodes", "steps", "eval_mean_error", "eval_e_ave",
                                                         "eval_score")},
        **({"hybrid": meta["hybrid"]} if meta.get("hybrid") else {}),
        "evaluation_command": (f"asvctl compare {controller} --policy asvctl/data/{dst.name} --trajectory sinusoid "
                               "--scenario paper --repeats 3 --seed 1"
                               + (f" --estimator {estimator}" if estimator != "none" else "")),
        "evaluation": {k: float(agg[k]) for k in ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s")},
        "evaluation_runs": [{k: (float(v) if isinstance(v, float) else v) for k, v in r.items()}
                            for r in res.runs.to_dict("records")],
        "learning_curve_evals": curve.dropna()[["episode", "steps", "wall_s", "eval_mean_error", "eval_e_ave"]]
        .to_dict("records"),
    }
    if selection is not None:
        record["seed_selection"] = {"command": f"python benchmarks/select_seed.py {run.parent.parent}",
                                    **json.loads(selection.read_text())}
    if with_target:
        record["target"] = target(dst, estimator)
    (DATA / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({k: record[k] for k in ("policy", "command", "episodes_trained", "wall_time_s", "evaluation")},
                     indent=2))


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("name")
    ap.add_argument("--target", action="store_true")
    ap.add_argument("--selection", type=Path, default=None)
    a = ap.parse_args()
    main(a.run, a.name, a.target, a.selection)
