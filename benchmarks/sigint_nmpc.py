"""How many Ctrl-Cs reach a running NMPC loop, by SIGINT handling (docs/nmpc.md, asvctl.interrupts).

    python benchmarks/sigint_nmpc.py [--signals 30]

Each mode runs the NMPC in a child process and sends it SIGINTs 0.15 s apart from this one;
the child counts the KeyboardInterrupts that reach its loop. Modes: ``default`` (Python's
handler), ``raising`` (a handler of our own that raises), ``asvctl`` (asvctl.interrupts, as
the CLI installs it). Writes benchmarks/results/sigint_nmpc.json.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time

from _results import emit

CHILD = """
import signal, sys, time
mode = sys.argv[1]
if mode == "raising":
    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGINT, handler)
elif mode == "asvctl":
    from asvctl import interrupts
    interrupts.install()
from asvctl.controllers import ControlContext, make_controller
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory
traj = make_trajectory("sinusoid")
ctrl = make_controller("nmpc")
ctrl.reset(ControlContext(VesselParams(), traj, 0.1))
print("ready", flush=True)
got, k, t0 = 0, 0, time.time()
while True:
    try:  # the whole iteration, the time check too: a Ctrl-C may land anywhere in it
        if time.time() - t0 >= float(sys.argv[2]):
            break
        q = traj(k * 0.1).copy()
        q[3:] = 0.0
        ctrl.act(k * 0.1, q)
        k += 1
    except KeyboardInterrupt:
        got += 1
print(got, flush=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--signals", type=int, default=30)
    n = ap.parse_args().signals
    out = {"signals sent": n}
    for mode in ("default", "raising", "asvctl"):
        child = subprocess.Popen([sys.executable, "-c", CHILD, mode, str(0.15 * n + 2.0)], stdout=subprocess.PIPE,
                                 stderr=subprocess.DEVNULL, text=True)
        assert child.stdout.readline().strip() == "ready"
        for _ in range(n):
            time.sleep(0.15)
            child.send_signal(signal.SIGINT)
        out[f"reached the loop, {mode}"] = int(child.communicate(timeout=120)[0])
    emit("sigint_nmpc", out)


if __name__ == "__main__":
    main()
