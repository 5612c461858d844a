"""Identification: parameters recovered from synthetic logs, honest standard errors, bad input."""


import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.controllers import make_controller
from asvctl.disturbances import Current, Scenario
from asvctl.errors import InputError, IdentificationError
from asvctl.evaluate import run_tracking
from asvctl.identify import THETA_NAMES as THETA, identify
from asvctl.model import VesselParams, read_vessel_file
from asvctl.trajectories import make_trajectory

ROBOAT = VesselParams()
HEAVY = VesselParams(m11=24, m22=48, m33=3.0, d11=18, d22=24, d33=4.05)  # 2x masses, 3x drag
NOISE = (0.0, 0.0, 0.0, 0.02, 0.02, 0.01)
runner = CliRunner()


def excitation_log(path, true=ROBOAT, noise=False, seed=0, duration=600, scenario=None, keep=None):
    """A real-vessel-like log: t, u, v, r, f1..f4 (the noisy estimate in u, v, r when noise is on)."""
    sc = scenario or Scenario(name="noise" if noise else "calm", noise_std=NOISE if noise else (0.0,) * 6)
    d = run_tracking(make_controller("excitation"), make_trajectory("sinusoid"), plant=true, scenario=sc,
                     seed=seed, duration=duration).data
    if noise:
        for c in "uvr":
            d[c] = d[f"{c}_meas"]
    cols = ["t", "u", "v", "r", "f1", "f2", "f3", "f4", *(keep or [])]
    d[cols].to_parquet(path, index=False)
    return path


def test_recovery_from_asvctl_track_excitation_no_noise(tmp_path):
    log = tmp_path / "exc.parquet"
    res = runner.invoke(app, ["track", "--controller", "excitation", "--duration", "600", "--out", str(log)])
    assert res.exit_code == 0, res.output
    out = tmp_path / "vessel.json"
    res = runner.invoke(app, ["identify", str(log), "--out", str(out)])
    assert res.exit_code == 0, res.output
    params, ident = read_vessel_file(out)
    np.testing.assert_allclose(params.theta, ROBOAT.theta, rtol=0.02)
    assert set(ident) >= {"estimates", "standard_errors", "validation_nrmse", "condition_number", "files", "method"}
    assert ident["files"][0]["rows"] == 6000 and ident["method"] == "simulation"
    assert "still water" not in res.output  # simulated logs carry current_u/current_v (zeros here)
    # ideal thrusters: the actuator search finds no lag, no delay and no dead band, and writes none as measured
    act = ident["actuator"]
    assert params.thrust_lag == 0 and params.actuation_delay == 0 and params.dead_band == 0
    assert act["thrust_lag"]["status"] != "estimated" and act["dead_band"]["status"] != "estimated"
    assert {"thrust_lag", "dead_band"} <= set(ident["not_identified"])
    # the vessel file feeds track
    res = runner.invoke(app, ["track", "--vessel", str(out), "--duration", "5", "--out", str(tmp_path / "t.parquet")])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize("true", [ROBOAT, HEAVY], ids=["roboat", "heavy"])
@pytest.mark.parametrize("noise, tol", [(False, 0.02), (True, 0.05)], ids=["clean", "noisy"])
def test_recovery(tmp_path, true, noise, tol):
    res = identify([excitation_log(tmp_path / "a.parquet", true, noise=noise)], actuator=False)
    np.testing.assert_allclose(res.theta, true.theta, rtol=tol)
    # the first stage alone is the weaker estimate under noise (errors in variables), stage 2 fixes it
    if noise:
        assert np.abs(res.theta / true.theta - 1).max() < np.abs(res.theta_equation / true.theta - 1).max()


def test_intervals_cover_the_truth_under_the_paper_disturbances(tmp_path):
    """Field logs (measured states, no disturbance columns) of the Roboat under wind, waves and current.

    The unmodelled environmental forces bias a plain least-squares fit and make its standard
    errors far too small; with the bias force per segment and cluster-robust errors the 95 %
    intervals must hold the truth at least 90 % of the time. 6 datasets x 6 parameters here (long for a
    reason, about 25 s: a coverage needs many fits); benchmarks/identify_coverage.py measures more.
    """
    from asvctl.logs import to_field_log, write_log

    covered, covered_plain = [], []
    for seed in range(6):
        log = run_tracking(make_controller("excitation"), make_trajectory("sinusoid"), scenario="paper",
                           seed=300 + seed, duration=400)
        field = to_field_log(log)
        path = write_log(tmp_path / f"{seed}.parquet", field.data, field.meta)
        r = identify([path], actuator=False)  # M and D here; the actuator's own tests: test_actuator_model.py
        plain = identify([path], bias=False, model="linear", max_delay=0, actuator=False)
        covered.append(np.abs(r.theta - ROBOAT.theta) <= r.interval_factor * r.stderr)
        covered_plain.append(np.abs(plain.theta - ROBOAT.theta) <= plain.interval_factor * plain.stderr)
    assert np.mean(covered) >= 0.9, np.mean(covered, axis=0)
    assert np.mean(covered_plain) < np.mean(covered)


def test_several_files_and_gaps_are_separate_segments(tmp_path):
    a = excitation_log(tmp_path / "a.parquet", duration=300, seed=1)
    b = excitation_log(tmp_path / "b.parquet", duration=300, seed=2)
    # cut a hole in b: the rows around it must not be differentiated or simulated across
    d = pd.read_parquet(b)
    d = d.drop(index=range(1000, 1200)).reset_index(drop=True)
    d.to_parquet(b, index=False)
    res = identify([a, b])
    np.testing.assert_allclose(res.theta, ROBOAT.theta, rtol=0.02)
    assert [f["rows"] for f in res.files] == [3000, 2800]


def test_logged_current_is_used(tmp_path):
    sc = Scenario(name="cur", current=Current(v_max=0.2, speed=0.2, mu=0.0, intensity=0.0, direction=1.0))
    path = excitation_log(tmp_path / "c.parquet", scenario=sc, duration=300, keep=["current_u", "current_v"])
    res = identify([path], actuator=False)
    np.testing.assert_allclose(res.theta, ROBOAT.theta, rtol=0.02)
    assert not any("still water" in n for n in res.notes)
    d = pd.read_parquet(path).drop(columns=["current_u", "current_v"])
    d.to_parquet(path, index=False)
    blind = identify([path], method="equation")  # same data, current unknown: visibly worse
    assert np.abs(blind.theta / ROBOAT.theta - 1).max() > 0.05


def _cli_fail(tmp_path, args):
    out = tmp_path / "v.json"
    res = runner.invoke(app, ["identify", *map(str, args), "--out", str(out)])
    assert res.exit_code == 2
    assert not out.exists() and not list(tmp_path.glob(".v.json*"))
    return " ".join(res.output.split())


def test_missing_file(tmp_path):
    msg = _cli_fail(tmp_path, [tmp_path / "none.parquet"])
    assert msg == f"error: log file {tmp_path / 'none.parquet'} does not exist"


def test_missing_column_is_named(tmp_path):
    p = excitation_log(tmp_path / "a.parquet", duration=60)
    pd.read_parquet(p).drop(columns=["f3"]).to_parquet(p, index=False)
    assert _cli_fail(tmp_path, [p]) == f"error: {p}: missing required column(s) f3"


def test_non_increasing_time(tmp_path):
    p = excitation_log(tmp_path / "a.parquet", duration=60)
    d = pd.read_parquet(p)
    d.loc[10, "t"] = 0.5
    d.to_parquet(p, index=False)
    assert _cli_fail(tmp_path, [p]) == (f"error: {p}: time column t is not strictly increasing at row 10 "
                                        "(t=0.9 then 0.5); sort the log or drop duplicate rows")


def test_nan_rows_are_dropped_and_counted(tmp_path):
    p = excitation_log(tmp_path / "a.parquet", duration=600)
    d = pd.read_parquet(p)
    d.loc[[100, 200, 300], "v"] = np.nan
    d.to_parquet(p, index=False)
    res = runner.invoke(app, ["identify", str(p), "--no-actuator", "--out", str(tmp_path / "v.json")])
    assert res.exit_code == 0 and "dropped 3 row(s) with NaN values" in " ".join(res.output.split())
    np.testing.assert_allclose(read_vessel_file(tmp_path / "v.json")[0].theta, ROBOAT.theta, rtol=0.02)
    d.loc[50:, "u"] = np.nan  # too few rows remain
    d.to_parquet(p, index=False)
    with pytest.raises(IdentificationError, match=r"too little data: \d+ usable rows for estimation, need at least 300"):
        identify([p])


def test_too_little_data(tmp_path):
    p = excitation_log(tmp_path / "a.parquet", duration=20)
    assert _cli_fail(tmp_path, [p]) == ("error: too little data: 160 usable rows for estimation, need at least 300 "
                                        "(30 s at 10 Hz, after the held-out part); log a longer run")
    assert _cli_fail(tmp_path, [p, "--validation-fraction", "0.8"]).endswith(
        "log a longer run or lower --validation-fraction (0.8 of each file is held out)")


def test_a_held_out_end_shorter_than_one_segment_is_refused(tmp_path):
    """40 s at the default 0.2: 8 s held out, shorter than the 10 s segments the structures are scored on (they
    were scored NaN, and the NaN written into the vessel file made it unreadable)."""
    p = excitation_log(tmp_path / "a.parquet", duration=40)
    # (no "raise --validation-fraction": 40 s cannot hold 10.5 s held out and the 30 s fit)
    assert _cli_fail(tmp_path, [p]) == (
        "error: no held-out segment: the last 0.2 of every file is shorter than one 10 s segment (plus 4 steps of "
        "delay), which the delay, lag and drag model are chosen on; log at least 53 s in one file")
    assert not list(tmp_path.glob("*.json"))
    assert _cli_fail(tmp_path, [excitation_log(tmp_path / "b.parquet", duration=52)]).endswith(
        "log at least 53 s in one file or raise --validation-fraction")
    res = runner.invoke(app, ["identify", str(excitation_log(tmp_path / "c.parquet", duration=53)), "--out",
                              str(tmp_path / "v.json")])
    assert res.exit_code == 0, res.output  # the length it asked for is enough


def test_no_sway_excitation_names_the_parameters(tmp_path):
    p = excitation_log(tmp_path / "a.parquet", duration=300)
    d = pd.read_parquet(p)
    d[["f3", "f4"]] = 0.0  # the bow/stern thrusters never ran...
    d["v"] = 0.0  # ...so the vessel never moved sideways
    d.to_parquet(p, index=False)
    msg = _cli_fail(tmp_path, [p])
    assert msg.startswith("error: too little excitation in sway (input RMS 0): m22, d22 cannot be identified "
                          "(condition number ")
    assert msg.endswith("log a run that excites surge, sway and yaw (e.g. asvctl track --controller excitation)")


def test_collinear_regressors_are_refused_by_the_condition_number(tmp_path):
    """Yaw rate a pure exponential, r = r0 exp(-t/T): r_dot = -r/T, so only d33 - m33/T is identifiable.

    Every channel keeps its input (the RMS check passes); the condition number must catch it,
    and name exactly the two yaw parameters.
    """
    from asvctl.identify import MAX_CONDITION

    p = excitation_log(tmp_path / "a.parquet", duration=300)
    d = pd.read_parquet(p)
    d["r"] = 0.1 * np.exp(-d["t"] / 40.0)
    d.to_parquet(p, index=False)
    with pytest.raises(IdentificationError) as exc:
        identify([p], method="equation")
    msg = str(exc.value)
    assert msg.startswith("too little excitation: m33, d33 cannot be identified (condition number ")
    cond = float(msg.split("condition number ")[1].split(")")[0])
    assert cond > MAX_CONDITION


def test_bad_method(tmp_path, capsys):
    from asvctl.cli import run

    p = excitation_log(tmp_path / "a.parquet", duration=60)
    assert run(["identify", str(p), "--method", "magic", "--out", str(tmp_path / "v.json")]) == 2
    assert capsys.readouterr().err.strip() == ("error: Invalid value for '--method': Value error, 'magic' is not one "
                                               "of 'equation', 'simulation'. (see asvctl identify --help)")
    with pytest.raises(InputError, match=r"^unknown method 'magic'; use equation or simulation$"):
        identify([p], method="magic")


def test_logs_of_different_sample_intervals_are_refused(tmp_path):
    a = excitation_log(tmp_path / "a.parquet", duration=60)
    d = pd.read_parquet(a)
    d["t"] = d["t"] * 0.5  # the same samples at 20 Hz
    d.to_parquet(tmp_path / "b.parquet", index=False)
    res = runner.invoke(app, ["identify", str(a), str(tmp_path / "b.parquet"), "--out", str(tmp_path / "v.json")])
    msg = " ".join(res.output.split())
    assert res.exit_code == 2 and "different sample intervals (a.parquet 0.1 s, b.parquet 0.05 s)" in msg
    assert not (tmp_path / "v.json").exists()


def test_infinite_values_are_refused(tmp_path):
    a = excitation_log(tmp_path / "a.parquet", duration=60)
    d = pd.read_parquet(a)
    d.loc[7, "u"] = np.inf
    d.to_parquet(a, index=False)
    res = runner.invoke(app, ["identify", str(a), "--out", str(tmp_path / "v.json")])
    assert res.exit_code == 2 and "infinite values in 1 row(s) (rows 7)" in " ".join(res.output.split())


def test_a_poor_fit_is_reported_and_a_good_one_is_not(tmp_path):
    log = excitation_log(tmp_path / "a.parquet", noise=True, duration=300)
    good = identify([log], actuator=False)
    assert max(good.nrmse.values()) < 0.2 and not [n for n in good.notes if n.startswith("warning")]
    # the wrong lever arms: the yaw channel cannot be explained, and the user is told so
    bad = identify([log], a=0.1, b=2.0, actuator=False)
    warnings = [n for n in bad.notes if n.startswith("warning: poor held-out fit")]
    assert max(bad.nrmse.values()) > 0.3 and len(warnings) == 1


def test_identify_says_how_long_a_log_the_target_width_needs(tmp_path):
    """The planning figure against a real longer log: from a 300 s log, the length it predicts for the width the
    600 s log reaches is about the 600 s log's own estimation length (standard errors fall as 1/sqrt(T))."""
    short = identify([excitation_log(tmp_path / "s.parquet", noise=True, duration=300, seed=4)], actuator=False)
    long = identify([excitation_log(tmp_path / "l.parquet", noise=True, duration=600, seed=4)], actuator=False)
    t_long = 0.8 * 600  # the estimation part (the last 20 % is held out)
    for name in ("m11", "m22", "d11", "d22"):
        width = long.log_needed[name]["relative_half_width"]
        rec = short.log_needed[name]
        assert rec["relative_half_width"] == pytest.approx(
            1.96 * short.stderr[THETA.index(name)] / short.theta[THETA.index(name)], rel=1e-12)
        predicted = rec["seconds_needed"] * (rec["target"] / width) ** 2
        assert 0.5 * t_long < predicted < 2.0 * t_long, (name, predicted)
    doc = short.to_dict()["log_needed"]
    assert doc["m11"]["target"] == 0.1 and doc["m11"]["enough"] == (doc["m11"]["relative_half_width"] <= 0.1)


def test_the_segment_sandwich_equals_the_full_sandwich_of_the_whole_jacobian():
    """The profiled, segment-by-segment sandwich (identify._segment_se) against the textbook one on the dense
    Jacobian (identify._cluster_se): shared columns dense, each segment's own columns only in its rows."""
    from asvctl.identify import _cluster_se, _segment_se

    rng = np.random.default_rng(3)
    S, n, P, q = 12, 30, 4, 6
    theta = rng.normal(size=(S, n, P))
    own = rng.normal(size=(S, n, q))
    r = rng.normal(size=(S, n)) * rng.uniform(0.5, 2.0, size=(S, 1))  # unequal segment variances
    J = np.zeros((S * n, P + S * q))
    for s in range(S):
        J[s * n:(s + 1) * n, :P] = theta[s]
        J[s * n:(s + 1) * n, P + s * q:P + (s + 1) * q] = own[s]
    full = _cluster_se(J, r.ravel(), np.repeat(np.arange(S), n))[:P]
    np.testing.assert_allclose(_segment_se(theta, own, r), full, rtol=1e-9)


def test_the_segment_jackknife_equals_refits_without_each_segment():
    """identify._segment_se(jackknife=True) on a linear least-squares problem of the same block shape (shared
    unknowns, each segment's own), against the delete-one-segment jackknife computed by refitting the problem
    with each segment left out: the one-step form is exact there."""
    from asvctl.identify import _segment_se

    rng = np.random.default_rng(4)
    S, n, P, q = 10, 25, 3, 4
    theta = rng.normal(size=(S, n, P))
    own = rng.normal(size=(S, n, q))
    y = rng.normal(size=(S, n)) * rng.uniform(0.5, 2.0, size=(S, 1))

    def fit(keep):
        J = np.zeros((len(keep) * n, P + len(keep) * q))
        for i, s in enumerate(keep):
            J[i * n:(i + 1) * n, :P] = theta[s]
            J[i * n:(i + 1) * n, P + i * q:P + (i + 1) * q] = own[s]
        x = np.linalg.lstsq(J, y[keep].ravel(), rcond=None)[0]
        return x, (y[keep].ravel() - J @ x).reshape(len(keep), n)

    x_all, r = fit(list(range(S)))
    loo = np.array([fit([k for k in range(S) if k != s])[0][:P] for s in range(S)])
    dev = loo - loo.mean(0)
    jack = np.sqrt(np.diag(dev.T @ dev) * (S - 1) / S)
    np.testing.assert_allclose(_segment_se(theta, own, r, jackknife=True), jack, rtol=1e-8)
    assert (jack > _segment_se(theta, own, r)).all()  # wider than the sandwich with 10 segments for 3 unknowns


def test_the_block_levenberg_marquardt_finds_scipys_least_squares_optimum():
    """identify._block_lm on a small nonlinear fit with the same block-arrow shape (a shared decay rate and
    gain, three start values per segment) against scipy.optimize.least_squares run to a tight tolerance;
    the bounded case holds the gain at its upper bound, as least_squares does."""
    from scipy.optimize import least_squares

    from asvctl.identify import _block_lm, _per_segment

    rng = np.random.default_rng(7)
    S, L, P, q = 9, 20, 2, 3
    t = np.linspace(0.0, 2.0, L)
    true = np.array([1.3, 0.8])
    own_true = rng.normal(size=(S, q))

    def model(x):  # residual order (sample, segment, channel) as identify's
        rate, gain = x[:2]
        nu = x[P:P + 3 * S].reshape(S, 3)
        wave = np.sin(t[:, None] + np.arange(3)[None, :])[:, None, :]  # (L, 1, 3)
        return np.exp(-rate * t)[:, None, None] * nu[None] + gain * wave + 0.2 * gain ** 2 * wave ** 2

    data = model(np.concatenate([true, own_true.ravel()])) + 0.01 * rng.normal(size=(L, S, 3))

    def resid(x):
        return (model(x) - data).ravel()

    def blocks(x):
        eps = 1e-7
        base = resid(x)
        cols = []
        for j in range(len(x)):
            d = np.zeros_like(x)
            d[j] = eps
            cols.append((resid(x + d) - base) / eps)
        J = np.stack(cols, axis=1)  # (m, n_x)
        jt = np.stack([_per_segment(J[:, j], S) for j in range(P)], axis=-1)
        je = np.stack([np.stack([_per_segment(J[:, P + 3 * s + c], S)[s] for c in range(3)], axis=-1)
                       for s in range(S)])
        return jt, je

    x0 = np.concatenate([[1.0, 1.0], np.ones(3 * S)])
    for upper in (np.array([np.inf, np.inf]), np.array([np.inf, 0.7])):
        lower = np.array([1e-6, 1e-6])
        x, r, _ = _block_lm(resid, blocks, x0, lower, upper, P, S, q)
        ref = least_squares(resid, np.clip(x0, np.r_[lower, [-np.inf] * 3 * S], np.r_[upper, [np.inf] * 3 * S]),
                            bounds=(np.r_[lower, [-np.inf] * 3 * S], np.r_[upper, [np.inf] * 3 * S]),
                            ftol=1e-14, xtol=1e-14, gtol=1e-14)
        assert 0.5 * r @ r <= ref.cost * (1 + 1e-8), (0.5 * r @ r, ref.cost)
        np.testing.assert_allclose(x[:P], ref.x[:P], rtol=1e-5)
    assert x[1] == 0.7  # held on its bound


def test_the_written_intervals_stay_within_what_the_quantity_can_be():
    """intervals_95 of a reverse efficiency near 1 ends at 1 and a lag's starts at 0, as the actuator record's."""
    from asvctl.identify import IdentificationResult
    from asvctl.model import VesselParams

    p = VesselParams()
    res = IdentificationResult(p, p.theta, p.theta * 0.01, p.theta, {}, 1.0, "simulation", [], [],
                               {"reverse_efficiency": (0.99, 0.05), "thrust_lag": (0.02, 0.05)}, "linear", 0, True,
                               False)
    res.interval_factor = 2.0
    iv = res.intervals()
    assert iv["reverse_efficiency"] == pytest.approx((0.89, 1.0))
    assert iv["thrust_lag"] == pytest.approx((0.0, 0.12))
    assert iv["m11"] == pytest.approx((p.m11 * 0.98, p.m11 * 1.02))


def test_the_compiled_batch_simulation_is_the_numpy_one(monkeypatch):
    """identify's batched RK4 in C (identify_rk4.c) against its NumPy path, on parameter sets with different
    masses, drags, quadratic drag, reverse efficiencies and lags, bias forces and a current: the same numbers."""
    import asvctl.identify as idf

    rng = np.random.default_rng(0)
    G, S, L = 6, 30, 40
    names = [*idf.THETA_NAMES, *idf.QUAD_NAMES, "reverse_efficiency", "thrust_lag"]
    X = np.column_stack([rng.uniform(20, 40, G), rng.uniform(30, 50, G), rng.uniform(3, 6, G), rng.uniform(5, 10, G),
                         rng.uniform(5, 10, G), rng.uniform(1, 3, G), rng.uniform(0, 3, (G, 3)),
                         [0.8, 0.8, 0.6, 0.6, 1.0, 0.8], [0.2, 0.2, 0.2, 0.0, 0.3, 0.2]])
    starts = np.arange(S + 1) * L
    segs = {"h": rng.uniform(0.09, 0.11, (L, S)), "tau_pos": rng.normal(0, 3, (L, 3, S)),
            "tau_neg": rng.normal(0, 1, (L, 3, S)), "cmd_pos": rng.normal(0, 2, (L * S, 3)),
            "cmd_neg": rng.normal(0, 1, (L * S, 3)), "starts": starts,
            "index": starts[None, :S] + np.arange(L)[:, None], "cur": rng.normal(0, 0.05, (L, 2, S))}
    NU0, B = rng.normal(0, 0.2, (G, S, 3)), rng.normal(0, 0.3, (G, S, 3))
    assert idf._rk4_kernel() is not None  # a C compiler is on this machine
    for cur in (segs["cur"], None):
        for cols in (6, 9, 11):
            sg = {**segs, "cur": cur}
            compiled = idf._simulate_many(X[:, :cols], NU0, B, sg, names[:cols])
            monkeypatch.setattr(idf, "_RK4", [None])
            numpy_path = idf._simulate_many(X[:, :cols], NU0, B, sg, names[:cols])
            monkeypatch.undo()
            assert compiled.shape == (L, G, S, 3)
            np.testing.assert_allclose(compiled, numpy_path, rtol=0, atol=1e-12)
            assert np.abs(numpy_path).max() > 0.1


def test_a_damaged_compiled_kernel_in_the_cache_is_rebuilt_and_an_unwritable_cache_is_not_an_error(tmp_path):
    """A cached library cut short (loading it would crash the process with a bus error) is found by its
    recorded checksum and rebuilt; a cache folder that cannot be written makes the compiled paths fall back to
    NumPy with a warning that names ASVCTL_CACHE_DIR, not fail."""
    import os
    import subprocess
    import sys

    code = "from asvctl.identify import _rk4_kernel; print(_rk4_kernel() is not None)"
    env = {**os.environ, "ASVCTL_CACHE_DIR": str(tmp_path / "cache")}
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert first.stdout.strip() == "True", first.stderr
    (lib,) = (tmp_path / "cache").glob("identify-rk4-*.so")
    lib.write_bytes(lib.read_bytes()[:5000])
    again = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert again.returncode == 0 and again.stdout.strip() == "True", again.stderr
    env["ASVCTL_CACHE_DIR"] = "/proc/asvctl-nope"
    code = ("import warnings; warnings.simplefilter('always'); import asvctl.identify as i; "
            "print(i._rk4_kernel() is None)")
    ro = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert ro.returncode == 0 and ro.stdout.strip() == "True", ro.stderr
    assert "the compile cache /proc/asvctl-nope cannot be written" in ro.stderr and "ASVCTL_CACHE_DIR" in ro.stderr
