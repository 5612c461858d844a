"""`asvctl import`: ROS 2 bags (MCAP, sqlite3) and tables to field logs, checked against the simulated run.

The bags are written here with `rosbags` from a simulated excitation run, by hand in ROS's frames (ENU world,
FLU body; REP 103/105), odometry at 20 Hz with header stamps and jittered record times, thrusts at 10 Hz
published 5-35 ms after the odometry they answer. Nothing here uses asvctl's own frame conversion.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.logs import read_log, to_field_log

pytest.importorskip("rosbags")

runner = CliRunner()
EPOCH_NS = 1_765_000_000 * 1_000_000_000  # a recording made in December 2025
ODOM, THRUST = "/boat/odom", "/boat/thrust_cmd"


@pytest.fixture(scope="module")
def sim_log():
    """A 200 s multilevel excitation run under `paper`, as the boat would log it (measured states)."""
    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.trajectories import make_trajectory

    log = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"), scenario="paper",
                       seed=3, duration=200)
    return to_field_log(log).data.reset_index(drop=True)


def _ros_rows(d: pd.DataFrame) -> np.ndarray:
    """asvctl's (NED/FRD) states as ROS ENU/FLU rows, by hand: x_enu, y_enu, yaw_enu, u, v_flu, r_flu."""
    return np.column_stack([d.y, d.x, math.pi / 2 - d.psi, d.u, -d.v, -d.r])


def _odometry_20hz(d: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns from the first) and ROS rows at 20 Hz: the 10 Hz rows and midpoints between them."""
    ros = _ros_rows(d)
    ros[:, 2] = np.unwrap(ros[:, 2])
    mid = 0.5 * (ros[:-1] + ros[1:])
    rows = np.empty((2 * len(ros) - 1, 6))
    rows[0::2], rows[1::2] = ros, mid
    stamps = np.arange(len(rows), dtype=np.int64) * 50_000_000
    return stamps, rows


def write_bag(path, d: pd.DataFrame, storage: str = "mcap", gap: tuple[float, float] | None = None,
              seed: int = 0, odom_type: str = "nav_msgs/msg/Odometry", backwards_at: int | None = None):
    """A ROS 2 bag of the run ``d``: odometry at 20 Hz (header stamps exact, record times 1-4 ms later) and
    thrusts at 10 Hz (record times 5-35 ms after their step's odometry). ``gap``: (start, end) seconds with no
    odometry. ``backwards_at``: the odometry message whose stamp goes back 0.1 s."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(seed)
    stamps, rows = _odometry_20hz(d)
    if gap is not None:
        keep = ~((stamps * 1e-9 > gap[0]) & (stamps * 1e-9 < gap[1]))
        stamps, rows = stamps[keep], rows[keep]
    recorded = stamps.copy()  # the bag's record times follow the true clock
    if backwards_at is not None:
        stamps = stamps.copy()
        stamps[backwards_at] -= 150_000_000
    msgs = []  # (record time, topic, message)
    for s, s_rec, (xe, ye, yaw, u, v, r) in zip(stamps, recorded, rows):
        stamp = T["builtin_interfaces/msg/Time"](sec=int((EPOCH_NS + s) // 10**9), nanosec=int((EPOCH_NS + s) % 10**9))
        header = T["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=stamp, frame_id="odom")
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=xe, y=ye, z=0.0),
                                           orientation=T["geometry_msgs/msg/Quaternion"](
                                               x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
        twist = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=u, y=v, z=0.0),
                                             angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=r))
        if odom_type == "nav_msgs/msg/Odometry":
            msg = T["nav_msgs/msg/Odometry"](
                header=header, child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
        else:
            msg = T["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
        msgs.append((EPOCH_NS + int(s_rec) + int(rng.integers(1_000_000, 4_000_000)), ODOM, msg))
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    for k, f in enumerate(d[["f1", "f2", "f3", "f4"]].to_numpy()):
        t_rec = EPOCH_NS + k * 100_000_000 + int(rng.integers(5_000_000, 35_000_000))
        msgs.append((t_rec, THRUST, T["std_msgs/msg/Float64MultiArray"](layout=layout, data=f.astype(float))))
    msgs.sort(key=lambda m: m[0])
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        path = path.with_suffix(".bag")
        writer, serialize = Writer1(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer as w:
        conns = {ODOM: w.add_connection(ODOM, odom_type, typestore=ts),
                 THRUST: w.add_connection(THRUST, "std_msgs/msg/Float64MultiArray", typestore=ts)}
        for t_rec, topic, msg in msgs:
            w.write(conns[topic], int(t_rec), serialize(msg, msg.__msgtype__))
    return path


def _import(*args):
    return runner.invoke(app, ["import", *map(str, args)])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3", "ros1"])
def test_a_bag_imports_to_the_simulated_log_and_identifies_the_same(tmp_path, sim_log, storage):
    bag = write_bag(tmp_path / "run", sim_log, storage)
    res = _import(bag, "--odometry", ODOM, "--thrust", THRUST, "--out", tmp_path / "imported.parquet")
    assert res.exit_code == 0, res.output
    assert "in 1 segment" in res.output
    got = read_log(tmp_path / "imported.parquet")
    assert got.meta["field_log"] is True and got.meta["imported"]["topics"] == {"odometry": ODOM, "thrust": THRUST}
    assert got.meta["imported"]["kind"] == ("ros1-bag" if storage == "ros1" else "ros2-bag")
    assert got.meta["imported"]["t0_unix_ns"] == EPOCH_NS
    d = got.data
    assert len(d) == len(sim_log)
    np.testing.assert_allclose(d.t, sim_log.t, atol=1e-9)
    np.testing.assert_allclose(d[["x", "y"]], sim_log[["x", "y"]], atol=1e-3)  # 1 mm
    dpsi = np.angle(np.exp(1j * (d.psi - sim_log.psi)))
    assert np.abs(dpsi).max() < 1e-3  # 1 mrad
    np.testing.assert_allclose(d[["u", "v", "r"]], sim_log[["u", "v", "r"]], atol=1e-3)  # 1 mm/s
    np.testing.assert_array_equal(d[["f1", "f2", "f3", "f4"]], sim_log[["f1", "f2", "f3", "f4"]])
    # identify from both: the same estimates within 2 %
    from asvctl.identify import identify
    from asvctl.logs import write_log

    write_log(tmp_path / "sim.parquet", sim_log)
    a = identify([tmp_path / "sim.parquet"], actuator=False, model="linear")
    b = identify([tmp_path / "imported.parquet"], actuator=False, model="linear")
    np.testing.assert_allclose(b.theta, a.theta, rtol=0.02)


def test_a_gap_in_the_odometry_splits_the_log_and_is_never_interpolated(tmp_path, sim_log):
    bag = write_bag(tmp_path / "gap", sim_log.iloc[:600], gap=(20.02, 23.0))
    assert _import(bag, "--odometry", ODOM, "--thrust", THRUST, "--out", tmp_path / "g.parquet").exit_code == 0
    d = read_log(tmp_path / "g.parquet").data
    # the odometry stops after 20.0 s and resumes at 23.0 s (a 3 s gap, over --max-gap 0.5): steps 20.1..22.9 dropped
    assert not ((d.t > 20.05) & (d.t < 22.95)).any() and np.isclose(d.t, 20.0).any() and np.isclose(d.t, 23.0).any()
    assert len(d) == 600 - 29
    keep = sim_log.iloc[:600].set_index(sim_log.t.iloc[:600].round(6))
    np.testing.assert_allclose(d[["x", "y"]], keep.loc[d.t.round(6), ["x", "y"]], atol=1e-3)
    meta = read_log(tmp_path / "g.parquet").meta["imported"]
    assert meta["segments"] == 2 and meta["dropped_steps"]["state_gap"] == 29
    from asvctl.identify import load_pieces

    est, val, *_ = load_pieces([tmp_path / "g.parquet"], 0.0, "auto")
    assert len(est) == 2  # identification's own segmentation sees the two pieces


def test_start_and_end_crop(tmp_path, sim_log):
    bag = write_bag(tmp_path / "crop", sim_log.iloc[:400])
    assert _import(bag, "--odometry", ODOM, "--thrust", THRUST, "--start", "5", "--end", "25",
                   "--out", tmp_path / "c.parquet").exit_code == 0
    d = read_log(tmp_path / "c.parquet").data
    assert d.t.iloc[0] == pytest.approx(0.0) and len(d) == 200  # steps at 5.0 ... 24.9 s of the recording
    start = sim_log.set_index(sim_log.t.round(6)).loc[5.0]
    assert d.x.iloc[0] == pytest.approx(start.x, abs=1e-3) and d.f1.iloc[0] == start.f1


def test_a_csv_with_a_mapping_in_degrees_knots_enu_milliseconds_and_pwm(tmp_path, sim_log):
    d = sim_log.iloc[:300]
    ros = _ros_rows(d)
    pwm = 1500 + d[["f1", "f2", "f3", "f4"]].to_numpy() / 6.0 * 400  # a linear ESC: 1100 us = -6 N, 1900 us = +6 N
    table = pd.DataFrame({"stamp_ms": 1.765e12 + d.t.to_numpy() * 1000, "east": ros[:, 0], "north": ros[:, 1],
                          "yaw_deg": np.degrees(ros[:, 2]), "surge_kn": ros[:, 3] / 0.514444,
                          "sway_kn": ros[:, 4] / 0.514444, "yaw_rate_dps": np.degrees(ros[:, 5]),
                          **{f"pwm{i}": pwm[:, i - 1] for i in range(1, 5)}})
    table.to_csv(tmp_path / "boat.csv", index=False)
    (tmp_path / "map.toml").write_text(
        '[time]\ncolumn = "stamp_ms"\nunit = "ms"\n\n'
        '[columns]\nx = "east"\ny = "north"\npsi = "yaw_deg"\nu = "surge_kn"\nv = "sway_kn"\nr = "yaw_rate_dps"\n'
        'f1 = "pwm1"\nf2 = "pwm2"\nf3 = "pwm3"\nf4 = "pwm4"\n\n'
        '[units]\npsi = "deg"\nu = "knots"\nv = "knots"\nr = "deg/s"\n\n'
        '[frames]\nworld = "enu"\nbody = "flu"\n\n'
        '[thrust]\ntable = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]\n')
    res = _import(tmp_path / "boat.csv", "--mapping", tmp_path / "map.toml", "--out", tmp_path / "t.parquet")
    assert res.exit_code == 0, res.output
    got = read_log(tmp_path / "t.parquet").data
    assert len(got) == len(d)
    np.testing.assert_allclose(got[["x", "y", "u", "v", "r"]], d[["x", "y", "u", "v", "r"]], atol=1e-6)
    assert np.abs(np.angle(np.exp(1j * (got.psi - d.psi)))).max() < 1e-6  # ms stamps at epoch scale: sub-us rounding
    np.testing.assert_allclose(got[["f1", "f2", "f3", "f4"]], d[["f1", "f2", "f3", "f4"]], atol=1e-9)


def test_integer_microsecond_stamps_at_epoch_scale_put_every_command_on_its_step(tmp_path, sim_log):
    """Epoch microseconds (1.7e15) as integers: subtracted exactly, so no command lands a step early (float
    seconds at epoch scale have 0.24 us resolution)."""
    d = sim_log.iloc[:300].assign(t=lambda d: 1_765_800_000_000_000 + (d.t * 1e6).round().astype("int64"))
    d.to_csv(tmp_path / "us.csv", index=False)
    (tmp_path / "us.toml").write_text('[time]\ncolumn = "t"\nunit = "us"\n')
    assert _import(tmp_path / "us.csv", "--mapping", tmp_path / "us.toml", "--out", tmp_path / "u.parquet").exit_code == 0
    got = read_log(tmp_path / "u.parquet").data
    assert len(got) == 300
    np.testing.assert_array_equal(got[["f1", "f2", "f3", "f4"]], sim_log.iloc[:300][["f1", "f2", "f3", "f4"]])


def test_a_table_in_asvctls_own_columns_needs_no_mapping(tmp_path, sim_log):
    sim_log.iloc[:100].to_csv(tmp_path / "own.csv", index=False)
    assert _import(tmp_path / "own.csv", "--out", tmp_path / "o.parquet").exit_code == 0
    np.testing.assert_allclose(read_log(tmp_path / "o.parquet").data.x, sim_log.x.iloc[:100], atol=1e-12)


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory, sim_log):
    return write_bag(tmp_path_factory.mktemp("bags") / "small", sim_log.iloc[:50])


def _one_line(res, message):
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and "Traceback" not in res.output, res.output
    assert message in lines[0], lines[0]


@pytest.mark.parametrize("args, message", [
    (["--thrust", THRUST], "name the nav_msgs/msg/Odometry topic with --odometry TOPIC; the bag has "
                           f"{ODOM} (nav_msgs/msg/Odometry), {THRUST} (std_msgs/msg/Float64MultiArray)"),
    (["--odometry", "/odom", "--thrust", THRUST], f"--odometry /odom: the bag has no such topic; it has {ODOM} ("),
    (["--odometry", THRUST, "--thrust", THRUST], f"--odometry {THRUST} is std_msgs/msg/Float64MultiArray; "
                                                 "--odometry needs nav_msgs/msg/Odometry"),
    (["--odometry", ODOM, "--thrust", THRUST, "--start", "10", "--end", "5"], "--end 5 must be after --start 10"),
    (["--odometry", ODOM, "--thrust", THRUST, "--start", "100"], "--start/--end leave 0 state and 0 command"),
    (["--odometry", ODOM, "--thrust", THRUST, "--dt", "0"], "--dt must be"),
    (["--odometry", ODOM, "--thrust", THRUST, "--mapping", "m.toml"], "--mapping m.toml: mapping file does not exist"),
])
def test_bad_bag_options_are_one_line_errors_and_write_nothing(tmp_path, small_bag, args, message):
    out = tmp_path / "o.parquet"
    _one_line(_import(small_bag, *args, "--out", out), message)
    assert not out.exists() and not list(tmp_path.glob(".o.parquet*"))


def test_bad_bags_are_one_line_errors(tmp_path, sim_log):
    (tmp_path / "junk.mcap").write_bytes(b"not a bag at all")
    _one_line(_import(tmp_path / "junk.mcap", "--odometry", ODOM, "--thrust", THRUST, "--out", tmp_path / "o.parquet"),
              "junk.mcap is not a readable ROS bag")
    back = write_bag(tmp_path / "back", sim_log.iloc[:50], backwards_at=20)
    _one_line(_import(back, "--odometry", ODOM, "--thrust", THRUST, "--out", tmp_path / "o.parquet"),
              f"the clock of {ODOM} (header stamps) goes backwards or repeats at message 21")
    pose = write_bag(tmp_path / "pose", sim_log.iloc[:50], odom_type="geometry_msgs/msg/PoseStamped")
    _one_line(_import(pose, "--odometry", ODOM, "--thrust", THRUST, "--out", tmp_path / "o.parquet"),
              f"--odometry {ODOM} is geometry_msgs/msg/PoseStamped; --odometry needs nav_msgs/msg/Odometry")
    _one_line(_import(tmp_path / "none.mcap", "--out", tmp_path / "o.parquet"), "none.mcap does not exist")
    assert not (tmp_path / "o.parquet").exists()


def test_bad_tables_are_one_line_errors(tmp_path, sim_log):
    sim_log.iloc[:20].drop(columns=["r"]).to_csv(tmp_path / "nor.csv", index=False)
    _one_line(_import(tmp_path / "nor.csv", "--out", tmp_path / "o.parquet"), "nor.csv: no column r; it has t, x,")
    sim_log.iloc[:20].to_csv(tmp_path / "ok.csv", index=False)
    (tmp_path / "bad-unit.toml").write_text('[units]\npsi = "grad"\n')
    _one_line(_import(tmp_path / "ok.csv", "--mapping", tmp_path / "bad-unit.toml", "--out", tmp_path / "o.parquet"),
              "unit 'grad' for psi is not one of rad, deg")
    (tmp_path / "bad-col.toml").write_text('[columns]\nheading = "psi"\n')
    _one_line(_import(tmp_path / "ok.csv", "--mapping", tmp_path / "bad-col.toml", "--out", tmp_path / "o.parquet"),
              "[columns] names heading; asvctl's columns are x, y, psi")
    shuffled = sim_log.iloc[:20].iloc[::-1]
    shuffled.to_csv(tmp_path / "rev.csv", index=False)
    _one_line(_import(tmp_path / "rev.csv", "--out", tmp_path / "o.parquet"),
              "goes backwards or repeats at row 2 (0.000 s then -0.100 s); sort the rows by time and drop duplicates")
    for name, text, message in [  # a mapping's typos and wrong types are named, never ignored
        ("typo-frames", '[frames]\nworl = "enu"\n', "[frames] has unknown key(s) worl; it takes world, body"),
        ("typo-time", '[time]\ncolum = "t"\n', "[time] has unknown key(s) colum; it takes column, unit"),
        ("typo-thrust", '[thrust]\ntabel = [[0, 0], [1, 1]]\n', "[thrust] has unknown key(s) tabel; it takes table"),
        ("list-unit", '[units]\nu = ["knots"]\n', "[units] u must be a string, got list"),
        ("list-col", '[columns]\nx = ["x"]\n', "[columns] x must be a string, got list")]:
        (tmp_path / f"{name}.toml").write_text(text)
        _one_line(_import(tmp_path / "ok.csv", "--mapping", tmp_path / f"{name}.toml", "--out", tmp_path / "o.parquet"),
                  message)
    ms = sim_log.iloc[:20].assign(t=lambda d: (1.7658e12 + d.t * 1000).round())  # ms stamps, no mapping saying so
    ms.to_csv(tmp_path / "ms.csv", index=False)
    _one_line(_import(tmp_path / "ms.csv", "--out", tmp_path / "o.parquet"),
              "the median step of column t is 100 s read as s; is the unit right?")
    _one_line(_import(tmp_path / "ok.csv", "--out", tmp_path / "o.csv"), "a field log is a Parquet file; name it .parquet")
    _one_line(_import(tmp_path / "ok.csv", "--odometry", ODOM, "--out", tmp_path / "o.parquet"),
              "--odometry, --gps, --imu, --heading and --thrust name a bag's topics")
    assert not (tmp_path / "o.parquet").exists()


def test_frames_by_hand():
    """REP 103/105 to asvctl, on hand-computed values: a boat heading north-east (ENU yaw 45 deg, counter-
    clockwise from east) at (east 3, north 4), moving forward 1 m/s and to port 0.5 m/s, turning left."""
    from asvctl.ingest import from_ros, to_ros

    q = from_ros(3.0, 4.0, math.radians(45), 1.0, 0.5, 0.2)[0]
    assert q == pytest.approx([4.0, 3.0, math.radians(45), 1.0, -0.5, -0.2])  # x north, y east, psi from north
    q = from_ros(0.0, 0.0, math.radians(180), 0.0, 0.0, 0.0)[0]  # facing west: 270 deg clockwise from north
    assert q[2] == pytest.approx(-math.pi / 2)
    back = to_ros(np.array([[4.0, 3.0, math.radians(45), 1.0, -0.5, -0.2]]))[0]
    assert back == pytest.approx([3.0, 4.0, math.radians(45), 1.0, 0.5, 0.2])


def test_the_shipped_example_csv_imports_to_the_run_it_was_made_from(tmp_path):
    """examples/field/boat.csv (ENU/FLU, degrees, knots, ms, PWM) against the simulated run it was written from."""
    from pathlib import Path

    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.trajectories import make_trajectory

    root = Path(__file__).resolve().parents[1] / "examples" / "field"
    res = _import(root / "boat.csv", "--mapping", root / "boat-mapping.toml", "--out", tmp_path / "b.parquet")
    assert res.exit_code == 0, res.output
    got = read_log(tmp_path / "b.parquet").data
    run = to_field_log(run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"),
                                    scenario="paper", seed=7, duration=60)).data
    np.testing.assert_allclose(got[["x", "y", "u", "v"]], run[["x", "y", "u", "v"]], atol=2e-5)  # the CSV's rounding
    np.testing.assert_allclose(got.r, run.r, atol=1e-5)
    assert np.abs(np.angle(np.exp(1j * (got.psi - run.psi)))).max() < 1e-5
    np.testing.assert_allclose(got[["f1", "f2", "f3", "f4"]], run[["f1", "f2", "f3", "f4"]], atol=1e-3)


def test_report_of_a_folder_of_logs_gives_the_compares_metrics(tmp_path, sim_log):
    """A folder with a simulated `track` log, the same run as a field log, and an imported table (no reference):
    the report's table holds asvctl.metrics.log_metrics of each, the tracking ones only where there is a
    reference."""
    from asvctl.metrics import log_metrics

    logs = tmp_path / "logs"
    assert runner.invoke(app, ["track", "--duration", "20", "--out", str(logs / "pid.parquet")]).exit_code == 0
    assert runner.invoke(app, ["track", "--duration", "20", "--field-log", "--scenario", "paper",
                               "--out", str(logs / "pid-field.parquet")]).exit_code == 0
    sim_log.iloc[:100][["t", "x", "y", "psi", "u", "v", "r", "f1", "f2", "f3", "f4"]].to_csv(tmp_path / "b.csv",
                                                                                          index=False)
    assert _import(tmp_path / "b.csv", "--out", logs / "boat.parquet").exit_code == 0
    res = runner.invoke(app, ["report", str(logs)])
    assert res.exit_code == 0, res.output
    md = (logs / "report.md").read_text()
    for name in ("pid", "pid-field"):
        m = log_metrics(read_log(logs / f"{name}.parquet"))
        row = next(line for line in md.splitlines() if line.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == f"{m.mean_error:.4f}" and cells[5] == f"{m.mean_thrust:.3f}" and cells[6] == f"{m.e_ave:.3f}"
    row = next(line for line in md.splitlines() if line.startswith("| boat |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    m = log_metrics(read_log(logs / "boat.parquet").__class__(
        read_log(logs / "boat.parquet").data.assign(x_ref=0.0, y_ref=0.0, psi_ref=0.0, u_ref=0.0, v_ref=0.0,
                                                   r_ref=0.0)))
    assert cells[1] == "–" and cells[5] == f"{m.mean_thrust:.3f}"  # effort only: it has no reference
    assert "boat: imported" in md and "pid-field: field log" in md and (logs / "logs.png").stat().st_size > 10000
    page = (logs / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 1


def write_gps_bag(path, d: pd.DataFrame, lat0=42.3601, lon0=-71.0942, compass: bool = False):
    """GPS fixes at 10 Hz (latitude/longitude from the ENU position by the local spherical formula, WGS84 radii
    of curvature at lat0, independent of pymap3d), an IMU at 50 Hz (ENU yaw quaternion, FLU yaw rate,
    interpolated from the run), thrusts at 10 Hz as in write_bag."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(lat0)
    r_n = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)  # prime vertical
    r_m = r_n * (1 - e2) / (1 - e2 * math.sin(phi) ** 2)  # meridian
    north, east = d.x.to_numpy() - d.x.iloc[0], d.y.to_numpy() - d.y.iloc[0]
    lat = lat0 + np.degrees(north / r_m)
    lon = lon0 + np.degrees(east / (r_n * math.cos(phi)))
    t_imu = np.arange(0, d.t.iloc[-1] + 1e-9, 0.02)
    yaw = np.interp(t_imu, d.t, np.unwrap(math.pi / 2 - d.psi.to_numpy()))
    rate = np.interp(t_imu, d.t, -d.r.to_numpy())

    def stamp(t):
        ns = EPOCH_NS + int(round(t * 1e9))
        return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    msgs = []
    for t, la, lo in zip(d.t, lat, lon):
        h = T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="gps")
        fix = T["sensor_msgs/msg/NavSatFix"](header=h, status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                                             latitude=float(la), longitude=float(lo), altitude=0.0,
                                             position_covariance=np.zeros(9), position_covariance_type=0)
        msgs.append((EPOCH_NS + int(round(t * 1e9)) + 2_000_000, "/gps/fix", fix))
    for t, psi in zip(d.t, d.psi) if compass else ():  # a compass: degrees clockwise from north, no header
        msgs.append((EPOCH_NS + int(round(t * 1e9)) + 1_000_000, "/compass",
                     T["std_msgs/msg/Float64"](data=float(np.degrees(psi) % 360.0))))
    for t, y_, r_ in zip(t_imu, yaw, rate) if not compass else ():
        h = T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="imu")
        v3 = T["geometry_msgs/msg/Vector3"]
        imu = T["sensor_msgs/msg/Imu"](header=h, orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(y_ / 2), w=math.cos(y_ / 2)), orientation_covariance=np.zeros(9),
            angular_velocity=v3(x=0.0, y=0.0, z=float(r_)), angular_velocity_covariance=np.zeros(9),
            linear_acceleration=v3(x=0.0, y=0.0, z=0.0), linear_acceleration_covariance=np.zeros(9))
        msgs.append((EPOCH_NS + int(round(t * 1e9)) + 1_000_000, "/imu", imu))
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    for k, f in enumerate(d[["f1", "f2", "f3", "f4"]].to_numpy()):
        msgs.append((EPOCH_NS + k * 100_000_000 + 8_000_000, THRUST,
                     T["std_msgs/msg/Float64MultiArray"](layout=layout, data=f.astype(float))))
    msgs.sort(key=lambda m: m[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {"/gps/fix": w.add_connection("/gps/fix", "sensor_msgs/msg/NavSatFix", typestore=ts),
                 "/imu": w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts),
                 "/compass": w.add_connection("/compass", "std_msgs/msg/Float64", typestore=ts),
                 THRUST: w.add_connection(THRUST, "std_msgs/msg/Float64MultiArray", typestore=ts)}
        for t_rec, topic, msg in msgs:
            w.write(conns[topic], int(t_rec), ts.serialize_cdr(msg, msg.__msgtype__))
    return path


def test_gps_and_imu_give_the_pose_and_the_body_velocities_from_it(tmp_path):
    """A 60 s excitation run without measurement noise (the velocities from the pose are then checked against
    the true ones, not against noise)."""
    pytest.importorskip("pymap3d")
    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.trajectories import make_trajectory

    d = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"), scenario="calm",
                     seed=5, duration=60).data
    bag = write_gps_bag(tmp_path / "gps", d)
    res = _import(bag, "--gps", "/gps/fix", "--imu", "/imu", "--thrust", THRUST, "--out", tmp_path / "g.parquet")
    assert res.exit_code == 0, res.output
    got = read_log(tmp_path / "g.parquet")
    assert got.meta["imported"]["gps_origin"]["latitude"] == pytest.approx(42.3601)
    g = got.data
    assert len(g) == len(d)
    np.testing.assert_allclose(g.x, d.x - d.x.iloc[0], atol=0.01)  # the first fix is the origin; 1 cm
    np.testing.assert_allclose(g.y, d.y - d.y.iloc[0], atol=0.01)
    assert np.abs(np.angle(np.exp(1j * (g.psi - d.psi)))).max() < 1e-3
    np.testing.assert_allclose(g.r, d.r, atol=1e-3)
    for c in ("u", "v"):  # differentiated from the positions: smoothed, so close but not exact
        assert np.sqrt(np.mean((g[c] - d[c]) ** 2)) < 0.02, c
    no_imu = _import(bag, "--gps", "/gps/fix", "--thrust", THRUST, "--out", tmp_path / "n.parquet")
    _one_line(no_imu, "--gps needs --imu TOPIC (sensor_msgs/msg/Imu) or --heading TOPIC (std_msgs/msg/Float64, "
                      "degrees clockwise from north) for the heading, one of them; the bag has /boat/thrust_cmd")
    # a compass instead of the IMU: the yaw rate then from the heading, by the same smoother
    bag = write_gps_bag(tmp_path / "compass", d, compass=True)
    res = _import(bag, "--gps", "/gps/fix", "--heading", "/compass", "--thrust", THRUST, "--out", tmp_path / "c.parquet")
    assert res.exit_code == 0, res.output
    c = read_log(tmp_path / "c.parquet").data
    assert np.abs(np.angle(np.exp(1j * (c.psi - d.psi)))).max() < 5e-3  # record times, 1 ms after the fixes
    # the yaw rate differentiated from a heading: smoothed over 0.9 s, it lags the excitation's steps (0.043 rad/s
    # RMS measured here; an IMU's gyro, above, is exact)
    assert np.sqrt(np.mean((c.r - d.r) ** 2)) < 0.06 and np.sqrt(np.mean((c.u - d.u) ** 2)) < 0.02


def test_a_bags_thrust_in_pwm_through_the_mappings_thrust_table(tmp_path, sim_log):
    d = sim_log.iloc[:100].copy()
    newtons = d[["f1", "f2", "f3", "f4"]].to_numpy()
    pwm = d.copy()
    pwm[["f1", "f2", "f3", "f4"]] = 1500 + newtons / 6.0 * 400
    bag = write_bag(tmp_path / "pwm", pwm)
    (tmp_path / "esc.toml").write_text("[thrust]\ntable = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]\n")
    res = _import(bag, "--odometry", ODOM, "--thrust", THRUST, "--mapping", tmp_path / "esc.toml",
                  "--out", tmp_path / "p.parquet")
    assert res.exit_code == 0, res.output
    np.testing.assert_allclose(read_log(tmp_path / "p.parquet").data[["f1", "f2", "f3", "f4"]], newtons, atol=1e-9)
    (tmp_path / "more.toml").write_text('[thrust]\ntable = [[0, 0], [1, 1]]\n[frames]\nworld = "enu"\n')
    _one_line(_import(bag, "--odometry", ODOM, "--thrust", THRUST, "--mapping", tmp_path / "more.toml",
                      "--out", tmp_path / "q.parquet"), "a bag takes only a [thrust] table (PWM/RPM -> N)")
