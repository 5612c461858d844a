"""Each reward term against hand-computed values."""

import math

import numpy as np
import pytest

from asvctl.rl.reward import (RewardConfig, r_action, r_energy, r_heading, r_position, r_yaw_rate, reward,
                              sight_heading)

C = RewardConfig()


def test_position_term():
    assert r_position(0.1, 0.05, C) == pytest.approx(2 ** (-4 * (3 * 0.05 + 1) * 0.1) - 1)
    assert r_position(0.0, 0.3, C) == 0.0


def test_sight_heading_points_to_the_lookahead_point():
    # reference at the origin heading +x, L = 0.5 ahead: sight point (0.5, 0); vessel 0.3 m to +y
    q = np.array([0.0, 0.3, 0.0, 0, 0, 0])
    qd = np.array([0.0, 0.0, 0.0, 0.2, 0, 0])
    assert sight_heading(q, qd, 0.5) == pytest.approx(math.atan2(-0.3, 0.5))
    qd2 = np.array([1.0, 1.0, math.pi / 2, 0.2, 0, 0])  # heading +y: sight point (1, 1.5)
    assert sight_heading(np.zeros(6), qd2, 0.5) == pytest.approx(math.atan2(1.5, 1.0))


def test_heading_term_both_branches():
    assert r_heading(0.3, C) == pytest.approx(math.exp(-0.9))
    assert r_heading(-0.3, C) == pytest.approx(math.exp(-0.9))
    assert r_heading(2.0, C) == pytest.approx(-math.exp(3 * (2.0 - math.pi)))
    # continuous in sign change at pi/2? no: +exp(-3pi/2) just below, -exp(-3pi/2) just above
    assert r_heading(math.pi / 2, C) == pytest.approx(math.exp(-1.5 * math.pi))
    assert r_heading(math.pi / 2 + 1e-9, C) == pytest.approx(-math.exp(-1.5 * math.pi))


def test_yaw_action_energy_terms():
    assert r_yaw_rate(0.3, 0.1, C) == pytest.approx(math.exp(-0.2) - 1)
    f, fp = np.array([1.0, -1.0, 0.5, 0.0]), np.zeros(4)
    assert r_action(f, fp, C) == pytest.approx(math.exp(-0.033 * 2.5) - 1)
    assert r_energy(f, C) == pytest.approx(math.exp(-0.017 * 2.25) - 1)
    # the l1 energy term: the sum of |f_i| that E_ave averages (2.5 here, not 2.25)
    assert r_energy(f, RewardConfig(energy_norm="l1")) == pytest.approx(math.exp(-0.017 * 2.5) - 1)


def test_the_env_and_training_take_the_energy_norm_and_refuse_others():
    from asvctl.errors import InputError
    from asvctl.rl.env import TrackingEnv
    from asvctl.rl.train import TrainConfig

    env = TrackingEnv(scenario="calm", energy_norm="l1", reward_weights={"k5": 0.05, "l5": 1.0})
    env.reset(seed=0)
    _, _, _, _, terms = env.step(np.array([0.5, -0.5, 0.25, 0.0], np.float32))
    assert terms["r_e"] == pytest.approx(math.exp(-0.05 * 6.0 * 1.25) - 1)  # f = 6 N x action
    for make in (lambda: TrackingEnv(energy_norm="l3"), lambda: TrainConfig(energy_norm="abs")):
        with pytest.raises(InputError, match=r"^energy_norm must be one of l2, l1, got '(l3|abs)'$"):
            make()


def test_total_reward_and_the_bound():
    q = np.array([0.1, 0.0, 0.1, 0.25, 0.0, 0.05])
    qd = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    f, fp = np.array([1.0, 1.0, 0.0, 0.0]), np.array([0.5, 1.0, 0.0, 0.0])
    e_p, e_v = 0.1, 0.05
    psi_s = math.atan2(0.0 - 0.0, 0.5 - 0.1)  # sight point (0.5, 0) from (0.1, 0)
    expected = (1.5 * (2 ** (-4 * (3 * e_v + 1) * e_p) - 1) + 0.5 * math.exp(-3 * abs(0.1 - psi_s))
                + 1.0 * (math.exp(-0.05) - 1) + 0.5 * (math.exp(-0.033 * 0.5) - 1) + 0.2 * (math.exp(-0.017 * 2.0) - 1))
    r, out, terms = reward(q, qd, f, fp, C)
    assert r == pytest.approx(expected) and not out
    simple, _, _ = reward(q, qd, f, fp, RewardConfig(kind="simple"))
    assert simple == pytest.approx(1.5 * (2 ** (-4 * (3 * e_v + 1) * e_p) - 1) + 0.5 * math.exp(-3 * abs(0.1 - psi_s)))
    # the -25 boundary at e_p > 1 m
    r, out, _ = reward(np.array([1.0001, 0, 0, 0, 0, 0]), np.zeros(6), f, fp, C)
    assert (r, out) == (-25.0, True)
    r, out, _ = reward(np.array([0.9999, 0, 0, 0, 0, 0]), np.zeros(6), f, fp, C)
    assert out is False and r > -25
