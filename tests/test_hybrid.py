"""The hybrid controller: a base controller plus a learned correction, trained with the base in the loop."""

import numpy as np
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.controllers import make_controller
from asvctl.controllers.hybrid import HybridCore
from asvctl.evaluate import policy_specs
from asvctl.logs import read_log
from asvctl.loop import run_tracking
from asvctl.model import CommandsInFlight, VesselParams
from asvctl.observation import ObsConfig
from asvctl.policyfile import load_policy
from asvctl.rl.env import TrackingEnv
from asvctl.trajectories import make_trajectory

runner = CliRunner()
BASE = "nmpc-offset-free:horizon=20"


class Constant(HybridCore):
    """A hybrid whose correction is a constant (0: the base alone)."""

    def __init__(self, correction, base=BASE):
        self._setup(base, 0.5, make_controller)
        self.correction = np.asarray(correction, dtype=float)
        self.seen = []

    def reset(self, ctx):
        super().reset(ctx)
        self._start_hybrid(ctx, ObsConfig(base=True))

    def _forward(self, obs):
        self.seen.append(obs[-4:].copy())
        return self.correction


def test_a_zero_correction_is_the_base_controller():
    traj = make_trajectory("sinusoid")
    alone = run_tracking(make_controller(BASE), traj, scenario="paper", seed=3, duration=15, estimator="ekf")
    hybrid = Constant(np.zeros(4))
    both = run_tracking(hybrid, traj, scenario="paper", seed=3, duration=15, estimator="ekf")
    np.testing.assert_array_equal(both.data[["f1", "f2", "f3", "f4"]].to_numpy(),
                                  alone.data[["f1", "f2", "f3", "f4"]].to_numpy())
    # the observation ends with the base's thrusts / f_max: what was applied, since the correction is 0
    np.testing.assert_allclose(np.array(hybrid.seen) * 6.0, alone.data[["f1", "f2", "f3", "f4"]].to_numpy(),
                               atol=1e-5)


def test_the_correction_is_added_and_the_base_told():
    """With a constant surge correction, the thrust is the base's plus it; and the base, told what was sent,
    does not mistake the correction for a disturbance (its own estimate stays what it is without it)."""
    traj = make_trajectory("line")
    c = np.array([0.4, 0.4, 0.0, 0.0])
    hybrid = Constant(c, base="nmpc-offset-free:horizon=20,disturbance_gain=0.2")
    log = run_tracking(hybrid, traj, scenario="calm", seed=0, duration=10)
    f = log.data[["f1", "f2", "f3", "f4"]].to_numpy()
    base_part = np.array(hybrid.seen) * 6.0
    np.testing.assert_allclose(f, np.clip(base_part + c, -6, 6), atol=1e-5)
    assert abs(hybrid.base._d[0]) < 0.05  # told: the 0.8 N of surge correction is not read as a disturbance


def test_resend_replaces_the_last_command_in_flight():
    p = VesselParams(actuation_delay=2, thrust_lag=0.3)
    a, b = CommandsInFlight(p, 0.1), CommandsInFlight(p, 0.1)
    for f in ([1.0, 0, 0, 0], [0, 2.0, 0, 0]):
        a.sent(np.array(f))
        b.sent(np.array(f))
    a.sent(np.array([3.0, 3.0, 0, 0]))
    got = a.resend(np.array([-1.0, 0.5, 0, 0]))
    want = b.sent(np.array([-1.0, 0.5, 0, 0]))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(a.delivered, b.delivered)
    assert [list(x) for x in a._queue] == [list(x) for x in b._queue]


def test_the_environment_hosts_the_base_in_its_loop():
    """Zero actions in the hybrid environment follow the base controller's own run from the same start and seed."""
    traj = make_trajectory("sinusoid")
    env = TrackingEnv(scenario="paper", trajectory=traj, base=BASE, base_scale=0.5)
    q0 = np.r_[traj(0.0)[:3], 0.0, 0.0, 0.0]
    obs, _ = env.reset(seed=1, options={"q0": q0, "disturbance_seed": 11})
    assert obs.shape == (34,) and env.observation_space.shape == (34,)  # 2 frames, integral, base
    states = [env.loop.state.copy()]
    for _ in range(60):
        env.step(np.zeros(4))
        states.append(env.loop.state.copy())
    alone = run_tracking(make_controller(BASE), traj, scenario="paper", seed=11, duration=6.1)
    np.testing.assert_allclose(np.array(states)[:61], alone.data[["x", "y", "psi", "u", "v", "r"]].to_numpy()[:61],
                               atol=1e-9)


def test_train_base_writes_a_hybrid_policy_that_only_hybrid_runs(tmp_path, tiny_train):
    run = tmp_path / "h"
    out = runner.invoke(app, ["train", "--base", BASE, "--base-scale", "0.25", "--episodes", "2", "--eval-every", "2",
                              *tiny_train, "--out", str(run)])
    assert out.exit_code == 0, out.output
    _, meta = load_policy(run / "policy.pt")
    assert meta["hybrid"] == {"base": BASE, "scale": 0.25}
    assert meta["observation"]["base"] is True and meta["observation"]["layout"][-4:] == ["b1", "b2", "b3", "b4"]
    assert "--base " + BASE in (run / "command.txt").read_text()
    res = runner.invoke(app, ["track", "--controller", "drl", "--policy", str(run / "policy.pt"), "--duration", "2",
                              "--out", str(tmp_path / "d.parquet")])
    assert res.exit_code == 2 and "is a hybrid policy" in res.output and "run it as hybrid" in res.output
    res = runner.invoke(app, ["track", "--controller", f"hybrid:policy={run / 'policy.pt'}", "--duration", "3",
                              "--out", str(tmp_path / "h.parquet")])
    assert res.exit_code == 0, res.output
    settings = read_log(tmp_path / "h.parquet").meta["controller"]["settings"]
    assert settings["base"] == BASE and settings["scale"] == 0.25
    # in a compare of both kinds, the hybrid policy goes to hybrid and drl keeps its shipped default
    specs = {a.spec: a.options for a in policy_specs(["hybrid", "drl"], policy=str(run / "policy.pt"))}
    assert specs == {"hybrid": {"policy": str(run / "policy.pt")}, "drl": {}}
    # the exported network outputs the correction in newtons, at most scale * f_max
    module, _ = load_policy(run / "policy.pt")
    assert float(module.f_max) == pytest.approx(0.25 * 6.0)


@pytest.mark.parametrize("args, message", [
    (["--base", "nosuch"], "unknown controller 'nosuch'"),
    (["--base", BASE, "--base-scale", "0"], "--base-scale must be > 0, got 0"),
    (["--base", BASE, "--base-scale", "3"], "--base-scale must be <= 2, got 3"),
    (["--base-scale", "0.3"], "--base-scale sizes a hybrid's correction; add base (--base nmpc-offset-free) or drop it"),
    (["--base", "hybrid"], "--base cannot be hybrid (a correction of a correction)"),
    (["--base", "nosuch", "--config", "CFG"], "error: unknown controller 'nosuch'"),  # typed, not the file's
])
def test_train_base_bad_input(tmp_path, args, message):
    (tmp_path / "cfg.toml").write_text("[train]\neval_duration = 3.0\n")
    args = [str(tmp_path / "cfg.toml") if a == "CFG" else a for a in args]
    out = runner.invoke(app, ["train", *args, "--episodes", "1", "--out", str(tmp_path / "r")])
    assert out.exit_code == 2 and message in out.output and "Traceback" not in out.output
    assert "--config" not in out.output
    assert not (tmp_path / "r").exists()


def test_compare_gives_shipped_names_to_their_kind():
    """A plain policy goes to drl and to hybrid (which blends it); a residual one to hybrid alone; a hybrid is not
    given both kinds to pool as seeds."""
    from asvctl.errors import InputError

    specs = {a.spec: a.options for a in policy_specs(["hybrid", "drl"], policy="robust")}
    assert specs == {"hybrid": {"policy": "robust"}, "drl": {"policy": "robust"}}
    specs = {a.label: a.options for a in policy_specs(["hybrid", "drl"], policy=["robust", "hybrid"])}
    assert specs == {"hybrid": {"policy": "hybrid"}, "drl": {"policy": "robust"}}
    with pytest.raises(InputError, match="policy mixes residual hybrid policies"):
        policy_specs(["hybrid"], policy=["robust", "hybrid"])


def test_a_plain_policy_is_blended_with_the_base():
    """hybrid:policy=PLAIN,blend=W sends least_thrust(sat((1 - W) f_base + W f_policy)): the same state through a
    separate base and a separate drl gives the same command, and its total thrust is never more than the sum's."""
    from asvctl.controllers import ControlContext
    from asvctl.model import least_thrust, saturate

    p, traj = VesselParams(), make_trajectory("sinusoid")
    ctx = ControlContext(p, traj, 0.1, 0)
    blend = make_controller(f"hybrid:policy=robust,blend=0.3,base={BASE}")
    base, drl = make_controller(BASE), make_controller("drl:policy=robust")
    for c in (blend, base, drl):
        c.reset(ctx)
    rng = np.random.default_rng(0)
    for k in range(5):
        q = traj(0.1 * k) + rng.normal(0, 0.05, 6)
        f = blend.act(0.1 * k, q)
        summed = saturate(0.7 * base.act(0.1 * k, q) + 0.3 * drl.act(0.1 * k, q), p.f_max)
        base.applied(f)
        np.testing.assert_allclose(f, least_thrust(summed, p), atol=1e-9)
        assert np.abs(f).sum() <= np.abs(summed).sum() + 1e-12
    assert blend.settings()["design"] == "blend" and blend.settings()["blend"] == 0.3


def test_least_thrust_is_the_linear_programs_optimum():
    """The same force and moment with the least sum |f_i| within the limits: scipy's LP as the reference."""
    from scipy.optimize import linprog

    from asvctl.model import least_thrust, thrust_to_tau

    p = VesselParams()
    B = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [p.a / 2, -p.a / 2, p.b / 2, -p.b / 2]])
    rng = np.random.default_rng(3)
    for f in np.clip(rng.normal(0, 0.6 * p.f_max, (200, 4)), -p.f_max, p.f_max):
        g = least_thrust(f, p)
        np.testing.assert_allclose(thrust_to_tau(*g, p), thrust_to_tau(*f, p), atol=1e-9)
        assert np.abs(g).max() <= p.f_max + 1e-12
        lp = linprog(np.r_[np.zeros(4), np.ones(4)],
                     A_ub=np.block([[np.eye(4), -np.eye(4)], [-np.eye(4), -np.eye(4)]]), b_ub=np.zeros(8),
                     A_eq=np.c_[B, np.zeros((3, 4))], b_eq=B @ f, bounds=[(-p.f_max, p.f_max)] * 4 + [(0, None)] * 4)
        assert np.abs(g).sum() == pytest.approx(lp.fun, abs=1e-7)


def test_hybrid_alone_is_the_scheduled_blend_of_the_robust_policy():
    """`hybrid` without settings: the blend of the shipped robust policy with the searched base, share, gate and
    schedule. Behind the EKF in calm water the gate is shut (the estimate stays 0): the base alone, and no
    warning about the policy's estimator (the default was measured behind the EKF). Without an estimate the gate
    and the schedule, left at auto, are off, with a warning: the plain blend at its share."""
    import warnings

    from asvctl.controllers import hybrid as h
    from asvctl.errors import AsvctlWarning

    s = make_controller("hybrid").settings()
    assert s["design"] == "blend" and s["blend"] == h.DEFAULT_SHARE and s["base"] == h.DEFAULT_BLEND_BASE
    assert (s["gate"], s["blend_high"], s["wander"]) == (h.DEFAULT_GATE, h.DEFAULT_BLEND_HIGH, list(h.DEFAULT_WANDER))
    assert s["policy"].endswith("robust-policy.pt") and s["auto"] == ["gate", "blend_high"]
    traj = make_trajectory("sinusoid")

    def thrusts(spec, estimator):
        log = run_tracking(make_controller(spec), traj, scenario="calm", seed=5, duration=6, estimator=estimator)
        return log.data[["f1", "f2", "f3", "f4"]].to_numpy()

    with warnings.catch_warnings():
        warnings.simplefilter("error", AsvctlWarning)
        np.testing.assert_allclose(thrusts("hybrid", "ekf"), thrusts("hybrid:blend=0,blend_high=0", "ekf"), atol=1e-9)
    with pytest.warns(AsvctlWarning, match=r"hybrid runs without a disturbance estimate, so its gate and blend_high "
                                           r"\(left at auto\) are off; run with --estimator ekf"):
        raw = thrusts("hybrid", "none")
    for estimator, effect in (("ekf", {"gate": h.DEFAULT_GATE, "blend_high": h.DEFAULT_BLEND_HIGH}),
                              ("none", {"gate": 0.0, "blend_high": None})):  # the log records what ran
        log = run_tracking(make_controller("hybrid"), traj, scenario="calm", seed=5, duration=1, estimator=estimator)
        assert log.meta["controller"]["settings"]["in_effect"] == {**effect, "policy_sees": "raw measurements"}
    np.testing.assert_allclose(raw, thrusts("hybrid:gate=0,blend_high=null", "none"), atol=1e-9)
    assert np.abs(raw - thrusts("hybrid:blend=0,gate=0,blend_high=null", "none")).max() > 0.01  # the share acts


def test_the_shipped_hybrid_policy_runs_with_its_base(tmp_path):
    res = runner.invoke(app, ["track", "--controller", "hybrid:policy=hybrid", "--estimator", "ekf", "--duration", "3",
                              "--out", str(tmp_path / "h.parquet")])
    assert res.exit_code == 0, res.output
    log = read_log(tmp_path / "h.parquet")
    settings = log.meta["controller"]["settings"]
    assert settings["base"] == "nmpc-offset-free:config=tuned" and settings["scale"] == 0.3
    assert settings["policy"].endswith("hybrid-policy.pt")


def test_the_gate_scales_the_correction_by_the_disturbance_estimate():
    """hybrid:gate=G multiplies the correction by min(1, |d| / G): in calm water (the EKF's estimate stays 0)
    the shipped hybrid is its base exactly; under `paper` with a tiny G it is the ungated hybrid exactly."""
    traj = make_trajectory("sinusoid")
    base = make_controller("hybrid:policy=hybrid").base_spec

    def thrusts(spec, scenario):
        log = run_tracking(make_controller(spec), traj, scenario=scenario, seed=5, duration=8, estimator="ekf")
        return log.data[["f1", "f2", "f3", "f4"]].to_numpy()

    calm_base, calm_gated = thrusts(base, "calm"), thrusts("hybrid:policy=hybrid,gate=0.1", "calm")
    assert np.abs(thrusts("hybrid:policy=hybrid", "calm") - calm_base).max() > 0.01  # ungated, the correction acts
    np.testing.assert_allclose(calm_gated, calm_base, atol=1e-9)
    # under `paper`: each correction is the network's times min(1, |d| / G), and the gate is open nearly always
    from asvctl.controllers.hybrid import HybridController

    class Recorded(HybridController):
        """Each step's network output, disturbance estimate and correction, as the product code computes them."""

        def reset(self, ctx):
            super().reset(ctx)
            self.rows = []
            net, dist = self._mlp, self._disturbance

            def mlp(obs):
                self.rows.append({"raw": net(obs)})
                return self.rows[-1]["raw"]

            def disturbance():
                self.rows[-1]["d"] = np.asarray(dist(), dtype=float)
                return self.rows[-1]["d"]

            self._mlp, self._disturbance = mlp, disturbance

        def _forward(self, obs):
            c = super()._forward(obs)
            self.rows[-1]["c"] = c
            return c

    rec = Recorded(None, None, make_controller, gate=0.1)
    run_tracking(rec, traj, scenario="paper", seed=5, duration=8, estimator="ekf")
    gains = [min(1.0, float(np.hypot(r["d"][0], r["d"][1])) / 0.1) for r in rec.rows]
    for r, g in zip(rec.rows, gains):
        np.testing.assert_allclose(r["c"], g * r["raw"], rtol=1e-12, atol=0)
    assert gains[0] == 0.0 and np.mean(gains) > 0.8  # the estimate starts at 0, then the gate opens
    gated = make_controller("hybrid:policy=hybrid,gate=0.1")
    assert gated.settings()["gate"] == 0.1
    with pytest.raises(Exception, match="hybrid setting gate needs the estimator's disturbance estimate; run with "
                                        "--estimator ekf"):
        run_tracking(gated, traj, scenario="calm", seed=5, duration=1)


def test_the_blend_gives_its_policy_what_it_was_trained_on():
    """policy_input=trained (the default): a policy trained on the raw measurements gets the raw measurement of
    each step behind the EKF (the log's measured columns), the NMPC the estimate; no estimator warning then.
    policy_input=estimate gives it the estimate, with the warning naming that setting; a policy trained behind
    the EKF gets the estimate."""
    import warnings

    from asvctl.controllers.hybrid import BlendController
    from asvctl.errors import AsvctlWarning
    from asvctl.loop import check_trained_estimator
    from asvctl.logs import EST, MEAS

    class Recorded(BlendController):
        def reset(self, ctx):
            super().reset(ctx)
            self.base_q, self.policy_q = [], []
            base_act, policy_act = self.base.act, self.policy.act
            self.base.act = lambda t, q: self.base_q.append(np.array(q)) or base_act(t, q)
            self.policy.act = lambda t, q: self.policy_q.append(np.array(q)) or policy_act(t, q)

    traj = make_trajectory("sinusoid")
    for policy_input, seen in (("trained", MEAS), ("estimate", EST)):
        rec = Recorded("robust", "nmpc-offset-free:config=hybrid-base", 0.1, make_controller, policy_input=policy_input)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AsvctlWarning)
            log = run_tracking(rec, traj, scenario="paper", seed=5, duration=3, estimator="ekf")
        np.testing.assert_array_equal(np.array(rec.policy_q), log.data[list(seen)].to_numpy())
        np.testing.assert_array_equal(np.array(rec.base_q), log.data[list(EST)].to_numpy())
        notes = [str(w.message) for w in caught if "was trained on" in str(w.message)]
        if policy_input == "trained":
            assert notes == []
        else:
            assert notes == [f"{rec.path} was trained on the raw measurements but this run gives it the ekf estimate; "
                             "drop policy_input=estimate to give it the raw measurements it was trained on"]
    default = make_controller("hybrid:policy=default")  # the shipped default drl policy was trained behind the EKF
    assert default.policy_estimator("ekf") == "ekf"
    with pytest.warns(AsvctlWarning, match="pass --estimator ekf to run it as trained"):
        check_trained_estimator(make_controller("hybrid:policy=default,gate=0,blend_high=null"), "none")


def test_the_wander_is_the_two_filters_of_its_definition():
    """Wander: sqrt(EMA_10s(|d - EMA_2.5s(d)|^2)), checked against scipy's lfilter of the same two first-order
    filters on a random disturbance path; a constant estimate does not wander, a wave-like swing does."""
    from scipy.signal import lfilter

    from asvctl.controllers.hybrid import WANDER_AVERAGE_S, WANDER_SLOW_S, Wander

    dt, rng = 0.1, np.random.default_rng(3)
    d = np.cumsum(rng.normal(0, 0.1, (400, 3)), axis=0)
    w = Wander(dt)
    got = np.array([w.update(x) for x in d])
    a, b = dt / WANDER_SLOW_S, dt / WANDER_AVERAGE_S
    # EMA from the first sample: slow_k = (1 - a) slow_{k-1} + a d_k with slow_{-1} = d_0
    slow = lfilter([a], [1, -(1 - a)], d[:, :2], axis=0, zi=((1 - a) * d[0, :2])[None, :])[0]
    e2 = ((d[:, :2] - slow) ** 2).sum(axis=1)
    power = lfilter([b], [1, -(1 - b)], e2)
    np.testing.assert_allclose(got, np.sqrt(power), rtol=1e-10, atol=1e-12)
    still = Wander(dt)
    assert max(still.update(np.array([2.0, -1.0, 0.3])) for _ in range(100)) == 0.0
    swing = Wander(dt)  # a 1 N swing at the `paper` waves' 0.8 rad/s, after a minute: most of its 0.71 N rms
    last = [swing.update(np.array([np.sin(0.8 * k * dt), 0.0, 0.0])) for k in range(600)][-1]
    assert 0.55 < last < 0.71


def test_the_blend_share_follows_the_wander_schedule():
    """hybrid:blend_high=H,wander_low=L,wander_high=U: each step's share is w + (H - w) clip((W - L) / (U - L)),
    W the wander of the disturbance estimate the EKF gives, recomputed here from the logged estimates; each
    command is the reallocated blend of the two parts at that share."""
    from asvctl.controllers.hybrid import BlendController, Wander
    from asvctl.model import least_thrust, saturate

    class Recorded(BlendController):
        def reset(self, ctx):
            super().reset(ctx)
            self.rows, self.dt = [], ctx.dt
            base_act, policy_act = self.base.act, self.policy.act

            def base(t, q):  # called first each step: the estimate the schedule reads, and the base's thrusts
                self.rows.append({"d": np.array(ctx.disturbance(), dtype=float), "fb": np.asarray(base_act(t, q))})
                return self.rows[-1]["fb"]

            def policy(t, q):
                self.rows[-1]["fp"] = np.asarray(policy_act(t, q))
                return self.rows[-1]["fp"]

            self.base.act, self.policy.act = base, policy

        def act(self, t, q):
            f = super().act(t, q)
            self.rows[-1]["f"] = f
            return f

    rec = Recorded("robust", "nmpc-offset-free:config=robust-blend-base", 0.05, make_controller, share_high=0.6,
                   wander=(0.05, 0.2))
    from pathlib import Path

    from asvctl.model import load_vessel

    lag = load_vessel(Path(__file__).parents[1] / "examples" / "plants" / "lag04.json")  # the estimate wanders
    run_tracking(rec, make_trajectory("sinusoid"), scenario="paper", seed=5, duration=12, estimator="ekf", plant=lag)
    w, shares = Wander(rec.dt), []
    for r in rec.rows:
        s = min(1.0, max(0.0, (w.update(r["d"]) - 0.05) / 0.15))
        share = 0.05 + 0.55 * s
        shares.append(share)
        expected = least_thrust(saturate((1 - share) * r["fb"] + share * r["fp"], rec._f_max), rec._p)
        np.testing.assert_allclose(r["f"], expected, rtol=1e-12, atol=1e-12)
    assert shares[0] == 0.05 and max(shares) == pytest.approx(0.6) and any(0.06 < s < 0.59 for s in shares)
    assert make_controller("hybrid:blend_high=0.3,wander_low=0.5,wander_high=0.9").settings()["wander"] == [0.5, 0.9]
    with pytest.raises(Exception, match="hybrid setting blend_high needs the estimator's disturbance estimate; run "
                                        "with --estimator ekf"):
        run_tracking(make_controller("hybrid:blend_high=0.3"), make_trajectory("sinusoid"), scenario="calm",
                     seed=5, duration=1)
