"""The paper's five-term tracking reward (docs/drl.md), as small pure functions.

With ``e_p = |p - p_d|``, ``e_v = |(u - u_d, v - v_d)|``:

* ``r_p = 2^(-k1 (mu e_v + 1) e_p) - 1``
* ``r_psi = exp(-k2 e)`` if ``e <= pi/2`` else ``-exp(k2 (e - pi))``, ``e = |wrap(psi - psi_s)|``,
  ``psi_s`` the line-of-sight heading towards the point ``L`` ahead of the reference point along its tangent
* ``r_w = exp(-k3 |r - r_d|) - 1``
* ``r_a = exp(-k4 sum_i |f_i(t) - f_i(t-1)|) - 1``
* ``r_e = exp(-k5 sum_i f_i^2) - 1`` (``energy_norm = "l2"``, the paper's), or ``exp(-k5 sum_i |f_i|) - 1``
  (``"l1"``: the sum that E_ave, the paper's energy figure, averages)

``r = l1 r_p + l2 r_psi + l3 r_w + l4 r_a + l5 r_e`` while ``e_p <= e_bound``, else
``-25`` and the episode ends. ``simple`` keeps ``l1 r_p + l2 r_psi`` (the paper's ablation).
Thrusts ``f`` are in newtons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..model import wrap_angle


@dataclass(frozen=True)
class RewardConfig:
    """Reward parameters (the paper's table) and the line-of-sight lookahead ``L`` [m]."""

    kind: str = "paper"  # paper | simple
    mu: float = 3.0
    k1: float = 4.0
    k2: float = 3.0
    k3: float = 1.0
    k4: float = 0.033
    k5: float = 0.017
    l1: float = 1.5
    l2: float = 0.5
    l3: float = 1.0
    l4: float = 0.5
    l5: float = 0.2
    e_bound: float = 1.0
    out_of_bound: float = -25.0
    lookahead: float = 0.5
    energy_norm: str = "l2"  # l2: sum f_i^2 (the paper's reward) | l1: sum |f_i| (what E_ave measures)

    def __post_init__(self):
        check_energy_norm(self.energy_norm)

    def to_dict(self) -> dict:
        return asdict(self)


#: the reward kinds: the paper's five terms, or its two-term ablation
REWARDS = ("paper", "simple")
#: the energy term's sums (:class:`RewardConfig` ``energy_norm``)
ENERGY_NORMS = ("l2", "l1")


def check_energy_norm(norm) -> str:
    """``l2`` or ``l1``, else the one-line error."""
    if norm not in ENERGY_NORMS:
        from ..errors import InputError

        raise InputError(f"energy_norm must be one of {', '.join(ENERGY_NORMS)}, got {norm!r}",
                         argument="energy_norm")
    return norm


#: the reward constants a training run may override (``TrainConfig.reward_weights``)
WEIGHTS = ("mu", "k1", "k2", "k3", "k4", "k5", "l1", "l2", "l3", "l4", "l5")


def check_weights(weights) -> dict:
    """Reward-constant overrides: a dict of names in :data:`WEIGHTS` to finite numbers >= 0."""
    from ..errors import InputError

    if not isinstance(weights, dict):
        raise InputError(f"reward_weights must be a table of names to numbers, got {weights!r}",
                         argument="reward_weights")
    for k, v in weights.items():
        if k not in WEIGHTS:
            raise InputError(f"reward_weights: unknown constant '{k}'; use any of {', '.join(WEIGHTS)}",
                             argument="reward_weights")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"reward_weights: {k} must be a finite number >= 0, got {v!r}",
                             argument="reward_weights")
    return dict(weights)


def sight_heading(q: np.ndarray, qd: np.ndarray, lookahead: float) -> float:
    """Heading from the vessel to the point ``lookahead`` ahead of the reference along its tangent."""
    xs = qd[0] + lookahead * math.cos(qd[2])
    ys = qd[1] + lookahead * math.sin(qd[2])
    return math.atan2(ys - q[1], xs - q[0])


def r_position(e_p: float, e_v: float, c: RewardConfig) -> float:
    return 2.0 ** (-c.k1 * (c.mu * e_v + 1.0) * e_p) - 1.0


def r_heading(e: float, c: RewardConfig) -> float:
    e = abs(e)
    return math.exp(-c.k2 * e) if e <= 0.5 * math.pi else -math.exp(c.k2 * (e - math.pi))


def r_yaw_rate(r: float, r_d: float, c: RewardConfig) -> float:
    return math.exp(-c.k3 * abs(r - r_d)) - 1.0


def r_action(f, f_prev, c: RewardConfig) -> float:
    total = 0.0
    for a, b in zip(f, f_prev):  # a plain loop: about 1.5x a generator's speed on four numbers
        total += abs(a - b)
    return math.exp(-c.k4 * total) - 1.0


def r_energy(f, c: RewardConfig) -> float:
    total = 0.0
    if c.energy_norm == "l1":
        for a in f:
            total += abs(a)
    else:
        for a in f:
            total += a * a
    return math.exp(-c.k5 * total) - 1.0



def reward(q: np.ndarray, qd: np.ndarray, f: np.ndarray, f_prev: np.ndarray, c: RewardConfig) -> tuple[float, bool, dict]:
    """Reward of one step and whether the vessel left the bound.

    Parameters
    ----------
    q, qd : (6,) true state and reference ``[x, y, psi, u, v, r]``
    f, f_prev : (4,) thrust of this step and of the previous one [N]

    Returns
    -------
    reward, out_of_bound, terms (dict of the five terms and e_p)
    """
    # Python floats: faster scalar math than NumPy scalars
    q, qd, f, f_prev = (np.asarray(x, float).tolist() for x in (q, qd, f, f_prev))
    e_p = math.hypot(q[0] - qd[0], q[1] - qd[1])
    if e_p > c.e_bound:
        return c.out_of_bound, True, {"e_p": e_p}
    e_v = math.hypot(q[3] - qd[3], q[4] - qd[4])
    terms = {"r_p": r_position(e_p, e_v, c),
             "r_psi": r_heading(wrap_angle(q[2] - sight_heading(q, qd, c.lookahead)), c)}
    total = c.l1 * terms["r_p"] + c.l2 * terms["r_psi"]
    if c.kind == "paper":
        terms["r_w"] = r_yaw_rate(q[5], qd[5], c)
        terms["r_a"] = r_action(f, f_prev, c)
        terms["r_e"] = r_energy(f, c)
        total += c.l3 * terms["r_w"] + c.l4 * terms["r_a"] + c.l5 * terms["r_e"]
    terms["e_p"] = e_p
    return total, False, terms


def batch_reward(q: np.ndarray, qd: np.ndarray, f: np.ndarray, f_prev: np.ndarray, c: RewardConfig):
    """:func:`reward` for rows ``(n, 6)`` / ``(n, 4)``: rewards ``(n,)``, out of bound ``(n,)``, e_p ``(n,)``.

    The same terms in NumPy over rows (a batched training environment's); tested against :func:`reward`
    through the environments (``tests/test_vecenv.py``): a change to one is a change to both."""
    e_p = np.hypot(q[:, 0] - qd[:, 0], q[:, 1] - qd[:, 1])
    e_v = np.hypot(q[:, 3] - qd[:, 3], q[:, 4] - qd[:, 4])
    r_p = 2.0 ** (-c.k1 * (c.mu * e_v + 1.0) * e_p) - 1.0
    sight = np.arctan2(qd[:, 1] + c.lookahead * np.sin(qd[:, 2]) - q[:, 1],
                       qd[:, 0] + c.lookahead * np.cos(qd[:, 2]) - q[:, 0])
    e = np.abs(wrap_angle(q[:, 2] - sight))
    r_psi = np.where(e <= 0.5 * math.pi, np.exp(-c.k2 * e), -np.exp(c.k2 * (e - math.pi)))
    total = c.l1 * r_p + c.l2 * r_psi
    if c.kind == "paper":
        energy = np.abs(f).sum(axis=1) if c.energy_norm == "l1" else (f * f).sum(axis=1)
        total = total + (c.l3 * (np.exp(-c.k3 * np.abs(q[:, 5] - qd[:, 5])) - 1.0)
                         + c.l4 * (np.exp(-c.k4 * np.abs(f - f_prev).sum(axis=1)) - 1.0)
                         + c.l5 * (np.exp(-c.k5 * energy) - 1.0))
    out = e_p > c.e_bound
    return np.where(out, c.out_of_bound, total), out, e_p
