"""Gymnasium environment for trajectory tracking (``asvctl/Tracking-v0``)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..disturbances import Scenario, load_scenario
from ..loop import Loop
from ..model import VesselParams, load_vessel, saturate, wrap_angle
from ..sim import DT
from ..trajectories import Trajectory, make_trajectory, random_sinusoid
from ..observation import ObsConfig, ObservationBuilder
from .reward import RewardConfig, reward


class TrackingEnv(gym.Env):
    """
    ## Description

    A four-thruster holonomic surface vessel (default: the MIT quarter-scale
    Roboat) must follow a reference trajectory under wind, waves, current and
    measurement noise, in the asvctl simulator (10 Hz control, RK4).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``: the four thrusts divided by ``f_max``.

    | Num | Action | Unit |
    |-----|--------|------|
    | 0 | left thruster f1 / f_max | - |
    | 1 | right thruster f2 / f_max | - |
    | 2 | bow thruster f3 / f_max | - |
    | 3 | stern thruster f4 / f_max | - |

    ## Observation Space

    ``Box(-high, high, (14 H + 2,), float32)`` (``+ 2`` with the error integral), built by
    :class:`asvctl.observation.ObservationBuilder` from the estimate of the *measured* state;
    frames newest first. ``high`` is exact where the value is bounded (sin, cos, actions) and a
    generous physical bound elsewhere (:meth:`asvctl.observation.ObsConfig.bounds`).

    | Num (frame k) | Observation | Unit |
    |-----|-------------|------|
    | 0, 1 | position error p_d - p in the body frame | m |
    | 2, 3 | sin, cos of the heading error psi_d - psi | - |
    | 4-6 | body velocities u, v, r | m/s, m/s, rad/s |
    | 7-9 | reference velocities u_d, v_d, r_d | m/s, m/s, rad/s |
    | 10-13 | previous action | - |
    | last 2 | leaky integral of the position error, body frame | m s |

    ## Rewards

    The paper's five-term reward (:mod:`asvctl.rl.reward`), or its two-term ``simple``
    ablation, computed on the true state; -25 when the position error exceeds 1 m.

    ## Starting State

    A trajectory of the chosen family (``random-sinusoid``: random amplitude, wavelength,
    speed and direction); the vessel starts at rest within 0.2 m of its first point, with a
    heading within ±45° of the reference heading.

    ``reset(options={"q0": q0, "disturbance_seed": s})`` starts at the state ``q0`` (shape (6,)) and
    seeds the episode's disturbances and noise with ``s`` (an evaluation that must match a
    :func:`asvctl.loop.run_tracking` run); the episode's other draws happen as usual.

    ## Episode End

    Terminated when the position error exceeds ``e_bound`` (1 m); truncated after
    ``episode_s`` (30 s, 300 steps). ``gymnasium.make`` registers ``max_episode_steps=300`` (the
    default episode); pass ``max_episode_steps`` with another ``episode_s``.

    ## Info

    The reward's terms (``r_p``, ``r_psi``, ``r_w``, ``r_a``, ``r_e``), the position error ``e_p`` [m],
    ``heading_error`` psi - psi_d [rad], ``thrust_abs_sum`` sum |f_i| [N] of the step and ``t`` [s].

    ## Arguments

    ``gymnasium.make("asvctl/Tracking-v0", vessel=None, scenario="paper", trajectory="random-sinusoid",
    reward="paper", history=2, integral=True, lookahead=0.5, episode_s=30.0, obs_noise=None,
    render_mode=None)``

    * ``vessel``: vessel file path or :class:`VesselParams` (Roboat defaults when None)
    * ``scenario``: ``calm``, ``paper``, a JSON file or a :class:`Scenario`
    * ``trajectory``: ``random-sinusoid`` or a fixed family name / :class:`Trajectory`
    * ``energy_norm``: the reward's energy term over ``sum f_i^2`` (``l2``, the paper's) or ``sum |f_i|`` (``l1``)
    * ``obs_noise``: measurement noise std on all six state components (overrides the scenario's)
    * ``randomize``: a :class:`asvctl.randomize.Randomization` (or spec file / dict): each episode
      simulates a plant drawn around ``vessel`` (the model); None simulates the vessel itself
    * ``estimator``: name or spec of the estimator between the measurement and the policy (:mod:`asvctl.estimators`)
    * ``dt``: control period [s]
    * ``base``: a controller spec (e.g. ``nmpc-offset-free``) inside the loop: the action is then a correction
      ``base_scale * f_max * action`` added to its thrusts, and the observation ends with them (a hybrid
      policy, :mod:`asvctl.controllers.hybrid`)
    * ``render_mode``: ``None`` or ``"rgb_array"`` (a 480x480 frame: the reference, the path so far,
      the vessel and its heading), so ``gymnasium.wrappers.RecordVideo`` works

    ## Version History

    * v0: initial version (finite observation bounds, ``max_episode_steps`` and the step's metrics in
      ``info`` added without changing the dynamics, the reward or the observation).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}

    def __init__(self, vessel: str | VesselParams | None = None, scenario: str | Scenario = "paper",
                 trajectory: str | Trajectory = "random-sinusoid", reward: str = "paper", history: int = 2,
                 integral: bool = True, lookahead: float = 0.5, episode_s: float = 30.0,
                 obs_noise: float | None = None, render_mode: str | None = None, randomize=None,
                 estimator: str = "none", reward_weights: dict | None = None, energy_norm: str = "l2",
                 dt: float = DT, base: str | None = None, base_scale: float = 0.5):
        super().__init__()
        from ..errors import InputError
        from ..estimators import make_estimator
        from ..randomize import load_randomization
        from .reward import REWARDS, check_weights

        self.estimator = make_estimator(estimator)
        self.randomize = load_randomization(randomize)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(f"unknown render_mode {render_mode!r}; use None or 'rgb_array'", argument="render_mode")
        if reward not in REWARDS:
            raise InputError(f"unknown reward '{reward}'; use one of {', '.join(REWARDS)}", argument="reward")
        self.render_mode = render_mode
        self._path: list[tuple[float, float]] = []
        self.params = vessel if isinstance(vessel, VesselParams) else load_vessel(vessel)
        if self.randomize is not None:
            self.randomize.check(self.params)
        sc = load_scenario(scenario)
        self.scenario = sc if obs_noise is None else sc.with_noise(obs_noise)
        self.trajectory_spec = trajectory
        self.reward_cfg = RewardConfig(kind=reward, lookahead=lookahead, energy_norm=energy_norm,
                                       **(check_weights(reward_weights) if reward_weights else {}))
        self.obs_cfg = ObsConfig(history=history, integral=integral, base=bool(base))
        # a hybrid's base controller inside the loop: the action is a correction of up to base_scale * f_max
        self.base, self.base_scale = None, float(base_scale)
        if base:
            from ..controllers import make_controller

            if not 0 < self.base_scale <= 2:
                raise InputError(f"base_scale must be in (0, 2], got {base_scale:g}", argument="base_scale")
            self.base = make_controller(base)
        self.dt = float(dt)
        self.episode_steps = int(round(episode_s / self.dt))
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        high = self.obs_cfg.bounds()
        self.observation_space = gym.spaces.Box(-high, high, (self.obs_cfg.size,), np.float32)
        self.plant = self.params
        # the one closed loop (asvctl.loop), with the agent in the controller's seat
        self.loop = Loop(self.params, self.params, self.scenario, self.estimator, self.dt)
        self._obs = ObservationBuilder(self.obs_cfg, self.dt)

    def _pick_trajectory(self) -> Trajectory:
        spec = self.trajectory_spec
        if isinstance(spec, Trajectory):
            return spec
        if spec == "random-sinusoid":
            return random_sinusoid(self.np_random)
        return make_trajectory(spec)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        # the stream's position before this episode's draws: a training checkpoint restores it,
        # so a resumed run starts with the episode an uninterrupted run would have had next
        self.rng_state_at_reset = rng.bit_generator.state
        self.traj = self._pick_trajectory()
        # the episode's reference in one vectorised call (one step then reads a row)
        self._ref = self.traj(np.arange(self.episode_steps + 1) * self.dt)
        qd = self._ref[0]
        r0, a0 = 0.2 * rng.uniform(), rng.uniform(-math.pi, math.pi)
        q0 = np.array([qd[0] + r0 * math.cos(a0), qd[1] + r0 * math.sin(a0),
                       qd[2] + rng.uniform(-math.pi / 4, math.pi / 4), 0.0, 0.0, 0.0])
        self.episode_seed = int(rng.integers(2 ** 63))  # seeds this episode's disturbances and noise
        options = options or {}
        if "q0" in options:  # a given start (the draws above still happen: the stream stays the same)
            q0 = np.asarray(options["q0"], dtype=float).reshape(6)
        if "disturbance_seed" in options:
            self.episode_seed = int(options["disturbance_seed"])
        if self.randomize is not None:  # drawn last, so a spec does not shift the draws above
            self.plant = self.randomize.draw(rng, self.params)
            self.loop = Loop(self.plant, self.params, self.scenario, self.estimator, self.dt)
        self._k = 0
        self._f_prev = np.zeros(4)
        self._path = [(q0[0], q0[1])]
        seen = self.loop.reset(q0, self.episode_seed)
        if self.base is not None:
            from ..controllers.base import ControlContext
            from ..loop import disturbance_source

            self.base.reset(ControlContext(self.params, self.traj, self.dt, self.episode_seed % 2 ** 32,
                                           **disturbance_source(self.loop.estimator)))
            self._fb = self._base_thrust(0.0, seen)
            return self._obs.reset(seen, qd, self._fb / self.params.f_max), {}
        return self._obs.reset(seen, qd), {}

    def _base_thrust(self, t: float, seen: np.ndarray) -> np.ndarray:
        return saturate(np.asarray(self.base.act(t, seen), dtype=float), self.params.f_max)

    def step(self, action):
        a = saturate(np.asarray(action, dtype=float), 1.0)
        f_max = self.params.f_max
        if self.base is not None:  # the base's thrusts plus the correction; the base is told what was sent
            cmd = saturate(self._fb + self.base_scale * f_max * a, f_max)
            self.base.applied(cmd)
            a = cmd / f_max  # the observation's previous action: what the thrusters were asked for
        else:
            cmd = a * f_max
        # the model's f_max scales, the plant's saturates (a no-op, skipped, when the plant is at least as strong)
        seen = self.loop.step(cmd, f_max <= self.plant.f_max)
        f = self.loop.thrust
        self._k += 1
        qd = self._ref[self._k] if self._k < len(self._ref) else self.traj(self._k * self.dt)
        q = self.loop.state
        self._path.append((q[0], q[1]))
        r, out, terms = reward(q, qd, f, self._f_prev, self.reward_cfg)
        self._f_prev = f
        if self.base is not None:
            self._fb = self._base_thrust(self._k * self.dt, seen)
            obs = self._obs(seen, qd, a, self._fb / f_max)
        else:
            obs = self._obs(seen, qd, a)
        truncated = self._k >= self.episode_steps and not out
        f1, f2, f3, f4 = f.tolist()  # Python floats: the step is training's hot path
        info = {**terms, "t": self._k * self.dt, "thrust_abs_sum": abs(f1) + abs(f2) + abs(f3) + abs(f4),
                "heading_error": wrap_angle(float(q[2] - qd[2]))}
        return obs, float(r), bool(out), bool(truncated), info

    def render(self):
        """An RGB frame ``(480, 480, 3) uint8`` in ``rgb_array`` mode (None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        q = self.loop.state
        t = np.arange(self.episode_steps + 1) * self.dt
        ref = self.traj(t)
        fig = Figure(figsize=(4.8, 4.8), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.1, 0.1, 0.85, 0.85))
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
        path = np.array(self._path)
        ax.plot(path[:, 0], path[:, 1], color="C0", lw=1.5, label="path")
        qd = self.traj(self._k * self.dt)
        ax.plot(qd[0], qd[1], "o", color="C3", ms=5, label="reference now")
        L, B = self.params.length, self.params.beam  # the hull as a pointed outline, heading psi
        hull = np.array([[0.5 * L, 0.0], [0.2 * L, 0.5 * B], [-0.5 * L, 0.5 * B], [-0.5 * L, -0.5 * B],
                         [0.2 * L, -0.5 * B], [0.5 * L, 0.0]])
        c, s = math.cos(q[2]), math.sin(q[2])
        ax.fill(q[0] + c * hull[:, 0] - s * hull[:, 1], q[1] + s * hull[:, 0] + c * hull[:, 1], color="C1",
                alpha=0.8, label="vessel")
        ax.annotate("", xy=(q[0] + 0.8 * L * c, q[1] + 0.8 * L * s), xytext=(q[0], q[1]),
                    arrowprops={"arrowstyle": "->", "color": "k"})
        span = max(np.ptp(ref[:, 0]), np.ptp(ref[:, 1]), 2.0) / 2 + 1.0
        cx, cy = (ref[:, 0].max() + ref[:, 0].min()) / 2, (ref[:, 1].max() + ref[:, 1].min()) / 2
        ax.set(xlim=(cx - span, cx + span), ylim=(cy + span, cy - span), aspect="equal",  # y to starboard
               xlabel="x [m]", ylabel="y [m]", title=f"t = {self._k * self.dt:.1f} s")
        ax.legend(loc="upper right", fontsize=7)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
