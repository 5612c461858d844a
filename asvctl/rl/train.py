"""DDPG (or TD3, SAC) training with stable-baselines3 (docs/drl.md): configuration, composed callbacks, the
held-out evaluation and selection, checkpoints and export. The run folder's layout is :mod:`asvctl.folders`'s.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import folders
from ..errors import InputError

EVAL_SEEDS = (9001, 9002, 9003)  # held-out evaluation trajectories and disturbance seeds


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run, in five groups (``cfg.group(name)``, :data:`CONFIG_GROUPS`):
    *algorithm* (the learner and its hyper-parameters), *reward*, *environment* (what the episodes
    simulate and what the policy sees), *evaluation* (the held-out runs and the choice of policy.pt)
    and *budget* (how long, on how many threads). A resume may change the budget only
    (:data:`RESUME_FREE`); :func:`train` checks it. The file stays flat (``config.json``): the group
    is each field's metadata.

    episodes : number of training episodes (the paper: about 3000)
    algo : ``ddpg`` (the paper's), ``td3`` or ``sac``
    reward : ``paper`` (five terms) or ``simple`` (position + heading)
    scenario : disturbances of the training episodes (``paper``, ``calm`` or a JSON file)
    vessel : vessel file: the model the training episodes simulate (Roboat defaults when None)
    plant : vessel file the held-out evaluations simulate, which pick the best policy (the vessel
        when None): the boat the policy is meant for, when it differs from the model trained on
    obs_noise : measurement noise std on all six state components during training
        (None: the scenario's own level); evaluation always uses the scenario's level
    seed : seeds the environment, the exploration noise and the networks
    history, integral, lookahead : observation frames, error-integral feature, LOS lookahead [m]
    learning_rate, gamma, batch_size, buffer_size, learning_starts, tau : DDPG hyper-parameters
    train_freq, gradient_steps : ``gradient_steps`` gradient steps after every ``train_freq`` environment
        steps. Default 4 and 1 (with two torch threads and the fused Adam: 3.3x the env steps per
        second of 1 and 1, and a held-out 0.02 m in 0.78x the wall time, 3 seeds each,
        ``benchmarks/train_speed.py``; docs/speed.md). 1 and 1 is the paper's setting (and every run
        before the speed round)
    fused_adam : torch's fused Adam kernel for actor and critic (same algorithm, one kernel per
        parameter group instead of a loop over tensors: about 1.5 ms less per gradient step here)
    ou_theta, ou_sigma : Ornstein–Uhlenbeck exploration noise (the paper: 0.2, 0.15)
    net : hidden layers of actor and critic (the paper: 300-300)
    randomize : domain randomisation spec (:mod:`asvctl.randomize`, resolved to a dict): each episode
        simulates a plant drawn around the vessel; the evaluation then also runs two fixed perturbed plants
    time_budget : stop cleanly (evaluate, checkpoint, export) after this many minutes of training
    until_plateau : also stop (cleanly) once the held-out error has stopped falling: the slope of the last
        PLATEAU_WINDOW evaluations has a 95 % interval that includes 0 or lies above it (:func:`learning_trend`)
    energy_norm : the reward's energy term over ``sum f_i^2`` (``l2``, the paper's) or ``sum |f_i|``
        (``l1``, the sum that E_ave averages; :mod:`asvctl.rl.reward`)
    select : which evaluated policy becomes ``policy.pt`` (:class:`Selection`): ``error`` (the lowest
        held-out mean error) or ``vs:CONTROLLER``, e.g. ``vs:nmpc`` (the one that beats that controller
        on the held-out set on both error and E_ave by the widest margin)
    reward_weights : overrides of the reward's constants (``{"k4": 0.33, "l4": 1.0}``: any of mu, k1-k5,
        l1-l5; :class:`asvctl.rl.reward.RewardConfig`), None for the paper's
    estimator : ``none`` (the policy sees the measurements) or ``ekf`` (it sees the EKF's estimate, in
        training and in the held-out evaluations; :mod:`asvctl.estimators`)
    base : a controller spec (``nmpc-offset-free``): train a *hybrid* policy, a correction of up to
        ``base_scale * f_max`` added to that controller's thrusts inside the loop (docs/hybrid.md); its
        held-out evaluations run the hybrid, and the policy file records the base and the scale
    base_scale : the largest correction, as a share of f_max, in (0, 2]
    n_envs : episodes run at once (:class:`asvctl.rl.vecenv.BatchTrackingEnv`: one batched simulator step moves
        them all, one forward pass of the actor acts for them all); ``train_freq`` counts steps of the batch.
        1 is the single :class:`~asvctl.rl.env.TrackingEnv` of every run before it (docs/speed.md). Above 1:
        no randomisation, no estimator, no base controller yet
    eval_every : evaluate every this many episodes
    eval_duration : seconds of each evaluation run
    threads : torch threads (2: both cores of a small machine; a sweep gives each run 1 unless set)
    max_steps : stop after this many env steps whatever the episode count (None: no cap)
    """

    episodes: int = field(default=3000, metadata={"group": "budget"})
    algo: str = field(default="ddpg", metadata={"group": "algorithm"})
    reward: str = field(default="paper", metadata={"group": "reward"})
    scenario: str = field(default="paper", metadata={"group": "environment"})
    vessel: str | None = field(default=None, metadata={"group": "environment"})
    plant: str | None = field(default=None, metadata={"group": "environment"})
    obs_noise: float | None = field(default=None, metadata={"group": "environment"})
    seed: int = field(default=0, metadata={"group": "algorithm"})
    history: int = field(default=2, metadata={"group": "environment"})
    integral: bool = field(default=True, metadata={"group": "environment"})
    lookahead: float = field(default=0.5, metadata={"group": "reward"})
    learning_rate: float = field(default=1e-3, metadata={"group": "algorithm"})
    gamma: float = field(default=0.98, metadata={"group": "algorithm"})
    batch_size: int = field(default=64, metadata={"group": "algorithm"})
    buffer_size: int = field(default=300_000, metadata={"group": "algorithm"})
    learning_starts: int = field(default=1000, metadata={"group": "algorithm"})
    tau: float = field(default=0.005, metadata={"group": "algorithm"})
    train_freq: int = field(default=4, metadata={"group": "algorithm"})
    gradient_steps: int = field(default=1, metadata={"group": "algorithm"})
    n_envs: int = field(default=1, metadata={"group": "algorithm"})
    fused_adam: bool = field(default=True, metadata={"group": "algorithm"})
    ou_theta: float = field(default=0.2, metadata={"group": "algorithm"})
    ou_sigma: float = field(default=0.15, metadata={"group": "algorithm"})
    net: tuple[int, ...] = field(default=(300, 300), metadata={"group": "algorithm"})
    eval_every: int = field(default=100, metadata={"group": "evaluation"})
    eval_duration: float = field(default=30.0, metadata={"group": "evaluation"})
    threads: int = field(default=2, metadata={"group": "budget"})
    max_steps: int | None = field(default=None, metadata={"group": "budget"})
    randomize: dict | None = field(default=None, metadata={"group": "environment"})
    time_budget: float | None = field(default=None, metadata={"group": "budget"})
    until_plateau: bool = field(default=False, metadata={"group": "budget"})
    estimator: str = field(default="none", metadata={"group": "environment"})
    reward_weights: dict | None = field(default=None, metadata={"group": "reward"})
    energy_norm: str = field(default="l2", metadata={"group": "reward"})
    select: str = field(default="error", metadata={"group": "evaluation"})
    base: str | None = field(default=None, metadata={"group": "environment"})
    base_scale: float = field(default=0.5, metadata={"group": "environment"})

    def __post_init__(self):
        from .. import checks

        from .export import ALGORITHMS

        if self.algo not in ALGORITHMS:
            raise InputError(f"unknown algo '{self.algo}'; use one of {', '.join(ALGORITHMS)}", argument="algo")
        from .reward import REWARDS

        if self.reward not in REWARDS:
            raise InputError(f"unknown reward '{self.reward}'; use one of {', '.join(REWARDS)}", argument="reward")
        if not isinstance(self.scenario, str):
            raise InputError(f"scenario must be a name or a file path, got {self.scenario!r}")
        for name in ("vessel", "plant"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), str):
                raise InputError(f"{name} must be a vessel file path, got {getattr(self, name)!r}", argument=name)
        checks.seed(self.seed)
        for name, low, high in (("episodes", 1, 10 ** 7), ("history", 1, 100), ("batch_size", 1, 1 << 16),
                                ("buffer_size", 1, 10 ** 8), ("learning_starts", 0, None), ("eval_every", 1, None),
                                ("threads", 1, 1024), ("train_freq", 1, 10 ** 6), ("gradient_steps", 1, 10 ** 6),
                                ("n_envs", 1, 1024)):
            # the checked value kept: 4.0 from a config file becomes 4 (frozen dataclass)
            object.__setattr__(self, name, checks.integer(name, getattr(self, name), low=low, high=high))
        if self.max_steps is not None:
            checks.integer("max_steps", self.max_steps, low=1, high=10 ** 12)
        if self.obs_noise is not None:
            checks.number("obs_noise", self.obs_noise, low=0.0, high=10.0)
        checks.number("learning_rate", self.learning_rate, low=1e-12, high=1.0)
        checks.number("gamma", self.gamma, low=0.0, low_open=True, high=1.0)
        checks.number("tau", self.tau, low=0.0, low_open=True, high=1.0)
        checks.number("ou_theta", self.ou_theta, low=0.0, high=100.0)
        checks.number("ou_sigma", self.ou_sigma, low=0.0, high=100.0)
        checks.number("lookahead", self.lookahead, low=0.0, high=100.0, unit="m")
        checks.number("eval_duration", self.eval_duration, low=0.1, high=checks.DURATION_MAX)
        if not self.net or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096
                                   for n in self.net):
            raise InputError(f"net must be one or more layer widths in [1, 4096], got {list(self.net)}", argument="net")
        if self.randomize is not None:
            from ..randomize import Randomization

            Randomization.from_dict(self.randomize)
        if self.time_budget is not None:
            checks.number("time_budget", self.time_budget, low=0.0, low_open=True, high=10 ** 6, unit="min")
        from ..estimators import make_estimator
        from .reward import check_weights

        if self.reward_weights is not None:
            check_weights(self.reward_weights)

        if not isinstance(self.estimator, str):
            raise InputError(f"estimator must be a name or spec, got {self.estimator!r}", argument="estimator")
        make_estimator(self.estimator)
        from .reward import check_energy_norm

        check_energy_norm(self.energy_norm)
        _check_select(self.select)
        checks.number("base_scale", self.base_scale, low=0.0, low_open=True, high=2.0)
        if self.base is None and self.base_scale != 0.5:
            raise InputError("base_scale sizes a hybrid's correction; add base (--base nmpc-offset-free) or drop it",
                             argument="base_scale")
        if self.base is not None:
            from ..controllers import make_controller
            from ..registry import parse_spec

            if not isinstance(self.base, str) or not self.base.strip():
                raise InputError(f"base must be a controller spec, e.g. nmpc-offset-free, got {self.base!r}",
                                 argument="base")
            if parse_spec(self.base)[0] == "hybrid":
                raise InputError("base cannot be hybrid (a correction of a correction); name the controller under "
                                 "it, e.g. nmpc-offset-free", argument="base")
            make_controller(self.base)  # a bad spec is refused here, before anything runs
        if self.n_envs > 1:
            for name, why in (("randomize", "randomise the plant"), ("base", "run a hybrid's base controller")):
                if getattr(self, name) is not None:
                    raise InputError(f"n_envs above 1 does not {why} yet; drop --{name} or use --n-envs 1",
                                     argument="n_envs")
            if self.estimator != "none":
                raise InputError("n_envs above 1 runs without an estimator yet; drop --estimator or use --n-envs 1",
                                 argument="n_envs")
        for name in ("integral", "fused_adam"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got {getattr(self, name)!r}")

    def group(self, name: str) -> dict[str, Any]:
        """The fields of one group (:data:`CONFIG_GROUPS`) and their values."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.metadata["group"] == name}

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net"] = list(self.net)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """A config from settings; the fields ``d`` leaves out take their defaults."""
        names = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in names}
        if "net" in d:
            d["net"] = tuple(d["net"])
        return cls(**d)

    @classmethod
    def from_run(cls, d: dict[str, Any]) -> "TrainConfig":
        """The config a run folder's ``config.json`` records; a field the file lacks (written before the
        field existed) takes the value every run used then (:data:`BEFORE_FIELD`), not today's default."""
        return cls.from_dict({**BEFORE_FIELD, **d})


def _check_select(select) -> None:
    """``error`` or ``vs:CONTROLLER`` naming a controller that needs no policy file."""
    if select == "error":
        return
    if not isinstance(select, str) or not select.startswith("vs:") or not select[3:].strip():
        raise InputError(f"select must be 'error' or 'vs:CONTROLLER' (e.g. vs:nmpc), got {select!r}",
                         argument="select")
    from ..controllers import CONTROLLERS
    from ..registry import parse_spec

    shown = select if select.isprintable() else repr(select)  # one line, whatever was typed

    def refused(exc: InputError) -> InputError:
        why = str(exc).replace("\n", "\\n")
        return InputError(f"select {shown}: {why}", argument="select")

    try:
        name = parse_spec(select[3:])[0]
    except InputError as exc:
        raise refused(exc) from None
    try:
        entry = CONTROLLERS.entry(name)
    except InputError as exc:
        raise refused(exc) from None
    if entry.settings is not None and any(f.name == "policy" for f in fields(entry.settings)):
        raise InputError(f"select {shown} would need a policy file; name a model-based baseline such as vs:nmpc",
                         argument="select")
    try:
        CONTROLLERS.make(select[3:])  # its settings too: a bad baseline is refused before any folder is touched
    except InputError as exc:
        raise refused(exc) from None


#: the groups of :class:`TrainConfig`, in order
CONFIG_GROUPS = ("algorithm", "reward", "environment", "evaluation", "budget")
#: the fields a resume may change: the budget group; every other field must match the run's config.json
RESUME_FREE = tuple(f.name for f in fields(TrainConfig) if f.metadata["group"] == "budget")


def check_resume(cfg: TrainConfig, run_dir: Path) -> TrainConfig:
    """The run's own config with ``cfg``'s budget: refuses any other field that differs from ``config.json``."""
    import dataclasses

    try:
        have = TrainConfig.from_run(folders.read_run_config(run_dir))
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(f"{run_dir}: {folders.CONFIG} is not a valid run config ({exc}); start a new run in "
                         "another folder", cli_message=f"--resume {run_dir}: {folders.CONFIG} is not a valid run "
                                                       f"config ({exc}); start a new run with --out") from None
    _check_checkpoint(have, run_dir)
    for f in fields(TrainConfig):
        if f.name not in RESUME_FREE and getattr(cfg, f.name) != getattr(have, f.name):
            flag = f.name.replace("_", "-")
            raise InputError(f"{f.name} = {getattr(cfg, f.name)!r} contradicts the run being resumed in {run_dir} "
                             f"({f.name} = {getattr(have, f.name)!r}); a resume changes only "
                             f"{', '.join(RESUME_FREE)}", argument=f.name,
                             cli_message=f"--{flag} {getattr(cfg, f.name)} contradicts the run being resumed "
                                         f"({f.name} = {getattr(have, f.name)}); drop it, or start a new run "
                                         "with --out")
    if cfg.max_steps is not None:  # it counts the whole run, not the resumed part
        try:
            done = int(json.loads((run_dir / folders.CHECKPOINT).read_text())["steps"])
        except (OSError, ValueError, KeyError, TypeError):
            done = None  # (a damaged checkpoint.json is _check_checkpoint's to report)
        if done is not None and cfg.max_steps <= done:
            raise InputError(f"max_steps = {cfg.max_steps} is not above the {done} steps the run in {run_dir} has "
                             "taken (it counts the whole run)", argument="max_steps",
                             cli_message=f"--max-steps {cfg.max_steps} is not above the {done} steps the run has "
                                         "taken (it counts the whole run); give a larger total, or --episodes N "
                                         "for N more episodes")
    return dataclasses.replace(have, **{k: getattr(cfg, k) for k in RESUME_FREE})


def _check_checkpoint(cfg: TrainConfig, run_dir: Path) -> None:
    """The checkpoint must be the run ``config.json`` describes: an edited config.json, or a damaged or foreign
    checkpoint file, is refused before anything is written (each file of the checkpoint is read here)."""
    import pickle
    import zipfile

    def damaged(name: str, why: str) -> InputError:
        return InputError(f"{run_dir}: the checkpoint's {name} is damaged ({why}); the run cannot be resumed: start "
                          "a new run, or restore the file")

    try:
        with zipfile.ZipFile(run_dir / folders.MODEL_LAST) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise damaged(folders.MODEL_LAST, type(exc).__name__) from None
    saved = {"learning_rate": data.get("learning_rate"), "gamma": data.get("gamma"),
             "batch_size": data.get("batch_size"), "tau": data.get("tau"), "buffer_size": data.get("buffer_size"),
             "learning_starts": data.get("learning_starts"), "gradient_steps": data.get("gradient_steps"),
             "net": tuple((data.get("policy_kwargs") or {}).get("net_arch") or ())}
    for name, value in saved.items():
        if value is not None and value != () and value != getattr(cfg, name):
            raise InputError(f"{run_dir}: {folders.CONFIG} says {name} = {getattr(cfg, name)!r} but the checkpoint "
                             f"was trained with {value!r}; {folders.CONFIG} was edited: restore it (a resume keeps the "
                             "run's settings), or start a new run")
    try:
        with np.load(run_dir / folders.REPLAY) as z:
            int(z["pos"]), bool(z["full"])
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise damaged(folders.REPLAY, type(exc).__name__) from None
    try:
        rng = pickle.loads((run_dir / folders.RNG_STATE).read_bytes())
        if not isinstance(rng, dict) or not {"env", "numpy", "torch", "noise"} <= set(rng):
            raise ValueError("not a table of the four random streams")
    except Exception as exc:  # unpickling garbage raises any of several types
        raise damaged(folders.RNG_STATE, type(exc).__name__) from None
    if folders.read_counters(run_dir) is None:
        raise damaged(folders.CHECKPOINT, "no episode counter")


#: what runs used before these TrainConfig fields were added (the speed round made 4, 1, True the defaults)
BEFORE_FIELD = {"train_freq": 1, "gradient_steps": 1, "fused_adam": False}


def make_env(cfg: TrainConfig):
    from .env import TrackingEnv

    return TrackingEnv(vessel=cfg.vessel, scenario=cfg.scenario, reward=cfg.reward, history=cfg.history,
                       integral=cfg.integral, lookahead=cfg.lookahead, obs_noise=cfg.obs_noise,
                       randomize=cfg.randomize, estimator=cfg.estimator, reward_weights=cfg.reward_weights,
                       energy_norm=cfg.energy_norm, base=cfg.base, base_scale=cfg.base_scale)


def eval_trajectories():
    """The fixed held-out evaluation set: the default sinusoid and two random sinusoids."""
    from ..trajectories import Sinusoid, random_sinusoid

    return [Sinusoid()] + [random_sinusoid(np.random.default_rng(s)) for s in EVAL_SEEDS[1:]]


#: the packages whose versions shape a training result (recorded in versions.json)
VERSIONED = ("numpy", "scipy", "pandas", "pyarrow", "torch", "stable-baselines3", "gymnasium", "casadi", "matplotlib")


def git_commit() -> dict[str, Any] | None:
    """The commit (and whether the tree had changes) of the checkout asvctl runs from; None when installed."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return {"commit": head.stdout.strip(), "dirty": bool(dirty.stdout.strip())}


def versions() -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version

    from .. import __version__

    out: dict[str, Any] = {"python": platform.python_version(), "asvctl": __version__}
    for name in VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    git = git_commit()
    if git is not None:
        out["git"] = git
    return out


def policy_meta(cfg: TrainConfig, env, extra: dict[str, Any]) -> dict[str, Any]:
    from ..sim import DT

    return {"algo": cfg.algo, "observation": env.obs_cfg.to_dict(), "f_max": env.params.f_max, "dt": DT,
            "vessel": env.params.to_dict(), "plant": cfg.plant, "randomize": cfg.randomize, "scenario": env.scenario.to_dict(), "reward": env.reward_cfg.to_dict(),
            "seed": cfg.seed, "obs_noise": cfg.obs_noise, "estimator": cfg.estimator, "train_config": cfg.to_dict(),
            **({"hybrid": {"base": cfg.base, "scale": cfg.base_scale}} if cfg.base else {}), **extra}


def fast_actor(model, n_obs: int):
    """``obs -> action in [-1, 1]`` of ``model``'s deterministic actor, for the held-out runs: the network the
    ``drl`` controller runs (:func:`asvctl.controllers.policy.fast_network`: compiled C or NumPy, checked against
    the TorchScript export), about 20x faster a step than SB3's ``predict``; ``predict`` where it does not apply."""
    import torch

    from ..controllers.policy import fast_network
    from .export import actor_module

    forward = fast_network(actor_module(model, 1.0), n_obs, torch)
    if forward is None:
        return lambda obs: model.predict(obs, deterministic=True)[0]
    return forward


def _sb3_controller(actor, obs_cfg, base: str | None = None, scale: float = 1.0):
    """The actor (:func:`fast_actor`) as an asvctl controller (same observation path as ``drl``, or ``hybrid``'s
    around ``base``), for evaluation."""
    from ..controllers.policy import ObservationController

    if base:
        from ..controllers import make_controller
        from ..controllers.hybrid import HybridCore

        class SB3Hybrid(HybridCore):
            def __init__(self):
                self._setup(base, scale, make_controller)

            def reset(self, ctx):
                super().reset(ctx)
                self._start_hybrid(ctx, obs_cfg)

            def _forward(self, obs):
                return actor(obs) * (scale * self._f_max)

        return SB3Hybrid()

    class SB3Controller(ObservationController):
        name = "drl"

        def reset(self, ctx):
            super().reset(ctx)
            self._start(ctx, obs_cfg, ctx.params.f_max)

        def _forward(self, obs):
            return actor(obs) * self._f_max

    return SB3Controller()


def evaluate_model(model, env, cfg: TrainConfig, plant=None) -> dict[str, float]:
    """Mean tracking error and E_ave of the deterministic policy over the held-out set.

    The runs simulate ``plant`` (the training model when None) and give the policy the model;
    with randomisation, also two fixed plants drawn from the spec around it.
    """
    actor = fast_actor(model, env.obs_cfg.size)  # extracted once, for every held-out run
    return evaluate_controller(lambda: _sb3_controller(actor, env.obs_cfg, cfg.base, cfg.base_scale), env, cfg, plant)


def evaluate_controller(make, env, cfg: TrainConfig, plant=None) -> dict[str, float]:
    """:func:`evaluate_model` for any controller: ``make()`` gives a fresh one per run.

    One :class:`asvctl.experiment.Experiment`: the held-out plants (the plant, or the randomisation's
    fixed evaluation plants) x the held-out trajectories, each with its own seed.
    """
    from ..disturbances import load_scenario
    from ..experiment import Arm, Case, Experiment, mean_figures

    base = load_scenario(cfg.scenario)  # the scenario's own (evaluation) noise level, whatever obs_noise was
    plants = [plant or env.params]
    if env.randomize is not None:
        plants = env.randomize.evaluation_plants(plants[0])
    cases = [Case(traj, f"held-out-{i}", p, seed, repeat=i, plant_name=f"plant-{j}")
             for j, p in enumerate(plants) for i, (traj, seed) in enumerate(zip(eval_trajectories(), EVAL_SEEDS))]
    experiment = Experiment([Arm(make, "evaluated")], cases, model=env.params, scenario=base,
                            duration=cfg.eval_duration, estimator=cfg.estimator, dt=env.dt)
    result = experiment.run(keep_logs=False)
    if result.interrupted:
        raise KeyboardInterrupt
    return mean_figures(result.runs)


def margin_score(error: float, e_ave: float, base_error: float, base_e_ave: float) -> float:
    """``max(error / base_error, E_ave / base_E_ave)``: below 1 beats the baseline on both figures."""
    return max(error / base_error, e_ave / base_e_ave)


class Selection:
    """Which evaluated policy becomes ``policy.pt``: the lowest score wins.

    ``error`` scores the held-out mean error. ``vs:CONTROLLER`` (e.g. ``vs:nmpc``) first runs that
    controller on the same held-out set (same plant, model, estimator and seeds) and scores a policy
    by ``max(error / error_b, E_ave / E_ave_b)``: the policy that beats the baseline on *both* by the
    widest margin, so a score below 1 tracks better and spends less on the held-out set.
    """

    def __init__(self, cfg: TrainConfig, env, plant=None):
        self.spec = cfg.select
        self.baseline: dict[str, float] | None = None
        if cfg.select != "error":
            from ..controllers import make_controller

            name = cfg.select.split(":", 1)[1]
            self.baseline = evaluate_controller(lambda: make_controller(name), env, cfg, plant)

    def score(self, ev: dict[str, float]) -> float:
        if self.baseline is None:
            return ev["eval_mean_error"]
        return margin_score(ev["eval_mean_error"], ev["eval_e_ave"], self.baseline["eval_mean_error"],
                            self.baseline["eval_e_ave"])

    def meta(self) -> dict[str, Any]:
        """What the policy's metadata records about how it was chosen."""
        out: dict[str, Any] = {"select": self.spec}
        if self.baseline is not None:
            out["select_baseline"] = dict(self.baseline)
        return out


def _write_curve(run_dir: Path, curve: list[dict[str, Any]]) -> None:
    import pandas as pd

    from ..fileio import atomic_output

    with atomic_output(run_dir / folders.CURVE) as tmp:
        pd.DataFrame(curve).to_parquet(tmp, index=False)


from ..folders import CHECKPOINT_FILES  # noqa: E402  (what a run folder must hold to be resumed)
#: the replay buffer's per-transition arrays that a checkpoint keeps (the filled part only)
_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _save_buffer(buffer, path: Path) -> None:
    """The filled part of an SB3 replay buffer (only that: a fresh buffer is mostly zeros). Not compressed:
    zlib took 0.2 s of every checkpoint at 60 000 transitions to halve the file (docs/speed.md)."""
    from ..fileio import atomic_output

    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {k: getattr(buffer, k)[:n] for k in _BUFFER_FIELDS if getattr(buffer, k, None) is not None}
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, pos=buffer.pos, full=buffer.full, **arrays)


def _load_buffer(buffer, path: Path) -> None:
    """Inverse of :func:`_save_buffer` into a buffer of the run's own ``buffer_size``."""
    with np.load(path) as z:
        for k in _BUFFER_FIELDS:
            if k in z.files:
                a = z[k]
                getattr(buffer, k)[:len(a)] = a
        buffer.pos, buffer.full = int(z["pos"]), bool(z["full"])


def _checkpoint(model, env, run_dir: Path, counters: dict[str, Any]) -> None:
    """Everything --resume needs, each file written atomically, ``checkpoint.json`` (the counters) last.

    The set is not one atomic unit: a kill between two files pairs a newer model with the
    previous counters or streams; such a folder still resumes (from slightly mixed state).

    Random streams: the env's generator (trajectories, starts, disturbance seeds), NumPy's global
    generator (SB3's exploration noise and minibatch sampling) and torch's.
    """
    import pickle

    import torch

    from ..fileio import atomic_output, atomic_write_text

    with atomic_output(run_dir / folders.MODEL_LAST) as tmp:
        with open(tmp, "wb") as fh:  # a file object: SB3 would append ".zip" to a path
            model.save(fh)
    _save_buffer(model.replay_buffer, run_dir / folders.REPLAY)
    rng = {"env": env.rng_state_at_reset, "numpy": np.random.get_state(),
           "torch": torch.get_rng_state(), "noise": model.action_noise,
           # the random actions before learning_starts come from the action space's own generator
           "action_space": model.action_space.np_random.bit_generator.state}
    with atomic_output(run_dir / folders.RNG_STATE) as tmp:
        tmp.write_bytes(pickle.dumps(rng))
    atomic_write_text(run_dir / folders.CHECKPOINT, json.dumps(counters, indent=2) + "\n")


def _restore(model, env, run_dir: Path) -> dict[str, Any]:
    """Load the replay buffer and random streams of a checkpoint into ``model`` and ``env``."""
    import pickle

    import torch

    _load_buffer(model.replay_buffer, run_dir / folders.REPLAY)
    rng = pickle.loads((run_dir / folders.RNG_STATE).read_bytes())
    venv = model.get_env()
    venv.reset()  # consumes the seed DDPG.load handed the VecEnv, so the next reset draws from the restored stream
    # the state before the draws of the episode that had just begun when the checkpoint was taken
    env.np_random.bit_generator.state = rng["env"]
    np.random.set_state(rng["numpy"])
    torch.set_rng_state(rng["torch"])
    model.action_noise = rng["noise"]
    model._last_obs = venv.reset()  # the first resumed episode: drawn from the continued stream
    if "action_space" in rng:  # a checkpoint from before it was kept: the warm-up actions restart their stream
        model.action_space.np_random.bit_generator.state = rng["action_space"]
    return json.loads((run_dir / folders.CHECKPOINT).read_text())


def _sb3_logger(run_dir: Path):
    """SB3's logger into ``logs/part<K>`` (K-th start of this run): CSV always, TensorBoard when installed."""
    from importlib.util import find_spec

    from stable_baselines3.common.logger import configure

    logs = run_dir / folders.SB3_LOGS
    k = 1
    while (logs / f"part{k}").exists():
        k += 1
    formats = ["csv"] + (["tensorboard"] if find_spec("tensorboard") is not None else [])
    return configure(str(logs / f"part{k}"), formats)


def _plot_curve(run_dir: Path, curve: list[dict[str, Any]]) -> None:
    """``learning_curve.png``: episode return (and its 20-episode mean) and the evaluation error."""
    from matplotlib.figure import Figure

    from ..fileio import atomic_output

    if not curve:
        return
    ep = np.array([r["episode"] for r in curve])
    ret = np.array([r["return"] for r in curve])
    fig = Figure(figsize=(8, 5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(ep, ret, lw=0.5, alpha=0.4, color="C0", label="episode return")
    w = min(20, len(ret))
    ax1.plot(ep[w - 1:], np.convolve(ret, np.ones(w) / w, mode="valid"), color="C0", label=f"mean of {w}")
    ax1.set(ylabel="return", title=f"learning curve ({run_dir.name})")
    ax1.legend(fontsize=8)
    ev = [(r["episode"], r["eval_mean_error"]) for r in curve if r["eval_mean_error"] == r["eval_mean_error"]]
    if ev:
        ax2.plot(*zip(*ev), "o-", color="C1")
    ax2.set(xlabel="episode", ylabel="eval mean error [m]")
    fig.tight_layout()
    with atomic_output(run_dir / folders.CURVE_PNG) as tmp:
        fig.savefig(tmp, dpi=90, format="png")


@dataclass
class TrainResult:
    run_dir: Path
    episodes: int
    steps: int
    wall_s: float
    best_eval_error: float
    interrupted: bool
    time_budget_hit: bool = False
    trend: dict | None = None  # learning_trend at the end: still improving, or a plateau
    plateau_hit: bool = False  # ended by until_plateau


def check_run_folder(run_dir: str | Path, *, resume: bool, force: bool) -> Path:
    """Refuse a run folder that would end up mixed: an existing one without resume/force, or a resume of a non-run."""
    from .. import checks

    run_dir = checks.output_folder(run_dir)
    if resume:
        missing = [n for n in CHECKPOINT_FILES if not (run_dir / n).is_file()]
        if missing:
            why = f"{run_dir}: not a resumable run folder (missing {', '.join(missing)})"
            raise InputError(f"{why}; start a new run in another folder",
                             cli_message=f"--resume {why}; start a new run with --out")
    elif run_dir.is_dir() and any(run_dir.iterdir()) and not force:
        raise InputError(f"run folder {run_dir} already holds a run; pass resume=True to continue it, "
                         "force=True to replace it, or choose another folder",
                         cli_message=f"run folder {run_dir} already holds a run; pass --resume {run_dir} to continue "
                                     "it, --force to replace it, or choose another --out")
    return run_dir


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False, force: bool = False, command: str = "",
          progress: Callable[[dict[str, Any]], None] | None = None,
          stop: Callable[[], bool] | None = None, callbacks: list | None = None) -> TrainResult:
    """Train DDPG on ``asvctl/Tracking-v0`` and write the run folder.

    ``progress`` is called after every episode with a dict (episode, steps, return, eval error).
    Ctrl-C (KeyboardInterrupt) stops training and still writes a usable checkpoint and policy; a
    checkpoint is also written at every evaluation, so a killed run resumes from the last one.
    ``stop`` (checked before every environment step) is the same stop asked for politely: when it
    returns True the run ends as if interrupted, between two steps rather than wherever the
    signal happened to land (inside a checkpoint being written, say).

    With ``resume``, ``cfg.episodes`` is the number of *further* episodes; the random streams,
    the episode and step counts and the wall time continue from the checkpoint, and
    ``config.json`` records the new total. A folder that already holds a run is refused unless
    ``resume`` or ``force`` (which deletes it first); a second writer of the folder is refused.
    A resume may change the budget only (:data:`RESUME_FREE`): any other field of ``cfg`` that differs
    from the run's ``config.json`` is refused here.

    Training is composed of :class:`EpisodeCallback` objects (:func:`default_callbacks`: time budget,
    evaluation, selection, checkpoint, progress, episode budget); ``callbacks`` adds the caller's own,
    run after those at every episode end (one returning False ends the run like the budget does).
    """
    import shutil

    from ..fileio import folder_lock

    run_dir = check_run_folder(run_dir, resume=resume, force=force)
    with folder_lock(run_dir):
        if resume:  # the rule of what a resume may change, checked here, once (RESUME_FREE)
            check_resume(cfg, run_dir)
        else:
            _preflight(cfg)  # everything that can fail before training, before a folder is made or deleted
        if force and not resume and run_dir.is_dir():
            shutil.rmtree(run_dir)
        new = not resume and not run_dir.exists()
        run_dir.mkdir(parents=True, exist_ok=True)
        try:
            res = _train(cfg, run_dir, resume, command, progress, stop, callbacks or [])
        except BaseException:  # an error, or a stop before the first checkpoint
            if new and not (run_dir / folders.CHECKPOINT).exists():  # nothing resumable: no half-made run left
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
    if res.steps <= cfg.learning_starts:
        import warnings

        from ..errors import AsvctlWarning

        warnings.warn(f"the run ended after {res.steps} environment steps, before learning_starts "
                      f"({cfg.learning_starts}): no gradient step was taken and the policy is the untrained "
                      "network; train for more episodes or lower learning_starts", AsvctlWarning, stacklevel=2)
    return res


def _preflight(cfg: TrainConfig) -> None:
    """Build what a run builds before its first step: the environment (vessel, scenario, estimator,
    randomisation, with the plants the randomisation draws for the evaluation and a few for training), the
    evaluation plant and the selection's baseline. Raises what the run would raise, before anything is deleted."""
    from ..controllers import make_controller
    from ..model import load_vessel

    from ..errors import AsvctlError
    from ..loop import blame_plugin

    env = make_env(cfg)
    load_vessel(cfg.plant)
    try:  # one step of the loop: the estimator's and the plant effects' own code runs once
        env.reset(seed=cfg.seed)
        env.step(np.zeros(4, dtype=np.float32))
    except (AsvctlError, KeyboardInterrupt):
        raise
    except Exception as exc:
        blame = blame_plugin(exc, [("estimator", env.estimator), *(("plant effect", e) for e in env.loop.sim.plugins)])
        if blame is None:
            raise
        raise blame from None
    if cfg.n_envs > 1:  # the batch itself (a plug-in plant effect is refused there), before a folder is touched
        from .vecenv import BatchTrackingEnv

        batch = BatchTrackingEnv(env, 2, seed=cfg.seed)
        batch.reset()
        batch.step(np.zeros((2, 4), dtype=np.float32))
    if env.randomize is not None:
        env.randomize.evaluation_plants(env.params)
        rng = np.random.default_rng(cfg.seed)
        for _ in range(8):
            env.randomize.draw(rng, env.params)
    if cfg.select != "error":
        make_controller(cfg.select.split(":", 1)[1])


class _StopRequested(Exception):
    """Raised when ``train(stop=...)`` asks for the run to end (checked before every step)."""


# ---------------------------------------------------------------- training as composed callbacks

PLOT_EVERY_S = 60.0  # learning_curve.png is redrawn at a checkpoint at most this often (and always at the end)


@dataclass
class RunState:
    """What the callbacks of one training run share: the counters, the curve, the chosen policy's score.

    A row of ``curve`` is one episode (episode, steps, return, length, wall_s, episode_seed and the
    held-out eval_mean_error / eval_e_ave where evaluated, NaN elsewhere).
    """

    cfg: TrainConfig
    run_dir: Path
    model: Any
    env: Any
    plant: Any
    selection: "Selection"
    target: int
    prior_wall: float = 0.0
    t0: float = field(default_factory=time.time)
    episodes: int = 0
    collect: Any = None  # the batched environment the episodes run in (n_envs > 1); None: ``env`` itself
    returns: Any = None  # per row of the batch: the episode's return so far, its length, its seed
    lengths: Any = None
    seeds: Any = None
    budget_hit: bool = False
    evaluated: bool = False
    curve: list = field(default_factory=list)
    best: float = math.inf  # the selection score of policy.pt
    best_error: float = math.inf  # and its held-out mean error
    trend: dict | None = None  # the held-out curve's trend (learning_trend), after each evaluation
    plateau_hit: bool = False
    plotted: float = -math.inf  # when learning_curve.png was last drawn (time.time())
    evaluated_at: int = -1  # the step count of the last held-out evaluation

    def wall(self) -> float:
        return self.prior_wall + time.time() - self.t0

    def export(self, tag: str, extra: dict[str, Any]) -> None:
        """``policy.pt`` (tag "") or ``policy_last.pt`` (tag "_last") with the run's metadata."""
        from .export import export_policy

        export_policy(self.model, self.run_dir / (folders.POLICY if not tag else folders.POLICY_LAST),
                      policy_meta(self.cfg, self.env, {**self.selection.meta(), **extra}))

    def checkpoint(self, final: bool = False) -> None:
        _write_curve(self.run_dir, self.curve)
        # the figure (about 0.5 s to draw) at the end and at most once a minute on the way, not at every evaluation
        if final or time.time() - self.plotted >= PLOT_EVERY_S:
            _plot_curve(self.run_dir, self.curve)
            self.plotted = time.time()
        _checkpoint(self.model, self.collect or self.env, self.run_dir, {"episodes": self.episodes,
                                                         "steps": int(self.model.num_timesteps),
                                                         "wall_s": self.wall()})


class EpisodeCallback:
    """One concern of a training run, told at the end of every episode (in the order composed).

    ``on_episode(state, row)`` returns False to end the training.
    """

    def on_episode(self, state: RunState, row: dict[str, Any]) -> bool | None:
        return None


class TimeBudget(EpisodeCallback):
    """Ends the run after ``cfg.time_budget`` minutes (it is evaluated, checkpointed and exported first)."""

    def on_episode(self, state, row):
        budget = state.cfg.time_budget
        if budget is not None and time.time() - state.t0 >= 60.0 * budget:
            state.budget_hit = True


class Evaluation(EpisodeCallback):
    """The held-out evaluation every ``eval_every`` episodes, at the last episode and when the budget ends."""

    def on_episode(self, state, row):
        due = state.episodes % state.cfg.eval_every == 0 or state.episodes == state.target or state.budget_hit
        # several episodes of a batch may end in one step: the network is evaluated once per step
        state.evaluated = due and state.model.num_timesteps != state.evaluated_at
        if state.evaluated:
            state.evaluated_at = state.model.num_timesteps
            ev = evaluate_model(state.model, state.env, state.cfg, state.plant)
            row.update(ev)
            logger = state.model.logger
            logger.record("eval/mean_error_m", ev["eval_mean_error"])
            logger.record("eval/e_ave_N", ev["eval_e_ave"])
            logger.record("eval/episodes", state.episodes)
            logger.dump(state.model.num_timesteps)  # SB3 dumps every 4 episodes itself; evaluations always


class SelectPolicy(EpisodeCallback):
    """``policy.pt`` becomes the evaluated policy when it scores better than the one there (:class:`Selection`)."""

    def on_episode(self, state, row):
        if row["eval_mean_error"] == row["eval_mean_error"]:
            self.consider(state, row)

    @staticmethod
    def consider(state: RunState, ev: dict[str, Any]) -> None:
        score = state.selection.score(ev)
        if score < state.best:
            state.best, state.best_error = score, ev["eval_mean_error"]
            figures = {"eval_mean_error": ev["eval_mean_error"], "eval_e_ave": ev["eval_e_ave"]}
            state.export("", {"episodes": state.episodes, "steps": int(state.model.num_timesteps), **figures,
                              "eval_score": score})


class Checkpoint(EpisodeCallback):
    """Everything --resume needs, after every evaluation but the last (the end of the run writes that one)."""

    def on_episode(self, state, row):
        if state.evaluated and state.episodes < state.target:
            state.checkpoint()  # a killed run resumes from here


#: the evaluations the learning trend is fitted over
PLATEAU_WINDOW = 8


def learning_trend(curve: list[dict[str, Any]], window: int = PLATEAU_WINDOW) -> dict[str, Any] | None:
    """The held-out error's trend over the last ``window`` evaluations: its least-squares slope per 100
    episodes with the 95 % t interval, and whether it is still falling (the interval below 0). None with
    fewer than 4 evaluations."""
    from ..stats import slope_interval

    points = [(r["episode"], r["eval_mean_error"]) for r in curve
              if r.get("eval_mean_error") is not None and r["eval_mean_error"] == r["eval_mean_error"]
              and math.isfinite(r["eval_mean_error"])][-window:]
    if len(points) < 4:
        return None
    ci = slope_interval([e for e, _ in points], [m for _, m in points])
    return {"slope_m_per_100": 100 * ci.mean, "low": 100 * ci.low, "high": 100 * ci.high, "evaluations": len(points),
            "improving": bool(ci.high < 0), "full_window": len(points) >= window}


def trend_text(trend: dict[str, Any] | None) -> str:
    """The trend as a sentence for the CLI and the run's report."""
    if trend is None:
        return "trend: fewer than 4 evaluations yet"
    mm = f"{1e3 * trend['slope_m_per_100']:+.2f} mm per 100 episodes [{1e3 * trend['low']:+.2f}, " \
         f"{1e3 * trend['high']:+.2f}] (95 % t interval of the slope, n = {trend['evaluations']} evaluations)"
    return ("still improving: " if trend["improving"] else "plateau (the slope's interval includes 0 or is above it): ") + mm


class Plateau(EpisodeCallback):
    """The held-out curve's trend after every evaluation (``row["trend"]``); with ``until_plateau`` it ends the
    run once a full window of evaluations has stopped falling."""

    def on_episode(self, state, row):
        if not state.evaluated:
            return None
        state.trend = learning_trend(state.curve)  # the episode's row is in the curve already
        if state.cfg.until_plateau and state.trend is not None and state.trend["full_window"] \
                and not state.trend["improving"]:
            state.plateau_hit = True
            return False
        return None


class Progress(EpisodeCallback):
    """``progress(row)`` of :func:`train`, after the episode's evaluation."""

    def __init__(self, progress: Callable[[dict[str, Any]], None] | None):
        self.progress = progress

    def on_episode(self, state, row):
        if self.progress:  # an evaluated episode also carries the held-out curve's trend (not in the curve file)
            self.progress({**row, "trend": state.trend} if state.evaluated else row)


class EpisodeBudget(EpisodeCallback):
    """Ends the run at the target episode count or when the time budget ran out."""

    def on_episode(self, state, row):
        if state.episodes >= state.target or state.budget_hit:
            return False


def default_callbacks(progress=None) -> list[EpisodeCallback]:
    """The composition :func:`train` runs, in order (each reads what the ones before it wrote)."""
    return [TimeBudget(), Evaluation(), SelectPolicy(), Plateau(), Checkpoint(), Progress(progress), EpisodeBudget()]


def _episodes_callback(state: RunState, callbacks: list[EpisodeCallback], stop):
    """The one SB3 callback: counts steps and episodes, asks ``stop``, and runs ``callbacks`` at every episode end."""
    from stable_baselines3.common.callbacks import BaseCallback

    from .. import interrupts

    signals = interrupts.received()

    def seeds() -> list:  # the seed of each row's episode now
        return [int(s) for s in state.collect.episode_seeds] if state.collect is not None else [state.env.episode_seed]

    class Episodes(BaseCallback):
        def _on_training_start(self) -> None:
            n = state.cfg.n_envs
            state.returns, state.lengths = np.zeros(n), np.zeros(n, dtype=int)
            state.seeds = seeds()  # the first episodes, drawn by SB3's reset in learn()

        def _on_step(self) -> bool:
            if stop is not None and stop():  # the same stop as Ctrl-C, asked for between two steps
                raise _StopRequested
            interrupts.check_since(signals)  # a Ctrl-C some library swallowed still stops at the next step
            dones = self.locals["dones"]
            state.returns += self.locals["rewards"]
            state.lengths += 1
            go_on = True
            for i in np.flatnonzero(dones):
                state.episodes += 1
                row = {"episode": state.episodes, "steps": int(self.num_timesteps), "return": float(state.returns[i]),
                       "length": int(state.lengths[i]), "wall_s": state.wall(), "episode_seed": state.seeds[i],
                       "eval_mean_error": math.nan, "eval_e_ave": math.nan}
                # in the curve before the evaluation: Ctrl-C during it keeps the counter and the curve agreeing
                state.curve.append(row)
                state.returns[i], state.lengths[i] = 0.0, 0
                state.seeds[i] = seeds()[i]  # the VecEnv has already reset the row for its next episode
                for cb in callbacks:
                    if cb.on_episode(state, row) is False:
                        go_on = False
                if not go_on:
                    return False
            return state.cfg.max_steps is None or self.num_timesteps < state.cfg.max_steps

    return Episodes()


def _new_model(cfg: TrainConfig, monitored):
    import numpy as np
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    from .export import algorithm_class

    kwargs: dict[str, Any] = {}
    if cfg.algo in ("ddpg", "td3"):  # SAC explores through its own stochastic policy
        kwargs["action_noise"] = OrnsteinUhlenbeckActionNoise(mean=np.zeros(4), sigma=cfg.ou_sigma * np.ones(4),
                                                              theta=cfg.ou_theta, dt=1.0)
    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net)}
    if cfg.fused_adam:
        policy_kwargs["optimizer_kwargs"] = {"fused": True}
    model = algorithm_class(cfg.algo)("MlpPolicy", monitored, learning_rate=cfg.learning_rate,
                                      buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
                                      batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                                      train_freq=(cfg.train_freq, "step"), gradient_steps=cfg.gradient_steps,
                                      policy_kwargs=policy_kwargs, seed=cfg.seed, device="cpu", verbose=0, **kwargs)
    if cfg.base:
        _start_near_zero(model)
    return model


def _start_near_zero(model, gain: float = 0.01) -> None:
    """A hybrid's actor starts with its last layer scaled by ``gain``: the correction starts near 0, so the
    hybrid starts as its base controller and learns from there."""
    import torch

    with torch.no_grad():
        for actor in (model.actor, getattr(model, "actor_target", None)):
            if actor is None:
                continue
            last = [m for m in actor.mu.modules() if isinstance(m, torch.nn.Linear)][-1]
            last.weight.mul_(gain)
            last.bias.mul_(gain)


def _train(cfg: TrainConfig, run_dir: Path, resume: bool, command: str, progress, stop,
           extra: list) -> TrainResult:
    import dataclasses

    import pandas as pd
    import torch
    from stable_baselines3.common.monitor import Monitor

    from ..fileio import atomic_write_text
    from ..model import load_vessel
    from .export import algorithm_class

    torch.set_num_threads(cfg.threads)  # the training process's own setting (train() is its entry point)
    env = make_env(cfg)
    plant = load_vessel(cfg.plant) if cfg.plant is not None else None
    selection = Selection(cfg, env, plant)  # a baseline's held-out runs, once (deterministic: again on resume)
    # SB3 sees the Monitor wrapper (episode stats to monitor.csv); asvctl keeps the TrackingEnv for its streams
    collect = None
    if cfg.n_envs > 1:  # the episodes run in one batched environment; the TrackingEnv evaluates and names things
        from stable_baselines3.common.monitor import ResultsWriter
        from stable_baselines3.common.vec_env import VecMonitor

        from .vecenv import BatchTrackingEnv

        collect = BatchTrackingEnv(env, cfg.n_envs, seed=cfg.seed)
        monitored = VecMonitor(collect)
        monitored.results_writer = ResultsWriter(str(run_dir / folders.MONITOR), header={"t_start": monitored.t_start},
                                                 override_existing=not resume)
    else:
        monitored = Monitor(env, str(run_dir / folders.MONITOR), override_existing=not resume)
    state = RunState(cfg, run_dir, None, env, plant, selection, target=cfg.episodes, collect=collect)
    if resume:
        state.model = algorithm_class(cfg.algo).load(run_dir / folders.MODEL_LAST, env=monitored, device="cpu")
        counters = _restore(state.model, collect or env, run_dir)
        state.episodes, state.prior_wall = int(counters["episodes"]), float(counters["wall_s"])
        if (run_dir / folders.CURVE).is_file():  # rows past the checkpoint were lost with the kill
            old = pd.read_parquet(run_dir / folders.CURVE)
            state.curve = old[old["episode"] <= state.episodes].to_dict("records")
        rows = [r for r in state.curve if r["eval_mean_error"] == r["eval_mean_error"]]
        if rows:
            chosen = min(rows, key=selection.score)
            state.best, state.best_error = selection.score(chosen), chosen["eval_mean_error"]
        cfg = state.cfg = dataclasses.replace(cfg, episodes=state.episodes + cfg.episodes)
        state.target = cfg.episodes
    else:
        state.model = _new_model(cfg, monitored)
        env.reset(seed=cfg.seed)  # (the batch was seeded when it was made)
    model = state.model
    model.set_logger(_sb3_logger(run_dir))
    atomic_write_text(run_dir / folders.CONFIG, json.dumps(cfg.to_dict(), indent=2) + "\n")
    folders.append_command(run_dir, command or "asvctl.rl.train.train(...)")
    folders.write_versions(run_dir, versions())
    state.t0 = time.time()
    callback = _episodes_callback(state, [*default_callbacks(progress), *extra], stop)
    interrupted = False
    try:
        model.learn(total_timesteps=10 ** 9, callback=callback, reset_num_timesteps=not resume)
    except (KeyboardInterrupt, _StopRequested):
        interrupted = True
    curve = state.curve
    if (not interrupted and curve and curve[-1]["eval_mean_error"] != curve[-1]["eval_mean_error"]
            and state.evaluated_at != model.num_timesteps):
        # stopped by max_steps between evaluations: the final policy is evaluated too
        curve[-1].update(evaluate_model(model, env, cfg, plant))
        SelectPolicy.consider(state, curve[-1])
    from ..interrupts import protected

    try:
        # the run's last files are written whole: a second Ctrl-C now is held until they are (then the run
        # stops as the first one asked), not raised half-way through the checkpoint or the exports
        with protected():
            state.checkpoint(final=True)
            last = curve[-1] if curve else {}
            state.export("_last", {"episodes": state.episodes, "steps": int(model.num_timesteps),
                                   "eval_mean_error": last.get("eval_mean_error"), "interrupted": interrupted})
            if not (run_dir / folders.POLICY).exists():  # no evaluation yet: the last policy is the best we have
                state.export("", {"episodes": state.episodes, "steps": int(model.num_timesteps)})
    except KeyboardInterrupt:
        interrupted = True  # asked again while saving: everything is saved, and the run stops
    return TrainResult(run_dir, state.episodes, int(model.num_timesteps), state.wall(), state.best_error, interrupted,
                       state.budget_hit, learning_trend(state.curve), state.plateau_hit)
