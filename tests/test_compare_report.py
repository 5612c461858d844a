"""compare and report: metrics recomputed from the logs, common random numbers, report files, bad input."""

import json
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.logs import read_log

runner = CliRunner()


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    res = runner.invoke(app, ["compare", "pid", "nmpc", "--trajectory", "sinusoid", "--repeats", "2",
                              "--duration", "15", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "ratio to pid" in res.output
    return out


def test_summary_metrics_match_an_independent_recomputation(folder):
    summary = pd.read_parquet(folder / "summary.parquet")
    runs = summary[summary["repeat"] != "aggregate"]
    for _, row in runs.iterrows():
        d = pd.read_parquet(folder / f"{row.controller}-sinusoid-{row['repeat']}.parquet")
        ex, ey = d.x.to_numpy() - d.x_ref.to_numpy(), d.y.to_numpy() - d.y_ref.to_numpy()
        e = np.sqrt(ex ** 2 + ey ** 2)
        dpsi = np.angle(np.exp(1j * (d.psi.to_numpy() - d.psi_ref.to_numpy())))
        f = d[["f1", "f2", "f3", "f4"]].to_numpy()
        assert row.mean_error == pytest.approx(e.mean(), rel=1e-12)
        assert row.rmse == pytest.approx(np.sqrt((e ** 2).mean()), rel=1e-12)
        assert row.heading_rmse == pytest.approx(np.sqrt((dpsi ** 2).mean()), rel=1e-9)
        assert row.e_ave == pytest.approx(np.sqrt(np.abs(f).sum(axis=1).mean()), rel=1e-12)
        assert row.compute_median_s == pytest.approx(np.median(d.compute_time_s), rel=1e-12)
    agg = summary[summary["repeat"] == "aggregate"].set_index("controller")
    for c in ("pid", "nmpc"):
        assert agg.loc[c, "mean_error"] == pytest.approx(runs[runs.controller == c].mean_error.mean(), rel=1e-12)
    csv = pd.read_csv(folder / "summary.csv")
    assert len(csv) == len(summary) == 6


def _draws(folder, ctrl, r):
    d = read_log(folder / f"{ctrl}-sinusoid-{r}.parquet").data
    speed = np.hypot(d.current_u, d.current_v)  # the current's speed and inertial direction do not depend on the vessel
    direction = np.angle(np.exp(1j * (d.psi + np.arctan2(d.current_v, d.current_u))))
    noise = np.column_stack([d[f"{c}_meas"] - d[c] for c in ("x", "y", "u", "v", "r")]
                            + [np.angle(np.exp(1j * (d.psi_meas - d.psi)))])
    return speed.to_numpy(), direction, noise


def test_common_random_numbers_within_a_repeat_and_not_across(folder):
    for r in (0, 1):
        s_pid, d_pid, n_pid = _draws(folder, "pid", r)
        s_mpc, d_mpc, n_mpc = _draws(folder, "nmpc", r)
        np.testing.assert_allclose(s_pid, s_mpc, atol=1e-12)
        moving = s_pid > 1e-3  # the direction of a (near-)zero current is numerically meaningless
        assert moving.sum() > 0.5 * len(moving)
        np.testing.assert_allclose(np.angle(np.exp(1j * (d_pid - d_mpc)))[moving], 0, atol=1e-9)
        np.testing.assert_allclose(n_pid, n_mpc, atol=1e-9)
    s0, d0, n0 = _draws(folder, "pid", 0)
    s1, d1, n1 = _draws(folder, "pid", 1)
    assert np.abs(s0 - s1).max() > 1e-3 and np.abs(n0 - n1).max() > 1e-3


def test_settings_record_the_run(folder):
    s = json.loads((folder / "settings.json").read_text())
    assert s["controllers"] == ["pid", "nmpc"] and s["repeats"] == 2 and s["scenario"]["name"] == "paper"
    assert len(set(s["repeat_seeds"])) == 2


def test_report_writes_figures_html_and_markdown(folder):
    figures = ("repeats", "states", "thrust", "disturbances", "compute", "metrics", "pareto")  # the paper's, and ours
    assert runner.invoke(app, ["report", str(folder), "--svg"]).exit_code == 0
    for f in figures:
        assert (folder / f"{f}.svg").read_text().lstrip().startswith("<?xml") and f"[SVG]({f}.svg)" in \
            (folder / "report.md").read_text()
    res = runner.invoke(app, ["report", str(folder)])  # without --svg: PNGs only, and no stale SVG left behind
    assert res.exit_code == 0, res.output
    for name in [f"{f}.png" for f in figures] + ["report.html", "report.md"]:
        assert (folder / name).stat().st_size > 1000, name
    assert not list(folder.glob("*.svg")) and "[SVG]" not in (folder / "report.md").read_text()
    page = (folder / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 7 and "src=\"repeats.png\"" not in page
    assert page.count("<figcaption>") == 7 and "T1, T2" in page and "+-f_max" in page and "Pareto front" in page
    assert "whose unit is sqrt(N) (the paper writes &#x27;N&#x27;)" in page
    md = (folder / "report.md").read_text()
    assert "| paper: nmpc" not in md and "| pid |" in md  # a 15 s run is not the paper's 60 s
    from asvctl.folders import load_compare
    from asvctl.report import _tables

    settings, summary, _ = load_compare(folder)
    assert _tables({**settings, "duration": None}, summary)[1][0][0] == "paper: nmpc"  # the paper's length: shown
    assert _tables({**settings, "duration": None, "plant_file": "boat.json"}, summary)[1] == []
    assert "verdict by mean error (lower is better): deploy " in md and "Pareto front of mean error vs mean thrust" in md


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_report_html_loads_all_images_in_headless_chromium(folder, tmp_path):
    runner.invoke(app, ["report", str(folder)])
    dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                          "--disable-background-networking", "--disable-component-update", "--disable-sync",
                          f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000", "--dump-dom",
                          (folder / "report.html").as_uri()], capture_output=True, text=True, timeout=120)
    assert 'data-images-loaded="true"' in dom.stdout and 'data-image-count="7"' in dom.stdout, dom.stderr[-2000:]


@pytest.mark.parametrize("args, message", [
    (["compare", "pid", "lqr"], "error: unknown controller 'lqr'; use one of pid, excitation, nmpc, nmpc-offset-free, drl, hybrid or package.module:Class"),
    (["compare", "pid", "--trajectory", "spiral"], "error: unknown trajectory 'spiral'; use one of sinusoid, c-curve, line"),
    (["compare", "drl", "--policy", "missing.pt"], "error: policy file missing.pt does not exist; pass --policy (or policy= in a controller spec) with a file "
                                                    "written by `asvctl train`"),
])
def test_compare_bad_input(tmp_path, args, message):
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and message in " ".join(res.output.split())
    assert not (tmp_path / "o" / "summary.parquet").exists()


def test_report_refuses_empty_and_foreign_folders(tmp_path):
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "holds no compare folder" in " ".join(res.output.split())
    (tmp_path / "settings.json").write_text('{"schema": "something/else"}')
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "is not a compare folder" in " ".join(res.output.split())
    res = runner.invoke(app, ["report", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "does not exist" in " ".join(res.output.split())


def test_compare_refuses_a_policy_trained_for_another_vessel(tmp_path):
    from asvctl.model import VesselParams, save_vessel

    save_vessel(tmp_path / "v.json", VesselParams(f_max=4.0))
    res = runner.invoke(app, ["compare", "drl", "nmpc", "--vessel", str(tmp_path / "v.json"), "--duration", "2",
                              "--out", str(tmp_path / "o")])
    msg = " ".join(res.output.split())
    assert res.exit_code == 2 and "trained for f_max = 6 N but the vessel model has f_max = 4 N" in msg
    assert not list((tmp_path / "o").glob("*.parquet"))


def test_report_reads_a_folder_written_before_the_failure_metrics(tmp_path):
    import pandas as pd

    from asvctl.evaluate import compare
    from asvctl.report import report

    compare(["pid"], "line", scenario="calm", repeats=1, duration=3, out_dir=tmp_path / "c")
    s = pd.read_parquet(tmp_path / "c" / "summary.parquet")
    old = s.drop(columns=["max_error", "frac_beyond_half_m", "left_corridor"])
    old.to_parquet(tmp_path / "c" / "summary.parquet", index=False)
    old.to_csv(tmp_path / "c" / "summary.csv", index=False)
    # as such a folder was written: no checksums of its summaries, no seed purpose
    (tmp_path / "c" / "sha256.json").unlink()
    settings = json.loads((tmp_path / "c" / "settings.json").read_text())
    del settings["seed_purpose"]
    (tmp_path / "c" / "settings.json").write_text(json.dumps(settings))
    files = report(tmp_path / "c")
    md = files["md"].read_text()
    assert "max error, mean over repeats [m]" in md and "| pid |" in md and "–" in md.split("| pid |")[1].splitlines()[0]


def test_the_report_names_the_policy_files():
    """One policy for several controllers, one each, or none: report.md says which file each used."""
    from asvctl.report import _policy_note

    assert _policy_note({"policy": "a.pt"}) == "a.pt"
    assert _policy_note({"policy": None, "policies": {"hybrid": "d.pt", "drl": "d.pt"}}) == "d.pt (hybrid, drl)"
    assert _policy_note({"policy": None, "policies": {"drl[a]": "a.pt", "drl[b]": "b.pt"}}) == "drl[a]: a.pt; drl[b]: b.pt"
    assert _policy_note({"policy": None, "policies": None}) == "none (no controller with a policy)"


def test_a_compare_without_policies_says_so(folder):
    assert runner.invoke(app, ["report", str(folder)]).exit_code == 0
    assert "Policy: none (no controller with a policy)." in (folder / "report.md").read_text()


def test_a_simulated_log_beside_a_field_log_is_also_reported_as_measured(tmp_path):
    """report of a folder holding a field log (states = the measurements) and a simulated one under `paper`: the
    simulated log gets a second row over its measured columns, equal to the field log made from those same
    measurements, and a note says why."""
    from asvctl.controllers import make_controller
    from asvctl.logs import MEAS, STATE, write_log
    from asvctl.loop import run_tracking
    from asvctl.metrics import log_metrics
    from asvctl.trajectories import make_trajectory

    log = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper", seed=3, duration=8)
    write_log(tmp_path / "sim.parquet", log.data, log.meta)
    field = log.data.drop(columns=MEAS).assign(**{s: log.data[m].to_numpy() for s, m in zip(STATE, MEAS)})
    write_log(tmp_path / "field.parquet", field, {**log.meta, "field_log": True})
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "report.md").read_text()
    field_error = log_metrics(type(log)(field, log.meta)).mean_error
    true_error = log_metrics(log).mean_error
    assert abs(field_error - true_error) > 1e-4  # the noise makes them differ
    assert f"| sim (as measured) | {field_error:.4f} |" in md and f"| field | {field_error:.4f} |" in md
    assert f"| sim | {true_error:.4f} |" in md and "The rows '(as measured)' take a simulated log's measured" in md


def test_a_bad_second_trajectory_is_refused_before_the_first_runs(tmp_path):
    from asvctl.errors import InputError
    from asvctl.evaluate import compare_many

    rows = []
    with pytest.raises(InputError, match="unknown trajectory 'nosuch'; use one of sinusoid"):
        compare_many(["pid"], ["sinusoid", "nosuch"], repeats=1, duration=3, out_dir=tmp_path / "c",
                     progress=rows.append)
    assert rows == [] and not (tmp_path / "c").exists()  # no run of the first, nothing written
