"""NMPC: tracking quality, agreement with IPOPT, offset-free action, failure handling."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from asvctl.sim import DT
from asvctl.cli import app
from asvctl.controllers import ControlContext, make_controller
from asvctl.controllers.nmpc import NMPCSettings
from asvctl.disturbances import Current, Scenario
from asvctl.errors import InputError
from asvctl.evaluate import metrics, run_tracking
from asvctl.logs import read_log
from asvctl.model import VesselParams, casadi_params_vector, casadi_rk4_step, model_vector
from asvctl.sim import Simulator, rollout
from asvctl.trajectories import make_trajectory

SIN = make_trajectory("sinusoid")
CROSS = Scenario(name="cross", current=Current(v_max=0.2, speed=0.2, mu=0.0, intensity=0.0, direction=np.pi / 2))


def test_calm_tracking_is_within_2_cm():
    m = metrics(run_tracking(make_controller("nmpc"), SIN, scenario="calm").data, t_start=5.0)
    assert m.mean_error <= 0.02


@pytest.mark.parametrize("seed", [0, 1])
def test_chosen_solver_matches_converged_ipopt(seed):
    rti = metrics(run_tracking(make_controller("nmpc"), SIN, scenario="paper", seed=seed, duration=30).data,
                  t_start=5.0)
    ref = metrics(run_tracking(make_controller("nmpc", solver="ipopt", tol=1e-9, max_iter=200), SIN,
                               scenario="paper", seed=seed, duration=30).data, t_start=5.0)
    assert rti.mean_error == pytest.approx(ref.mean_error, rel=0.05)


def test_the_gauss_newton_hessian_tracks_within_1_percent_of_the_exact_one():
    """The default real-time iteration with the Gauss-Newton Hessian against the exact Lagrangian Hessian,
    both under paper on the same draws: the errors agree to 1 %, the thrusts closely."""
    gn = run_tracking(make_controller("nmpc", solver="sqp-rti"), SIN, scenario="paper", seed=3, duration=30).data
    exact = run_tracking(make_controller("nmpc", solver="sqp-rti", hessian="exact"), SIN, scenario="paper", seed=3,
                         duration=30).data
    assert metrics(gn, t_start=5.0).mean_error == pytest.approx(metrics(exact, t_start=5.0).mean_error, rel=0.01)
    assert not gn.solver_status.str.startswith("error").any()
    f = ["f1", "f2", "f3", "f4"]
    assert np.abs(gn[f].to_numpy() - exact[f].to_numpy()).mean() < 0.05  # N, of thrusts up to 6 N


def test_the_gauss_newton_hessian_is_the_cost_as_squared_residuals():
    """J = |R|^2 exactly (2 (1 - cos e) = (2 sin(e/2))^2), so 2 J_R' J_R is the Gauss-Newton Hessian of J;
    at a point where every residual is zero it equals the cost's exact Hessian."""
    import casadi as ca

    from asvctl.controllers.nmpc import NS, NX, _nlp

    N = 3
    nlp = _nlp(N, DT)
    gn = nlp.pop("gauss_newton")
    H_exact = ca.Function("h", [nlp["x"], nlp["p"]], [ca.hessian(nlp["f"], nlp["x"])[0]])
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(6, N + 1))
    p = np.concatenate([ref.T.ravel(), np.zeros(3 + 3 * N), model_vector(VesselParams()),
                        [20.0, 2.0, 1.0, 0.2, 0.005, 0.05, 5.0, 0.0]])  # r_l1 = 0: a sum of squares
    w = np.zeros(NS * N + NX)
    for k in range(N + 1):  # on the reference, with zero thrusts: every residual vanishes
        w[NS * k:NS * k + 6] = ref[:, k]
    w[NS * N:NS * N + 6] = ref[:, N]
    H = np.array(gn(w, p, 1.0, np.zeros(NX * N)))
    np.testing.assert_allclose(H, np.array(H_exact(w, p)), atol=1e-9)
    w2 = w + rng.normal(size=w.size) * 0.3  # elsewhere: symmetric, positive semi-definite
    H2 = np.array(gn(w2, p, 1.0, np.zeros(NX * N)))
    np.testing.assert_allclose(H2, H2.T, atol=1e-12)
    assert np.linalg.eigvalsh(H2).min() > -1e-9


def test_offset_free_halves_the_error_under_a_cross_current():
    nominal = metrics(run_tracking(make_controller("nmpc"), SIN, scenario=CROSS).data, t_start=5.0)
    offset_free = metrics(run_tracking(make_controller("nmpc-offset-free"), SIN, scenario=CROSS).data, t_start=5.0)
    assert offset_free.mean_error <= 0.5 * nominal.mean_error


class FailingNMPC(type(make_controller("nmpc"))):
    """Faults injected from outside the product code: the next ``fail_next`` solver calls raise."""

    fail_next = 0

    def _solve(self, w0, params):
        if self.fail_next > 0:
            self.fail_next -= 1
            raise RuntimeError("injected solver failure")
        return super()._solve(w0, params)


def test_a_failed_solve_applies_the_shifted_plan_and_is_logged():
    ctrl = FailingNMPC(NMPCSettings(solver="sqp-rti"))
    ctrl.reset(ControlContext(VesselParams(), SIN, DT))
    q = np.array([*SIN(0.0)[:3], 0, 0, 0])
    ctrl.act(0.0, q)
    plan = ctrl._plan.copy()
    ctrl.fail_next = 2
    f1 = ctrl.act(0.1, q)
    assert ctrl.status == "error: injected solver failure"
    f2 = ctrl.act(0.2, q)
    np.testing.assert_array_equal(f1, plan[1])
    np.testing.assert_array_equal(f2, plan[2])
    ctrl.act(0.3, q)
    assert ctrl.status == "ok"


def test_a_run_survives_solver_failures():
    class Flaky(FailingNMPC):
        def act(self, t, q):
            if abs(t - 10.0) < 1e-9:
                self.fail_next = 5
            return super().act(t, q)

    log = run_tracking(Flaky(NMPCSettings(solver="sqp-rti")), SIN, scenario="calm", duration=20)
    status = log.data["solver_status"]
    assert (status == "error: injected solver failure").sum() == 5 and (status == "ok").sum() == 195
    assert metrics(log.data, t_start=5.0).mean_error < 0.02


def test_prediction_model_equals_the_simulator():
    rng = np.random.default_rng(0)
    p = VesselParams(m11=20, d33=2.0)
    step = casadi_rk4_step(None, 0.1, parametric=True)
    for _ in range(20):
        q0 = rng.normal(size=6)
        f = rng.uniform(-6, 6, 4)
        sim = rollout(Simulator(p), q0, f[None])[-1, 0]
        pred = np.array(step(q0, f, np.zeros(3), np.zeros(2), casadi_params_vector(p))).ravel()
        np.testing.assert_allclose(pred, sim, atol=1e-12)


def test_settings_file_and_errors(tmp_path):
    path = tmp_path / "nmpc.json"
    path.write_text(json.dumps({"horizon": 20, "q_pos": 5.0}))
    s = NMPCSettings.from_file(path, solver="ipopt")
    assert (s.horizon, s.q_pos, s.solver) == (20, 5.0, "ipopt")
    path.write_text(json.dumps({"horizn": 20}))
    with pytest.raises(InputError, match="unknown keys horizn"):
        NMPCSettings.from_file(path)
    with pytest.raises(InputError, match="NMPC setting solver must be one of rti, sqp-rti, fatrop, ipopt, got 'acados'"):
        NMPCSettings(solver="acados")
    with pytest.raises(InputError, match="NMPC setting hessian must be gauss-newton or exact, got 'bfgs'"):
        NMPCSettings(hessian="bfgs")


def test_track_cli_logs_status_and_compute_time(tmp_path):
    out = tmp_path / "n.parquet"
    res = CliRunner().invoke(app, ["track", "--controller", "nmpc-offset-free", "--horizon", "20", "--duration", "5",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    log = read_log(out)
    assert (log.data["solver_status"] == "ok").all() and (log.data["compute_time_s"] > 0).all()
    assert log.meta["controller"]["name"] == "nmpc-offset-free" and log.meta["controller"]["settings"]["horizon"] == 20


def test_the_l1_thrust_weight_trades_tracking_for_the_metrics_effort():
    """r_l1 prices sum_i |f_i|, the mean thrust E_ave is the root of: a larger weight spends less and tracks worse,
    and the smoothed |f| is within L1_EPS of the true one."""
    from asvctl.controllers.nmpc import L1_EPS

    figures = []
    for w in (0.0, 0.1):
        log = run_tracking(make_controller(f"nmpc-offset-free:r_l1={w}"), SIN, scenario="paper", seed=3, duration=30.0)
        figures.append(metrics(log.data, t_start=5.0))
    plain, priced = figures
    assert priced.mean_thrust < 0.97 * plain.mean_thrust
    assert priced.mean_error > plain.mean_error
    f = np.linspace(-3, 3, 61)
    assert np.max(np.sqrt(f ** 2 + L1_EPS ** 2) - np.abs(f)) <= L1_EPS


def test_least_allocation_sends_the_plans_force_at_the_least_total_thrust():
    """allocation=least: every command sent has the least sum_i |f_i| for its own body force and moment (scipy's
    linear program as the reference), so the run spends less than the plan's own thrusts and tracks the same."""
    from scipy.optimize import linprog

    p = VesselParams()
    B = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [p.a / 2, -p.a / 2, p.b / 2, -p.b / 2]])
    runs = {}
    for allocation in ("plan", "least"):
        log = run_tracking(make_controller(f"nmpc-offset-free:config=tuned,allocation={allocation}"), SIN,
                           scenario="paper", seed=3, duration=20.0)
        runs[allocation] = (log.data[["f1", "f2", "f3", "f4"]].to_numpy(), metrics(log.data, t_start=5.0))
    f, least = runs["least"]
    for g in f[::20]:
        lp = linprog(np.r_[np.zeros(4), np.ones(4)], A_ub=np.block([[np.eye(4), -np.eye(4)], [-np.eye(4), -np.eye(4)]]),
                     b_ub=np.zeros(8), A_eq=np.c_[B, np.zeros((3, 4))], b_eq=B @ g,
                     bounds=[(-p.f_max, p.f_max)] * 4 + [(0, None)] * 4)
        assert np.abs(g).sum() == pytest.approx(lp.fun, abs=1e-7)
    plan = runs["plan"][1]
    assert least.mean_thrust < 0.99 * plan.mean_thrust
    assert least.mean_error == pytest.approx(plan.mean_error, rel=0.1)


def test_least_allocation_needs_linear_thrusters():
    from dataclasses import replace

    ctx = ControlContext(replace(VesselParams(), reverse_efficiency=0.7), SIN, DT, 0)
    with pytest.raises(InputError, match="allocation=least needs linear thrusters, but the vessel has "
                                         "reverse_efficiency 0.7 and dead_band 0; drop allocation"):
        make_controller("nmpc-offset-free:allocation=least").reset(ctx)
    with pytest.raises(InputError, match="NMPC setting allocation must be plan or least, got 'lp'"):
        NMPCSettings(allocation="lp")
