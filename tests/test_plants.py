"""Plants beyond the linear model: each effect against an independent closed-form or shifted reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asvctl.errors import VesselFileError
from asvctl.model import VesselParams, read_vessel_file, save_vessel
from asvctl.sim import Simulator

ROBOAT = VesselParams()


def _surge_speed(p, thrust, seconds=120.0, backend="numpy"):
    sim = Simulator(p, backend=backend)
    sim.reset(np.zeros(6))
    for _ in range(int(seconds / 0.1)):
        sim.step(np.array([thrust, thrust, 0.0, 0.0]))
    return sim.state[0, 3]


def test_quadratic_drag_gives_the_closed_form_steady_speed():
    """d u + dq u^2 = F at steady state."""
    p = VesselParams(dq11=20.0)
    F = 2 * 3.0
    expected = (-p.d11 + math.sqrt(p.d11 ** 2 + 4 * p.dq11 * F)) / (2 * p.dq11)
    assert _surge_speed(p, 3.0) == pytest.approx(expected, rel=1e-6)
    assert _surge_speed(ROBOAT, 3.0) == pytest.approx(F / ROBOAT.d11, rel=1e-6)


def test_reverse_efficiency_and_dead_band():
    p = VesselParams(reverse_efficiency=0.6)
    assert _surge_speed(p, -3.0) == pytest.approx(-0.6 * 6.0 / p.d11, rel=1e-6)
    assert _surge_speed(p, 3.0) == pytest.approx(6.0 / p.d11, rel=1e-6)
    q = VesselParams(dead_band=0.5)
    assert _surge_speed(q, 0.4) == 0.0
    assert _surge_speed(q, 0.6) == pytest.approx(1.2 / q.d11, rel=1e-6)


def test_delays_shift_the_response_and_the_measurement_by_whole_steps():
    rng = np.random.default_rng(0)
    thrusts = rng.uniform(-6, 6, (60, 4))

    def run(p):
        sim = Simulator(p, backend="numpy")
        sim.reset(np.zeros(6))
        states, meas = [], []
        for f in thrusts:
            states.append(sim.state[0])
            meas.append(sim.measure()[0])
            sim.step(f)
        return np.array(states), np.array(meas)

    base, _ = run(ROBOAT)
    delayed, _ = run(VesselParams(actuation_delay=3))
    np.testing.assert_allclose(delayed[:3], 0.0, atol=1e-15)  # nothing happens for three steps
    np.testing.assert_allclose(delayed[3:], base[:-3], atol=1e-12)  # then the same response, three steps late
    states, meas = run(VesselParams(measurement_delay=2))
    np.testing.assert_allclose(meas[2:], states[:-2], atol=0)
    np.testing.assert_allclose(meas[:2], 0.0)


def test_the_fast_backends_are_kept_for_linear_vessels_only():
    assert Simulator(ROBOAT).backend == "float"
    for effect in ({"dq22": 1.0}, {"thrust_lag": 0.2}, {"dead_band": 0.1}, {"measurement_delay": 1}):
        assert Simulator(VesselParams(**effect)).backend != "float", effect
    assert VesselParams(dq11=3.0, dead_band=0.2).linear() == ROBOAT


def test_vessel_files_carry_the_effects_and_refuse_impossible_ones(tmp_path):
    river = VesselParams(dq11=10.0, reverse_efficiency=0.7, dead_band=0.1, actuation_delay=1, measurement_delay=2)
    save_vessel(tmp_path / "v.json", river)
    back, _ = read_vessel_file(tmp_path / "v.json")
    assert back == river and isinstance(back.actuation_delay, int)
    for bad, message in [({"reverse_efficiency": 0.0}, "reverse_efficiency must be in (0, 1], got 0.0"),
                         ({"reverse_efficiency": 1.5}, "reverse_efficiency must be in (0, 1], got 1.5"),
                         ({"dq11": -1.0}, "dq11 must be in [0, 1000], got -1.0"),
                         ({"dead_band": 7.0}, "dead_band must be in [0, 6] N, got 7.0"),
                         ({"actuation_delay": 1.5}, "actuation_delay must be a whole number of control steps"),
                         ({"measurement_delay": 51}, "measurement_delay must be a whole number of control steps")]:
        with pytest.raises(VesselFileError) as exc:
            VesselParams(**bad)
        assert message in str(exc.value)
