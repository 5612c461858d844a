"""Export a stable-baselines3 actor (DDPG, TD3 or SAC) as a policy file (:mod:`asvctl.policyfile`)."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

from ..policyfile import save_policy

#: the algorithms ``asvctl train --algo`` offers; DDPG is the paper's
ALGORITHMS = ("ddpg", "td3", "sac")


def algorithm_class(name: str):
    """The stable-baselines3 class of ``name`` (one of :data:`ALGORITHMS`); DDPG's with the lean update
    (:class:`asvctl.rl.ddpg.LeanDDPG`, the same algorithm)."""
    from stable_baselines3 import SAC, TD3

    from .ddpg import LeanDDPG

    return {"ddpg": LeanDDPG, "td3": TD3, "sac": SAC}[name]


def actor_module(model, f_max: float):
    """The deterministic actor of ``model`` as a scripted ``obs -> f_max * action`` module.

    DDPG and TD3 actors end in tanh (``actor.mu``); SAC's deterministic action is
    ``tanh(mu(latent_pi(features)))``. The features extractor is the identity flatten
    of a 1-D observation for all three.
    """
    import torch
    from stable_baselines3.sac.policies import Actor as SACActor

    actor = copy.deepcopy(model.actor).cpu().eval()
    if isinstance(actor, SACActor):
        net = torch.nn.Sequential(actor.latent_pi, actor.mu, torch.nn.Tanh())
    else:
        net = actor.mu

    from ..policyfile import no_jit_deprecation, scaled_policy

    with no_jit_deprecation():
        return torch.jit.script(scaled_policy(net, f_max))


def export_policy(model, path: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Write ``model``'s actor as a TorchScript policy with ``meta`` (must hold ``f_max``), atomically. A hybrid
    policy's network outputs its correction: ``scale * f_max * action`` (``meta["hybrid"]["scale"]``)."""
    scale = float(meta["hybrid"]["scale"]) if meta.get("hybrid") else 1.0
    return save_policy(actor_module(model, meta["f_max"] * scale), path, meta)
