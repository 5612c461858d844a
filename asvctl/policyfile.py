"""The policy file (docs/conventions.md): a self-contained TorchScript module plus its metadata.

``torch.jit.load(path)(obs)`` returns the four thrusts in newtons. The metadata travels
in the archive as ``asvctl.json`` (``torch.jit.load(path, _extra_files={"asvctl.json": ""})``):
the observation layout, ``f_max``, ``dt``, the training algorithm, vessel and scenario.

This module sits below both ``asvctl.controllers`` (which runs policies) and
``asvctl.rl`` (which writes them); it knows nothing of stable-baselines3.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .errors import PolicyError
from .fileio import atomic_output
from .observation import ObsConfig

POLICY_SCHEMA = "asvctl.policy/1"
META_NAME = "asvctl.json"


def save_policy(module, path: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Write a scripted ``module`` (observation -> thrust [N]) with ``meta`` to ``path`` (atomic)."""
    import torch

    path = Path(path)
    meta = {"schema": POLICY_SCHEMA, **meta}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp, no_jit_deprecation():
        torch.jit.save(module, str(tmp), _extra_files={META_NAME: json.dumps(meta)})
    return path


def load_policy(path: str | os.PathLike):
    """Load a TorchScript policy and its metadata; raises :class:`PolicyError` with the fix."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise PolicyError(f"policy file {path} is a folder; pass the policy.pt inside it (e.g. {path}/policy.pt)")
    if not path.is_file():
        from .fileio import not_a_file

        why = not_a_file(path)
        raise PolicyError(f"policy file {path} {why}; pass a file written by `asvctl train`",
                          cli_message=f"policy file {path} {why}; pass --policy (or policy= in a controller spec) with a "
                                      "file written by `asvctl train`")
    extra = {META_NAME: ""}
    exported = _is_exported_program(path)
    try:
        if exported:  # a torch.export program (`asvctl export --pt2`)
            import logging

            quiet = logging.getLogger("torch.export")
            level, quiet.level = quiet.level, logging.CRITICAL  # a damaged archive: our one line, not its traceback
            try:
                program = torch.export.load(str(path), extra_files=extra)
            finally:
                quiet.setLevel(level)
        else:
            with no_jit_deprecation():
                module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError/ValueError variants for non-archives
        raise PolicyError(f"{path} is not a TorchScript or torch.export policy ({type(exc).__name__}); "
                          "pass a .pt file written by `asvctl train` (or a .pt2 from `asvctl export --pt2`)") \
            from None
    from .fileio import loads_bounded

    try:
        meta = loads_bounded(extra[META_NAME] or "{}", allow_nan=True)
    except ValueError:  # not JSON, or not UTF-8 (a damaged archive)
        meta = {}
    if not isinstance(meta, dict) or meta.get("schema") != POLICY_SCHEMA:
        raise PolicyError(f"{path} has no asvctl metadata (schema {POLICY_SCHEMA}); export it with `asvctl train`")
    if exported:
        return _exported_policy(program.module(), float(meta.get("f_max", 1.0))), meta
    module.eval()
    return module, meta


def _is_exported_program(path: Path) -> bool:
    """A zip archive with torch.export's ``archive_format`` entry (a TorchScript archive has none)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return any(name.endswith("/archive_format") for name in z.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return False


class no_jit_deprecation:
    """torch 2.13 deprecates torch.jit.save/load/script in favour of torch.export; asvctl keeps TorchScript as its
    policy format (and reads torch.export programs too), so that note is not shown to its users."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.filterwarnings("ignore", category=DeprecationWarning, message=r".*torch\.jit.*")
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def _exported_policy(graph, f_max: float):
    """A torch.export program's module as a policy: a 1-D observation gives a 1-D thrust, as TorchScript's does
    (the program was exported for a batch); ``f_max`` as an attribute, as the scripted policy has it."""
    import torch

    class ExportedPolicy(torch.nn.Module):
        def __init__(self, graph, f_max: float):
            super().__init__()
            self.graph = graph
            self.f_max = f_max

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            if obs.dim() == 1:
                return self.graph(obs.unsqueeze(0))[0]
            return self.graph(obs)

    return ExportedPolicy(graph, f_max)


#: the parameter-free torch.nn layers asvctl's policies are made of (asvctl.rl.export), rebuilt by name
_ACTIVATIONS = {"ReLU", "Tanh", "ELU", "LeakyReLU", "Sigmoid", "Identity", "Flatten"}


def scaled_policy(mu, f_max: float):
    """The policy network: observation -> thrust [N], ``f_max * mu(obs)`` with ``mu`` ending in tanh (what
    :mod:`asvctl.rl.export` scripts, and :func:`export_pt2` exports)."""
    import torch

    class ScaledPolicy(torch.nn.Module):
        def __init__(self, mu: torch.nn.Module, f_max: float):
            super().__init__()
            self.mu = mu
            self.f_max = f_max

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return self.mu(obs) * self.f_max

    return ScaledPolicy(mu, float(f_max))


def _rebuild(scripted, where: str = "mu"):
    """A scripted Sequential / Linear / activation tree as plain torch.nn, parameters copied."""
    import torch

    kind = getattr(scripted, "original_name", type(scripted).__name__)
    if kind == "Sequential":
        return torch.nn.Sequential(*[_rebuild(c, f"{where}.{n}") for n, c in scripted.named_children()])
    if kind == "Linear":
        layer = torch.nn.Linear(scripted.weight.shape[1], scripted.weight.shape[0], bias=scripted.bias is not None)
        layer.load_state_dict(scripted.state_dict())
        return layer
    if kind in _ACTIVATIONS:
        return getattr(torch.nn, kind)()
    raise PolicyError(f"the policy's layer {where} is a {kind}, which asvctl cannot rebuild for torch.export; "
                      "export it with --onnx instead")


def export_pt2(policy: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write the TorchScript policy at ``policy`` as a ``torch.export`` program (dynamic batch) with the same
    metadata; checked against the original on random observations (within 1e-6 f_max) before it is moved
    into place. Every asvctl command reads either."""
    import tempfile

    import numpy as np
    import torch

    from . import checks

    out = checks.output_file(out, "out")
    module, meta = load_policy(policy)
    if not hasattr(module, "mu") or not hasattr(module, "f_max"):
        raise PolicyError(f"{policy} is not a TorchScript policy of `asvctl train` (f_max * mu(obs)); "
                          "pass the .pt it wrote")
    n_obs = len(meta.get("observation", {}).get("layout", [])) or None
    if n_obs is None:
        raise PolicyError(f"{policy}: metadata lacks the observation layout; re-export it with `asvctl train`")
    f_max = float(module.f_max)
    net = scaled_policy(_rebuild(module.mu), f_max).eval()
    from torch.export import Dim

    program = torch.export.export(net, (torch.zeros(2, n_obs),), dynamic_shapes={"obs": {0: Dim.DYNAMIC}})
    meta_out = {**meta, "format": "torch.export", "exported_from": str(policy)}
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "policy.pt2"
        torch.export.save(program, str(raw), extra_files={META_NAME: json.dumps(meta_out)})
        back, _ = load_policy(raw)
        probe = torch.from_numpy(np.random.default_rng(0).normal(size=(16, n_obs)).astype(np.float32))
        with torch.no_grad():
            err = max(float((back(probe) - module(probe)).abs().max()),
                      float((back(probe[0]) - module(probe[0])).abs().max()))
        if not err <= 1e-6 * f_max:
            raise PolicyError(f"the torch.export program differs from {policy} by {err:.3g} N; nothing written")
        with atomic_output(out) as tmp_out:
            Path(tmp_out).write_bytes(raw.read_bytes())
    return out


def check_meta(meta: dict[str, Any], path, *, f_max: float, dt: float) -> ObsConfig:
    """The observation settings of a policy, after checking its metadata against the run (vessel f_max, dt)."""
    obs = meta.get("observation", {})
    try:
        history, tau = obs["history"], float(obs["integral_tau"])
        if isinstance(history, bool) or not isinstance(history, int) or not 1 <= history <= 100:
            raise ValueError("history")
        if not 0 < tau < 1e6:
            raise ValueError("integral_tau")
        base = obs.get("base", False)
        if not isinstance(base, bool):
            raise ValueError("base")
        cfg = ObsConfig(history=history, integral=bool(obs["integral"]), integral_tau=tau, base=base)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise PolicyError(f"{path}: metadata lacks valid observation settings (history: 1 to 100 frames, integral, "
                          "integral_tau); export the policy with `asvctl train`") from None
    if obs.get("layout") != cfg.layout():
        raise PolicyError(f"{path}: observation layout {obs.get('layout')} does not match this asvctl's "
                          f"{cfg.layout()}; retrain the policy with this version")
    try:
        trained = float(meta.get("f_max", float("nan")))
        step = float(meta.get("dt", dt))
    except (TypeError, ValueError):
        raise PolicyError(f"{path}: metadata f_max or dt is not a number; export the policy with `asvctl train`") \
            from None
    if not abs(trained - f_max) <= 1e-9:
        raise PolicyError(f"{path}: trained for f_max = {trained:g} N but the vessel model has "
                          f"f_max = {f_max:g} N; use a policy trained for this vessel")
    if not abs(step - dt) <= 1e-12:
        raise PolicyError(f"{path}: trained at dt = {meta['dt']} s, the run uses {dt} s")
    return cfg


def export_onnx(policy: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write the policy at ``policy`` as an ONNX model (input ``obs`` (batch, n), output ``thrust`` [N]).

    The asvctl metadata travels as the model's ``metadata_props["asvctl.json"]``. The file is
    checked against the TorchScript module with onnxruntime on random observations (within
    1e-5 f_max) before it is moved into place. Needs the ``onnx`` extra (onnx, onnxruntime).
    """
    import tempfile
    import warnings

    import numpy as np
    import torch

    from . import checks

    try:
        import onnx
        import onnxruntime as ort
    except ImportError:
        raise PolicyError("ONNX export needs onnx and onnxruntime: pip install 'asvctl[onnx]'") from None
    out = checks.output_file(out, "out")
    module, meta = load_policy(policy)
    n_obs = len(meta.get("observation", {}).get("layout", [])) or None
    if n_obs is None:
        raise PolicyError(f"{policy}: metadata lacks the observation layout; re-export it with `asvctl train`")
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.onnx"
        with warnings.catch_warnings():  # TorchScript's own deprecation notes
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (torch.zeros(1, n_obs),), str(raw), input_names=["obs"],
                              output_names=["thrust"], dynamic_axes={"obs": {0: "batch"}, "thrust": {0: "batch"}},
                              dynamo=False)
        model = onnx.load(str(raw))
        entry = model.metadata_props.add()
        entry.key, entry.value = META_NAME, json.dumps(meta)
        probe = np.random.default_rng(0).normal(size=(16, n_obs)).astype(np.float32)
        session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
        got = session.run(None, {"obs": probe})[0]
        with torch.no_grad():
            want = module(torch.from_numpy(probe)).numpy()
        f_max = float(meta.get("f_max", 1.0))
        if not np.allclose(got, want, atol=1e-5 * f_max, rtol=0):
            raise PolicyError(f"{policy}: the ONNX model differs from the TorchScript policy by "
                              f"{float(np.abs(got - want).max()):.3g} N; not written")
        with atomic_output(out) as tmp_out:
            tmp_out.write_bytes(model.SerializeToString())
    return out
