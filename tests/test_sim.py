"""Integration accuracy and closed-loop behaviour of the simulator."""

import numpy as np
import pytest

from asvctl.controllers import make_controller
from asvctl.evaluate import metrics, run_tracking
from asvctl.model import VesselParams
from asvctl.sim import DEFAULT_SUBSTEPS, Simulator, rollout
from asvctl.trajectories import make_trajectory


def _pid_thrusts():
    return run_tracking(make_controller("pid"), make_trajectory("sinusoid"), duration=60).data[["f1", "f2", "f3", "f4"]].to_numpy()


def test_default_substep_is_mm_accurate_over_60_s():
    """The convergence test behind DEFAULT_SUBSTEPS: replay 60 s of pid thrusts with 1 vs 64 substeps."""
    f = _pid_thrusts()
    q0 = np.array([0, 0, make_trajectory("sinusoid")(0.0)[2], 0, 0, 0])
    fine = rollout(Simulator(substeps=64), q0, f)[:, 0]
    coarse = rollout(Simulator(substeps=DEFAULT_SUBSTEPS), q0, f)[:, 0]
    err = np.hypot(*(fine[:, :2] - coarse[:, :2]).T).max()
    assert err < 1e-5  # 0.01 mm; measured ~1e-8 m
    # and the test can fail: a 20x longer step is visibly less accurate
    coarse20 = rollout(Simulator(dt=2.0), q0, f[::20])[:, 0]
    assert np.hypot(*(fine[::20, :2] - coarse20[:, :2]).T).max() > 1e-4


@pytest.mark.parametrize("name", ["sinusoid", "c-curve", "line"])
def test_pid_tracks_in_calm_water(name):
    log = run_tracking(make_controller("pid"), make_trajectory(name), scenario="calm")
    assert metrics(log.data).mean_error < 0.10


def test_paper_disturbances_cost_about_a_quarter_more_effort():
    """docs/simulator.md: the paper's disturbances need about 25 % more control effort than calm water.

    pid on the default sinusoid, five disturbance seeds; measured 1.28-1.39x (mean 1.32x).
    """
    calm = metrics(run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="calm").data)
    ratios, errors = [], []
    for seed in range(5):
        paper = metrics(run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper",
                                     seed=seed).data)
        ratios.append(paper.e_ave / calm.e_ave)
        errors.append(paper.mean_error)
    assert 1.15 <= np.mean(ratios) <= 1.45, ratios
    assert all(1.1 <= r <= 1.6 for r in ratios), ratios
    assert max(errors) < 0.10


def test_paper_scenario_runs_are_seeded():
    """Same seed, same disturbed trajectory to the bit; another seed, another one."""
    p = VesselParams()
    f = np.random.default_rng(0).uniform(-3, 3, (50, 4))
    a = rollout(Simulator(p, make_paper()), np.zeros(6), f, seed=3)
    b = rollout(Simulator(p, make_paper()), np.zeros(6), f, seed=3)
    np.testing.assert_array_equal(a, b)
    c = rollout(Simulator(p, make_paper()), np.zeros(6), f, seed=4)
    assert np.abs(a - c).max() > 1e-3


def make_paper():
    from asvctl.disturbances import SCENARIOS

    return SCENARIOS["paper"]


def _one_process(name):
    """``paper`` with only one of its processes left on (and its measurement noise)."""
    from dataclasses import replace

    from asvctl.disturbances import SCENARIOS, Current, Waves, Wind

    sc = SCENARIOS["paper"]
    off = {"wind": Wind(), "waves": Waves(), "current": Current()}
    return replace(sc, name=name, **{k: v for k, v in off.items() if k != name})


@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize("scenario", ["paper", "river", "wind", "waves", "current"])
def test_the_disturbed_compiled_step_equals_the_numpy_path_step_by_step(scenario, n):
    """Wind, waves and current inside the C kernel: states, the logged forces and current, the process
    states and the measurement (noise) equal the NumPy path on the same seed, every step of 30 s."""
    from asvctl.compiled import c_compiler
    from asvctl.disturbances import SCENARIOS

    if c_compiler() is None:
        pytest.skip("no C compiler: the simulator runs the NumPy path only")
    sc = SCENARIOS.get(scenario) or _one_process(scenario)
    rng = np.random.default_rng(7)
    q0 = rng.normal(size=(n, 6)) * [1, 1, 3, 0.3, 0.3, 0.3]
    f = rng.uniform(-6, 6, size=(300, n, 4))
    sims = [Simulator(scenario=sc, n=n, backend=b) for b in ("numpy", "compiled")]
    for sim in sims:
        sim.reset(q0, seed=12)
    assert sims[1]._kernel is not None and sims[1].backend == "compiled"
    for fk in f:
        seen = []
        for sim in sims:
            sim.step(fk)
            seen.append(np.concatenate([sim.state, sim.tau_env, sim.current_body, sim.measure(),
                                        np.stack(sim.env.wave_force(), axis=1), sim.env.current_speed[:, None]],
                                       axis=1))
        np.testing.assert_allclose(seen[0], seen[1], rtol=0, atol=1e-12)
    assert np.abs(seen[0][:, 6:11]).max() > 0.01  # the disturbances were there


@pytest.mark.parametrize("scenario", ["calm", "paper"])
def test_compiled_kernel_equals_the_numpy_path(scenario):
    from asvctl.compiled import c_compiler
    from asvctl.disturbances import load_scenario

    if c_compiler() is None:
        pytest.skip("no C compiler: the simulator runs the NumPy path only")
    rng = np.random.default_rng(5)
    q0 = rng.normal(size=(16, 6)) * [1, 1, 1, 0.3, 0.3, 0.3]
    f = rng.uniform(-6, 6, size=(60, 16, 4))
    sc = load_scenario(scenario)
    a = rollout(Simulator(scenario=sc, n=16, backend="numpy"), q0, f, seed=2)
    b = rollout(Simulator(scenario=sc, n=16, backend="compiled"), q0, f, seed=2)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert Simulator(n=16)._kernel is not None  # auto picks the kernel when it can
