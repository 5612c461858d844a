"""Does a sweep use every core? The same grid on a local Ray of 1 CPU (in sequence) and of all cores.

    python benchmarks/sweep_scaling.py [--runs 4] [--episodes 20] [--cpus 2]

Prints a table and writes benchmarks/results/sweep_scaling.json. Target (issue 12): wall time on
all cores <= 0.55 x the wall time in sequence. Both sweeps run the identical runs (seeds 0..runs-1,
the default DDPG setting, paper scenario) from empty folders, Ray start-up and the evaluation
included; run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import emit


def one(cpus: int, runs: int, episodes: int, folder: Path) -> float:
    cmd = [sys.executable, "-m", "asvctl", "sweep", "train", "--seeds", f"0-{runs - 1}", "--episodes", str(episodes),
           "--eval-every", str(episodes), "--baseline", "none", "--repeats", "1", "--duration", "10",
           "--cpus", str(cpus), "--out", str(folder)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--cpus", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        seq = one(1, args.runs, args.episodes, Path(tmp) / "seq")
        par = one(args.cpus, args.runs, args.episodes, Path(tmp) / "par")
    ratio = par / seq
    emit("sweep_scaling", {"runs": args.runs, "episodes": args.episodes, "cpus": args.cpus,
                           "sequential_wall_s": seq, "parallel_wall_s": par, "ratio": ratio, "target": 0.55,
                           "target_met": "yes" if ratio <= 0.55 else "NO"})

if __name__ == "__main__":
    main()
