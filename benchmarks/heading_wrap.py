"""Mean tracking error by reference direction, every controller, noise std 1e-6 (the ±pi fix, docs/nmpc.md).

    python benchmarks/heading_wrap.py

Calm water is rotation-invariant, so each controller should track a sinusoid heading in
any direction equally well; a controller that differences raw wrapped headings does not.
Prints a table and writes benchmarks/results/heading_wrap.json.
"""

from __future__ import annotations

import math

from _results import emit

from asvctl.controllers import make_controller

#: drl runs the paper policy (raw measurements; the default before the energy round), as these figures did
PAPER = {"drl": {"policy": "paper"}}
from asvctl.disturbances import SCENARIOS
from asvctl.evaluate import metrics, run_tracking
from asvctl.trajectories import CCurve, Sinusoid

DIRECTIONS = {"east": 0.0, "north": math.pi / 2, "west": math.pi, "south": -math.pi / 2, "3.0 rad": 3.0}


def main() -> None:
    noisy = SCENARIOS["calm"].with_noise(1e-6)
    out = {}
    for name in ("nmpc", "nmpc-offset-free", "pid", "drl"):
        for label, d in DIRECTIONS.items():
            log = run_tracking(make_controller(name, **PAPER.get(name, {})), Sinusoid(direction=d), scenario=noisy, seed=0, duration=30)
            out[f"{name} sinusoid {label} [m]"] = metrics(log.data).mean_error
        log = run_tracking(make_controller(name, **PAPER.get(name, {})), CCurve(direction=math.pi / 2), scenario=noisy, seed=0)
        out[f"{name} c-curve through pi [m]"] = metrics(log.data).mean_error
    emit("heading_wrap", out)


if __name__ == "__main__":
    main()
