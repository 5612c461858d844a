"""``N`` tracking episodes at once on one batched simulator: the environment of ``train --n-envs N``.

:class:`BatchTrackingEnv` is an SB3 ``VecEnv`` whose ``N`` rows are the episodes of
:class:`asvctl.rl.env.TrackingEnv` (same trajectories, starts, reward, observation and episode end),
stepped together: one call of the batched simulator (:class:`asvctl.loop.BatchLoop`, compiled C where it
applies) moves every vessel, and the observation and the reward are computed for all rows in NumPy
(:class:`asvctl.observation.BatchObservations`, :func:`asvctl.rl.reward.batch_reward`, each beside the
one-row definition it restates). A row whose episode ends starts its next one at once (SB3's convention: the
finished episode's last observation is in ``infos[i]["terminal_observation"]``), while the others
go on; :meth:`asvctl.sim.Simulator.restart` draws that row's disturbances afresh.

What it does not do (``train`` refuses these with ``--n-envs`` above 1): domain randomisation (one
plant per row would need a kernel per row), an estimator between measurement and policy, a hybrid's
base controller (each is a per-vessel Python object), and plug-in plant effects (their per-vessel state
cannot be restarted for one row). The random streams: one generator,
seeded by ``seed``, draws every row's episode (trajectory, start, disturbance seed) in the order the
rows start them; the per-step draws (waves, current, noise) come from the batch's own processes.
So a seed gives the same run, but not the episodes a single ``TrackingEnv`` with that seed gives.
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from ..errors import InputError
from ..loop import BatchLoop
from ..model import saturate
from ..observation import BatchObservations
from ..trajectories import random_sinusoid
from .reward import batch_reward


class BatchTrackingEnv(VecEnv):
    """``n`` rows of ``TrackingEnv``'s episodes on one batched simulator (see the module docstring).

    ``template`` is a :class:`asvctl.rl.env.TrackingEnv`: its vessel, scenario, reward, observation,
    trajectory family, episode length and control period are the batch's.
    """

    def __init__(self, template, n: int, seed: int = 0):
        if template.randomize is not None:
            raise InputError("n_envs above 1 does not randomise the plant yet; drop --randomize or use --n-envs 1",
                             argument="n_envs")
        if template.base is not None:
            raise InputError("n_envs above 1 does not run a hybrid's base controller yet; drop --base or use "
                             "--n-envs 1", argument="n_envs")
        if getattr(template.estimator, "name", "none") != "none":
            raise InputError("n_envs above 1 runs without an estimator yet; drop --estimator or use --n-envs 1",
                             argument="n_envs")
        self.render_mode = None  # SB3 asks; the batch does not render (a TrackingEnv does)
        super().__init__(n, template.observation_space, template.action_space)
        self.template = template
        self.params, self.scenario, self.dt = template.params, template.scenario, template.dt
        self.obs_cfg, self.reward_cfg = template.obs_cfg, template.reward_cfg
        self.episode_steps = template.episode_steps
        self.loop = BatchLoop(self.params, self.scenario, n, self.dt)
        self._obs = BatchObservations(self.obs_cfg, self.dt, n)
        self._ref = np.zeros((n, self.episode_steps + 1, 6))
        self.trajectories: list = [None] * n  # each row's episode now
        self._k = np.zeros(n, dtype=int)
        self._f_prev = np.zeros((n, 4))
        self.episode_seeds = np.zeros(n, dtype=np.uint64)
        self._actions = np.zeros((n, 4))
        self.seed(seed)
        self._started = False

    # -- episodes -----------------------------------------------------------
    def seed(self, seed: int | None = None):
        self.np_random = np.random.default_rng(seed)
        return [seed] * self.num_envs

    def _draw(self, rows) -> np.ndarray:
        """Each row's next episode, drawn as TrackingEnv.reset draws one; the rows' starting states."""
        rng, q0 = self.np_random, np.zeros((len(rows), 6))
        t = np.arange(self.episode_steps + 1) * self.dt
        for j, i in enumerate(rows):
            traj = self.template.trajectory_spec
            traj = random_sinusoid(rng) if traj == "random-sinusoid" else self.template._pick_trajectory()
            self._ref[i] = traj(t)
            self.trajectories[i] = traj
            qd = self._ref[i, 0]
            r0, a0 = 0.2 * rng.uniform(), rng.uniform(-math.pi, math.pi)
            q0[j] = (qd[0] + r0 * math.cos(a0), qd[1] + r0 * math.sin(a0),
                     qd[2] + rng.uniform(-math.pi / 4, math.pi / 4), 0.0, 0.0, 0.0)
            self.episode_seeds[i] = int(rng.integers(2 ** 63))
        return q0

    def reset(self):
        rows = np.arange(self.num_envs)
        q0 = self._draw(rows)
        self.loop.reset(q0, int(self.np_random.integers(2 ** 63)))  # the batch's per-step draws
        for i in rows:
            self.loop.restart(i, q0[i], int(self.episode_seeds[i]))
        self._k[:] = 0
        self._f_prev[:] = 0.0
        self._obs.restart(rows, self.loop.measure(), self._ref[:, 0])
        self._started = True
        return self._obs.out.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=float).reshape(self.num_envs, 4)

    def step_wait(self):
        if not self._started:
            raise RuntimeError("reset() the batched environment before stepping it")
        a = saturate(self._actions, 1.0)
        f = a * self.params.f_max  # within the plant's limit: the model is the plant
        self.loop.step(f)
        self._k += 1
        rows = np.arange(self.num_envs)
        k = np.minimum(self._k, self.episode_steps)
        qd = self._ref[rows, k]
        q = self.loop.state
        rewards, out, e_p = batch_reward(q, qd, f, self._f_prev, self.reward_cfg)
        self._f_prev = f
        seen = self.loop.measure()
        self._obs.step(seen, qd, a)
        truncated = (self._k >= self.episode_steps) & ~out
        dones = out | truncated
        obs = self._obs.out.copy()
        thrust = np.abs(f).sum(axis=1)
        infos = [{"e_p": float(e_p[i]), "thrust_abs_sum": float(thrust[i]), "t": float(self._k[i] * self.dt)}
                 for i in rows]
        ended = np.flatnonzero(dones)
        if len(ended):
            for i in ended:
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i])
                infos[i]["episode_seed"] = int(self.episode_seeds[i])
            q0 = self._draw(ended)
            for j, i in enumerate(ended):
                self.loop.restart(i, q0[j], int(self.episode_seeds[i]))
            self._k[ended] = 0
            self._f_prev[ended] = 0.0
            self._obs.restart(ended, self.loop.measure()[ended], self._ref[ended, 0])
            obs[ended] = self._obs.out[ended]
        return obs, rewards.astype(np.float32), dones, infos

    # -- the rest of SB3's VecEnv interface ---------------------------------
    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else indices

    @property
    def rng_state_at_reset(self):
        """The episode stream's state (a checkpoint keeps it; a resumed run starts every row's next episode from it)."""
        return self.np_random.bit_generator.state
