"""Closed-loop simulator of one vessel or a batch of vessels.

The control input is held over a control period ``dt`` (0.1 s, 10 Hz); the
vessel is integrated with RK4 on ``substeps`` internal substeps. Wind and wave
forces are evaluated at the start of each control step and held over it
(zero-order hold, like the control); the current enters through the relative
velocity at every RK4 stage.

``DEFAULT_SUBSTEPS = 1`` comes from the convergence test in
``benchmarks/bench_sim.py --convergence`` (also asserted in
``tests/test_sim.py``): over a 60 s run of the default sinusoid under the
``pid`` controller, one RK4 step per 0.1 s stays within 0.01 mm of a
solution with 64 substeps; see ``docs/simulator.md``.
"""

from __future__ import annotations

import math

import numpy as np

from .disturbances import SCENARIOS, Environment, Scenario
from .registry import label
from .model import (CASADI_PARAM_NAMES, VesselParams, actuate, casadi_params_vector, rk4, saturate, thrust_to_tau,
                    to_body)

DT = 0.1
DEFAULT_SUBSTEPS = 1


def _loop_source(fn, strides_in: tuple[int, ...], strides_out: tuple[int, ...]) -> str:
    """C of ``asv_batch(n, p)``: the CasADi function ``fn`` called once per vessel.

    ``p`` is a table of addresses, the inputs then the outputs; argument ``k`` of vessel ``i`` starts
    at ``p[k] + strides_in[k] * i`` (stride 0: shared by all). One table argument instead of one per
    array: ctypes converts each argument of every call (about 0.15 us each).
    """
    n_in = len(strides_in)
    set_in = " ".join(f"arg[{k}] = (const casadi_real*)p[{k}] + {st} * i;" for k, st in enumerate(strides_in))
    set_out = " ".join(f"res[{k}] = (casadi_real*)p[{n_in + k}] + {st} * i;" for k, st in enumerate(strides_out))
    return f"""
int asv_batch(casadi_int n, void* const* p) {{
  const casadi_real* arg[{fn.sz_arg()}];
  casadi_real* res[{fn.sz_res()}];
  casadi_int iw[{fn.sz_iw() + 1}];
  casadi_real w[{fn.sz_w() + 1}];
  casadi_int i;
  for (i = 0; i < n; ++i) {{
    {set_in}
    {set_out}
    if ({fn.name()}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""


def _compile_loop(tag: str, key: str, fn, strides_in, strides_out):
    """``asv_batch`` of :func:`_loop_source` compiled (cached on disk) and loaded; None without a C compiler."""
    import ctypes

    from .compiled import build_library

    def write(folder):
        import casadi as ca

        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(str(folder) + "/")
        src = folder / f"{fn.name()}.c"
        src.write_text(src.read_text() + _loop_source(fn, strides_in, strides_out))
        return [src]

    lib = build_library(tag, key, write, flags=("-O3", "-fno-math-errno"))
    if lib is None:
        return None
    loop = ctypes.CDLL(str(lib)).asv_batch
    loop.argtypes = [ctypes.c_longlong, ctypes.c_void_p]  # n and the address of the table of addresses
    loop.restype = ctypes.c_int
    return loop


def _address_table(addresses: list[int]):
    """A C array of the given addresses and its own address (the ``p`` of ``asv_batch``)."""
    import ctypes

    table = (ctypes.c_void_p * len(addresses))(*addresses)
    return table, ctypes.addressof(table)


class _BatchKernel:
    """The RK4 step of :func:`asvctl.model.casadi_rk4_step` as compiled C, looped over vessels.

    The same CasADi expression the NMPC predicts with, generated as C and called through ctypes
    on C-contiguous arrays: ``(n, q[6], f[4], tau_env[3], current[2], vessel[8] shared, out[6])``;
    None when no C compiler works.
    """

    _cache: dict = {}

    @classmethod
    def get(cls, dt: float, substeps: int):
        key = (round(dt, 12), substeps)
        if key not in cls._cache:
            from .model import casadi_rk4_step

            step = casadi_rk4_step(None, dt, substeps=substeps, parametric=True)
            cls._cache[key] = _compile_loop("asv-batch-step", f"kernel3|{dt!r}|{substeps}", step,
                                            (6, 4, 3, 2, 0), (6,))
        return cls._cache[key]


#: the scenario constants the disturbed kernel takes, in order (one vector shared by all vessels)
_SCENARIO_INPUTS = ("wind_on", "wind_speed", "force_std", "moment_std", "drift_max", "moment_drift_max",
                    "drift_intensity", "moment_drift_intensity", "w0", "damping", "v_max", "mu", "intensity",
                    "steady")


def _scenario_vector(sc: Scenario) -> np.ndarray:
    # wind_on is not wind_speed > 0 restated for nothing: with no wind the formula still gives the
    # air drag of the vessel's own motion, which the NumPy path leaves out (the process is off)
    w, c = sc.waves, sc.current
    return np.array([float(sc.wind.speed > 0), sc.wind.speed, w.force_std, w.moment_std, w.drift_max,
                     w.moment_drift_max, w.drift_intensity, w.moment_drift_intensity, w.w0, w.damping,
                     c.v_max, c.mu, c.intensity, float(c.steady is not None)], dtype=float)


class _DisturbedKernel:
    """One whole control step under wind, waves and current, as compiled C looped over vessels.

    Built by CasADi from the same functions the NumPy path runs (:func:`asvctl.disturbances.wind_force`,
    ``wave_force``, ``wave_step``, ``current_step`` and the RK4 step), so there is one definition
    of each formula. Per vessel: ``q[6], f[4], directions[3] (wind, waves, current), wave state[6],
    current speed[1], wave draws[4], current draw[1]``; shared: ``vessel[8], scenario[14]``; out:
    ``q_next[6], tau_env[3], current_body[2], wave state[6], current speed[1]``. The random draws
    come from the processes' own generators in Python, so the streams are those of the NumPy path.
    """

    _cache: dict = {}

    @classmethod
    def get(cls, dt: float, substeps: int):
        key = (round(dt, 12), substeps)
        if key not in cls._cache:
            cls._cache[key] = _compile_loop("asv-disturbed-step", f"disturbed2|{dt!r}|{substeps}",
                                            cls._function(dt, substeps), (6, 4, 3, 6, 1, 4, 1, 0, 0),
                                            (6, 3, 2, 6, 1))
        return cls._cache[key]

    @staticmethod
    def _function(dt: float, substeps: int):
        import casadi as ca
        from types import SimpleNamespace

        from .disturbances import current_step, wave_force, wave_step, wind_force
        from .model import casadi_rk4_step

        q, f, dirs, wave = ca.SX.sym("q", 6), ca.SX.sym("f", 4), ca.SX.sym("dirs", 3), ca.SX.sym("wave", 6)
        speed, xw, xc = ca.SX.sym("current_speed"), ca.SX.sym("xi_waves", 4), ca.SX.sym("xi_current")
        theta = ca.SX.sym("vessel", len(CASADI_PARAM_NAMES))
        sc = ca.SX.sym("scenario", len(_SCENARIO_INPUTS))
        k = SimpleNamespace(**{name: sc[i] for i, name in enumerate(_SCENARIO_INPUTS)})
        psi, u, v = q[2], q[3], q[4]
        wind = wind_force(u, v, psi, k.wind_speed, dirs[0], ca)
        waves = wave_force(wave[1] + wave[2], wave[4] + wave[5], dirs[1], psi, ca)
        tau = ca.vertcat(*[k.wind_on * wind[i] + waves[i] for i in range(3)])
        cur = ca.vertcat(speed * ca.cos(dirs[2]), speed * ca.sin(dirs[2]))
        q_next = casadi_rk4_step(None, dt, substeps=substeps, parametric=True)(q, f, tau, cur, theta)
        body = ca.vertcat(*to_body(psi, cur[0], cur[1], ca))
        wave_next = ca.vertcat(*wave_step([wave[i] for i in range(6)], xw, u, v, psi, dirs[1], k, dt, ca))
        stepped = current_step(speed, xc, SimpleNamespace(steady=None, mu=k.mu, intensity=k.intensity,
                                                          v_max=k.v_max), dt, ca)
        speed_next = ca.if_else(k.steady, speed, stepped)
        return ca.Function("asv_disturbed", [q, f, dirs, wave, speed, xw, xc, theta, sc],
                           [q_next, tau, body, wave_next, speed_next])


def _ptr(a: np.ndarray) -> int:
    """Address of a C-contiguous float64 array's data, for the kernel."""
    return a.ctypes.data


class _Buffers:
    """The arrays a compiled step reads and writes, allocated once with their addresses (about 1 us each
    to look up): ``fixed`` ones (thrusts, draws, forces) and two sets of the ``state`` ones (vessel,
    wave and current states), read from one set and written to the other, in turn."""

    def __init__(self, n: int):
        self.fixed = {"f": np.zeros((n, 4)), "xw": np.zeros((4, n)), "xw_rows": np.zeros((n, 4)),
                      "xc": np.zeros(n), "tau": np.zeros((n, 3)), "body": np.zeros((n, 2))}
        self.sets = [{"q": np.zeros((n, 6)), "wave": np.zeros((n, 6)), "speed": np.zeros(n)} for _ in range(2)]
        self.ptr = {k: _ptr(a) for k, a in self.fixed.items()}
        self.set_ptrs = [{k: _ptr(a) for k, a in st.items()} for st in self.sets]
        self.live = 0
        self.tables: list = []  # per live set: the kernel's (table, address) reading it and writing the other


BACKENDS = ("auto", "float", "numpy", "compiled")


class Simulator:
    """Simulate ``n`` vessels with the same parameters under one scenario.

    Parameters
    ----------
    params : VesselParams
    scenario : Scenario
        Disturbances and measurement noise; ``calm`` by default.
    n : int
        Number of vessels stepped together (each with its own disturbance draws).
    dt : float
        Control period [s].
    substeps : int
        RK4 substeps per control period.
    backend : str
        Chosen once, here: ``float`` (pure Python floats, one vessel in calm water with ideal
        thrusters), ``compiled`` (the RK4 step as C generated by CasADi, looped over vessels),
        ``numpy`` (any case, vectorised over the batch), or ``auto``: float when it applies, else
        compiled when a C compiler is found and it implements every active plant effect
        (:mod:`asvctl.effects`), else numpy. ``backend_reason`` says why.

    Notes
    -----
    States are ``(n, 6)`` arrays ``[x, y, psi, u, v, r]``, thrusts ``(n, 4)``. All three
    backends run the same RK4 step (:func:`asvctl.model.rk4`) and agree to rounding (tested).
    ``tau_env`` and ``current_body`` (the last step's wind + wave force and body-frame current, for
    the log) are arrays the next step overwrites under the compiled backend: copy them to keep them.
    """

    def __init__(self, params: VesselParams | None = None, scenario: Scenario | None = None, n: int = 1,
                 dt: float = DT, substeps: int = DEFAULT_SUBSTEPS, backend: str = "auto"):
        from .errors import InputError

        self.params = params or VesselParams()
        self.scenario = scenario or SCENARIOS["calm"]
        self.n = int(n)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.t = 0.0
        self.env: Environment | None = None
        if backend not in BACKENDS:
            raise InputError(f"unknown simulator backend '{backend}'; use one of {', '.join(BACKENDS)}")
        p = self.params
        from . import effects

        self._plugins = effects.make_effects(p.effects)
        missing = effects.unsupported(p, "compiled", self._plugins)  # what the compiled (linear-model) kernel lacks
        float_ok = self.n == 1 and self.scenario.is_calm and p.is_linear
        if backend == "float" and not float_ok:
            raise InputError("backend 'float' simulates one linear-model vessel in calm water; use numpy")
        if backend == "compiled" and missing:
            raise InputError(f"backend 'compiled' does not implement the plant effect '{missing[0]}'; use numpy or "
                             "auto (docs/simulator.md lists which backend implements which effect)")
        self._kernel = None
        if backend == "compiled" or (backend == "auto" and not missing and not float_ok):
            kernel = _BatchKernel if self.scenario.is_calm else _DisturbedKernel
            self._kernel = kernel.get(self.dt, self.substeps)
            if self._kernel is None and backend == "compiled":
                raise InputError("backend 'compiled' needs a C compiler (cc or gcc) on PATH")
        if backend == "auto":
            backend = "float" if float_ok else "compiled" if self._kernel is not None else "numpy"
            self.backend_reason = (
                "one linear-model vessel in calm water" if backend == "float"
                else "no plant effect beyond what the compiled step implements" if backend == "compiled"
                else f"the compiled step does not implement {', '.join(missing)}" if missing
                else "no C compiler for the compiled step")
        else:
            self.backend_reason = "asked for"
        self.backend = backend
        self._step = {"float": self._step_float, "numpy": self._step_numpy, "compiled": self._step_compiled}[backend]
        self._calm = self.scenario.is_calm
        self._theta = casadi_params_vector(self.params)
        self._zeros3, self._zeros2 = np.zeros((self.n, 3)), np.zeros((self.n, 2))
        self._theta_ptr, self._zeros3_ptr, self._zeros2_ptr = _ptr(self._theta), _ptr(self._zeros3), _ptr(self._zeros2)
        self._scenario_vec = _scenario_vector(self.scenario)
        self._scenario_ptr = _ptr(self._scenario_vec)
        self._q = np.zeros((self.n, 6))  # (n, 6) C-contiguous; the float backend keeps a list in _qs
        self._qs: list[float] = [0.0] * 6
        self._f_act = np.zeros((4, self.n))
        self.tau_env = np.zeros((self.n, 3))
        self.current_body = np.zeros((self.n, 2))
        self._actuator = p.dead_band > 0 or p.reverse_efficiency != 1.0
        self._plugin_thrust = [e for e in self._plugins if e.acts_on_thrust()]
        self._plugin_force = [e for e in self._plugins if e.acts_on_force()]
        self._commands: list[np.ndarray] = []  # actuation delay line
        self._past: list[np.ndarray] = []  # measurement delay line (true states)

    @property
    def plugins(self) -> list:
        """The plug-in plant effects this simulator runs (:mod:`asvctl.effects`)."""
        return list(self._plugins)

    # -- state -------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """True states, shape (n, 6) (a copy)."""
        if self.backend == "float":
            return np.array([self._qs])
        return self._q.copy()

    def reset(self, q0: np.ndarray, seed: int | np.random.SeedSequence | None = 0) -> None:
        """Start at ``q0`` (shape (6,) or (n, 6)) at t = 0 with disturbances seeded by ``seed``."""
        self.t = 0.0
        self._q = np.array(np.broadcast_to(np.asarray(q0, dtype=float), (self.n, 6)))
        self._qs = [float(v) for v in self._q[0]]
        self._f_act = np.zeros((4, self.n))
        self.env = self.scenario.make(self.n, seed)
        self.tau_env = np.zeros((self.n, 3))
        self.current_body = np.zeros((self.n, 2))
        if self.backend == "compiled":
            self._reset_buffers()
        self._commands = [np.zeros((self.n, 4))] * self.params.actuation_delay
        self._past = [self.state] * self.params.measurement_delay
        for i, effect in enumerate(self._plugins):  # each its own stream: the scenario's draws stay as they were
            effect.reset(np.random.default_rng(_effect_seed(seed, i)), self.n, self.dt)

    def restart(self, i: int, q0: np.ndarray, seed: int) -> None:
        """Start vessel ``i`` again at ``q0`` while the others go on (a batched environment's finished episode).

        Its disturbances are drawn afresh from ``seed``, as :meth:`reset` of a one-vessel simulator draws
        them (wind, wave and current directions, the wave state, the current speed); its actuator and
        delay lines start empty. The per-step draws stay the batch's. Plug-in effects keep per-vessel
        state this cannot restart: they are refused.
        """
        if self.env is None:
            raise RuntimeError("reset() the simulator before restarting one of its vessels")
        if self._plugins:
            from .errors import InputError

            raise InputError("a batched environment cannot restart a vessel with plug-in plant effects; use one "
                             "environment (--n-envs 1)")
        fresh, env = self.scenario.make(1, seed), self.env
        env.wind.direction[i] = fresh.wind.direction[0]
        env.waves.direction[i], env.waves.state[i] = fresh.waves.direction[0], fresh.waves.state[0]
        env.current.direction[i], env.current.speed[i] = fresh.current.direction[0], fresh.current.speed[0]
        if self.backend == "compiled":
            self._directions[i] = (env.wind.direction[i], env.waves.direction[i], env.current.direction[i])
        self._q[i] = q0
        if self.backend == "float":
            self._qs = [float(v) for v in q0]
        self._f_act[:, i] = 0.0
        self._commands = [c.copy() for c in self._commands]
        for c in self._commands:
            c[i] = 0.0
        for past in self._past:  # copies already (state is a copy)
            past[i] = q0

    def _reset_buffers(self) -> None:
        """The compiled step's buffers, holding this run's start (the processes' states live in them)."""
        env, b = self.env, _Buffers(self.n)
        start = b.sets[0]
        start["q"][:] = self._q
        start["wave"][:], start["speed"][:] = env.waves.state, env.current.speed
        self._q, env.waves.state, env.current.speed = start["q"], start["wave"], start["speed"]
        self.tau_env, self.current_body = b.fixed["tau"], b.fixed["body"]
        # per vessel, for the disturbed kernel: the directions drawn for this run
        self._directions = np.ascontiguousarray(np.stack([env.wind.direction, env.waves.direction,
                                                          env.current.direction], axis=1))
        directions = _ptr(self._directions)
        self._buffers = b
        xw = "xw_rows" if self.n > 1 else "xw"  # (4, n) drawn, (n, 4) per vessel; the same memory for n = 1
        for live in (0, 1):
            src, dst = b.set_ptrs[live], b.set_ptrs[1 - live]
            if self._calm:
                addresses = [src["q"], b.ptr["f"], self._zeros3_ptr, self._zeros2_ptr, self._theta_ptr, dst["q"]]
            else:
                addresses = [src["q"], b.ptr["f"], directions, src["wave"], src["speed"], b.ptr[xw],
                             b.ptr["xc"], self._theta_ptr, self._scenario_ptr, dst["q"], b.ptr["tau"], b.ptr["body"],
                             dst["wave"], dst["speed"]]
            b.tables.append(_address_table(addresses))

    def measure(self) -> np.ndarray:
        """The state the controllers see, (n, 6): the state ``measurement_delay`` steps ago plus the scenario's noise."""
        q = self._past[0] if self._past else None
        if not self.env.noise.enabled:
            return self.state if q is None else q.copy()  # state is a copy already
        return self.env.measure((self.state if q is None else q).T).T

    # -- stepping ----------------------------------------------------------
    def step(self, f: np.ndarray) -> None:
        """Command thrusts ``f`` ((4,) or (n, 4), saturated at ±f_max) for one control period.

        The plant's effects act in order: actuation delay (the command of ``actuation_delay`` steps
        ago is applied), dead band and reverse efficiency, thrust lag, then the dynamics.
        """
        p = self.params
        if self._commands or self._actuator or self._plugin_thrust:
            f = saturate(np.broadcast_to(np.asarray(f, dtype=float), (self.n, 4)), p.f_max)
            if self._commands:
                self._commands.append(f)
                f = self._commands.pop(0)
            if self._actuator:
                f = actuate(f, p)
            for effect in self._plugin_thrust:
                out = np.asarray(effect.actuate(f), dtype=float)
                if out.shape != (self.n, 4):
                    from .errors import PluginError

                    raise PluginError(f"plant effect '{label(effect)}': actuate returned shape {out.shape}, not the "
                                      f"({self.n}, 4) thrusts it was given; fix the plug-in")
                f = out
        if self._past:
            self._past.append(self.state)
            self._past.pop(0)
        self._step(f)
        self.t += self.dt

    def _disturbances(self, q: np.ndarray):
        """Wind/wave force (held over the step) and current for states ``q (6, n)``; recorded for the log."""
        tau_env, cur = self.env.forces(q)
        self.tau_env = np.ascontiguousarray(tau_env.T)
        self.current_body = np.stack(to_body(q[2], cur[0], cur[1], np), axis=1)
        return tau_env, (cur if self.env.current.enabled else None)

    def _step_float(self, f) -> None:
        p = self.params
        fm = p.f_max
        f1, f2, f3, f4 = [saturate(x, fm) for x in np.ravel(f).tolist()]
        tau = thrust_to_tau(f1, f2, f3, f4, p)
        q, h = self._qs, self.dt / self.substeps
        for _ in range(self.substeps):
            q = rk4(q, h, tau, tau, tau, None, p, math)
        self._qs = q

    def _step_compiled(self, f) -> None:
        b, fm = self._buffers, self.params.f_max
        saturate(f, fm, out=b.fixed["f"])  # into the kernel's buffer
        if not self._calm:  # disturbances and their processes run in the kernel; the draws from their own streams
            env = self.env
            if env.waves.enabled:
                env.waves.draw(out=b.fixed["xw"])
                if self.n > 1:
                    np.copyto(b.fixed["xw_rows"], b.fixed["xw"].T)
            if env.current.enabled:
                env.current.draw(out=b.fixed["xc"])
        self._kernel(self.n, b.tables[b.live][1])
        b.live = 1 - b.live
        new = b.sets[b.live]
        self._q = new["q"]
        if not self._calm:
            self.env.waves.state, self.env.current.speed = new["wave"], new["speed"]

    def _step_numpy(self, f) -> None:
        p = self.params
        fn = saturate(np.broadcast_to(np.asarray(f, dtype=float), (self.n, 4)), p.f_max).T  # (4, n)
        q = self._q.T
        tau_env, current = ((0.0, 0.0, 0.0), None) if self._calm else self._disturbances(q)
        if self._plugin_force:  # plug-in forces, held over the step like the wind and the waves
            extra = np.zeros((3, self.n))
            for e in self._plugin_force:
                out = np.asarray(e.force(q, fn.T), dtype=float)
                if out.shape != (3, self.n):
                    from .errors import PluginError

                    raise PluginError(f"plant effect '{label(e)}': force returned shape {out.shape}, not (3, {self.n}) "
                                      "(X, Y, N per vessel); fix the plug-in")
                extra = extra + out
            tau_env = extra if self._calm else tau_env + extra
            if self._calm:
                self.tau_env = np.ascontiguousarray(extra.T)
        h = self.dt / self.substeps
        x = [q[i] for i in range(6)]
        lag = p.thrust_lag
        f0 = self._f_act
        for j in range(self.substeps):
            if lag > 0:
                # exact first-order response to the held command, sampled at the RK4 stage times
                stages = [fn + (f0 - fn) * math.exp(-(j * h + off) / lag) for off in (0.0, 0.5 * h, h)]
            else:
                stages = [fn, fn, fn]
            taus = []
            for fs in stages:
                tb = thrust_to_tau(fs[0], fs[1], fs[2], fs[3], p)
                taus.append(tb if self._calm and not self._plugin_force else [tb[i] + tau_env[i] for i in range(3)])
            x = rk4(x, h, taus[0], taus[1], taus[2], current, p, np)
        self._f_act = fn + (f0 - fn) * math.exp(-self.dt / lag) if lag > 0 else fn
        if not self._calm:
            self.env.advance(self.dt, q)
        self._q = np.ascontiguousarray(np.stack(x, axis=1))


def _effect_seed(seed, i: int) -> np.random.SeedSequence:
    """The stream of the ``i``-th plug-in effect of a run seeded by ``seed`` (apart from the scenario's four)."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, 1000 + i))
    return np.random.SeedSequence(seed, spawn_key=(1000 + i,))


def rollout(sim: Simulator, q0: np.ndarray, thrusts: np.ndarray, seed: int = 0) -> np.ndarray:
    """Open-loop run: states before each step and after the last, shape (steps + 1, n, 6).

    ``thrusts`` has shape (steps, 4) or (steps, n, 4).
    """
    sim.reset(q0, seed)
    out = [sim.state]
    for f in thrusts:
        sim.step(f)
        out.append(sim.state)
    return np.stack(out)
