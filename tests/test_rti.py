"""The NMPC's real-time iteration split (solver rti): the Riccati kernel against CasADi's own QP solver on the
NLP's own linearisation, the feedback phase against a fresh solve, closed-loop tracking against sqp-rti, and the
loop around it (prepare after the thrust, feedback_time_s, failures, no compiler)."""

from dataclasses import replace

import numpy as np
import pytest

from asvctl.controllers import ControlContext, make_controller
from asvctl.controllers.nmpc import NMPCSettings, _nlp, _stage_functions
from asvctl.controllers.rti import RealTimeIteration
from asvctl.errors import InputError
from asvctl.evaluate import metrics, run_tracking
from asvctl.model import VesselParams, model_vector
from asvctl.sim import DT
from asvctl.trajectories import make_trajectory

SIN = make_trajectory("sinusoid")
N = 12
LAGGING = replace(VesselParams(), thrust_lag=0.4, actuation_delay=1, dq11=2.0, dq22=3.0, reverse_efficiency=0.7)


def _problem(nx: int, seed: int, d=(0.1, -0.2, 0.05), forecast: bool = False):
    """A plan off the reference (random thrusts and states), its parameters and the vessel's f_max;
    ``forecast``: a disturbance that changes over the horizon (``dw``, an oscillator's shape), else constant."""
    rng = np.random.default_rng(seed)
    k = np.arange(N)[:, None]
    dw = (np.array([0.3, -0.2, 0.03]) * np.sin(0.08 * k)) if forecast else np.zeros((N, 3))
    ns = nx + 4
    t = np.arange(N + 1) * DT
    ref = np.zeros((N + 1, 6))
    ref[:, 0], ref[:, 1], ref[:, 3] = 0.3 * t, 0.5 * np.sin(t), 0.3
    s = NMPCSettings()
    p = LAGGING if nx == 14 else VesselParams()
    fixed = np.concatenate([model_vector(p), [s.q_pos, s.q_psi, s.q_vel, s.q_r, s.r_thrust, s.r_rate, s.q_terminal,
                                              s.r_l1]])
    w = np.zeros(ns * N + nx)
    stages = w[:ns * N].reshape(N, ns)
    stages[:, :6] = ref[:N] + rng.normal(0, 0.05, (N, 6))
    stages[:, nx:] = rng.normal(0, 2.0, (N, 4))
    w[ns * N:ns * N + 6] = ref[N]
    return w, np.concatenate([ref.ravel(), d, dw.ravel(), fixed])


def _reference_qp(nx: int, w, params, e, f_max, dd=None):
    """The same QP from the NLP's own derivatives (its Gauss-Newton Hessian, gradient, constraint Jacobian and
    gaps, as sqp-rti hands them to its QP solver), solved by CasADi's qrqp: the step in the NLP's layout.
    ``dd``: a change of the disturbance parameter, entering the gaps through their derivative in it."""
    import casadi as ca

    nlp = _nlp(N, DT, nx)
    W, P, g = nlp["x"], nlp["p"], nlp["g"]
    H = nlp["gauss_newton"](W, P, 1.0, ca.MX.zeros(g.numel()))
    o = 6 * (N + 1)
    lin = ca.Function("lin", [W, P], [H, ca.gradient(nlp["f"], W), ca.jacobian(g, W), g,
                                      ca.jacobian(g, P)[:, o:o + 3]])
    Hn, gn, An, gg, Gd = (np.array(v) for v in lin(w, params))
    gg = gg.ravel() + (Gd @ dd if dd is not None else 0)
    ns = nx + 4
    lbx, ubx = np.full(w.size, -np.inf), np.full(w.size, np.inf)
    for k in range(N):
        lbx[ns * k + nx:ns * (k + 1)] = -f_max - w[ns * k + nx:ns * (k + 1)]
        ubx[ns * k + nx:ns * (k + 1)] = f_max - w[ns * k + nx:ns * (k + 1)]
    lbx[:nx] = ubx[:nx] = e
    qp = ca.conic("qp", "qrqp", {"h": ca.DM(Hn).sparsity(), "a": ca.DM(An).sparsity()},
                  {"print_iter": False, "print_header": False})
    sol = qp(h=Hn, g=gn, a=An, lba=-gg, uba=-gg, lbx=lbx, ubx=ubx)
    return np.array(sol["x"]).ravel()


def _active(dw, w, nx, f_max):
    u = (w + dw)[:(nx + 4) * N].reshape(N, nx + 4)[:, nx:]
    return int((np.abs(np.abs(u) - f_max) < 1e-7).sum())


@pytest.mark.parametrize("nx, with_disturbance", [(10, False), (10, True), (14, False), (14, True)])
@pytest.mark.parametrize("f_max", [6.0, 2.5, 1e3])
def test_the_kernel_solves_the_nlps_qp_as_qrqp_does(nx, with_disturbance, f_max):
    """Prepared at the plan and fed back a measured start off it, the kernel's step equals qrqp's solution of
    the QP sqp-rti would solve there, with and without active thrust bounds, with and without the lag's states
    and the disturbance state (with it, a disturbance forecast that changes over the horizon)."""
    w, params = _problem(nx, seed=nx + f_max.__int__(), forecast=with_disturbance)
    rti = RealTimeIteration(N, DT, nx, 0, "auto", "test", _stage_functions(nx), with_disturbance=with_disturbance)
    assert rti.prepare(w, params, f_max) > 0
    e = np.random.default_rng(5).normal(0, 0.05, nx)
    e[6:10] = 0  # the previous thrust is known exactly
    code = rti.feedback(np.concatenate([e, np.zeros(3)]) if with_disturbance else e)
    assert code > 0
    ref = _reference_qp(nx, w, params, e, f_max)
    np.testing.assert_allclose(rti.step(w) - w, ref, atol=1e-7)
    if f_max == 2.5:
        assert _active(ref, w, nx, f_max) >= 5  # the bounds do bind in this case


def test_the_disturbance_state_moves_the_gaps_as_the_nlps_derivative_does():
    """A new disturbance estimate fed back as the QP's initial disturbance state gives the QP whose gaps move
    by the NLP's own derivative in the disturbance parameter (the offset-free feedback's definition)."""
    nx, f_max = 10, 6.0
    w, params = _problem(nx, seed=3)
    rti = RealTimeIteration(N, DT, nx, 0, "auto", "test", _stage_functions(nx), with_disturbance=True)
    rti.prepare(w, params, f_max)
    e = np.zeros(nx)
    e[:6] = 0.02
    for dd in (np.array([1e-3, -2e-3, 5e-4]), np.array([0.6, 0.4, -0.2])):
        assert rti.feedback(np.concatenate([e, dd])) > 0
        ref = _reference_qp(nx, w, params, e, f_max, dd)
        np.testing.assert_allclose(rti.step(w) - w, ref, atol=1e-7)
    assert np.abs(ref - _reference_qp(nx, w, params, e, f_max)).max() > 0.05  # the disturbance does matter


def test_feedback_reuses_the_preparation_and_corrects_the_active_set():
    """Fed back a start that changes which bounds bind, the feedback's active-set loop goes on from the
    preparation's and ends at the same solution as a solve from scratch."""
    nx, f_max = 10, 2.5
    w, params = _problem(nx, seed=11)
    rti = RealTimeIteration(N, DT, nx, 0, "auto", "test", _stage_functions(nx))
    rti.prepare(w, params, f_max)
    before = rti.active.copy()
    e = np.zeros(nx)
    e[:6] = [0.3, -0.3, 0.2, 0.3, -0.2, 0.2]
    assert rti.feedback(e) > 1  # more than one forward pass: the active set changed
    assert (rti.active != before).any()
    np.testing.assert_allclose(rti.step(w) - w, _reference_qp(nx, w, params, e, f_max), atol=1e-7)
    small = RealTimeIteration(N, DT, nx, 0, "auto", "test", _stage_functions(nx))
    small.prepare(w, params, f_max)
    assert small.feedback(np.full(nx, 1e-6) * (np.arange(nx) < 6)) == 1  # a small deviation: one forward pass


@pytest.mark.parametrize("name", ["nmpc", "nmpc-offset-free"])
def test_rti_tracks_as_sqp_rti_on_the_roboat(name):
    """Today's solver (sqp-rti, HPIPM) and the split on the same draws: error and effort within 1 %."""
    a = metrics(run_tracking(make_controller(name, solver="sqp-rti"), SIN, scenario="paper", seed=1).data,
                t_start=5.0)
    b = metrics(run_tracking(make_controller(name), SIN, scenario="paper", seed=1).data, t_start=5.0)
    assert b.mean_error == pytest.approx(a.mean_error, rel=0.01)
    assert b.e_ave == pytest.approx(a.e_ave, rel=0.01)


def test_rti_with_lag_and_delay_tracks_at_least_as_well_as_sqp_rti():
    """With the lag's actuator states, a delay and quadratic drag in the model (sqp-rti's line search shortens
    its steps there, the split takes the full Gauss-Newton step): no worse than sqp-rti."""
    kw = dict(scenario="paper", seed=2, duration=30, plant=LAGGING, model=LAGGING)
    a = metrics(run_tracking(make_controller("nmpc-offset-free", solver="sqp-rti"), SIN, **kw).data, t_start=5.0)
    ctrl = make_controller("nmpc-offset-free")
    log = run_tracking(ctrl, SIN, **kw)
    assert ctrl._rti.nq == 17  # vessel state, previous thrust, delivered thrust, disturbance
    b = metrics(log.data, t_start=5.0)
    assert b.mean_error <= 1.005 * a.mean_error
    assert (log.data.solver_status == "ok").all()


def test_a_loop_that_never_calls_prepare_gets_the_same_thrusts():
    """prepare() only moves work out of the feedback: without it, act() prepares first, and the thrusts are
    the same to the last bit."""
    out = []
    for call_prepare in (True, False):
        ctrl = make_controller("nmpc-offset-free")
        ctrl.reset(ControlContext(VesselParams(), SIN, DT))
        q, fs = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0]), []
        for k in range(30):
            f = ctrl.act(k * DT, q)
            fs.append(f)
            if call_prepare:
                ctrl.prepare()
            q = q + np.array([0.02, 0.01, 0.0, 0.01, 0.0, 0.0])
        out.append(np.array(fs))
    np.testing.assert_array_equal(out[0], out[1])


def test_feedback_time_is_logged_and_part_of_the_step():
    log = run_tracking(make_controller("nmpc"), SIN, scenario="paper", duration=5).data
    assert (log.feedback_time_s > 0).all() and (log.feedback_time_s <= log.compute_time_s).all()


def test_a_failed_feedback_applies_the_shifted_plan_and_recovers():
    """Faults injected from outside: the kernel's feedback reports failure twice; the previous plan, one step
    on each time, is sent and logged as failed; then it solves again."""
    ctrl = make_controller("nmpc")
    ctrl.reset(ControlContext(VesselParams(), SIN, DT))
    q = np.array([*SIN(0.0)[:3], 0, 0, 0])
    ctrl.act(0.0, q)
    ctrl.prepare()
    plan = ctrl._plan.copy()
    real, fails = ctrl._rti.feedback, [2]

    def failing(e):
        if fails[0] > 0:
            fails[0] -= 1
            return 0
        return real(e)

    ctrl._rti.feedback = failing
    f1 = ctrl.act(0.1, q)
    assert ctrl.status == "failed"
    ctrl.prepare()
    f2 = ctrl.act(0.2, q)
    np.testing.assert_array_equal(f1, plan[1])
    np.testing.assert_array_equal(f2, plan[2])
    ctrl.prepare()
    ctrl.act(0.3, q)
    assert ctrl.status == "ok"


def test_a_missed_step_is_prepared_at_the_measurement():
    """A step arriving two periods after the last (a lost odometry message on the boat): the QP prepared for
    the step in between is not used; the one solved at the measured state is."""
    ctrl = make_controller("nmpc")
    ctrl.reset(ControlContext(VesselParams(), SIN, DT))
    q = np.array([*SIN(0.0)[:3], 0, 0, 0])
    ctrl.act(0.0, q)
    ctrl.prepare()
    assert ctrl._t_next == pytest.approx(DT)
    ctrl.act(2 * DT, q)
    assert ctrl._t_next == pytest.approx(2 * DT) and ctrl.status == "ok"


def test_without_compiling_rti_runs_as_sqp_rti():
    a = make_controller("nmpc", compile="never")
    la = run_tracking(a, SIN, scenario="paper", duration=3).data
    b = make_controller("nmpc", solver="sqp-rti", compile="never")
    lb = run_tracking(b, SIN, scenario="paper", duration=3).data
    assert a._rti is None
    f = ["f1", "f2", "f3", "f4"]
    np.testing.assert_array_equal(la[f].to_numpy(), lb[f].to_numpy())


def test_rti_refuses_the_exact_hessian_and_a_qp_without_thrust_weights():
    with pytest.raises(InputError, match="NMPC hessian exact needs solver sqp-rti"):
        NMPCSettings(hessian="exact")
    with pytest.raises(InputError, match=r"^NMPC solver rti needs r_thrust or r_rate above 0 .* or use solver sqp-rti$"):
        NMPCSettings(r_thrust=0.0, r_rate=0.0)
    assert NMPCSettings(r_thrust=0.0, r_rate=0.0, solver="sqp-rti").r_rate == 0


def test_a_reference_beyond_the_vessel_fails_steps_but_never_diverges_or_sends_nan():
    """The sluggish boat asked for 1.5 m/s (about three times what it can do): the QPs linearised along a
    runaway plan fail (before: a NaN plan kept, NaN thrust, the simulation diverged at 5 s); now each failed
    step sends the shifted plan and the next starts cold, the run ends, every thrust is finite."""
    sluggish = replace(VesselParams(), m11=22.0, m22=40.0, m33=3.0, d11=4.5, d22=6.0, d33=1.0125, dq11=6.0, dq22=23.5,
                       dq33=0.3, thrust_lag=0.5, reverse_efficiency=0.7, dead_band=0.05, actuation_delay=2)
    log = run_tracking(make_controller("nmpc"), make_trajectory("sinusoid:speed=1.5"), plant=sluggish,
                       model=sluggish, scenario="paper", seed=0, duration=30).data
    assert np.isfinite(log[["f1", "f2", "f3", "f4"]].to_numpy()).all()
    status = log.solver_status.value_counts()
    assert status.get("failed", 0) > 0 and status.get("ok", 0) > 0


def test_settings_files_take_the_command_lines_solver_before_they_are_checked(tmp_path):
    """A settings file with hessian exact (written for sqp-rti, the default before) and --solver sqp-rti:
    accepted (the check sees the override); without it, the one-line error."""
    path = tmp_path / "n.json"
    path.write_text('{"hessian": "exact"}')
    assert NMPCSettings.from_file(path, solver="sqp-rti").hessian == "exact"
    with pytest.raises(InputError, match="NMPC hessian exact needs solver sqp-rti"):
        NMPCSettings.from_file(path)


def test_the_log_says_when_rti_ran_as_sqp_rti():
    ctrl = make_controller("nmpc", compile="never")
    ctrl.reset(ControlContext(VesselParams(), SIN, DT))
    assert ctrl.settings()["solver_used"].startswith("sqp-rti (no C compiler, or compile never")
    ctrl = make_controller("nmpc")
    ctrl.reset(ControlContext(VesselParams(), SIN, DT))
    assert "solver_used" not in ctrl.settings()


def test_track_warns_when_most_solver_steps_fail(tmp_path):
    from pathlib import Path

    from typer.testing import CliRunner

    from asvctl.cli import app

    boat = str(Path(__file__).resolve().parents[1] / "examples" / "plants" / "sluggish.json")
    res = CliRunner().invoke(app, ["track", "-c", "nmpc", "--scenario", "paper", "--trajectory", "sinusoid:speed=1.5",
                                   "--plant", boat, "--vessel", boat, "--duration", "20",
                                   "--out", str(tmp_path / "o.parquet")])
    assert res.exit_code == 0, res.output
    assert "solver steps were not ok (most often 'failed'): the reference may be beyond the vessel" in " ".join(
        res.output.split())
