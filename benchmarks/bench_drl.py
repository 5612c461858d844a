"""DRL timings: policy inference per control step and training throughput.

    python benchmarks/bench_drl.py [--train-steps 3000]

``policy_step_us``: median over repeats of one ``drl`` controller step
(reference lookup, observation building, the network as compiled C, clipping);
``torchscript_forward_us``, ``numpy_mlp_us``, ``compiled_mlp_us``: the network
alone, three ways. ``gradient_step_ms_*``: one DDPG gradient step timed with ``model.train``,
one thread and the loop-over-tensors Adam vs two threads and the fused Adam. ``train_env_steps_per_s``: env steps per second of `asvctl train` with the
default TrainConfig (DDPG, one gradient step per 4 env steps, two torch threads,
fused Adam, batch 64, 300-300 networks, `paper` scenario) measured after
``learning_starts``; ``benchmarks/train_speed.py`` compares settings. Writes benchmarks/results/drl.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import emit, median_time

from asvctl.sim import DT
from asvctl.controllers import ControlContext, make_controller
from asvctl.controllers.policy import default_policy_path
from asvctl.model import VesselParams
from asvctl.rl.env import TrackingEnv
from asvctl.rl.train import TrainConfig, train
from asvctl.trajectories import make_trajectory


def policy_step_us(policy: Path, reps: int = 7, inner: int = 2000) -> float:
    ctrl = make_controller("drl", policy=policy)
    traj = make_trajectory("sinusoid")
    ctrl.reset(ControlContext(VesselParams(), traj, DT))
    q = np.array([*traj(0.0)[:3], 0.0, 0.0, 0.0])
    step = iter(range(10 ** 9))
    return median_time(lambda: ctrl.act(0.1 * next(step), q), reps, inner, warmup=200) * 1e6


def forward_us(policy: Path, reps: int = 7, inner: int = 3000) -> dict[str, float]:
    """The network alone: TorchScript call vs the same weights as NumPy mat-vecs (one thread)."""
    import torch

    from asvctl.policyfile import load_policy

    module, _ = load_policy(policy)
    torch.set_num_threads(1)
    sd = module.state_dict()  # mu.<i>.weight / mu.<i>.bias of the Linear layers, in order
    idx = sorted({int(k.split(".")[1]) for k in sd if k.endswith(".weight")})
    layers = [(sd[f"mu.{i}.weight"].numpy(), sd[f"mu.{i}.bias"].numpy()) for i in idx]
    obs = np.zeros(layers[0][0].shape[1], np.float32)
    x = torch.from_numpy(obs)

    def numpy_mlp():
        h = obs
        for i, (W, b) in enumerate(layers):
            h = W @ h + b
            h = np.maximum(h, 0.0) if i < len(layers) - 1 else np.tanh(h)
        return h

    from asvctl.controllers.policy import _compiled_mlp

    compiled = _compiled_mlp([(W.astype(np.float32), b.astype(np.float32)) for W, b in layers], 6.0)
    with torch.inference_mode():
        return {"torchscript_forward_us": median_time(lambda: module(x), reps, inner, warmup=200) * 1e6,
                "numpy_mlp_us": median_time(numpy_mlp, reps, inner, warmup=200) * 1e6,
                "compiled_mlp_us": (median_time(lambda: compiled(obs), reps, inner, warmup=200) * 1e6
                                    if compiled is not None else float("nan"))}


def gradient_step_ms(threads: int, fused: bool, steps: int = 200) -> float:
    """One DDPG gradient step (batch 64, 300-300 networks) timed directly with ``model.train``."""
    import torch
    from stable_baselines3 import DDPG

    torch.set_num_threads(threads)
    kwargs = {"net_arch": [300, 300], **({"optimizer_kwargs": {"fused": True}} if fused else {})}
    model = DDPG("MlpPolicy", TrackingEnv(), batch_size=64, learning_starts=0, policy_kwargs=kwargs, device="cpu",
                 seed=0)
    model.learn(300)  # fills the buffer (and warms up)
    tic = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=64)
    return (time.perf_counter() - tic) / steps * 1e3


def env_step_us(reps: int = 5, inner: int = 1000) -> float:
    env = TrackingEnv()
    env.reset(seed=0)
    a = np.zeros(4, np.float32)

    def step():
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()

    return median_time(step, reps, inner) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train-steps", type=int, default=3000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        policy = default_policy_path()
        if not policy.is_file():  # timing does not depend on the weights
            train(TrainConfig(episodes=1, learning_starts=10, eval_every=1, eval_duration=1), Path(tmp) / "p")
            policy = Path(tmp) / "p" / "policy.pt"
        step_us = policy_step_us(policy)
        network = forward_us(policy)
        env_us = env_step_us()  # before training: torch's threads stay busy for a while after it
        grads = {"gradient_step_ms_1_thread": gradient_step_ms(1, False),
                 "gradient_step_ms_2_threads_fused": gradient_step_ms(2, True)}
        cfg = TrainConfig(episodes=10 ** 6, max_steps=args.train_steps, learning_starts=1000, eval_every=10 ** 6)
        tic = time.time()
        res = train(cfg, Path(tmp) / "t")
        wall = time.time() - tic
    # steps after learning_starts over the time they took (the first 1000 random steps are cheap)
    out = {"policy_step_us": step_us, **network, "env_step_us": env_us, **grads,
           "train_env_steps_per_s": (res.steps - 1000) / max(res.wall_s - 1000 * env_us * 1e-6, 1e-9),
           "train_wall_s": wall, "train_steps": res.steps}
    emit("drl", out)


if __name__ == "__main__":
    main()
