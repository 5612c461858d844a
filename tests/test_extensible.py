"""The open core: plant vs model, registries and plug-ins, the library `track`, layering, no global side effects."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from asvctl.controllers import ControlContext, Controller, make_controller
from asvctl.controllers.pid import PIDGains
from asvctl.errors import InputError
from asvctl.evaluate import compare, metrics, run_tracking, track
from asvctl.logs import read_log
from asvctl.model import VesselParams, save_vessel
from asvctl.sim import DT, Simulator
from asvctl.trajectories import Sinusoid, make_trajectory

ROOT = Path(__file__).resolve().parents[1]
HEAVY = VesselParams(m11=18.0, m22=30.0, d11=9.0, d22=12.0)  # a plant unlike the Roboat model


def _cli(args, cwd, env_extra=None, timeout=300):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "asvctl", *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=timeout)


# -- plant vs model ----------------------------------------------------------------------------

class Spy(Controller):
    """Zero thrust; remembers the model it was given."""

    name = "spy"

    def reset(self, ctx):
        super().reset(ctx)
        self.given = ctx.params

    def act(self, t, q):
        return np.array([1.0, 1.0, 0.5, -0.5])


def test_the_plant_is_simulated_and_the_model_is_given_to_the_controller():
    spy = Spy()
    log = run_tracking(spy, Sinusoid(), plant=HEAVY, model=VesselParams(), duration=5)
    assert spy.given == VesselParams()
    # replaying the applied thrusts through an independent simulator of the plant gives the logged states
    sim = Simulator(HEAVY, backend="numpy")
    sim.reset(log.data[["x", "y", "psi", "u", "v", "r"]].to_numpy()[0])
    for k, f in enumerate(log.data[["f1", "f2", "f3", "f4"]].to_numpy()[:-1]):
        sim.step(f)
        np.testing.assert_allclose(sim.state[0], log.data.iloc[k + 1][["x", "y", "psi", "u", "v", "r"]].to_numpy(),
                                   atol=1e-12)
    assert log.meta["plant"]["m11"] == 18.0 and log.meta["vessel"]["m11"] == 12.0
    # the same thrusts on the model would have gone elsewhere
    other = run_tracking(Spy(), Sinusoid(), plant=VesselParams(), duration=5)
    assert abs(other.data["u"].iloc[-1] - log.data["u"].iloc[-1]) > 0.01


def test_track_command_takes_plant_and_vessel_and_records_both(tmp_path):
    save_vessel(tmp_path / "boat.json", HEAVY)
    save_vessel(tmp_path / "model.json", VesselParams())
    res = _cli(["track", "--plant", "boat.json", "--vessel", "model.json", "--duration", "5", "-o", "a.parquet"],
               tmp_path)
    assert res.returncode == 0, res.stderr
    meta = read_log(tmp_path / "a.parquet").meta
    assert meta["plant"]["m11"] == 18.0 and meta["vessel"]["m11"] == 12.0
    assert meta["plant_file"] == "boat.json" and meta["vessel_file"] == "model.json"
    assert "--plant boat.json" in meta["command"]
    # without --plant the plant is the vessel (the behaviour before the split)
    res = _cli(["track", "--vessel", "boat.json", "--duration", "5", "-o", "b.parquet"], tmp_path)
    meta = read_log(tmp_path / "b.parquet").meta
    assert meta["plant"] == meta["vessel"] and meta["plant"]["m11"] == 18.0 and meta["plant_file"] == "boat.json"


def test_a_model_mismatch_costs_the_pid_tracking_accuracy():
    matched = track("pid", "sinusoid", plant=HEAVY, vessel=HEAVY, duration=30).metrics.mean_error
    mismatched = track("pid", "sinusoid", plant=HEAVY, vessel=VesselParams(), duration=30).metrics.mean_error
    assert mismatched > 1.2 * matched


def test_compare_records_plant_and_vessel(tmp_path):
    res = compare(["pid"], "line", scenario="calm", repeats=1, plant=HEAVY, duration=2, out_dir=tmp_path / "c")
    s = json.loads((tmp_path / "c" / "settings.json").read_text())
    assert s["plant"]["m11"] == 18.0 and s["vessel"]["m11"] == 12.0
    assert res.settings["plant"] == s["plant"]


# -- registries --------------------------------------------------------------------------------

def test_make_controller_takes_its_settings_as_keywords_and_specs():
    assert make_controller("pid", kp=(1.0, 1.0, 2.0)).gains == PIDGains(kp=(1.0, 1.0, 2.0))
    assert make_controller("pid:kp=[1,1,2],i_max=0.2").gains == PIDGains(kp=(1.0, 1.0, 2.0), i_max=0.2)
    assert make_controller("nmpc", horizon=20).s.horizon == 20
    assert make_controller("nmpc-offset-free").s.offset_free is True
    with pytest.raises(InputError) as exc:
        make_controller("pid", kq=1)
    assert str(exc.value) == "controller 'pid' has no setting 'kq'; it takes kp, ki, kv, i_max"


def test_trajectory_specs_set_the_family_parameters():
    assert make_trajectory("sinusoid:amplitude=1.5,wavelength=6") == Sinusoid(amplitude=1.5, wavelength=6.0)
    t = np.arange(0, 60, 0.1)
    assert np.abs(make_trajectory("sinusoid:amplitude=1.5")(t)[:, 1]).max() == pytest.approx(1.5, abs=1e-3)
    with pytest.raises(InputError, match=r"^trajectory 'sinusoid': speed must be in \[0.0001, 100\] m/s, got -1.0$"):
        make_trajectory("sinusoid:speed=-1")
    with pytest.raises(InputError, match=r"^'amplitude' in 'sinusoid:amplitude,speed=1' is not key=value \(e.g. sinusoid:speed=0.3\)$"):
        make_trajectory("sinusoid:amplitude,speed=1")


def test_cli_trajectory_parameters_reach_the_log(tmp_path):
    res = _cli(["track", "-t", "sinusoid:amplitude=1.5,wavelength=6", "--duration", "30", "-o", "a.parquet"],
               tmp_path)
    assert res.returncode == 0, res.stderr
    log = read_log(tmp_path / "a.parquet")
    assert log.meta["trajectory"]["amplitude"] == 1.5 and log.meta["trajectory"]["wavelength"] == 6.0
    assert log.data["y_ref"].max() == pytest.approx(1.5, abs=1e-3)


def test_the_example_controller_runs_through_compare(tmp_path):
    """examples/my_controller.py, untouched asvctl: by module:Class on PYTHONPATH, with a setting, and by file."""
    res = _cli(["compare", "pid", "my_controller:PDController", "my_controller:PDController:kp=8",
                "--scenario", "calm", "--repeats", "1", "--duration", "30", "-o", "c"], tmp_path,
               {"PYTHONPATH": str(ROOT / "examples")})
    assert res.returncode == 0, res.stderr
    summary = pd.read_csv(tmp_path / "c" / "summary.csv")
    agg = summary[summary["repeat"] == "aggregate"].set_index("controller")["mean_error"]
    assert list(agg.index) == ["pid", "my_controller:PDController", "my_controller:PDController:kp=8"]
    assert agg["my_controller:PDController"] < 0.1  # it really tracks
    assert agg["my_controller:PDController:kp=8"] != agg["my_controller:PDController"]  # the setting arrived
    res = _cli(["track", "-c", f"{ROOT / 'examples' / 'my_controller.py'}:PDController", "--duration", "10",
                "-o", "t.parquet"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert read_log(tmp_path / "t.parquet").meta["controller"]["name"] == "pd"


def test_an_installed_plugin_is_found_through_its_entry_point(tmp_path):
    """A package declaring [asvctl.controllers] my-pd = my_controller:PDController (a dist-info on the path)."""
    site = tmp_path / "site"
    dist = site / "my_plugin-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[asvctl.controllers]\nmy-pd = my_controller:PDController\n")
    (site / "my_controller.py").write_text((ROOT / "examples" / "my_controller.py").read_text())
    res = _cli(["compare", "my-pd", "--scenario", "calm", "--repeats", "1", "--duration", "10", "-o", "c"],
               tmp_path, {"PYTHONPATH": str(site)})
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "c" / "settings.json").read_text())["controllers"] == ["my-pd"]
    code = ("from asvctl.controllers import controller_names; print(controller_names())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(site)}).stdout
    assert "'my-pd'" in out


def test_compare_accepts_controller_objects_and_names(tmp_path):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        from my_controller import PDController
    finally:
        sys.path.pop(0)
    res = compare([PDController(), "pid"], "line", scenario="calm", repeats=1, duration=5, out_dir=tmp_path / "c")
    assert list(res.summary["controller"]) == ["pd", "pid"]
    assert (tmp_path / "c" / "pd-line-0.parquet").is_file()
    with pytest.raises(InputError, match=r"^each controller may be named once \('pid' twice\)$"):
        compare(["pid", "pid"], "line", out_dir=tmp_path / "d")


def test_bad_plugins_are_one_line_errors(tmp_path):
    for spec, message in [("nosuchmod:X", "error: cannot import nosuchmod for controller 'nosuchmod:X'"),
                          ("json:loads", "error: controller 'json:loads' is <function loads"),
                          ("asvctl.model:Nope", "error: asvctl.model has no 'Nope' (for controller 'asvctl.model:Nope')")]:
        res = _cli(["track", "-c", spec, "-o", "a.parquet"], tmp_path)
        assert res.returncode == 2 and res.stderr.startswith(message), res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


# -- library messages name library arguments; the CLI names flags ------------------------------

def test_library_errors_name_arguments_and_the_cli_names_flags(tmp_path):
    with pytest.raises(InputError, match=r"^repeats must be at least 1, got 0$"):
        compare(["pid"], repeats=0, out_dir=tmp_path / "c")
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "x").write_text("")
    with pytest.raises(InputError, match=r"pass replace=True to replace it"):
        from asvctl.fileio import staged_folder
        with staged_folder(tmp_path / "c", replace=False):
            pass
    res = _cli(["compare", "pid", "--repeats", "0"], tmp_path)
    assert res.stderr.strip() == "error: --repeats must be at least 1, got 0"
    res = _cli(["compare", "pid", "--duration", "1", "-o", "c"], tmp_path)
    assert "pass --force to replace it, or choose another --out" in res.stderr


# -- layering and side effects -------------------------------------------------------------------

def _imports(folder: Path) -> set[str]:
    found = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add(("." * node.level) + node.module)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
    return found


def test_controllers_do_not_import_rl_and_the_shared_layer_imports_neither():
    pkg = ROOT / "asvctl"
    assert not [m for m in _imports(pkg / "controllers") if m.startswith(("..rl", "asvctl.rl"))]
    for low in ("observation.py", "policyfile.py", "model.py", "registry.py"):
        tree = ast.parse((pkg / low).read_text())
        mods = {("." * n.level) + (n.module or "") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not [m for m in mods if m.startswith((".controllers", ".rl", ".evaluate"))], low


def test_no_global_side_effects_in_the_library(tmp_path):
    """report() leaves matplotlib's backend and pyplot alone; the drl controller leaves torch's threads; NMPC the cwd."""
    code = f"""
import os, sys, torch, matplotlib
torch.set_num_threads(2)
backend = dict.__getitem__(matplotlib.rcParams, "backend")  # get_backend() would import pyplot itself
from asvctl.evaluate import compare
from asvctl.report import report
compare(["pid", "drl"], "line", scenario="calm", repeats=1, duration=2, out_dir={str(tmp_path / 'c')!r})
report({str(tmp_path / 'c')!r})
assert "matplotlib.pyplot" not in sys.modules, "pyplot imported"
assert dict.__getitem__(matplotlib.rcParams, "backend") == backend
assert torch.get_num_threads() == 2, torch.get_num_threads()
cwd = os.getcwd()
def no_chdir(path):
    raise AssertionError("os.chdir called")
os.chdir = no_chdir
from asvctl.controllers import ControlContext, make_controller
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory
make_controller("nmpc", horizon=7).reset(ControlContext(VesselParams(), make_trajectory("line"), 0.1))
print("clean")
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={**os.environ, "ASVCTL_CACHE_DIR": str(tmp_path / "cache")}, timeout=300)
    assert res.stdout.strip() == "clean", res.stderr
    assert list((tmp_path / "cache").glob("nmpc-*N7*.so"))  # the build really ran (fresh cache)


def test_the_simulator_chooses_its_backend_once(monkeypatch):
    import asvctl.sim as sim_mod
    from asvctl.disturbances import SCENARIOS

    def no_kernel(*a):
        raise AssertionError("kernel built")

    monkeypatch.setattr(sim_mod._BatchKernel, "get", no_kernel)
    assert Simulator(VesselParams(), SCENARIOS["calm"]).backend == "float"  # one calm vessel: no C kernel
    assert Simulator(VesselParams(thrust_lag=0.2), SCENARIOS["paper"], n=3).backend == "numpy"
    monkeypatch.undo()
    assert Simulator(VesselParams(), SCENARIOS["paper"], n=3, backend="numpy").backend == "numpy"
    with pytest.raises(InputError, match="backend 'float' simulates one linear-model vessel in calm water"):
        Simulator(VesselParams(), SCENARIOS["paper"], backend="float")


def test_the_three_backends_agree():
    from asvctl.disturbances import Scenario

    calm_noise = Scenario(name="n").with_noise(0.0)
    rng = np.random.default_rng(0)
    thrusts = rng.uniform(-6, 6, (100, 4))
    out = {}
    for backend in ("float", "numpy", "compiled"):
        sim = Simulator(VesselParams(), calm_noise, backend=backend)
        sim.reset(np.array([1.0, -2.0, 3.0, 0.1, 0.0, 0.0]))
        for f in thrusts:
            sim.step(f)
        out[backend] = sim.state[0]
    np.testing.assert_allclose(out["float"], out["numpy"], atol=1e-12)
    np.testing.assert_allclose(out["float"], out["compiled"], atol=1e-12)


def test_disturbance_processes_have_reset_and_step():
    from asvctl.disturbances import SCENARIOS, CurrentProcess, Environment, WaveProcess

    sc = SCENARIOS["paper"]
    env = Environment(sc, n=4, seed=5)
    ss = np.random.SeedSequence(5).spawn(4)
    waves, current = WaveProcess(sc.waves), CurrentProcess(sc.current)
    waves.reset(np.random.default_rng(ss[1]), 4)
    current.reset(np.random.default_rng(ss[2]), 4)
    q = np.zeros((6, 4))
    for _ in range(50):
        env.advance(DT, q)
        waves.step(DT, q)
        current.step(DT, q)
    np.testing.assert_array_equal(env.waves.magnitude()[0], waves.magnitude()[0])
    np.testing.assert_array_equal(env.current_speed, current.speed)


def test_dt_is_a_parameter_of_the_controllers():
    """PID at 20 Hz: its integrator uses the run's dt (the log's time step), and it tracks."""
    log = run_tracking(make_controller("pid"), Sinusoid(), dt=0.05, duration=30)
    assert np.diff(log.data["t"]).max() == pytest.approx(0.05)
    assert metrics(log.data).mean_error < 0.05
    with pytest.raises(TypeError):
        ControlContext(VesselParams(), Sinusoid())  # no dt, no run


def test_a_user_trajectory_family_runs_with_its_parameters_from_the_cli(tmp_path):
    """A Trajectory subclass in the user's own file, its fields set on the command line."""
    (tmp_path / "shapes.py").write_text('''
from dataclasses import dataclass
from typing import ClassVar
import numpy as np
from asvctl.trajectories import Trajectory

@dataclass(frozen=True)
class Circle(Trajectory):
    family: ClassVar[str] = "circle"
    radius: float = 2.0
    speed: float = 0.2

    def local_path(self, t):
        w = self.speed / self.radius
        R = self.radius
        return (R * np.sin(w * t), R * (1 - np.cos(w * t)), R * w * np.cos(w * t), R * w * np.sin(w * t),
                -R * w * w * np.sin(w * t), R * w * w * np.cos(w * t))
''')
    res = _cli(["track", "-t", "shapes.py:Circle:radius=1.5", "--duration", "20", "-o", "c.parquet"], tmp_path)
    assert res.returncode == 0, res.stderr
    log = read_log(tmp_path / "c.parquet")
    assert log.meta["trajectory"] == {"family": "circle", "x0": 0.0, "y0": 0.0, "direction": 0.0, "radius": 1.5,
                                      "speed": 0.2}
    assert log.data["y_ref"].max() <= 3.0 + 1e-9 and metrics(log.data).mean_error < 0.1
