"""Training speed: environment steps per second and time to a held-out mean error of 0.02 m.

    python benchmarks/train_speed.py [--settings 1x1 4x1] [--seeds 0 1 2] [--target 0.02]
                                     [--max-episodes 400] [--jobs 2]

A setting ``FxG[tT][f][nN]`` is ``train_freq=F, gradient_steps=G`` (G gradient steps after every F
environment steps, or F steps of the batch), ``threads=T`` (default 1), with ``f``, ``fused_adam``, and with
``nN``, ``n_envs=N`` (N episodes at once on the batched simulator), with ``bB``, ``batch_size=B``; ``1x1`` (one thread, the
loop-over-tensors Adam) is the paper's and the setting before this benchmark existed. Every (setting, seed)
trains DDPG with the defaults otherwise (``paper`` scenario, full reward), evaluating every 10
episodes (the training's own held-out evaluation, ``paper``), and stops at the first evaluation
with mean error <= ``--target`` (or after ``--max-episodes``). Runs go ``--jobs`` at a time,
settings interleaved, so every setting meets the same contention. Reported per setting: env
steps/s after ``learning_starts``, and wall time, env steps and episodes to the target (each seed,
median). Writes benchmarks/results/train_speed.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _results import emit


def run(setting: str, seed: int, target: float, max_episodes: int, eval_every: int = 10) -> dict:
    import pandas as pd

    from asvctl.rl.train import TrainConfig, train

    import re

    m = re.fullmatch(r"(\d+)x(\d+)(?:t(\d+))?(f?)(?:n(\d+))?(?:b(\d+))?(?:l([0-9.e-]+))?(?:u([0-9.e-]+))?", setting)
    if m is None:
        raise SystemExit(f"setting {setting!r} is not FxG[tT][f][nN][bB], e.g. 1x1, 4x1t2f or 1x1t2fn8")
    cfg = TrainConfig(episodes=max_episodes, seed=seed, eval_every=eval_every, train_freq=int(m[1]),
                      gradient_steps=int(m[2]), threads=int(m[3] or 1), fused_adam=bool(m[4]), n_envs=int(m[5] or 1),
                      batch_size=int(m[6] or 64), learning_rate=float(m[7] or 1e-3), tau=float(m[8] or 0.005))
    hit = {"row": None}

    def progress(row: dict) -> None:
        if hit["row"] is None and row["eval_mean_error"] <= target:
            hit["row"] = dict(row)

    with tempfile.TemporaryDirectory() as tmp:
        res = train(cfg, Path(tmp) / "run", progress=progress, stop=lambda: hit["row"] is not None)
        curve = pd.read_parquet(Path(tmp) / "run" / "learning_curve.parquet")
    # throughput: steps after learning_starts over their wall time (from the curve's episode ends)
    late = curve[curve.steps > cfg.learning_starts]
    first = late.iloc[0] if len(late) else curve.iloc[-1]
    rate = (res.steps - first.steps) / max(res.wall_s - first.wall_s, 1e-9)
    row = hit["row"]
    return {"setting": setting, "seed": seed, "env_steps_per_s": float(rate), "reached": row is not None,
            "time_to_target_s": float(row["wall_s"]) if row else None,
            "steps_to_target": int(row["steps"]) if row else None,
            "episodes_to_target": int(row["episode"]) if row else None,
            "best_eval_error": float(res.best_eval_error), "episodes_run": res.episodes}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--settings", nargs="+", default=["1x1", "4x1"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--target", type=float, default=0.02)
    ap.add_argument("--max-episodes", type=int, default=400)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--eval-every", type=int, default=10, help="episodes between held-out evaluations")
    args = ap.parse_args()
    jobs = [(s, seed) for seed in args.seeds for s in args.settings]  # interleaved
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run, *zip(*jobs), [args.target] * len(jobs), [args.max_episodes] * len(jobs),
                             [args.eval_every] * len(jobs)))
    out = {"target_m": args.target, "eval_every": args.eval_every, "runs": rows, "settings": {}}
    print(f"{'setting':<8}{'seed':>5}{'steps/s':>9}{'to target [s]':>15}{'steps':>8}{'episodes':>10}")
    for r in rows:
        t = f"{r['time_to_target_s']:.0f}" if r["reached"] else "not reached"
        print(f"{r['setting']:<8}{r['seed']:>5}{r['env_steps_per_s']:>9.0f}{t:>15}"
              f"{r['steps_to_target'] or '-':>8}{r['episodes_to_target'] or '-':>10}")
    base = args.settings[0]
    for s in args.settings:
        mine = [r for r in rows if r["setting"] == s]
        times = [r["time_to_target_s"] for r in mine if r["reached"]]
        out["settings"][s] = {
            "env_steps_per_s_median": float(np.median([r["env_steps_per_s"] for r in mine])),
            "reached": f"{len(times)}/{len(mine)}",
            "time_to_target_s_median": float(np.median(times)) if len(times) == len(mine) else None,
            "time_to_target_s": [r["time_to_target_s"] for r in mine],
        }
    b = out["settings"][base]
    for s, v in out["settings"].items():
        ratio = v["env_steps_per_s_median"] / b["env_steps_per_s_median"] if b["env_steps_per_s_median"] else None
        tt = (v["time_to_target_s_median"] / b["time_to_target_s_median"]
              if v["time_to_target_s_median"] and b["time_to_target_s_median"] else None)
        v["throughput_vs_" + base] = ratio
        v["time_to_target_vs_" + base] = tt
        shown = f"{ratio:.2f}x" if ratio else "-"
        print(f"{s}: {v['env_steps_per_s_median']:.0f} steps/s ({shown} {base}; target >= 3x), "
              f"reached {v['reached']}, median time to {args.target} m "
              f"{v['time_to_target_s_median'] if v['time_to_target_s_median'] is None else round(v['time_to_target_s_median'])} s"
              + (f" ({tt:.2f}x {base})" if tt else ""))
    emit("train_speed", out, [])
    print(json.dumps(out["settings"], indent=1))


if __name__ == "__main__":
    main()
