"""The ``drl`` controller: a TorchScript policy written by ``asvctl train``.

The observation is built by the same :class:`asvctl.observation.ObservationBuilder`
the training environment uses; the policy's metadata (observation layout, f_max, dt)
is checked by :func:`asvctl.policyfile.check_meta` before the run, and a mismatch is refused.

torch's thread count is a process-wide setting, so this controller leaves it alone:
the ``asvctl`` command sets one thread (the fastest for this small network);
a library user sets ``torch.set_num_threads`` as their program needs.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import PolicyError
from ..model import saturate, smooth_action
from .base import ControlContext, Controller

DEFAULT_POLICY = "default-policy.pt"
#: shipped policies by name (``--policy robust``): asvctl/data/<name>-policy.pt
SHIPPED = ("default", "paper", "simple", "robust")


def default_policy_path() -> Path:
    """The policy shipped in ``asvctl/data``."""
    return Path(str(resources.files("asvctl") / "data" / DEFAULT_POLICY))


def shipped_policy_path(name: str) -> Path:
    """``asvctl/data/<name>-policy.pt`` for a name in :data:`SHIPPED`."""
    return Path(str(resources.files("asvctl") / "data" / f"{name}-policy.pt"))


class ObservationController(Controller):
    """A controller that maps the training observation to thrusts: subclasses give ``_forward``.

    Builds the observation exactly as the training environment does and feeds
    the previous action back; shared by the ``drl`` controller and the
    evaluation of a policy during training.
    """

    #: weight of the previous command in the first-order filter on the network's output
    #: (:func:`asvctl.model.smooth_action`); 0 passes the network's thrusts through
    action_filter: float = 0.0

    def _start(self, ctx: ControlContext, cfg, f_max: float) -> None:
        from ..observation import ObservationBuilder

        self._obs = ObservationBuilder(cfg, ctx.dt)
        self._first = True
        self._a_prev = np.zeros(4)
        self._f_max = f_max
        self._preview_k0, self._preview = 0, np.empty((0, 6))

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        """Thrusts [N] for one observation."""
        raise NotImplementedError

    def _torch_forward(self, obs: np.ndarray) -> np.ndarray:
        """The TorchScript (or torch.export) network ``self.module`` on one observation, through torch."""
        with self._torch.inference_mode():
            return self.module(self._torch.from_numpy(obs)).numpy().astype(float)

    def _reference(self, t: float) -> np.ndarray:
        """q_d(t), from a preview of the next 256 control steps computed in one vectorised call."""
        dt = self.ctx.dt
        k = int(round(t / dt))
        if abs(t - k * dt) > 1e-9:  # off the control grid: evaluate directly
            return self.ctx.trajectory(t)
        i = k - self._preview_k0
        if not 0 <= i < len(self._preview):
            self._preview_k0, i = k, 0
            self._preview = self.ctx.trajectory((k + np.arange(256)) * dt)
        return self._preview[i]

    def _observation(self, t: float, q: np.ndarray, base=None) -> np.ndarray:
        """This step's observation (the first of a run resets the builder); ``base``: a hybrid's base thrusts
        / f_max."""
        qd = self._reference(t)
        if self._first:
            self._first = False
            return self._obs.reset(q, qd, base)
        return self._obs(q, qd, self._a_prev, base)

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        f = self._forward(self._observation(t, q))
        a = saturate(f, self._f_max) / self._f_max
        if self.action_filter:  # the filtered command is what the thrusters get and what the next step sees
            a = smooth_action(a, self._a_prev, self.action_filter)
            f = a * self._f_max
        self._a_prev = a
        return f


class PolicyController(ObservationController):
    name = "drl"

    def __init__(self, policy: str | Path | None = None, action_filter: float = 0.0):
        from .. import checks
        from ..policyfile import load_policy

        if policy is not None and str(policy) in SHIPPED and not Path(policy).exists():
            policy = shipped_policy_path(str(policy))  # --policy robust: the shipped one of that name
        self.path = Path(policy) if policy is not None else default_policy_path()
        if policy is None and not self.path.is_file():
            raise PolicyError(f"no default policy is shipped at {self.path}; pass policy=FILE")
        self.module, self.meta = load_policy(self.path)
        self.action_filter = checks.number("drl setting action_filter", action_filter, low=0.0, high=1.0,
                                           high_open=True)

    def reset(self, ctx: ControlContext) -> None:
        import torch

        from ..policyfile import check_meta

        super().reset(ctx)
        cfg = check_meta(self.meta, self.path, f_max=ctx.params.f_max, dt=ctx.dt)
        if cfg.base:
            raise PolicyError(f"{self.path} is a hybrid policy (a correction to {self.meta.get('hybrid', {}).get('base')}"
                              "); run it as hybrid (--policy with the hybrid controller)")
        f_max = ctx.params.f_max
        self._torch = torch
        self._start(ctx, cfg, f_max)
        self._mlp = None
        try:  # one forward pass on a zero observation: the network must take this layout and give 4 thrusts
            out = self._forward(np.zeros(cfg.size, dtype=np.float32))
        except Exception as exc:  # TorchScript raises RuntimeError variants on a shape mismatch
            raise PolicyError(f"{self.path}: the network does not accept the {cfg.size}-value observation its "
                              f"metadata declares ({type(exc).__name__}); re-export it with `asvctl train`") from None
        if np.shape(out) != (4,):
            raise PolicyError(f"{self.path}: the network outputs shape {tuple(np.shape(out))}, not the 4 thrusts "
                              "f1..f4; re-export it with `asvctl train`")

        # the network as compiled C, else float32 NumPy, each checked against TorchScript; else TorchScript
        self._mlp = fast_network(self.module, cfg.size, torch)
        self.network = getattr(self._mlp, "kind", "torchscript")

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        if self._mlp is not None:
            return self._mlp(obs)
        return self._torch_forward(obs)

    def settings(self) -> dict:
        return {"policy": str(self.path), "action_filter": self.action_filter,
                "trained": {k: self.meta.get(k) for k in ("algo", "seed", "reward", "scenario", "episodes", "obs_noise",
                                                          "estimator")}}


def _layers(module, n_obs: int):
    """``(f_max, [(W, b), ...])`` in float32 from the archive's state dict, or None for another architecture.

    asvctl's policies are ``f_max * tanh(W_k relu(... relu(W_1 obs + b_1) ...) + b_k)`` (DDPG, TD3 and
    SAC actors as exported by :mod:`asvctl.rl.export`): the Linear layers in order.
    """
    sd = module.state_dict()
    weights = [k for k, v in sd.items() if k.endswith("weight") and v.dim() == 2]
    try:
        layers = [(sd[k].numpy().astype(np.float32), sd[k[:-len("weight")] + "bias"].numpy().astype(np.float32))
                  for k in weights]
        f_max = float(module.f_max)
    except (KeyError, AttributeError, RuntimeError):
        return None
    if not layers or layers[0][0].shape[1] != n_obs or layers[-1][0].shape[0] != 4:
        return None
    return f_max, layers


def fast_network(module, n_obs: int, torch):
    """The fastest forward that equals the TorchScript module on random observations (within 1e-5 f_max:
    float32 rounding of 300-term sums in another order): compiled C, else NumPy; None: TorchScript."""
    found = _layers(module, n_obs)
    if found is None:
        return None
    f_max, layers = found
    probe = np.random.default_rng(0).normal(size=(8, n_obs)).astype(np.float32)
    with torch.inference_mode():
        reference = module(torch.from_numpy(probe)).numpy()
    for make in (_compiled_mlp, _numpy_mlp):
        forward = make(layers, f_max)
        if forward is not None and np.allclose(np.stack([forward(o) for o in probe]), reference,
                                               atol=1e-5 * f_max, rtol=0):
            return forward
    return None


def _numpy_mlp(layers, f_max: float):
    """The network as float32 NumPy mat-vecs (about half the time of a TorchScript call here)."""
    hidden, (w_out, b_out) = layers[:-1], layers[-1]
    bufs = [np.empty(W.shape[0], np.float32) for W, _ in hidden]
    res = np.empty(4, np.float32)

    def forward(obs: np.ndarray) -> np.ndarray:
        h = obs
        for (W, b), buf in zip(hidden, bufs):  # preallocated: no temporaries per step
            np.dot(W, h, out=buf)
            buf += b
            np.maximum(buf, 0.0, out=buf)
            h = buf
        np.dot(w_out, h, out=res)
        np.add(res, b_out, out=res)
        np.tanh(res, out=res)
        return np.multiply(res, f_max, dtype=np.float64)  # res.astype(float) * f_max, one temporary less

    forward.kind = "numpy"
    return forward


def _cpu_flags() -> tuple[str, ...]:
    """Compiler flags for this CPU's vector units (AVX2 + FMA when /proc/cpuinfo lists them)."""
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((line.split(":", 1)[1].split() for line in fh if line.startswith("flags")), [])
    except OSError:
        flags = []
    return ("-mavx2", "-mfma") if {"avx2", "fma"} <= set(flags) else ()


def _mlp_source(sizes: list[int], f_max: float) -> str:
    """C of ``asv_mlp(params, obs, work, out)`` for layer widths ``sizes`` (inputs first).

    ``params`` holds, per layer, the weights transposed (input-major) and then the biases, so each
    layer is a sum of scaled weight rows: a loop the compiler vectorises without reordering any sum.
    """
    body, off, work = [], 0, 0
    for k, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        last = k == len(sizes) - 2
        src = "x" if k == 0 else f"(h + {work - sizes[k]})"
        dst = f"(h + {work})"
        blocks = n_in // 4 * 4
        body.append(f"""  {{
    const float* restrict wt = p + {off}; const float* restrict b = p + {off + n_in * n_out};
    const float* restrict in = {src}; float* restrict y = {dst};
    for (int i = 0; i < {n_out}; ++i) y[i] = b[i];
    for (int j = 0; j < {blocks}; j += 4) {{  /* four inputs per pass: y stays in registers */
      const float x0 = in[j], x1 = in[j + 1], x2 = in[j + 2], x3 = in[j + 3];
      const float* restrict w0 = wt + {n_out} * j; const float* restrict w1 = w0 + {n_out};
      const float* restrict w2 = w1 + {n_out}; const float* restrict w3 = w2 + {n_out};
      for (int i = 0; i < {n_out}; ++i) {{
        float acc = y[i];
        acc += w0[i] * x0; acc += w1[i] * x1; acc += w2[i] * x2; acc += w3[i] * x3;
        y[i] = acc;
      }}
    }}
    for (int j = {blocks}; j < {n_in}; ++j) {{
      const float xj = in[j]; const float* restrict w = wt + {n_out} * j;
      for (int i = 0; i < {n_out}; ++i) y[i] += w[i] * xj;
    }}
    for (int i = 0; i < {n_out}; ++i) {"out[i] = (double)tanhf(y[i]) * " + repr(f_max) if last else "y[i] = y[i] > 0.0f ? y[i] : 0.0f"};
  }}""")
        off += n_in * n_out + n_out
        work += n_out
    return ("#include <math.h>\nvoid asv_mlp(const float* restrict p, const float* restrict x, float* restrict h, "
            "double* restrict out) {\n" + "\n".join(body) + "\n}\n")


def _compiled_mlp(layers, f_max: float):
    """The network as one compiled C call (no NumPy call per layer), or None without a C compiler."""
    import ctypes

    from ..compiled import build_library

    sizes = [layers[0][0].shape[1]] + [W.shape[0] for W, _ in layers]
    flags = ("-O3", "-fno-math-errno", *_cpu_flags())
    source = _mlp_source(sizes, f_max)

    def write(folder):
        (folder / "mlp.c").write_text(source)
        return [folder / "mlp.c"]

    lib = build_library("asv-mlp", "mlp1|" + source, write, flags=flags)
    if lib is None:
        return None
    fn = ctypes.CDLL(str(lib)).asv_mlp
    fn.argtypes, fn.restype = [ctypes.c_void_p] * 4, None
    params = np.concatenate([np.concatenate([W.T.ravel(), b]) for W, b in layers]).astype(np.float32)
    x, work, out = np.zeros(sizes[0], np.float32), np.zeros(sum(sizes[1:]), np.float32), np.zeros(4)
    addresses = (params.ctypes.data, x.ctypes.data, work.ctypes.data, out.ctypes.data)  # looked up once

    def forward(obs: np.ndarray) -> np.ndarray:
        np.copyto(x, obs)
        fn(*addresses)
        return out.copy()

    forward.kind = "compiled"
    forward.keep = (params, x, work, out)  # the buffers live as long as the function
    return forward
