"""Ctrl-C reaches the caller even while CasADi runs (asvctl.interrupts)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from asvctl import interrupts


@pytest.fixture
def installed():
    previous = signal.getsignal(signal.SIGINT)
    interrupts.install()
    yield
    signal.signal(signal.SIGINT, previous)


def test_a_signal_inside_a_protected_section_is_raised_when_it_ends(installed):
    reached_end = False
    with pytest.raises(KeyboardInterrupt):
        with interrupts.protected():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here; it must not raise inside the section
            reached_end = True
    assert reached_end


def test_a_signal_outside_is_raised_at_once(installed):
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)


CHILD = """
import sys, time
from asvctl import interrupts
interrupts.install()  # before CasADi is imported, as the CLI does
from asvctl.controllers import ControlContext, make_controller
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory
traj = make_trajectory("sinusoid")
ctrl = make_controller("nmpc")
ctrl.reset(ControlContext(VesselParams(), traj, 0.1))
print("ready", flush=True)
expected, limit = int(sys.argv[1]), float(sys.argv[2])
got, k, t0 = 0, 0, time.time()
done = False
while not done:
    try:  # the whole loop, its own jumps too (Python runs a signal's handler at a loop's backward jump)
        while True:
            # ends once every signal arrived (a loaded machine may deliver the last one late), or at the limit
            if got >= expected or time.time() - t0 >= limit:
                done = True
                break
            q = traj(k * 0.1).copy()
            q[3:] = 0.0
            ctrl.act(k * 0.1, q)
            k += 1
    except KeyboardInterrupt:
        got += 1
print(got, k, flush=True)
"""


def test_every_ctrl_c_reaches_a_running_nmpc_loop():
    """Without the protected solver call, most SIGINTs are swallowed inside CasADi (measured: 5 of 30)."""
    sent = 10
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(sent), "60"], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    assert child.stdout.readline().strip() == "ready"
    for _ in range(sent):
        time.sleep(0.25)
        child.send_signal(signal.SIGINT)
    out, _ = child.communicate(timeout=90)
    got, steps = map(int, out.split())
    assert got == sent and steps > 20


def test_a_ctrl_c_a_plug_in_swallows_still_ends_an_experiment_at_the_next_run(installed):
    """A controller (user code, not asvctl's) that catches KeyboardInterrupt: the experiment still stops
    before its next run, keeps the run that finished, and says it was interrupted."""
    import numpy as np

    from asvctl.controllers import Controller
    from asvctl.experiment import Arm, Experiment
    from asvctl.trajectories import make_trajectory

    class Swallowing(Controller):
        name = "swallowing"

        def reset(self, ctx):
            self.calls = 0

        def act(self, t, q):
            self.calls += 1
            if self.calls == 5:
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)
                except KeyboardInterrupt:
                    pass
            return np.zeros(4)

    from asvctl.model import VesselParams

    exp = Experiment.grid([Arm(Swallowing, "s")], {"sinusoid": make_trajectory("sinusoid")},
                          plants={"roboat": VesselParams()}, repeats=3, seed=0, duration=2.0)
    result = exp.run(keep_logs=False)
    assert result.interrupted and len(result.runs) == 1
