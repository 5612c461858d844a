"""`asvctl run` against `asvctl serve-plant` over loopback Zenoh for 60 s, beside the same controller's offline
`asvctl track` (calm water, the default sinusoid); then pid with 10 % of messages dropped each way and 50 ms
of latency. Prints a table and writes benchmarks/results/live_loop.json.

    python benchmarks/live_loop.py [--duration 60]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asvctl.logs import read_log
from asvctl.metrics import log_metrics

CLI = [sys.executable, "-m", "asvctl"]
CASES = [("pid", "none", []), ("nmpc", "none", []), ("drl", "ekf", []),
         ("pid", "none", ["--drop", "0.1", "--latency", "0.05", "--seed", "3"])]


def port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for controller, estimator, plant_args in CASES:
            p = port()
            plant = subprocess.Popen([*CLI, "serve-plant", "--listen", f"tcp/127.0.0.1:{p}", "--duration",
                                      str(args.duration + 2), *plant_args], stdout=subprocess.PIPE, text=True)
            live = Path(tmp) / f"live-{len(rows)}.parquet"
            t0 = time.time()
            run = subprocess.run([*CLI, "run", controller, "--connect", f"tcp/127.0.0.1:{p}", "--duration",
                                  str(args.duration), "--estimator", estimator, "--out", str(live)],
                                 capture_output=True, text=True)
            wall = time.time() - t0
            served = plant.communicate(timeout=120)[0].strip()
            off = Path(tmp) / f"off-{len(rows)}.parquet"
            subprocess.run([*CLI, "track", "-c", controller, "--duration", str(args.duration), "--estimator",
                            estimator, "--out", str(off)], capture_output=True, text=True, check=True)
            lg = read_log(live)
            m_live, m_off = log_metrics(lg).mean_error, log_metrics(read_log(off)).mean_error
            kinds = {}
            for e in lg.meta["run"]["events"]:
                kinds[e["event"]] = kinds.get(e["event"], 0) + 1
            rows.append({"controller": controller, "estimator": estimator, "plant": " ".join(plant_args) or "-",
                         "steps": len(lg.data), "mean_error_live_m": m_live, "mean_error_offline_m": m_off,
                         "ratio": m_live / m_off, "late_steps": lg.meta["run"]["late_steps"], "events": kinds,
                         "feedback_median_ms": 1e3 * float(lg.data.feedback_time_s.median()),
                         "feedback_max_ms": 1e3 * float(lg.data.feedback_time_s.max()), "returncode": run.returncode,
                         "wall_s": wall, "served": served})
            r = rows[-1]
            print(f"{controller:5s} {estimator:4s} {r['plant']:38s} steps {r['steps']:4d}  live {1e3 * m_live:6.2f} mm"
                  f"  offline {1e3 * m_off:6.2f} mm  ratio {r['ratio']:.3f}  late {r['late_steps']}  "
                  f"feedback median {r['feedback_median_ms']:.2f} ms  events {kinds}", flush=True)
    out = Path(__file__).resolve().parent / "results" / "live_loop.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"duration_s": args.duration, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
