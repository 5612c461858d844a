"""The hybrid controller against the tuned offset-free NMPC and the shipped policy (numbers for docs/hybrid.md).

    python benchmarks/hybrid_table.py POLICY [POLICY ...] [--repeats 10] [--seed 1] [--hybrid SPEC]

The hybrid policies (several training seeds of one recipe) are pooled into one ``hybrid`` group: its
intervals are over the seeds' means. ``--hybrid``: the hybrid's spec each policy is given to (default
``hybrid``: the residual with residual policies, the blend with plain ones); ``--extra``: controllers run in
every setting beside the baselines (the blend's base alone). Every controller behind the EKF; the three trajectories under
`paper`, the sinusoid in calm water (against the offset-free NMPC with its default weights too), on a
plant with a 0.4 s thrust lag the models do not have (`examples/plants/lag04.json`, `paper`) and on
the river plant under `river`. Reporting seeds (base 1: training selected on its own held-out seeds,
the tune on 2000001). Writes benchmarks/results/hybrid_table.json and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from pathlib import Path

from asvctl.controllers import make_controller
from asvctl.errors import AsvctlError
from asvctl.evaluate import ArmSpec, compare, resolve_policies

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ["nmpc-offset-free:config=tuned", "drl"]
SETTINGS = [("sinusoid", "paper", None, []), ("c-curve", "paper", None, []), ("line", "paper", None, []),
            ("sinusoid", "calm", None, ["nmpc-offset-free"]),
            ("sinusoid", "paper", str(ROOT / "examples" / "plants" / "lag04.json"), ["nmpc-offset-free"]),
            ("sinusoid", "river", str(ROOT / "examples" / "plants" / "river.json"), ["nmpc-offset-free"])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="+", help="the hybrid's policy files (training seeds of one recipe: pooled)")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default="hybrid_table.json",
                    help="the result file in benchmarks/results (the default overwrites the committed one)")
    ap.add_argument("--hybrid", default="hybrid", help="the hybrid's spec; each policy is given to it as policy=")
    ap.add_argument("--extra", nargs="*", default=[], help="more controllers in every setting (e.g. the blend's base)")
    ap.add_argument("--raw-extra", nargs="*", default=[],
                    help="controllers run on the raw measurements (no estimator) in every setting, in a compare of "
                         "their own on the same seeds: policies trained that way, as trained (means only)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    try:  # a bad file or spec in one line, before any run
        entries = resolve_policies(args.policies)
        for spec in [args.hybrid, *args.extra, *args.raw_extra]:
            given = {"policy": entries[0].path} if spec == args.hybrid else {}  # the hybrid gets each policy
            make_controller(spec, **given)
    except AsvctlError as exc:
        ap.error(str(exc))
    out: dict = {"command": shlex.join(["python", "benchmarks/hybrid_table.py", *sys.argv[1:]]),
                 "repeats": args.repeats, "seed": args.seed, "estimator": "ekf", "policies": args.policies,
                 "hybrid": args.hybrid, "settings": {}}
    arms = [ArmSpec(args.hybrid, f"hybrid[{e.label}]" if len(entries) > 1 else "hybrid", "hybrid",
                    {"policy": e.path}) for e in entries]  # one policy: its own row, no pooled group
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for traj, scenario, plant, extra in SETTINGS:
            key = f"{traj}/{scenario}" + (f"/{Path(plant).stem}-plant" if plant else "")
            controllers = ["hybrid", *BASELINES, *args.extra, *extra]
            res = compare([*arms, *BASELINES, *args.extra, *extra], traj, scenario=scenario, plant=plant, repeats=args.repeats,
                          seed=args.seed, out_dir=Path(tmp) / key.replace("/", "_"), estimator="ekf")
            s = res.summary.set_index("controller")
            d = res.differences.set_index(["controller", "metric"])
            rows = {}
            for c in controllers:
                r = s.loc[c]
                row = {k: float(r[k]) for k in ("mean_error", "mean_thrust", "e_ave")}
                for k in ("mean_error", "mean_thrust"):
                    row[f"{k}_ci"] = [float(r[f"{k}_ci_low"]), float(r[f"{k}_ci_high"])]
                if c != "hybrid":  # minus the hybrid, paired by repeat
                    for k in ("mean_error", "mean_thrust"):
                        if (c, k) in d.index:
                            e = d.loc[(c, k)]
                            row[f"{k}_minus_hybrid"] = [float(e["mean_difference"]), float(e["ci_low"]),
                                                        float(e["ci_high"])]
                rows[c] = row
            out["settings"][key] = {"controllers": rows, "verdict": res.verdict.as_dict()}
            if args.raw_extra:
                raw = compare(list(args.raw_extra), traj, scenario=scenario, plant=plant, repeats=args.repeats,
                              seed=args.seed, out_dir=Path(tmp) / (key.replace("/", "_") + "-raw"), estimator="none")
                for c, r in raw.summary.set_index("controller").iterrows():
                    rows[f"{c} (raw measurements)"] = {
                        **{k: float(r[k]) for k in ("mean_error", "mean_thrust", "e_ave")},
                        **{f"{k}_ci": [float(r[f"{k}_ci_low"]), float(r[f"{k}_ci_high"])]
                           for k in ("mean_error", "mean_thrust")}}
            print(f"\n{key}")
            print("| controller | mean error [mm] (95 %) | mean thrust [N] | minus hybrid: error [mm] | thrust [N] |")
            print("| --- | --- | --- | --- | --- |")
            for c, row in rows.items():
                lo, hi = row["mean_error_ci"]
                de = row.get("mean_error_minus_hybrid")
                dt = row.get("mean_thrust_minus_hybrid")
                fmt = (lambda v, m=1.0: f"{m * v[0]:+.2f} [{m * v[1]:+.2f}, {m * v[2]:+.2f}]" if v else "")
                print(f"| {c} | {1e3 * row['mean_error']:.2f} [{1e3 * lo:.2f}, {1e3 * hi:.2f}] | "
                      f"{row['mean_thrust']:.3f} | {fmt(de, 1e3)} | {fmt(dt)} |")
    out["wall_s"] = time.time() - t0
    path = ROOT / "benchmarks" / "results" / args.json
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {path} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
