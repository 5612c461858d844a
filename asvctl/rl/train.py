"""DDPG training with stable-baselines3 (SPEC §9), run folders, evaluation, export.

A run folder holds::

    config.json            the resolved TrainConfig
    command.txt            the command line
    versions.json          python, asvctl, torch, stable-baselines3, gymnasium, numpy
    learning_curve.parquet one row per episode (steps, return, length, eval error where evaluated)
    policy.pt              best policy by evaluation error (TorchScript, thrust in N)
    policy_last.pt         the last policy
    model_last.zip, replay_buffer.pkl   for --resume
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import InputError

EVAL_SEEDS = (9001, 9002, 9003)  # held-out evaluation trajectories and disturbance seeds


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run.

    episodes : number of training episodes (the paper: about 3000)
    reward : ``paper`` (five terms) or ``simple`` (position + heading)
    scenario : disturbances of the training episodes (``paper``, ``calm`` or a JSON file)
    vessel : vessel file (Roboat defaults when None)
    obs_noise : measurement noise std on all six state components during training
        (None: the scenario's own level); evaluation always uses the scenario's level
    seed : seeds the environment, the exploration noise and the networks
    history, integral, lookahead : observation frames, error-integral feature, LOS lookahead [m]
    learning_rate, gamma, batch_size, buffer_size, learning_starts, tau : DDPG hyper-parameters
    ou_theta, ou_sigma : Ornstein–Uhlenbeck exploration noise (the paper: 0.2, 0.15)
    net : hidden layers of actor and critic (the paper: 300-300)
    eval_every : evaluate every this many episodes
    eval_duration : seconds of each evaluation run
    threads : torch threads
    max_steps : stop after this many env steps whatever the episode count (None: no cap)
    """

    episodes: int = 3000
    reward: str = "paper"
    scenario: str = "paper"
    vessel: str | None = None
    obs_noise: float | None = None
    seed: int = 0
    history: int = 2
    integral: bool = True
    lookahead: float = 0.5
    learning_rate: float = 1e-3
    gamma: float = 0.98
    batch_size: int = 64
    buffer_size: int = 300_000
    learning_starts: int = 1000
    tau: float = 0.005
    ou_theta: float = 0.2
    ou_sigma: float = 0.15
    net: tuple[int, ...] = (300, 300)
    eval_every: int = 100
    eval_duration: float = 30.0
    threads: int = 1
    max_steps: int | None = None

    def __post_init__(self):
        if self.episodes < 1:
            raise InputError(f"--episodes must be at least 1, got {self.episodes}")
        if self.reward not in ("paper", "simple"):
            raise InputError(f"unknown reward '{self.reward}'; use paper or simple")
        if self.obs_noise is not None and self.obs_noise < 0:
            raise InputError(f"--obs-noise must be >= 0, got {self.obs_noise:g}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net"] = list(self.net)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in names}
        if "net" in d:
            d["net"] = tuple(d["net"])
        return cls(**d)


def make_env(cfg: TrainConfig):
    from .env import TrackingEnv

    return TrackingEnv(vessel=cfg.vessel, scenario=cfg.scenario, reward=cfg.reward, history=cfg.history,
                       integral=cfg.integral, lookahead=cfg.lookahead, obs_noise=cfg.obs_noise)


def eval_trajectories():
    """The fixed held-out evaluation set: the default sinusoid and two random sinusoids."""
    from ..trajectories import Sinusoid, random_sinusoid

    return [Sinusoid()] + [random_sinusoid(np.random.default_rng(s)) for s in EVAL_SEEDS[1:]]


def versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    from .. import __version__

    return {"python": platform.python_version(), "asvctl": __version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "numpy": np.__version__}


def policy_meta(cfg: TrainConfig, env, extra: dict[str, Any]) -> dict[str, Any]:
    from ..sim import DT

    return {"observation": env.obs_cfg.to_dict(), "f_max": env.params.f_max, "dt": DT,
            "vessel": env.params.to_dict(), "scenario": env.scenario.to_dict(), "reward": env.reward_cfg.to_dict(),
            "seed": cfg.seed, "obs_noise": cfg.obs_noise, "train_config": cfg.to_dict(), **extra}


def _sb3_controller(model, obs_cfg):
    """The SB3 actor as an asvctl controller (same observation path as ``drl``), for evaluation."""
    from ..controllers.policy import ObservationController

    class SB3Controller(ObservationController):
        name = "drl"

        def reset(self, ctx):
            super().reset(ctx)
            self._start(ctx, obs_cfg, ctx.params.f_max)

        def _forward(self, obs):
            return model.predict(obs, deterministic=True)[0] * self._f_max

    return SB3Controller()


def evaluate_model(model, env, cfg: TrainConfig) -> dict[str, float]:
    """Mean tracking error and E_ave of the deterministic policy over the held-out set."""
    from ..evaluate import metrics, run_tracking

    from ..disturbances import load_scenario

    base = load_scenario(cfg.scenario)  # the scenario's own (evaluation) noise level, whatever obs_noise was
    errs, energies = [], []
    for traj, seed in zip(eval_trajectories(), EVAL_SEEDS):
        log = run_tracking(_sb3_controller(model, env.obs_cfg), traj, params=env.params, scenario=base, seed=seed,
                           duration=cfg.eval_duration)
        m = metrics(log.data)
        errs.append(m.mean_error)
        energies.append(m.e_ave)
    return {"eval_mean_error": float(np.mean(errs)), "eval_e_ave": float(np.mean(energies))}


def _write_curve(run_dir: Path, curve: list[dict[str, Any]]) -> None:
    import pandas as pd

    from ..fileio import atomic_output

    with atomic_output(run_dir / "learning_curve.parquet") as tmp:
        pd.DataFrame(curve).to_parquet(tmp, index=False)


@dataclass
class TrainResult:
    run_dir: Path
    episodes: int
    steps: int
    wall_s: float
    best_eval_error: float
    interrupted: bool


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False, command: str = "",
          progress: Callable[[dict[str, Any]], None] | None = None) -> TrainResult:
    """Train DDPG on ``asvctl/Tracking-v0`` and write the run folder.

    ``progress`` is called after every episode with a dict (episode, steps, return, eval error).
    Ctrl-C (KeyboardInterrupt) stops training and still writes a usable checkpoint and policy.
    """
    import pandas as pd
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    from .export import export_policy

    run_dir = Path(run_dir)
    torch.set_num_threads(cfg.threads)
    env = make_env(cfg)
    curve: list[dict[str, Any]] = []
    done_episodes = 0
    best = math.inf
    if resume:
        model = DDPG.load(run_dir / "model_last.zip", env=env, device="cpu")
        if (run_dir / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(run_dir / "replay_buffer.pkl")
        old = pd.read_parquet(run_dir / "learning_curve.parquet")
        curve = old.to_dict("records")
        done_episodes = int(old["episode"].max()) if len(old) else 0
        best = float(np.nanmin(old["eval_mean_error"])) if old["eval_mean_error"].notna().any() else math.inf
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        noise = OrnsteinUhlenbeckActionNoise(mean=np.zeros(4), sigma=cfg.ou_sigma * np.ones(4), theta=cfg.ou_theta,
                                             dt=1.0)
        model = DDPG("MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                     learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                     train_freq=(1, "step"), gradient_steps=1, action_noise=noise,
                     policy_kwargs={"net_arch": list(cfg.net)}, seed=cfg.seed, device="cpu", verbose=0)
        env.reset(seed=cfg.seed)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    with open(run_dir / "command.txt", "a") as fh:
        fh.write((command or "asvctl.rl.train.train(...)") + "\n")
    (run_dir / "versions.json").write_text(json.dumps(versions(), indent=2) + "\n")
    target = done_episodes + cfg.episodes if resume else cfg.episodes
    t0 = time.time()
    state = {"episodes": done_episodes, "return": 0.0, "length": 0}

    def save(tag: str, extra: dict[str, Any]) -> None:
        export_policy(model, run_dir / f"policy{tag}.pt", policy_meta(cfg, env, extra))

    class Callback(BaseCallback):
        def _on_step(self) -> bool:
            nonlocal best
            state["return"] += float(self.locals["rewards"][0])
            state["length"] += 1
            if self.locals["dones"][0]:
                state["episodes"] += 1
                row = {"episode": state["episodes"], "steps": int(self.num_timesteps), "return": state["return"],
                       "length": state["length"], "wall_s": time.time() - t0,
                       "eval_mean_error": math.nan, "eval_e_ave": math.nan}
                if state["episodes"] % cfg.eval_every == 0 or state["episodes"] == target:
                    ev = evaluate_model(model, env, cfg)
                    row.update(ev)
                    if ev["eval_mean_error"] < best:
                        best = ev["eval_mean_error"]
                        save("", {"episodes": state["episodes"], "steps": int(self.num_timesteps), **ev})
                curve.append(row)
                if not math.isnan(row["eval_mean_error"]):  # keep the curve on disk readable while training
                    _write_curve(run_dir, curve)
                if progress:
                    progress(row)
                state["return"], state["length"] = 0.0, 0
                if state["episodes"] >= target:
                    return False
            return cfg.max_steps is None or self.num_timesteps < cfg.max_steps

    interrupted = False
    try:
        model.learn(total_timesteps=10 ** 9, callback=Callback(), reset_num_timesteps=not resume)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.time() - t0
    model.save(run_dir / "model_last.zip")
    model.save_replay_buffer(run_dir / "replay_buffer.pkl")
    _write_curve(run_dir, curve)
    last = curve[-1] if curve else {}
    save("_last", {"episodes": state["episodes"], "steps": int(model.num_timesteps),
                   "eval_mean_error": last.get("eval_mean_error"), "interrupted": interrupted})
    if not (run_dir / "policy.pt").exists():  # no evaluation happened yet: the last policy is the best we have
        save("", {"episodes": state["episodes"], "steps": int(model.num_timesteps)})
    return TrainResult(run_dir, state["episodes"], int(model.num_timesteps), wall, best, interrupted)
