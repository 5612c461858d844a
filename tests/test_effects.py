"""Plant effects declare their backends; a user's own effect and disturbance process in their own file."""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.disturbances import load_scenario
from asvctl.effects import BUILTIN, unsupported
from asvctl.errors import InputError
from asvctl.model import VesselParams
from asvctl.sim import Simulator

runner = CliRunner()

TOYS = '''
from dataclasses import dataclass

import numpy as np

from asvctl.effects import PlantEffect


class HalfThrust(PlantEffect):
    """A toy actuator effect: the thrusters deliver half of what they are asked for."""

    name = "half-thrust"

    def actuate(self, f):
        return 0.5 * f


@dataclass(frozen=True)
class PushSettings:
    force: float = 1.0


class Push(PlantEffect):
    """A toy disturbance process: a steady surge force of random sign, drawn from its own stream."""

    name = "push"
    Settings = PushSettings

    def reset(self, rng, n, dt):
        self.sign = rng.choice([-1.0, 1.0], size=n)

    def force(self, q, f):
        return np.stack([self.settings.force * self.sign, np.zeros(len(self.sign)), np.zeros(len(self.sign))])
'''


@pytest.fixture()
def toys(tmp_path):
    path = tmp_path / "toys.py"
    path.write_text(textwrap.dedent(TOYS))
    return str(path)


def test_every_built_in_effect_is_declared_and_the_compiled_step_refuses_what_it_lacks():
    declared = {f for e in BUILTIN for f in e.fields}
    assert declared == set(VesselParams.EFFECTS) - {"effects"}  # a new field must be declared here
    lag = VesselParams(thrust_lag=0.2)
    assert unsupported(lag, "compiled") == ["thrust_lag"]
    with pytest.raises(InputError, match="backend 'compiled' does not implement the plant effect 'thrust_lag'"):
        Simulator(lag, load_scenario("paper"), backend="compiled")
    auto = Simulator(lag, load_scenario("paper"))
    assert auto.backend == "numpy" and auto.backend_reason == "the compiled step does not implement thrust_lag"
    assert Simulator(VesselParams(dead_band=0.1), load_scenario("paper")).backend in ("compiled", "numpy")


def test_a_users_actuator_effect_acts_and_takes_the_numpy_path(toys):
    """Half the thrust delivered equals half the thrust commanded, state for state."""
    sim = Simulator(VesselParams(effects=(f"{toys}:HalfThrust",)), load_scenario("calm"))
    ref = Simulator(VesselParams(), load_scenario("calm"), backend="numpy")
    assert sim.backend == "numpy" and "half-thrust" in sim.backend_reason
    with pytest.raises(InputError, match="does not implement the plant effect 'half-thrust'"):
        Simulator(VesselParams(effects=(f"{toys}:HalfThrust",)), load_scenario("calm"), backend="compiled")
    for s in (sim, ref):
        s.reset(np.zeros(6), 0)
    f = np.array([2.0, 1.0, 0.5, -0.5])
    for _ in range(30):
        sim.step(f)
        ref.step(0.5 * f)
    np.testing.assert_allclose(sim.state, ref.state, atol=1e-12)


def test_a_users_disturbance_process_matches_the_analytic_surge_response(toys):
    """A steady surge force F on a vessel at rest: u(t) = s F / d11 (1 - exp(-d11 t / m11))."""
    p = VesselParams(effects=(f"{toys}:Push:force=1.5",))
    sim = Simulator(p, load_scenario("calm"))
    sim.reset(np.zeros(6), 7)
    sign = sim._plugins[0].sign[0]
    for _ in range(50):
        sim.step(np.zeros(4))
    expect = sign * 1.5 / p.d11 * (1 - math.exp(-p.d11 * 5.0 / p.m11))
    assert sim.state[0, 3] == pytest.approx(expect, rel=1e-6)
    # its draws come from a stream of its own: the scenario's noise is drawn as without it
    plain, pushed = Simulator(VesselParams(), load_scenario("paper")), Simulator(p, load_scenario("paper"))
    for s in (plain, pushed):
        s.reset(np.zeros(6), 3)
    np.testing.assert_array_equal(plain.measure(), pushed.measure())


def test_a_vessel_file_names_the_effect_and_the_log_says_which_simulator_ran(toys, tmp_path):
    vessel = {"schema": "asvctl.vessel/1", **VesselParams().to_dict(), "effects": [f"{toys}:HalfThrust"]}
    (tmp_path / "v.json").write_text(json.dumps(vessel))
    out = tmp_path / "t.parquet"
    res = runner.invoke(app, ["track", "--plant", str(tmp_path / "v.json"), "--duration", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    import pyarrow.parquet as pq

    meta = json.loads(pq.read_schema(out).metadata[b"asvctl"])
    assert meta["simulator"] == {"backend": "numpy", "reason": "the compiled step does not implement half-thrust"}
    assert meta["plant"]["effects"] == [f"{toys}:HalfThrust"] and "effects" not in meta["vessel"]
    (tmp_path / "bad.json").write_text(json.dumps({**vessel, "effects": [f"{toys}:Nothing"]}))
    bad = runner.invoke(app, ["track", "--plant", str(tmp_path / "bad.json"), "--out", str(tmp_path / "b.parquet")])
    assert bad.exit_code == 2 and "has no 'Nothing'" in bad.output
