"""Simulate the pid controller on the default sinusoid under the `paper` scenario and plot it.

    python examples/simulate_and_plot.py [OUT.png]

Uses the library API only (no CLI).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from asvctl.controllers import make_controller  # noqa: E402
from asvctl.evaluate import metrics, run_tracking  # noqa: E402
from asvctl.trajectories import Sinusoid  # noqa: E402


def main(out: Path) -> None:
    traj = Sinusoid(amplitude=1.0, wavelength=8.0, speed=0.2)
    log = run_tracking(make_controller("pid"), traj, scenario="paper", seed=0, duration=60)
    d, m = log.data, metrics(log.data)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(d.x_ref, d.y_ref, "k--", label="reference")
    ax1.plot(d.x, d.y, label="pid")
    ax1.set(xlabel="x [m]", ylabel="y [m]", title="trajectory", aspect="equal")
    ax1.invert_yaxis()  # y points to starboard (NED-style)
    ax1.legend()
    ax2.plot(d.t, np.hypot(d.x - d.x_ref, d.y - d.y_ref))
    ax2.set(xlabel="t [s]", ylabel="position error [m]", title=f"mean {m.mean_error:.3f} m, E_ave {m.e_ave:.2f} N")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    print(f"mean error {m.mean_error:.4f} m, E_ave {m.e_ave:.3f} N; figure written to {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/example.png"))
