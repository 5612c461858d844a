"""The lean DDPG update (asvctl.rl.ddpg) is stable-baselines3's DDPG: same seed, same parameters."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def _pair(steps: int, n_envs: int = 1):
    from stable_baselines3 import DDPG
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    from asvctl.rl.ddpg import LeanDDPG
    from asvctl.rl.train import TrainConfig, make_env

    models = []
    for cls in (DDPG, LeanDDPG):
        torch.manual_seed(0)
        np.random.seed(0)
        venv = DummyVecEnv([lambda: make_env(TrainConfig(seed=0)) for _ in range(n_envs)])
        venv.seed(0)
        model = cls("MlpPolicy", venv, learning_rate=1e-3, buffer_size=10_000, learning_starts=100, batch_size=32,
                    tau=0.005, gamma=0.98, train_freq=(2, "step"), gradient_steps=2,
                    policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu", verbose=0,
                    action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(4), 0.15 * np.ones(4), theta=0.2, dt=1.0))
        model.set_logger(Logger(None, []))  # SB3 would make a log folder in /tmp for every model
        model.start = [p.detach().clone() for p in model.actor.parameters()]
        model.learn(total_timesteps=steps)
        models.append(model)
    return models


@pytest.mark.parametrize("n_envs", [1, 3])
def test_lean_ddpg_trains_exactly_as_sb3(n_envs):
    sb3, lean = _pair(420, n_envs)
    assert lean._n_updates == sb3._n_updates > 100
    rb_a, rb_b = sb3.replay_buffer, lean.replay_buffer
    assert rb_a.pos == rb_b.pos
    np.testing.assert_array_equal(rb_a.actions[:rb_a.pos], rb_b.actions[:rb_b.pos])  # exploration: same numbers
    np.testing.assert_array_equal(rb_a.observations[:rb_a.pos], rb_b.observations[:rb_b.pos])
    for name in ("actor", "critic", "actor_target", "critic_target"):
        a = dict(getattr(sb3, name).named_parameters())
        b = dict(getattr(lean, name).named_parameters())
        assert a.keys() == b.keys()
        for k in a:
            # bit for bit: the same products and sums in the same order
            np.testing.assert_array_equal(b[k].detach().numpy(), a[k].detach().numpy(), err_msg=f"{name}.{k}")
    # and the networks did move (a test of equality between two frozen copies would pass too)
    moved = max(float((p - q).detach().abs().max()) for p, q in zip(lean.actor.parameters(), lean.start))
    assert moved > 1e-3


def test_lean_ddpg_reads_sb3_zips(tmp_path):
    from stable_baselines3 import DDPG

    from asvctl.rl.ddpg import LeanDDPG

    sb3, _ = _pair(150)
    sb3.save(tmp_path / "m.zip")
    lean = LeanDDPG.load(tmp_path / "m.zip", device="cpu")
    obs = np.zeros((1, sb3.observation_space.shape[0]), np.float32)
    np.testing.assert_array_equal(lean.predict(obs, deterministic=True)[0], sb3.predict(obs, deterministic=True)[0])
    lean.save(tmp_path / "l.zip")
    assert type(DDPG.load(tmp_path / "l.zip", device="cpu")) is DDPG
