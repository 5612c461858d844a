"""Physics checks of the vessel model against independent references."""


import numpy as np
import pytest

from asvctl.errors import VesselFileError
from asvctl.model import (VesselParams, casadi_dynamics, casadi_rk4_step, dynamics, kinetic_energy,
                          read_vessel_file, save_vessel)
from asvctl.sim import Simulator, rollout

P = VesselParams()


@pytest.mark.parametrize("F", [0.5, 2.0, 4.0])
def test_steady_surge_speed_is_2F_over_d11(F):
    sim = Simulator(P)
    traj = rollout(sim, np.zeros(6), np.tile([F, F, 0, 0], (600, 1)))  # 60 s >> m11/d11 = 2 s
    u = traj[-1, 0, 3]
    assert u == pytest.approx(2 * F / P.d11, rel=1e-9)
    assert abs(traj[-1, 0, 4]) < 1e-12 and abs(traj[-1, 0, 5]) < 1e-12


def test_surge_transient_matches_first_order_solution():
    # u(t) = (2F/d11)(1 - exp(-t d11/m11)) from rest: RK4 at dt=0.1 is exact to ~1e-7
    F = 3.0
    traj = rollout(Simulator(P), np.zeros(6), np.tile([F, F, 0, 0], (50, 1)))
    t = np.arange(51) * 0.1
    expected = 2 * F / P.d11 * (1 - np.exp(-t * P.d11 / P.m11))
    np.testing.assert_allclose(traj[:, 0, 3], expected, atol=1e-6)


def test_saturation_caps_steady_speed():
    traj = rollout(Simulator(P), np.zeros(6), np.tile([50.0, 50.0, 0, 0], (600, 1)))
    assert traj[-1, 0, 3] == pytest.approx(2 * P.f_max / P.d11, rel=1e-9)


def test_thrust_lag_matches_analytic_second_order_response():
    T = 0.5
    p = VesselParams(thrust_lag=T)
    F = 2.0
    traj = rollout(Simulator(p), np.zeros(6), np.tile([F, F, 0, 0], (40, 1)))
    t = np.arange(41) * 0.1
    tm = p.m11 / p.d11
    # m u' + d u = 2F (1 - e^{-t/T}), u(0)=0
    expected = 2 * F / p.d11 * (1 - (tm * np.exp(-t / tm) - T * np.exp(-t / T)) / (tm - T))
    np.testing.assert_allclose(traj[:, 0, 3], expected, atol=2e-5)


def test_coriolis_does_no_work():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(200, 6))
    qdot = dynamics(q, np.zeros((200, 4)), P)
    nu, nudot = q[:, 3:], qdot[:, 3:]
    power = (nu * nudot * np.array([P.m11, P.m22, P.m33])).sum(1)  # d/dt 1/2 nu^T M nu
    dissipation = (nu ** 2 * np.array([P.d11, P.d22, P.d33])).sum(1)
    np.testing.assert_allclose(power, -dissipation, rtol=1e-12, atol=1e-12)


def test_energy_decays_at_the_dissipation_rate_along_a_trajectory():
    q0 = np.array([0, 0, 0.3, 0.8, -0.4, 0.6])
    sim = Simulator(P, dt=0.01)
    traj = rollout(sim, q0, np.zeros((1000, 4)))[:, 0]
    E = kinetic_energy(traj, P)
    diss = (traj[:, 3:] ** 2 * np.array([P.d11, P.d22, P.d33])).sum(1)
    # E(T) - E(0) = -integral nu^T D nu dt (Simpson's rule on the 0.01 s grid)
    from scipy.integrate import simpson

    assert E[-1] - E[0] == pytest.approx(-simpson(diss, dx=0.01), rel=1e-6)


def test_batch_equals_single_runs():
    rng = np.random.default_rng(3)
    n = 5
    q0 = rng.normal(size=(n, 6)) * [1, 1, 1, 0.3, 0.3, 0.3]
    f = rng.uniform(-6, 6, size=(80, n, 4))
    batch = rollout(Simulator(P, n=n), q0, f)
    for i in range(n):
        single = rollout(Simulator(P), q0[i], f[:, i])
        np.testing.assert_allclose(batch[:, i], single[:, 0], rtol=0, atol=1e-12)


def test_numpy_and_casadi_dynamics_agree():
    rng = np.random.default_rng(4)
    fn = casadi_dynamics(P)
    step = casadi_rk4_step(P, 0.1)
    for _ in range(50):
        q, f, te, cur = rng.normal(size=6) * 2, rng.uniform(-6, 6, 4), rng.normal(size=3), rng.normal(size=2) * 0.2
        ref = dynamics(q, f, P, tau_env=te, current=cur)
        np.testing.assert_allclose(np.array(fn(q, f, te, cur)).ravel(), ref, rtol=1e-12, atol=1e-12)
    # the discrete RK4 step agrees with the simulator's (float path)
    q0, f = np.array([0.1, -0.2, 0.3, 0.4, 0.1, -0.2]), np.array([1.0, 2.0, -1.0, 0.5])
    sim_next = rollout(Simulator(P), q0, f[None])[-1, 0]
    np.testing.assert_allclose(np.array(step(q0, f, np.zeros(3), np.zeros(2))).ravel(), sim_next, atol=1e-12)


def test_vessel_file_round_trip(tmp_path):
    p = VesselParams(m11=20, d22=13.5, thrust_lag=0.2)
    path = tmp_path / "v.json"
    save_vessel(path, p, {"method": "test"})
    back, ident = read_vessel_file(path)
    assert back == p and ident == {"method": "test"}


@pytest.mark.parametrize("content, message", [
    ("{", "is not valid JSON"),
    ('{"m11": 1}', 'lacks "schema": "asvctl.vessel/1"'),
    ('{"schema": "asvctl.vessel/1", "m11": 12}', "is missing m22, m33, d11, d22, d33, a, b, f_max"),
    ('{"schema": "asvctl.vessel/1", "m11": -1, "m22": 1, "m33": 1, "d11": 1, "d22": 1, "d33": 1, "a": 1, "b": 1, "f_max": 1}',
     "vessel parameter m11 must be a positive finite number"),
    ('{"schema": "asvctl.vessel/1", "m11": "x", "m22": 1, "m33": 1, "d11": 1, "d22": 1, "d33": 1, "a": 1, "b": 1, "f_max": 1}',
     "m11 must be a number, got 'x'"),
    ('{"schema": "asvctl.vessel/1", "mass11": 1, "m11": 1, "m22": 1, "m33": 1, "d11": 1, "d22": 1, "d33": 1, "a": 1, "b": 1, "f_max": 1}',
     "unknown keys mass11"),
])
def test_vessel_file_validation(tmp_path, content, message):
    path = tmp_path / "v.json"
    path.write_text(content)
    with pytest.raises(VesselFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_vessel_file(path)


def test_missing_vessel_file(tmp_path):
    with pytest.raises(VesselFileError, match="does not exist"):
        read_vessel_file(tmp_path / "nope.json")
