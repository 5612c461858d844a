"""Disturbance models: symmetry, signs, statistics, seeding, scenario files."""

import json

import numpy as np
import pytest

from asvctl.disturbances import SCENARIOS, Current, Scenario, Waves, load_scenario, wind_force
from asvctl.errors import ScenarioError
from asvctl.model import VesselParams
from asvctl.sim import Simulator


def test_wind_moment_is_antisymmetric_and_force_symmetric():
    # mirror the relative wind about the hull's x axis: gamma -> -gamma
    beta = np.linspace(-3.0, 3.0, 61)
    X1, Y1, N1 = wind_force(0.0, 0.0, 0.0, 2.0, beta)
    X2, Y2, N2 = wind_force(0.0, 0.0, 0.0, 2.0, -beta)
    np.testing.assert_allclose(X1, X2, atol=1e-15)
    np.testing.assert_allclose(Y1, -Y2, atol=1e-15)
    np.testing.assert_allclose(N1, -N2, atol=1e-15)
    assert np.abs(N1).max() > 1e-3


def test_wind_pushes_the_vessel_downwind():
    q = 0.5 * 1.225 * 2.0 ** 2
    X, Y, _ = wind_force(0.0, 0.0, 0.0, 2.0, 0.0)  # from astern, blowing towards +x
    assert X == pytest.approx(q * 0.60 * 0.045) and abs(Y) < 1e-12
    X, Y, _ = wind_force(0.0, 0.0, 0.0, 2.0, np.pi / 2)  # blowing towards +y (starboard)
    assert Y == pytest.approx(q * 0.9 * 0.09) and abs(X) < 1e-12


def test_steady_current_carries_an_unpowered_vessel():
    sc = Scenario(name="steady", current=Current(v_max=0.2, speed=0.2, mu=0.0, intensity=0.0, direction=np.pi / 2))
    sim = Simulator(VesselParams(), sc)
    sim.reset(np.array([0, 0, 0.4, 0, 0, 0]))
    for _ in range(600):
        sim.step(np.zeros(4))
    q = sim.state[0]
    c, s = np.cos(q[2]), np.sin(q[2])
    ground = np.array([c * q[3] - s * q[4], s * q[3] + c * q[4]])
    np.testing.assert_allclose(ground, [0.0, 0.2], atol=1e-6)
    np.testing.assert_allclose(sim.current_body[0], [0.2 * np.sin(q[2]), 0.2 * np.cos(q[2])], atol=1e-6)


@pytest.mark.parametrize("dt", [0.1, 0.02])
def test_wave_force_statistics_do_not_depend_on_the_step(dt):
    w = Waves(force_std=0.3, moment_std=0.05, w0=0.8, damping=0.1, direction=0.0)
    env = Scenario(name="w", waves=w).make(n=2000, seed=1)
    q = np.zeros((6, 2000))
    for _ in range(int(40 / dt)):
        env.advance(dt, q)
    F, N = env.wave_force()
    assert F.std() == pytest.approx(0.3, rel=0.1)
    assert N.std() == pytest.approx(0.05, rel=0.1)


def test_current_stays_within_its_bounds():
    env = SCENARIOS["paper"].make(n=500, seed=2)
    q = np.zeros((6, 500))
    lo, hi = np.inf, -np.inf
    for _ in range(600):
        env.advance(0.1, q)
        lo, hi = min(lo, env.current_speed.min()), max(hi, env.current_speed.max())
    assert lo >= 0.0 and hi <= 0.2 and hi > 0.15


def test_same_seed_same_draws_different_seed_different():
    def draws(seed):
        env = SCENARIOS["paper"].make(n=1, seed=seed)
        q = np.zeros((6, 1))
        out = []
        for _ in range(50):
            tau, cur = env.forces(q)
            out.append(np.concatenate([tau.ravel(), cur.ravel(), env.measure(q).ravel()]))
            env.advance(0.1, q)
        return np.array(out)

    np.testing.assert_array_equal(draws(5), draws(5))
    assert np.abs(draws(5) - draws(6)).max() > 0.01


def test_scenario_file_round_trip_and_errors(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(SCENARIOS["paper"].to_dict()))
    assert load_scenario(str(path)) == SCENARIOS["paper"]
    path.write_text(json.dumps({"current": {"speed": 0.2, "v_max": 0.2, "direction": 1.0}, "noise_std": 0.01}))
    sc = load_scenario(str(path))
    assert sc.current.direction == 1.0 and sc.noise_std == (0.01,) * 6 and sc.name == "s"
    path.write_text(json.dumps({"wnd": {}}))
    with pytest.raises(ScenarioError, match="unknown keys wnd"):
        load_scenario(str(path))
    path.write_text(json.dumps({"wind": {"speed": "fast"}}))
    with pytest.raises(ScenarioError, match="wind.speed must be a number"):
        load_scenario(str(path))
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(str(tmp_path / "none.json"))
    with pytest.raises(ScenarioError, match="unknown scenario 'stormy'; use one of calm, paper, river or a .json file"):
        load_scenario("stormy")
