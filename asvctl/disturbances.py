"""Wind, waves, current and measurement noise (docs/simulator.md), bundled as scenarios.

A :class:`Scenario` is a frozen description; :meth:`Scenario.make` turns it
into an :class:`Environment` holding the random processes of ``n`` vessels.
The environment draws from four independent generators spawned from one seed
(wind, waves, current, noise), and every step draws the same number of
variates whatever the vessel does, so two runs with the same seed see the same
random sequences (common random numbers for ``compare``).

Directions (``direction`` fields) are the inertial angle the wind, waves or
current *travel towards*, measured like psi; ``None`` draws one per run,
uniform in [-pi, pi).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError
from .fileio import read_json_file
from .model import to_body, wrap_angle

SCENARIO_SCHEMA = "asvctl.scenario/1"
KNOT = 0.514444  # m/s
G = 9.81

# Wind model constants (Roboat, docs/simulator.md)
RHO_AIR = 1.225  # air density [kg/m^3]
A_FW = 0.045  # frontal projected area above water [m^2]
A_LW = 0.09  # lateral projected area above water [m^2]
L_OA = 0.9  # length overall [m]
CD_T = 0.9  # transverse drag coefficient (beam wind)
DELTA = 0.6  # cross-force parameter of the Blendermann denominator
CD_L_HEAD = 0.55  # longitudinal drag coefficient C_DlAF, wind from ahead (|gamma| <= pi/2)
CD_L_STERN = 0.60  # the same, wind from astern
CN_SLOPE = 0.18  # yaw-moment coefficient: C_N = -CN_SLOPE (|gamma| - pi/2) C_Y


def _atan2(y, x, ops):
    return ops.arctan2(y, x) if ops is np else ops.atan2(y, x)


def _where(cond, a, b, ops):
    return np.where(cond, a, b) if ops is np else ops.if_else(cond, a, b)


def _clip(x, low, high, ops):
    return np.clip(x, low, high) if ops is np else ops.fmin(ops.fmax(x, low), high)


def _hypot(a, b, ops):
    return np.hypot(a, b) if ops is np else ops.sqrt(a * a + b * b)


def wind_force(u, v, psi, speed, direction, ops=np):
    """Blendermann-type wind force and moment in the body frame.

    Parameters
    ----------
    u, v, psi : array_like
        Body velocities [m/s] and heading [rad] of the vessel(s).
    speed, direction : array_like
        Wind speed V_w [m/s] and the inertial direction it blows towards [rad].
    ops : module
        ``numpy`` (arrays) or ``casadi`` (the compiled simulator step builds its C from this same
        function); the formulas are written once for both.

    Returns
    -------
    X, Y, N : ndarray
        Force [N, N] and moment [N m].
    """
    rel = direction - psi
    u_rw = u - speed * ops.cos(rel)
    v_rw = v - speed * ops.sin(rel)
    v2 = u_rw * u_rw + v_rw * v_rw
    gamma = -_atan2(v_rw, u_rw, ops)
    cdl_af = _where(abs(gamma) <= 0.5 * np.pi, CD_L_HEAD, CD_L_STERN, ops)
    cdl = cdl_af * A_FW / A_LW
    den = 1.0 - 0.5 * DELTA * (1.0 - cdl / CD_T) * ops.sin(2.0 * gamma) ** 2
    cx = -cdl_af * ops.cos(gamma) / den
    cy = CD_T * ops.sin(gamma) / den
    # |gamma| (not signed gamma as in the authors' code) keeps C_N antisymmetric in gamma
    cn = -CN_SLOPE * (abs(gamma) - 0.5 * np.pi) * cy
    q = 0.5 * RHO_AIR * v2
    return q * cx * A_FW, q * cy * A_LW, q * cn * A_LW * L_OA


def wave_force(F, N, direction, psi, ops=np):
    """Body-frame force and moment of a wave force ``F`` travelling towards ``direction`` and moment ``N``."""
    bx, by = to_body(psi, F * ops.cos(direction), F * ops.sin(direction), ops)
    return bx, by, N


def wave_step(state, xi, u, v, psi, direction, w: "Waves", dt: float, ops=np):
    """The wave state ``(F x1, F x2, F d, N x1, N x2, N d)`` one step of ``dt`` on (:class:`Waves`).

    ``xi``: four unit normal draws (oscillator force, oscillator moment, drift force, drift
    moment). The encounter frequency depends on the vessel's speed and heading. Semi-implicit
    Euler for the oscillators: velocity first, then position with the new velocity (stable).
    """
    speed = _hypot(u, v, ops)
    we = abs(w.w0 - (w.w0 ** 2 / G) * speed * ops.cos(direction - psi))
    gain = ops.sqrt(4 * w.damping * w.w0)  # ops: the fields may be CasADi symbols
    sq = math.sqrt(dt)
    out = []
    for k, (std, dmax, intensity) in enumerate(((w.force_std, w.drift_max, w.drift_intensity),
                                                (w.moment_std, w.moment_drift_max, w.moment_drift_intensity))):
        x1, x2, d = state[3 * k], state[3 * k + 1], state[3 * k + 2]
        x2 = x2 + (dt * (-we ** 2 * x1 - 2 * w.damping * we * x2) + std * gain * sq * xi[k])
        x1 = x1 + dt * x2
        d = _clip(d + ops.sqrt(intensity * dt) * xi[2 + k], -dmax, dmax, ops)
        out += [x1, x2, d]
    return out


def current_step(speed, xi, c: "Current", dt: float, ops=np):
    """The Gauss–Markov current speed one step of ``dt`` on (unchanged when ``c.steady``)."""
    if c.steady is not None:
        return speed
    return _clip(speed - dt * c.mu * speed + ops.sqrt(c.intensity * dt) * xi, 0.0, c.v_max, ops)


@dataclass(frozen=True)
class Wind:
    """Constant-speed wind. ``speed`` [m/s]; ``direction`` [rad] or None (drawn per run)."""

    speed: float = 0.0
    direction: float | None = None


@dataclass(frozen=True)
class Waves:
    """Linear (2nd-order) Pierson–Moskowitz approximation plus a slow drift, for force F and yaw moment N.

    ``x1' = x2``, ``x2' = -w_e^2 x1 - 2 lambda w_e x2 + K w(t)``, ``F = x2 + d``, ``d' = w_d(t)``
    with ``|d| <= drift_max``. The gain is ``K = force_std * sqrt(4 lambda w0)`` so that, at
    ``w_e = w0``, the oscillatory part has stationary standard deviation ``force_std``;
    ``w(t)`` is unit-intensity white noise and ``w_d`` white noise of intensity ``drift_intensity``.
    Both are sampled as N(0, q/dt) per step, so statistics do not depend on dt.
    """

    force_std: float = 0.0  # N, stationary std of the oscillatory force
    moment_std: float = 0.0  # N m
    drift_max: float = 0.0  # N
    moment_drift_max: float = 0.0  # N m
    drift_intensity: float = 0.0  # N^2/s
    moment_drift_intensity: float = 0.0  # (N m)^2/s
    w0: float = 0.8  # rad/s, modal frequency
    damping: float = 0.1  # lambda
    direction: float | None = None

    @property
    def enabled(self) -> bool:
        return max(self.force_std, self.moment_std, self.drift_max, self.moment_drift_max) > 0


@dataclass(frozen=True)
class Current:
    """Gauss–Markov current speed ``V' + mu V = w``, saturated to [0, v_max].

    ``speed`` is the initial speed [m/s] (None: drawn uniform in [0, v_max]);
    ``intensity`` the white-noise intensity [m^2/s^3]. ``steady`` [m/s] is the one-key steady
    current: that speed for the whole run (``v_max``, ``mu``, ``intensity`` ignored), in
    ``direction`` (drawn per run when None).
    """

    v_max: float = 0.0
    speed: float | None = None
    mu: float = 0.01
    intensity: float = 0.0
    direction: float | None = None
    steady: float | None = None

    @property
    def enabled(self) -> bool:
        return self.v_max > 0 or bool(self.steady)


@dataclass(frozen=True)
class Scenario:
    """Disturbances and measurement noise of a simulated run."""

    name: str = "calm"
    wind: Wind = field(default_factory=Wind)
    waves: Waves = field(default_factory=Waves)
    current: Current = field(default_factory=Current)
    noise_std: tuple[float, float, float, float, float, float] = (0.0,) * 6

    @property
    def is_calm(self) -> bool:
        """True when nothing acts on the vessel (measurement noise may still be set)."""
        return self.wind.speed == 0 and not self.waves.enabled and not self.current.enabled

    def with_noise(self, std) -> "Scenario":
        """Copy with measurement noise ``std`` (a float for all six components, or six values)."""
        std = tuple(float(s) for s in (np.broadcast_to(np.asarray(std, float), (6,))))
        return Scenario(self.name, self.wind, self.waves, self.current, std)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["noise_std"] = list(self.noise_std)
        return {"schema": SCENARIO_SCHEMA, **d}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "scenario") -> "Scenario":
        if not isinstance(d, dict):
            raise ScenarioError(f"{source}: a scenario must be a JSON object")
        if "schema" in d and d["schema"] != SCENARIO_SCHEMA:
            raise ScenarioError(f"{source}: schema {d['schema']!r} is not {SCENARIO_SCHEMA}; "
                                "pass a scenario file, not a vessel or settings file")
        parts = {"wind": Wind, "waves": Waves, "current": Current}
        allowed = {"schema", "name", "noise_std", *parts}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ScenarioError(f"{source}: unknown keys {', '.join(unknown)} (allowed: {', '.join(sorted(allowed))})")
        kwargs: dict[str, Any] = {"name": str(d.get("name", Path(source).stem))}
        for key, kind in parts.items():
            sub = d.get(key, {})
            names = {f.name for f in fields(kind)}
            if not isinstance(sub, dict) or set(sub) - names:
                raise ScenarioError(f"{source}: {key} takes only {', '.join(sorted(names))}")
            for k, val in sub.items():
                if val is not None and (isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val)):
                    raise ScenarioError(f"{source}: {key}.{k} must be a number, got {val!r}")
                if val is not None and k != "direction" and val < 0:
                    raise ScenarioError(f"{source}: {key}.{k} must be >= 0, got {val!r}")
            kwargs[key] = kind(**sub)
        if kwargs["waves"].enabled and kwargs["waves"].w0 <= 0:
            raise ScenarioError(f"{source}: waves.w0 (the modal frequency) must be > 0 rad/s, "
                                f"got {kwargs['waves'].w0!r}")
        noise = d.get("noise_std", [0.0] * 6)
        if isinstance(noise, (int, float)) and not isinstance(noise, bool):
            noise = [noise] * 6
        if not (isinstance(noise, list) and len(noise) == 6 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                                and math.isfinite(x) and x >= 0 for x in noise)):
            raise ScenarioError(f"{source}: noise_std must be one number or six numbers >= 0 (x, y, psi, u, v, r)")
        kwargs["noise_std"] = tuple(float(x) for x in noise)
        return cls(**kwargs)

    def make(self, n: int = 1, seed: int | np.random.SeedSequence | None = 0) -> "Environment":
        """The random processes of ``n`` vessels, seeded by ``seed``."""
        return Environment(self, n, seed)


#: Evaluation-level measurement noise of ``paper``: a LiDAR-SLAM-like estimate (docs/simulator.md).
PAPER_NOISE = (0.02, 0.02, 0.02, 0.02, 0.02, 0.02)

SCENARIOS: dict[str, Scenario] = {
    "calm": Scenario(name="calm"),
    "paper": Scenario(
        name="paper",
        wind=Wind(speed=4 * KNOT),
        waves=Waves(force_std=0.3, moment_std=0.03, drift_max=0.3, moment_drift_max=0.03,
                    drift_intensity=1e-3, moment_drift_intensity=1e-5),
        current=Current(v_max=0.2, mu=0.01, intensity=2e-5),
        noise_std=PAPER_NOISE,
    ),
    # The paper's field day on the Charles River (Sec. V): wind "around 18 kph", waves "less than one
    # foot"; a river current up to about 0.3 m/s (here a steady 0.25 m/s, direction drawn per run).
    # Reasoning and numbers: docs/simulator.md.
    "river": Scenario(
        name="river",
        wind=Wind(speed=18 / 3.6),
        waves=Waves(force_std=0.6, moment_std=0.06, drift_max=0.5, moment_drift_max=0.05,
                    drift_intensity=2e-3, moment_drift_intensity=2e-5, w0=1.2),
        current=Current(steady=0.25),
        noise_std=PAPER_NOISE,
    ),
}


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """A named scenario (``calm``, ``paper``) or one read from a JSON file."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    key = str(name_or_path)
    if key in SCENARIOS:
        return SCENARIOS[key]
    path = Path(key)
    if path.suffix.lower() != ".json":
        raise ScenarioError(f"unknown scenario '{key}'; use one of {', '.join(SCENARIOS)} or a .json file")
    return Scenario.from_dict(read_json_file(path, "scenario file", ScenarioError), source=str(path))


def _direction(value: float | None, rng: np.random.Generator, n: int) -> np.ndarray:
    # always draw, so fixing one direction does not shift the other draws of the stream
    drawn = rng.uniform(-np.pi, np.pi, n)
    return drawn if value is None else np.full(n, float(value))


class WindProcess:
    """Constant wind of one speed; the direction of each vessel's wind drawn at reset.

    ``force(q)`` is the Blendermann force on vessels in states ``q (6, n)``: ``(3, n)``.
    """

    def __init__(self, spec: Wind):
        self.spec = spec
        self.enabled = spec.speed > 0

    def reset(self, rng: np.random.Generator, n: int) -> None:
        self.direction = _direction(self.spec.direction, rng, n)

    def force(self, q: np.ndarray) -> np.ndarray:
        return np.array(wind_force(q[3], q[4], q[2], self.spec.speed, self.direction))

    def step(self, dt: float, q: np.ndarray) -> None:  # the wind is steady
        pass


class WaveProcess:
    """Force F and moment N of the second-order wave model plus drift (:class:`Waves`), per vessel.

    ``state`` is ``(n, 6)``: ``(x1, x2, d)`` for the force, then the same for the moment; it starts
    in the oscillators' stationary distribution at ``w0`` and with the drift uniform in half its band.
    """

    def __init__(self, spec: Waves):
        self.spec = spec
        self.enabled = spec.enabled

    def reset(self, rng: np.random.Generator, n: int) -> None:
        w = self.spec
        self._rng, self.n = rng, n
        self.direction = _direction(w.direction, rng, n)
        z = rng.standard_normal((4, n))
        u = rng.uniform(-0.5, 0.5, (2, n))
        self.state = np.stack([z[0] * w.force_std / w.w0, z[1] * w.force_std, u[0] * w.drift_max,
                               z[2] * w.moment_std / w.w0, z[3] * w.moment_std, u[1] * w.moment_drift_max], axis=1)

    def magnitude(self) -> tuple[np.ndarray, np.ndarray]:
        """Wave force F [N] and moment N [N m] now, shape (n,) each."""
        return self.state[:, 1] + self.state[:, 2], self.state[:, 4] + self.state[:, 5]

    def force(self, q: np.ndarray) -> np.ndarray:
        return np.stack(wave_force(*self.magnitude(), self.direction, q[2]))

    def draw(self, out: np.ndarray | None = None) -> np.ndarray:
        """The unit normal draws of one step, ``(4, n)`` (see :func:`wave_step`), into ``out`` when given."""
        return self._rng.standard_normal((4, self.n), out=out)

    def step(self, dt: float, q: np.ndarray, xi: np.ndarray | None = None) -> None:
        """Advance by ``dt`` given the vessel states ``q (6, n)`` (and the draws ``xi``, else drawn here)."""
        xi = self.draw() if xi is None else xi
        self.state = np.stack(wave_step(self.state.T, xi, q[3], q[4], q[2], self.direction, self.spec, dt), axis=1)


class CurrentProcess:
    """Gauss–Markov current speed (:class:`Current`) in a direction drawn at reset; ``velocity()`` is inertial (2, n)."""

    def __init__(self, spec: Current):
        self.spec = spec
        self.enabled = spec.enabled

    def reset(self, rng: np.random.Generator, n: int) -> None:
        c = self.spec
        self._rng, self.n = rng, n
        self.direction = _direction(c.direction, rng, n)
        v0 = rng.uniform(0.0, c.v_max, n)
        if c.steady is not None:
            self.speed = np.full(n, float(c.steady))
        else:
            self.speed = v0 if c.speed is None else np.full(n, min(float(c.speed), c.v_max))

    def velocity(self) -> np.ndarray:
        return np.stack([self.speed * np.cos(self.direction), self.speed * np.sin(self.direction)])

    def draw(self, out: np.ndarray | None = None) -> np.ndarray:
        """The unit normal draw of one step, ``(n,)`` (into ``out`` when given); drawn even when steady, so
        the other streams do not shift."""
        return self._rng.standard_normal(self.n, out=out)

    def step(self, dt: float, q: np.ndarray, xi: np.ndarray | None = None) -> None:
        xi = self.draw() if xi is None else xi
        self.speed = current_step(self.speed, xi, self.spec, dt)


class MeasurementNoise:
    """White Gaussian noise of std ``noise_std`` on the six state components; the heading stays wrapped."""

    def __init__(self, std):
        self.std = np.asarray(std, float)[:, None]
        self.enabled = bool(np.any(self.std))

    def reset(self, rng: np.random.Generator, n: int) -> None:
        self._rng = rng

    def measure(self, q: np.ndarray) -> np.ndarray:
        """Noisy copy of ``q (6, n)``."""
        if not self.enabled:
            return q.copy()
        out = q + self.std * self._rng.standard_normal(q.shape)
        out[2] = wrap_angle(out[2])
        return out


class Environment:
    """The random processes of ``n`` vessels under one scenario and one seed.

    Four independent processes (wind, waves, current, measurement noise), each with its own
    generator spawned from the seed and a ``reset(rng, n)``. Use :meth:`forces` at the start of a
    control step (forces held over the step), :meth:`advance` after it, and :meth:`measure` for
    the noisy state a controller sees. States ``q`` are ``(6, n)`` arrays.
    """

    def __init__(self, scenario: Scenario, n: int = 1, seed: int | np.random.SeedSequence | None = 0):
        self.scenario = scenario
        self.n = n
        self.wind = WindProcess(scenario.wind)
        self.waves = WaveProcess(scenario.waves)
        self.current = CurrentProcess(scenario.current)
        self.noise = MeasurementNoise(scenario.noise_std)
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        for process, child in zip((self.wind, self.waves, self.current, self.noise), ss.spawn(4)):
            process.reset(np.random.default_rng(child), n)

    @property
    def current_speed(self) -> np.ndarray:
        return self.current.speed

    def wave_force(self) -> tuple[np.ndarray, np.ndarray]:
        """Wave force magnitude F [N] and moment N [N m] now, shape (n,) each."""
        return self.waves.magnitude()

    def forces(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wind + wave body force ``(3, n)`` and inertial current velocity ``(2, n)`` for states ``q (6, n)``."""
        tau = np.zeros((3, self.n))
        if self.wind.enabled:
            tau += self.wind.force(q)
        if self.waves.enabled:
            tau += self.waves.force(q)
        return tau, self.current.velocity()

    def advance(self, dt: float, q: np.ndarray) -> None:
        """Step the wave and current processes by ``dt`` given the vessel states ``q (6, n)``."""
        for process in (self.wind, self.waves, self.current):
            if process.enabled:
                process.step(dt, q)

    def measure(self, q: np.ndarray) -> np.ndarray:
        """Noisy copy of ``q (6, n)`` as a controller sees it (heading wrapped)."""
        return self.noise.measure(q)
