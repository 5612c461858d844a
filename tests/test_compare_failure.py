"""A run that raises in the middle of a compare: what finished for every controller is kept, and the error
says which run failed and where the rest is (nothing lost, nothing half-written)."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from asvctl.controllers.pid import PIDController
from asvctl.errors import RunFailed
from asvctl.evaluate import compare, compare_many


class FailsLater(PIDController):
    """pid until its ``after``-th step over all runs (one object serves every repeat), then an exception."""

    name = "fails-later"

    def __init__(self, after: int):
        super().__init__()
        self.after, self.calls = after, 0

    def act(self, t, q):
        self.calls += 1
        if self.calls > self.after:
            raise RuntimeError("thruster driver lost")
        return super().act(t, q)


STEPS = 100  # 10 s at 10 Hz


def test_a_failure_in_repeat_2_keeps_repeats_0_and_1_of_every_controller(tmp_path):
    out = tmp_path / "cmp"
    with pytest.raises(RunFailed) as err:
        compare(["pid", FailsLater(after=2 * STEPS + 30)], "sinusoid", repeats=4, duration=10, out_dir=out)
    assert str(err.value).startswith("fails-later failed on repeat 2 (PluginError: the controller "
                                     "'test_compare_failure:FailsLater' "
                                     "raised RuntimeError: thruster driver lost")
    assert str(err.value).endswith(f"the 2 repeats that finished for every controller are in {out} (settings.json "
                                   "says failed); fix the controller and rerun with --force")
    assert sorted(p.name for p in out.glob("*.parquet")) == [
        "fails-later-sinusoid-0.parquet", "fails-later-sinusoid-1.parquet", "pid-sinusoid-0.parquet",
        "pid-sinusoid-1.parquet", "summary.parquet"]  # repeat 2 of pid (it finished) is not kept alone
    settings = json.loads((out / "settings.json").read_text())
    assert settings["repeats"] == 2 and settings["repeats_asked"] == 4 and settings["interrupted"] is True
    assert settings["failed"] == err.value.what
    runs = pd.read_csv(out / "summary.csv")
    assert sorted(runs[runs.repeat.isin(["0", "1"])].controller) == ["fails-later", "fails-later", "pid", "pid"]
    assert not list(tmp_path.glob(".*"))  # no staging folder left


def test_a_failure_before_any_repeat_finished_writes_nothing_and_force_keeps_the_old_folder(tmp_path):
    out = tmp_path / "cmp"
    with pytest.raises(RunFailed, match="no repeat had finished for every controller, so nothing was written"):
        compare(["pid", FailsLater(after=STEPS // 2)], "sinusoid", repeats=2, duration=10, out_dir=out)
    assert not out.exists()
    compare(["pid"], "sinusoid", repeats=1, duration=10, out_dir=out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(RunFailed, match=f"--force replaces a folder only with a complete compare, so {out} was left"):
        compare(["pid", FailsLater(after=STEPS + 10)], "sinusoid", repeats=2, duration=10, out_dir=out, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_compare_many_keeps_the_trajectories_before_the_failing_one(tmp_path):
    out = tmp_path / "many"
    with pytest.raises(RunFailed) as err:
        compare_many(["pid", FailsLater(after=2 * STEPS + 10)], ["sinusoid", "line"], repeats=2, duration=10,
                     out_dir=out)
    assert str(err.value).startswith("fails-later failed on repeat 0 (")
    assert f"on trajectory line; the trajectories and repeats that finished are in {out}" in str(err.value)
    assert json.loads((out / "sinusoid" / "settings.json").read_text())["repeats"] == 2
    assert not (out / "line").exists()  # none of its repeats finished for both
    assert set(pd.read_csv(out / "summary.csv").trajectory) == {"sinusoid"}
    record = json.loads((out / "incomplete.json").read_text())  # the folder says what it lacks
    assert record["finished"] == ["sinusoid"] and record["stopped_on"] == "line"
    assert record["reason"].startswith("fails-later failed on repeat 0 (")
    from typer.testing import CliRunner

    from asvctl.cli import app

    res = CliRunner().invoke(app, ["report", str(out)])  # reports what finished, and says what did not
    assert res.exit_code == 0, res.output
    assert "note: this compare stopped on trajectory line (fails-later failed on repeat 0" in res.output
    assert "not complete: line" in res.output


def test_compare_many_under_force_leaves_a_complete_folder_as_it_was(tmp_path):
    out = tmp_path / "many"
    compare_many(["pid"], ["sinusoid", "line"], repeats=1, duration=10, out_dir=out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(RunFailed, match=f"on trajectory line; --force replaces a folder only with a complete "
                                        f"compare, so {out} was left as it was"):
        compare_many(["pid", FailsLater(after=2 * STEPS + 50)], ["sinusoid", "line"], repeats=2, duration=10,
                     out_dir=out, force=True)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
