"""The shipped policy against the baselines at their best, with intervals that cover (numbers for docs/results.md).

    python benchmarks/verdict_table.py [--repeats 10] [--seed 1] [--policy SWEEP_OR_FILE] [--json NAME]

``--policy sweeps/energy6`` pools the four training seeds of the default policy's recipe (the sweep of
docs/results.md) into one `drl` group: its intervals are then over the seeds' means (n = 4).

Every controller behind the EKF (the shipped default policy was trained behind it), on the three
trajectories under `paper`, the sinusoid under `calm`, and the sinusoid on the river plant under
`river`; each a `compare` (asvctl.evaluate.compare, the code behind `asvctl compare`) with its
verdict by mean error and its Pareto front of error vs thrust. Controllers: the shipped policy, the
nominal and offset-free NMPC with their default weights, the offset-free NMPC and the PID with the
presets `asvctl tune` chose (`:config=tuned`, docs/tune.md). Reporting seeds (base 1: the tunes chose on
2000001). Writes benchmarks/results/verdict_table.json and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from asvctl.evaluate import compare

CONTROLLERS = ["drl", "nmpc", "nmpc-offset-free", "nmpc-offset-free:config=tuned", "pid", "pid:config=tuned"]
ROOT = Path(__file__).resolve().parents[1]
SETTINGS = [("sinusoid", "paper", None), ("c-curve", "paper", None), ("line", "paper", None),
            ("sinusoid", "calm", None), ("sinusoid", "river", str(ROOT / "examples" / "plants" / "river.json"))]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--policy", default=None, help="policy file, run folder or sweep folder (default: the shipped one)")
    ap.add_argument("--json", default="verdict_table.json", help="file name under benchmarks/results/")
    args = ap.parse_args()
    out: dict = {"repeats": args.repeats, "seed": args.seed, "estimator": "ekf", "policy": args.policy or "default",
                 "settings": {}}
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for traj, scenario, plant in SETTINGS:
            key = f"{traj}/{scenario}" + ("/river-plant" if plant else "")
            res = compare(CONTROLLERS, traj, scenario=scenario, plant=plant, repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / key.replace("/", "_"), estimator="ekf", policy=args.policy)
            s = res.summary.set_index("controller")
            d = res.differences.set_index(["controller", "metric"])
            drl = res.settings["groups"][res.settings["controllers"][0]]  # "drl", or the sweep's group of seeds
            s = s.rename(index={drl: "drl"})
            d = d.rename(index={drl: "drl"}, level="controller")
            rows = {}
            for c in CONTROLLERS:
                r = s.loc[c]
                row = {k: float(r[k]) for k in ("mean_error", "mean_thrust", "e_ave", "thrust_rate", "power",
                                                "hf_thrust", "chatter")}
                for k in ("mean_error", "mean_thrust"):
                    row[f"{k}_ci"] = [float(r[f"{k}_ci_low"]), float(r[f"{k}_ci_high"])]
                if c != CONTROLLERS[0]:  # minus the policy, paired by repeat
                    for k in ("mean_error", "mean_thrust"):
                        dd = d.loc[(c, k)]
                        row[f"{k}_minus_drl"] = [float(dd.mean_difference), float(dd.ci_low), float(dd.ci_high)]
                rows[c] = row
            ci_n = int(s.loc["drl", "ci_n"])
            out["settings"][key] = {"controllers": rows, "verdict": res.verdict.as_dict(), "drl_ci_n": ci_n,
                                    "drl_ci_method": str(s.loc["drl", "ci_method"]),
                                    "ci": f"95 % Student t, n = {args.repeats} repeats (paired t for differences)"
                                          + (f"; drl pooled over {ci_n} training seeds" if args.policy else "")}
            print(f"{key}: {time.time() - t0:.0f} s", flush=True)
    out["wall_s"] = time.time() - t0
    path = ROOT / "benchmarks" / "results" / args.json
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\n95 % Student t intervals, n = {args.repeats} repeats, EKF in front of every controller, base seed "
          f"{args.seed}")
    print("\n| setting | controller | mean error [m] (95 % CI) | mean thrust [N] (95 % CI) | minus drl: error [m] | "
          "minus drl: thrust [N] | chatter |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for key, block in out["settings"].items():
        for c, r in block["controllers"].items():
            de = r.get("mean_error_minus_drl")
            dt = r.get("mean_thrust_minus_drl")
            fmt = (lambda x, p: f"{x[0]:+.{p}f} [{x[1]:+.{p}f}, {x[2]:+.{p}f}]")
            print(f"| {key} | {c} | {r['mean_error']:.4f} [{r['mean_error_ci'][0]:.4f}, {r['mean_error_ci'][1]:.4f}] "
                  f"| {r['mean_thrust']:.3f} [{r['mean_thrust_ci'][0]:.3f}, {r['mean_thrust_ci'][1]:.3f}] | "
                  f"{fmt(de, 4) if de else '–'} | {fmt(dt, 3) if dt else '–'} | {r['chatter']:.0%} |")
    print("\n| setting | deploy (by mean error) | cannot be told apart | Pareto front (error vs thrust) |")
    print("| --- | --- | --- | --- |")
    for key, block in out["settings"].items():
        v = block["verdict"]
        print(f"| {key} | {v['best']} | {', '.join(v['ties']) or '–'} | {', '.join(v['pareto'])} |")
    print(f"\nwall time {out['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
