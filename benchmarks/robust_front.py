"""The NMPC's front under `paper` against its robustness, beside the hybrid blend (numbers for docs/hybrid.md).

    python benchmarks/robust_front.py [--r-l1 0.176 0.25 0.35 0.5] [--q-pos 75 100 130]
        [--blend W:R_L1:Q_POS[:POLICY] ...] [--allocation plan least] [--repeats 3] [--seed 2000001]
        [--json robust_front.json]

Each arm runs on the selection seed (the tune's 2000001; no reporting seed), every controller behind the EKF:
the three trajectories under `paper` (its mean error and thrust, as ratios to the tuned offset-free NMPC's
on the same draws), the sinusoid in calm water, and the sinusoid on the two mismatched plants of the hybrid
table (a 0.4 s thrust lag under `paper`, the river plant under `river`). The arms: the tuned offset-free NMPC
with its L1 thrust weight ``r_l1`` and position weight ``q_pos`` set to each pair (``--allocation``: with the
plan's thrusts, and with the least total thrust for the same force and moment), and blends
``W:R_L1:Q_POS[:POLICY]`` (a drl policy, by default the shipped one, at share W on that NMPC, as ``hybrid``).
Writes benchmarks/results/robust_front.json (or ``--json``) and prints a Markdown table, the Pareto-efficient
arms (no other arm at most as bad on all five figures) marked.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from _results import write_result
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import BlendController
from asvctl.errors import AsvctlWarning
from asvctl.evaluate import compare

ROOT = Path(__file__).resolve().parents[1]
TUNED = "nmpc-offset-free:config=tuned"
NOMINAL = ("sinusoid", "c-curve", "line")
MISMATCHED = {"lag": ("paper", ROOT / "examples" / "plants" / "lag04.json"),
              "river": ("river", ROOT / "examples" / "plants" / "river.json")}
FIGURES = ("error_ratio", "thrust_ratio", "calm_error", "lag_error", "river_error")
#: (trajectory, scenario, plant file or None, key) of every setting an arm runs in
SETTINGS = ([(traj, "paper", None, traj) for traj in NOMINAL] + [("sinusoid", "calm", None, "calm")]
            + [("sinusoid", scenario, str(plant), key) for key, (scenario, plant) in MISMATCHED.items()])


def arms(args) -> list:
    out = [make_controller(TUNED)]
    out[0].name = "reference"
    for allocation in args.allocation:
        for l1 in args.r_l1:
            for q in args.q_pos:
                c = make_controller(f"{TUNED},r_l1={l1},q_pos={q},allocation={allocation}")
                c.name = f"nmpc r_l1={l1:g} q_pos={q:g} {allocation}"
                out.append(c)
    for spec in args.blend:
        w, l1, q, *policy = spec.split(":")
        policy = policy[0] if policy else "default"
        c = BlendController(policy, f"{TUNED},r_l1={l1},q_pos={q}", float(w), make_controller,
                            policy_input=args.policy_input)
        c.name = f"blend w={float(w):g} on r_l1={float(l1):g} q_pos={float(q):g}" + (
            f" policy {policy}" if policy != "default" else "")
        out.append(c)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--r-l1", type=float, nargs="+", default=[0.176, 0.25, 0.35, 0.5])
    ap.add_argument("--q-pos", type=float, nargs="+", default=[75.456, 100, 130])
    ap.add_argument("--allocation", nargs="+", default=["plan"], choices=["plan", "least"])
    ap.add_argument("--blend", nargs="*", default=["0.075:0.35:75.456", "0.15:0.35:75.456"])
    ap.add_argument("--policy-input", default="trained", choices=["trained", "estimate", "measurement"],
                    help="what a blend's policy sees (hybrid's policy_input; robust_front.json was run before it "
                         "existed, with estimate)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2000001)
    ap.add_argument("--json", default="robust_front.json",
                    help="the result file: a bare name lies in benchmarks/results (the default overwrites the "
                         "committed one), a path where it says")
    args = ap.parse_args()
    for spec in args.blend:
        parts = spec.split(":")
        try:
            [float(x) for x in parts[:3]]
        except ValueError:
            parts = []
        if len(parts) not in (3, 4):
            ap.error(f"--blend {spec}: give W:R_L1:Q_POS or W:R_L1:Q_POS:POLICY (e.g. 0.1:0.35:100:robust)")
    warnings.filterwarnings("once", category=AsvctlWarning)  # a policy's estimator note once, not per run
    t0 = time.time()
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for traj, scenario, plant, key in SETTINGS:
            res = compare(arms(args), traj, scenario=scenario, plant=plant, repeats=args.repeats, seed=args.seed,
                          out_dir=Path(tmp) / key, estimator="ekf")
            for _, r in res.summary.iterrows():
                rows.setdefault(r["controller"], {})[key] = (float(r["mean_error"]), float(r["mean_thrust"]))
    ref = rows["reference"]
    points = {}
    for label, r in rows.items():
        error = np.mean([r[t][0] / ref[t][0] for t in NOMINAL])
        thrust = np.mean([r[t][1] / ref[t][1] for t in NOMINAL])
        points[label] = {"error_ratio": float(error), "thrust_ratio": float(thrust),
                         "calm_error": r["calm"][0], "lag_error": r["lag"][0], "river_error": r["river"][0],
                         "nominal": {t: r[t] for t in NOMINAL}}
    for label, p in points.items():
        p["efficient"] = not any(all(q[k] <= p[k] for k in FIGURES) and any(q[k] < p[k] for k in FIGURES)
                                 for other, q in points.items() if other != label)
    out = {"command": shlex.join(["python", "benchmarks/robust_front.py", *sys.argv[1:]]), "seed": args.seed,
           "repeats": args.repeats, "estimator": "ekf", "reference": TUNED, "points": points,
           "wall_s": time.time() - t0}
    print("| arm | `paper` error ratio | `paper` thrust ratio | calm [mm] | lag 0.4 s plant [mm] | river plant [mm] | "
          "efficient |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, p in points.items():
        print(f"| {label} | {p['error_ratio']:.3f} | {p['thrust_ratio']:.3f} | {1e3 * p['calm_error']:.2f} | "
              f"{1e3 * p['lag_error']:.1f} | {1e3 * p['river_error']:.1f} | {'yes' if p['efficient'] else ''} |")
    write_result(args.json, out)


if __name__ == "__main__":
    main()
