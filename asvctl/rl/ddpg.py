"""DDPG with a lean update: stable-baselines3's algorithm, its per-step overhead removed (docs/speed.md).

On this project's networks (actor and critic 300-300, minibatch 64) a gradient step is a few dozen small
matrix products; SB3's :meth:`TD3.train` wraps them in per-step work that costs about as much as they do
(a target-policy noise draw DDPG multiplies by zero, a critic gradient the actor's loss computes and the
next step zeroes, one ``polyak_update`` loop per tensor, SB3's ``predict`` for every exploration action).
:class:`LeanDDPG` does the same arithmetic without it:

- the critic's target ``r + (1 - done) gamma Q'(s', mu'(s'))`` and its mean-squared loss, one Adam step;
- the actor's loss ``-Q(s, mu(s))`` differentiated for the actor's parameters only (``torch.autograd.grad``),
  one Adam step: SB3's gradient for the actor's parameters, without the critic's which it discards;
- the targets moved by ``tau`` (``p' (1 - tau) + tau p``, as SB3) in two ``torch._foreach`` calls;
- the exploration action from the actor's network directly (SB3's ``predict`` is observation
  preprocessing, a tensor round trip and the same network).

Same seed, same run: the replay buffer's draws (NumPy's global generator), the exploration noise and
the environment's streams are used exactly as SB3 uses them; ``tests/test_lean_ddpg.py`` trains both
side by side and compares every parameter. Saved models are SB3 DDPG zips (``DDPG.load`` reads them, and
this class reads SB3's).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3 import DDPG


def _no_mode_switch(mode: bool) -> None:
    return None


def _mode_dependent():
    import torch

    return (torch.nn.modules.batchnorm._BatchNorm, torch.nn.modules.dropout._DropoutNd)


class LeanDDPG(DDPG):
    """SB3's DDPG (``policy_delay=1``, no target-policy smoothing, one critic) with a lean gradient step."""

    def _setup_model(self) -> None:
        super()._setup_model()
        self._lean_ready = False

    def _lean_setup(self) -> None:
        # after load() too: the networks are the policy's own modules, looked up once
        critic, actor = self.critic, self.actor
        self._q, self._q_target = critic.q_networks[0], self.critic_target.q_networks[0]
        self._mu, self._mu_target = actor.mu, self.actor_target.mu
        self._actor_params = list(actor.parameters())
        self._sources = [*critic.parameters(), *actor.parameters()]
        self._targets = [*self.critic_target.parameters(), *self.actor_target.parameters()]
        # SB3 switches every module between train and eval mode twice per step (a walk over all of them,
        # about 0.2 ms); the MLP policy has no module whose output depends on the mode
        if not any(isinstance(m, _mode_dependent()) for m in self.policy.modules()):
            self.policy.set_training_mode = _no_mode_switch
        self._lean_ready = True

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        import torch
        import torch.nn.functional as F

        if not self._lean_ready:
            self._lean_setup()
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        q, q_target, mu, mu_target = self._q, self._q_target, self._mu, self._mu_target
        critic_opt, actor_opt = self.critic.optimizer, self.actor.optimizer
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma
            with torch.no_grad():
                next_q = q_target(torch.cat([data.next_observations, mu_target(data.next_observations)], dim=1))
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
            critic_loss = F.mse_loss(q(torch.cat([data.observations, data.actions], dim=1)), target_q)
            critic_opt.zero_grad()
            critic_loss.backward()
            critic_opt.step()
            actor_loss = -q(torch.cat([data.observations, mu(data.observations)], dim=1)).mean()
            grads = torch.autograd.grad(actor_loss, self._actor_params)
            for p, g in zip(self._actor_params, grads):
                p.grad = g
            actor_opt.step()
            with torch.no_grad():  # SB3's polyak_update, in two calls instead of two per tensor
                torch._foreach_mul_(self._targets, 1 - self.tau)
                torch._foreach_add_(self._targets, self._sources, alpha=self.tau)
            critic_losses.append(critic_loss.item())
            actor_losses.append(actor_loss.item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        if self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)  # the uniform warm-up
        import torch

        if not self._lean_ready:
            self._lean_setup()
        with torch.no_grad():
            obs = torch.as_tensor(np.asarray(self._last_obs, dtype=np.float32)).reshape(n_envs, -1)
            action = self._mu(obs).numpy()
        # SB3's own rescaling, so the numbers are its numbers to the last bit (predict unscales the squashed
        # action, _sample_action scales it back, adds the noise, clips and unscales what the env gets)
        policy = self.policy
        scaled = policy.scale_action(policy.unscale_action(action))
        if action_noise is not None:
            scaled = np.clip(scaled + action_noise(), -1, 1)
        return policy.unscale_action(scaled), scaled
