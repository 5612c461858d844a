"""Self-contained TorchScript policies (SPEC §9).

``torch.jit.load(path)(obs)`` returns the four thrusts in newtons (the tanh
actor's output times ``f_max``, inside the archive). The metadata travels in
the archive as ``asvctl.json`` (read it with
``torch.jit.load(path, _extra_files={"asvctl.json": ""})``).
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

from ..errors import PolicyError
from ..fileio import atomic_output

POLICY_SCHEMA = "asvctl.policy/1"
META_NAME = "asvctl.json"


def _module(actor_mu, f_max: float):
    import torch

    class ScaledPolicy(torch.nn.Module):
        """Observation -> thrust [N]: ``f_max * mu(obs)`` with ``mu`` ending in tanh."""

        def __init__(self, mu: torch.nn.Module, f_max: float):
            super().__init__()
            self.mu = mu
            self.f_max = f_max

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return self.mu(obs) * self.f_max

    mu = copy.deepcopy(actor_mu).cpu().eval()
    return torch.jit.script(ScaledPolicy(mu, float(f_max)))


def export_policy(model, path: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Write the SB3 DDPG ``model``'s actor as a TorchScript policy with ``meta`` (atomic)."""
    import torch

    path = Path(path)
    meta = {"schema": POLICY_SCHEMA, **meta}
    scripted = _module(model.actor.mu, meta["f_max"])
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        torch.jit.save(scripted, str(tmp), _extra_files={META_NAME: json.dumps(meta)})
    return path


def load_policy(path: str | os.PathLike):
    """Load a TorchScript policy and its metadata; raises :class:`PolicyError` with the fix."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise PolicyError(f"policy file {path} is a folder; pass the policy.pt inside it (e.g. {path}/policy.pt)")
    if not path.is_file():
        raise PolicyError(f"policy file {path} does not exist; pass --policy with a file written by `asvctl train`")
    extra = {META_NAME: ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError/ValueError variants for non-archives
        raise PolicyError(f"{path} is not a TorchScript policy ({type(exc).__name__}); "
                          "pass a .pt file written by `asvctl train`") from None
    try:
        meta = json.loads(extra[META_NAME] or "{}")
    except ValueError:  # not JSON, or not UTF-8 (a damaged archive)
        meta = {}
    if not isinstance(meta, dict) or meta.get("schema") != POLICY_SCHEMA:
        raise PolicyError(f"{path} has no asvctl metadata (schema {POLICY_SCHEMA}); export it with `asvctl train`")
    module.eval()
    return module, meta
