"""``asvctl import``: a boat's recording (a ROS 2 or ROS 1 bag, a CSV or Parquet table) to a field log.

Data flow, top to bottom: a reader gives two time series, the **states** (pose and body velocities,
already in asvctl's frames) and the **commands** (four thrusts in N), each on its own clock;
:func:`resample` puts them on the control period; :func:`import_log` writes the field log
(docs/conventions.md, "Log files") that ``identify``, ``compare --plant`` and ``report`` read.

**Frames** (docs/deploy.md): asvctl's are the paper's (Fossen's): world x north, y east, ψ clockwise
from north seen from above; body x forward, y starboard, r clockwise. ROS (REP 103/105) is ENU world and
FLU body: ``x = y_enu, y = x_enu, ψ = π/2 − yaw_enu, u = u_flu, v = −v_flu, r = −r_flu``
(:func:`from_ros`). A table says its frames in its mapping file; without one it is in asvctl's.

**Time**: a message's header stamp (its acquisition time) where it has one (``nav_msgs/msg/Odometry``),
the bag's record time otherwise (``std_msgs/msg/Float64MultiArray`` has no header). Stamps are kept as
integer nanoseconds until the origin is subtracted, so no float rounding at epoch scale.

**Resampling** (:func:`resample`): the control grid starts at the newest state at or before the first
command (the measurement that command answered) and steps by ``dt``. States are interpolated
linearly (the heading unwrapped first); a grid step whose bracketing states are more than ``max_gap``
apart is dropped, never interpolated across. A command belongs to the control step it was published
in, ``k = floor((t_command - t0) / dt)`` (a command published a few ms after the odometry of step k is
step k's), and holds (zero-order) until the next; a step whose command is older than ``max_gap`` is
dropped, and the grid ends at the last command's step. The dropped steps split the log into segments,
which ``identify`` treats separately.

Bags need the ``field`` extra (``rosbags``); tables need nothing beyond the core install.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import InputError
from .logs import STATE, THRUST
from .model import to_body, wrap_angle

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
THRUST_TYPE = "std_msgs/msg/Float64MultiArray"
GPS_TYPE = "sensor_msgs/msg/NavSatFix"
IMU_TYPE = "sensor_msgs/msg/Imu"
HEADING_TYPE = "std_msgs/msg/Float64"
#: how to install what `import --gps`, bags and `run` need
FIELD_EXTRA = "pip install 'asvctl[field]'"
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: unit -> factor to asvctl's unit, per kind of column
UNITS = {"angle": {"rad": 1.0, "deg": math.pi / 180.0},
         "rate": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
         "speed": {"m/s": 1.0, "knots": 1852.0 / 3600.0, "km/h": 1.0 / 3.6},
         "length": {"m": 1.0},
         "force": {"N": 1.0}}
KIND = {"x": "length", "y": "length", "psi": "angle", "u": "speed", "v": "speed", "r": "rate",
        "f1": "force", "f2": "force", "f3": "force", "f4": "force"}


@dataclass
class Series:
    """Samples on one clock: ``t`` seconds from the recording's origin (strictly increasing), ``values`` (n, k)."""

    t: np.ndarray
    values: np.ndarray
    name: str


@dataclass
class Recording:
    """What a reader found: the states (x, y, psi, u, v, r in asvctl's frames) and the commands (f1..f4, N)."""

    states: Series
    commands: Series
    origin_ns: int  # the recording's first stamp, ns since the Unix epoch (or the table's own zero)
    source: dict = field(default_factory=dict)  # what was read and how, for the log's metadata
    pose_only: bool = False  # u, v are not measured (GPS): derived from the pose on the grid


# ---- frames -----------------------------------------------------------------------------------------------

def yaw_from_quaternion(qx, qy, qz, qw):
    """Yaw (rotation about z) of a quaternion, in its own frame's convention (ENU: counter-clockwise from east)."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def from_ros(x_enu, y_enu, yaw_enu, u_flu, v_flu, r_flu) -> np.ndarray:
    """REP 103/105 (world ENU, body FLU) to asvctl's frames (world NED, body FRD): columns x, y, psi, u, v, r."""
    return np.column_stack([y_enu, x_enu, wrap_angle(np.pi / 2 - np.asarray(yaw_enu, dtype=float)), u_flu,
                            -np.asarray(v_flu, dtype=float), -np.asarray(r_flu, dtype=float)])


def to_ros(q: np.ndarray) -> np.ndarray:
    """asvctl's state rows (x, y, psi, u, v, r) to ROS: x_enu, y_enu, yaw_enu, u_flu, v_flu, r_flu (the inverse)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    return np.column_stack([q[:, 1], q[:, 0], wrap_angle(np.pi / 2 - q[:, 2]), q[:, 3], -q[:, 4], -q[:, 5]])


# ---- readers ----------------------------------------------------------------------------------------------

def _increasing(t_ns: np.ndarray, what: str, table: bool = False) -> None:
    if len(t_ns) > 1 and np.all(t_ns == t_ns[0]):
        raise InputError(f"every stamp of {what} is the same ({t_ns[0]} ns): the publisher did not set its time "
                         "(header.stamp); fix the recorder")
    d = np.diff(t_ns)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        fix = ("sort the rows by time and drop duplicates" if table else
               "fix the recording's clock, or crop past it with --start/--end")
        raise InputError(f"the clock of {what} goes backwards or repeats at {'row' if table else 'message'} {i + 1} "
                         f"({(t_ns[i - 1] - t_ns[0]) * 1e-9:.3f} s then {(t_ns[i] - t_ns[0]) * 1e-9:.3f} s); {fix}")


def is_bag(path: Path) -> bool:
    """A ROS 2 bag folder (metadata.yaml), a ROS 2 storage file (.mcap, .db3) or a ROS 1 bag (.bag)."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or path.suffix.lower() in (".mcap", ".db3", ".bag")


def read_bag(path: Path, odometry: str | None, thrust: str | None, gps: str | None = None,
             imu: str | None = None, heading: str | None = None) -> Recording:
    """Odometry (``nav_msgs/msg/Odometry``, ENU/FLU, header stamps) or GPS fixes with an IMU, and thrusts
    (``Float64MultiArray``, record times)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(f"reading a ROS bag needs the field extra: {FIELD_EXTRA}") from None
    bag = path
    if path.is_file() and path.suffix.lower() in (".mcap", ".db3") and (path.parent / "metadata.yaml").is_file():
        bag = path.parent  # a storage file inside a bag folder: the folder is the bag
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for a damaged or foreign file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path} is not a readable ROS bag ({type(exc).__name__}: {first}); pass a bag "
                         "folder, an .mcap, .db3 or ROS 1 .bag file") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        shown = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"

        def pick(topic: str | None, flag: str, msgtype: str):
            if topic is None:
                raise InputError(f"name the {msgtype} topic with {flag} TOPIC; the bag has {shown}")
            if topic not in topics:
                raise InputError(f"{flag} {topic}: the bag has no such topic; it has {shown}")
            if topics[topic] != msgtype:
                raise InputError(f"{flag} {topic} is {topics[topic]}; {flag} needs {msgtype}")
            return [c for c in reader.connections if c.topic == topic]

        if gps is not None:
            if odometry is not None:
                raise InputError("give --odometry or --gps with --imu (or --heading), not both")
            if (imu is None) == (heading is None):
                raise InputError(f"--gps needs --imu TOPIC ({IMU_TYPE}) or --heading TOPIC ({HEADING_TYPE}, degrees "
                                 f"clockwise from north) for the heading, one of them; the bag has {shown}")
            source = (pick(imu, "--imu", IMU_TYPE) if imu is not None else pick(heading, "--heading", HEADING_TYPE))
            return _read_gps(path, reader, pick(gps, "--gps", GPS_TYPE), source, pick(thrust, "--thrust", THRUST_TYPE),
                             gps, imu or heading, thrust, bag, compass=heading is not None)
        if imu is not None or heading is not None:
            raise InputError("--imu and --heading go with --gps; --odometry carries its own heading and yaw rate")
        odo_conn = pick(odometry, "--odometry", ODOMETRY_TYPE)
        cmd_conn = pick(thrust, "--thrust", THRUST_TYPE)
        stamps, rows = [], []
        for conn, _, raw in reader.messages(connections=odo_conn):
            m = reader.deserialize(raw, conn.msgtype)
            p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
            stamps.append(_stamp(m))
            rows.append((p.x, p.y, yaw_from_quaternion(o.x, o.y, o.z, o.w), tw.linear.x, tw.linear.y, tw.angular.z))
        cmd_ns, cmds = _commands(reader, cmd_conn, thrust)
    except InputError:
        raise
    except Exception as exc:  # a damaged message: rosbags' deserialisers raise what the bytes make them raise
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: a message cannot be read ({type(exc).__name__}: {first}); the bag is damaged: "
                         "record it again, or import the part before the damage (ros2 bag convert)") from None
    finally:
        reader.close()
    if not stamps:
        raise InputError(f"--odometry {odometry} has no messages in {path}")
    odo_ns = np.asarray(stamps, dtype=np.int64)
    _increasing(odo_ns, f"{odometry} (header stamps)")
    origin = int(min(odo_ns[0], cmd_ns[0]))
    raw = np.asarray(rows, dtype=float)
    states = Series((odo_ns - origin) * 1e-9, from_ros(*raw.T), odometry)
    commands = Series((cmd_ns - origin) * 1e-9, cmds, thrust)
    return Recording(states, commands, origin, {
        "kind": _bag_kind(bag), "topics": {"odometry": odometry, "thrust": thrust},
        "message_types": [ODOMETRY_TYPE, THRUST_TYPE], "time": {"odometry": "header stamp", "thrust": "record time"},
        "frames": ROS_FRAMES})


ROS_FRAMES = ("ROS REP 103/105 (ENU world, FLU body) converted: x = y_enu, y = x_enu, psi = pi/2 - yaw_enu, "
              "u = u_flu, v = -v_flu, r = -r_flu")


def _bag_kind(bag: Path) -> str:
    return "ros1-bag" if bag.suffix.lower() == ".bag" else "ros2-bag"


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _commands(reader, conns, thrust: str) -> tuple[np.ndarray, np.ndarray]:
    """The thrust messages: record times [ns] and (n, 4) thrusts; refused when empty, short or out of order."""
    cmd_t, cmds = [], []
    for conn, t_rec, raw in reader.messages(connections=conns):
        data = np.asarray(reader.deserialize(raw, conn.msgtype).data, dtype=float)
        if data.shape != (4,):
            raise InputError(f"--thrust {thrust}: message {len(cmds) + 1} has {data.size} values; asvctl needs "
                             "4 (f1..f4 in N, in asvctl's thruster order: docs/deploy.md)")
        cmd_t.append(int(t_rec))
        cmds.append(data)
    if not cmds:
        raise InputError(f"--thrust {thrust} has no messages in this bag")
    cmd_ns = np.asarray(cmd_t, dtype=np.int64)
    _increasing(cmd_ns, f"{thrust} (record times)")
    return cmd_ns, np.asarray(cmds, dtype=float)


def _read_gps(path, reader, gps_conn, imu_conn, cmd_conn, gps, imu, thrust, bag, compass: bool = False) -> Recording:
    """GPS fixes to a local tangent plane (pymap3d, origin the first fix), heading and yaw rate from the IMU
    (ENU/FLU) at the fixes' stamps; the body velocities are left to :func:`velocities_from_pose`."""
    try:
        import pymap3d
    except ImportError:
        raise InputError(f"--gps needs pymap3d, in the field extra: {FIELD_EXTRA}") from None
    fixes, fix_t = [], []
    for conn, _, raw in reader.messages(connections=gps_conn):
        m = reader.deserialize(raw, conn.msgtype)
        if int(m.status.status) < 0:  # STATUS_NO_FIX
            continue
        fix_t.append(_stamp(m))
        fixes.append((m.latitude, m.longitude, m.altitude))
    imu_t, imu_rows = [], []
    for conn, t_rec, raw in reader.messages(connections=imu_conn):
        m = reader.deserialize(raw, conn.msgtype)
        if compass:  # a compass heading [deg] clockwise from north (MAVROS's compass_hdg): ENU yaw, rate later
            imu_t.append(int(t_rec))
            imu_rows.append((math.pi / 2 - math.radians(float(m.data)), math.nan))
            continue
        o = m.orientation
        imu_t.append(_stamp(m))
        imu_rows.append((yaw_from_quaternion(o.x, o.y, o.z, o.w), m.angular_velocity.z))
    cmd_ns, cmds = _commands(reader, cmd_conn, thrust)
    for name, flag, seq in ((gps, "--gps", fix_t), (imu, "--heading" if compass else "--imu", imu_t)):
        if not seq:
            raise InputError(f"{flag} {name} has no messages (with a fix) in {path}")
    fix_ns, imu_ns = np.asarray(fix_t, dtype=np.int64), np.asarray(imu_t, dtype=np.int64)
    _increasing(fix_ns, f"{gps} (header stamps)")
    _increasing(imu_ns, f"{imu} ({'record times' if compass else 'header stamps'})")
    geo = np.asarray(fixes, dtype=float)
    lat0, lon0, alt0 = (float(v) for v in geo[0])
    east, north, _ = pymap3d.geodetic2enu(geo[:, 0], geo[:, 1], geo[:, 2], lat0, lon0, alt0)
    origin = int(min(fix_ns[0], imu_ns[0], cmd_ns[0]))
    tf, ti = (fix_ns - origin) * 1e-9, (imu_ns - origin) * 1e-9
    imu_arr = np.asarray(imu_rows, dtype=float)
    yaw = np.interp(tf, ti, np.unwrap(imu_arr[:, 0]))  # the IMU at each fix's stamp
    rate = np.interp(tf, ti, imu_arr[:, 1])  # NaN from a compass: from the heading, on the grid
    nan = np.full(len(tf), np.nan)
    states = Series(tf, from_ros(east, north, yaw, nan, nan, rate), gps)
    commands = Series((cmd_ns - origin) * 1e-9, cmds, thrust)
    key = "heading" if compass else "imu"
    return Recording(states, commands, origin, {
        "kind": _bag_kind(bag), "topics": {"gps": gps, key: imu, "thrust": thrust},
        "message_types": [GPS_TYPE, HEADING_TYPE if compass else IMU_TYPE, THRUST_TYPE],
        "time": {"gps": "header stamp", key: "record time" if compass else "header stamp", "thrust": "record time"},
        "frames": ROS_FRAMES, "gps_origin": {"latitude": lat0, "longitude": lon0, "altitude": alt0},
        "velocities": f"from the pose: {VELOCITY_SMOOTHER}"}, pose_only=True)


#: how u and v are derived from a pose (GPS): per segment, on the control grid
VELOCITY_SMOOTHER = ("Savitzky-Golay derivative of x and y (window 9 steps, quadratic; shorter at a segment's "
                     "ends), rotated into the body frame by psi")


def velocities_from_pose(data: pd.DataFrame, dt: float) -> pd.DataFrame:
    """u, v (and r where it is missing: a compass) from the pose of each segment (gaps in ``t``):
    :data:`VELOCITY_SMOOTHER`."""
    d = data.copy()
    cuts = np.flatnonzero(np.diff(d.t.to_numpy()) > 1.5 * dt) + 1
    xd, yd, rd = (np.concatenate([_derivative(part, dt) for part in np.split(d[c].to_numpy(), cuts)])
                  for c in ("x", "y", "psi"))  # psi is continuous (resample unwraps it)
    d["u"], d["v"] = to_body(d.psi.to_numpy(), xd, yd, ops=np)
    if d.r.isna().any():
        d["r"] = rd
    return d


def _derivative(x: np.ndarray, dt: float) -> np.ndarray:
    """Savitzky-Golay derivative (window 9 steps, quadratic; shorter for a short segment, 0 under 3 samples)."""
    from scipy.signal import savgol_filter

    w = min(9, len(x) if len(x) % 2 else len(x) - 1)
    if w < 3:
        return np.zeros(len(x))
    return savgol_filter(x, w, 2, deriv=1, delta=dt, mode="interp")


def load_mapping(path: Path | None) -> dict:
    """A table's mapping file (TOML/YAML/JSON): ``[time]``, ``[columns]``, ``[units]``, ``[frames]``, ``[thrust]``."""
    if path is None:
        return {}
    from .fileio import read_table_file

    try:
        data = read_table_file(path, "mapping")
    except InputError as exc:
        raise InputError(str(exc).replace("--config", "--mapping"), argument="mapping") from None
    extra = sorted(set(data) - set(MAPPING_KEYS))
    if extra:
        raise InputError(f"--mapping {path}: unknown section(s) {', '.join(extra)}; use {', '.join(MAPPING_KEYS)}")
    for section, keys in MAPPING_KEYS.items():
        if section not in data:
            continue
        if not isinstance(data[section], dict):
            raise InputError(f"--mapping {path}: [{section}] must be a table")
        if keys is not None:
            wrong = sorted(set(data[section]) - set(keys))
            if wrong:
                raise InputError(f"--mapping {path}: [{section}] has unknown key(s) {', '.join(wrong)}; it takes "
                                 f"{', '.join(keys)}")
        if section != "thrust":
            for key, value in data[section].items():
                if not isinstance(value, str):
                    raise InputError(f"--mapping {path}: [{section}] {key} must be a string, got "
                                     f"{type(value).__name__}")
    return data


#: a mapping file's sections and the keys each takes (None: asvctl's column names, checked where used)
MAPPING_KEYS = {"time": ("column", "unit"), "columns": None, "units": None, "frames": ("world", "body"),
                "thrust": ("table",)}


def _pwm_table(spec: Any, path) -> tuple[np.ndarray, np.ndarray]:
    table = spec.get("table") if isinstance(spec, dict) else None
    try:
        arr = np.asarray(table, dtype=float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 2 or not np.all(np.isfinite(arr)):
        raise InputError(f"--mapping {path}: [thrust] table must be rows [value, newtons], at least two, e.g. "
                         "[[1100, -6.0], [1500, 0.0], [1900, 6.0]]")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise InputError(f"--mapping {path}: [thrust] table's values must increase row by row")
    return arr[:, 0], arr[:, 1]


def read_table(path: Path, mapping: dict, mapping_path: Path | None) -> Recording:
    """A CSV or Parquet table: states and commands from named columns, in the units and frames ``mapping`` (from
    ``mapping_path``) says; its ``[thrust]`` table is applied by :func:`import_log`, as for a bag."""
    where = f"--mapping {mapping_path}" if mapping_path else "the table (no --mapping: asvctl's own names)"
    try:
        df = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
    except Exception as exc:  # pandas and pyarrow raise several types for a damaged or foreign file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path} is not a readable {'Parquet' if path.suffix.lower() == '.parquet' else 'CSV'} "
                         f"table ({type(exc).__name__}: {first})") from None
    if df.empty:
        raise InputError(f"{path} has no rows")
    time_spec = mapping.get("time", {})
    t_col = time_spec.get("column", "t")
    unit = time_spec.get("unit", "s")
    if unit not in TIME_UNITS:
        raise InputError(f"{where}: time unit {unit!r} is not one of {', '.join(TIME_UNITS)}")
    cols = {name: mapping.get("columns", {}).get(name, name) for name in (*STATE, *THRUST)}
    unknown = sorted(set(mapping.get("columns", {})) - set(cols))
    if unknown:
        raise InputError(f"{where}: [columns] names {', '.join(unknown)}; asvctl's columns are "
                         f"{', '.join(cols)}")
    missing = [f"{src} (for {name})" if src != name else name for name, src in [("t", t_col), *cols.items()]
               if src not in df.columns]
    if missing:
        raise InputError(f"{path}: no column {', '.join(missing)}; it has {', '.join(map(str, df.columns))}; "
                         "name the columns in a --mapping file (docs/deploy.md)")
    values = {}
    for name, src in [("t", t_col), *cols.items()]:
        v = pd.to_numeric(df[src], errors="coerce").to_numpy(dtype=float)
        if not np.all(np.isfinite(v)):
            row = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError(f"{path}: column {src} has a missing or non-numeric value at row {row + 1}")
        values[name] = v
    units = mapping.get("units", {})
    for name, u in units.items():
        if name not in KIND:
            raise InputError(f"{where}: [units] names {name}; asvctl's columns are {', '.join(KIND)}")
        table = UNITS[KIND[name]]
        if u not in table:
            raise InputError(f"{where}: unit {u!r} for {name} is not one of {', '.join(table)}")
        values[name] = values[name] * table[u]
    frames = mapping.get("frames", {})
    world, body = frames.get("world", "ned"), frames.get("body", "frd")
    if world not in ("ned", "enu") or body not in ("frd", "flu"):
        raise InputError(f"{where}: [frames] world must be ned or enu and body frd or flu, got {world!r}, {body!r}")
    x, y, psi, u, v, r = (values[c] for c in STATE)
    if world == "enu":
        x, y, psi = y, x, np.pi / 2 - psi
    if body == "flu":
        v, r = -v, -r
    raw_t = df[t_col]
    if pd.api.types.is_integer_dtype(raw_t):  # integer stamps (epoch us, ns): exact, in integer arithmetic
        ticks, ns_per_tick = raw_t.to_numpy(dtype=np.int64), int(round(1e9 * TIME_UNITS[unit]))
        t_ns, origin_ns = (ticks - ticks[0]) * ns_per_tick, int(ticks[0]) * ns_per_tick
    else:  # the first stamp subtracted in the table's own unit, before any scaling
        stamps = values["t"]
        t_ns = np.round((stamps - stamps[0]) * TIME_UNITS[unit] * 1e9).astype(np.int64)
        origin_ns = int(round(stamps[0] * TIME_UNITS[unit] * 1e9))
    _increasing(t_ns, f"{path} (column {t_col})", table=True)
    tt = t_ns * 1e-9
    step = float(np.median(np.diff(tt))) if len(tt) > 1 else 0.0
    if len(tt) > 1 and not 1e-4 <= step <= 10.0:
        raise InputError(f"{path}: the median step of column {t_col} is {step:g} s read as {unit}; is the unit "
                         "right? say it in the mapping's [time] unit (s, ms, us or ns)")
    states = Series(tt, np.column_stack([x, y, wrap_angle(psi), u, v, r]), "states")
    commands = Series(tt.copy(), np.column_stack([values[c] for c in THRUST]), "commands")
    return Recording(states, commands, origin_ns, {
        "kind": "parquet-table" if path.suffix.lower() == ".parquet" else "csv-table",
        "mapping": mapping or None, "mapping_file": str(mapping_path) if mapping_path else None,
        "time": f"column {t_col} [{unit}]", "frames": f"world {world}, body {body}" +
        (" converted to NED/FRD" if (world, body) != ("ned", "frd") else "")})


# ---- the control grid -------------------------------------------------------------------------------------

@dataclass
class Resampled:
    data: pd.DataFrame  # t (from the grid's start), x..r, f1..f4: the kept control steps
    t0: float  # the grid's start, seconds from the recording's origin
    steps: int  # grid steps in the recording's span
    dropped_state_gap: int
    dropped_command_gap: int
    segments: int


def resample(rec: Recording, dt: float, max_gap: float, start: float | None = None,
             end: float | None = None) -> Resampled:
    """The recording on the control grid (see the module's docstring for the rules)."""
    ts, S = rec.states.t, rec.states.values.copy()
    tc, C = rec.commands.t, rec.commands.values
    lo = -np.inf if start is None else start
    hi = np.inf if end is None else end
    keep_s, keep_c = (ts >= lo) & (ts <= hi), (tc >= lo) & (tc <= hi)
    if keep_s.sum() < 2 or not keep_c.any():
        if start is None and end is None:
            raise InputError(f"the recording has {len(ts)} state and {len(tc)} command samples; a log needs at "
                             "least two states and a command")
        raise InputError(f"--start/--end leave {int(keep_s.sum())} state and {int(keep_c.sum())} command samples; "
                         "widen them (seconds from the recording's first message)")
    ts, S, tc, C = ts[keep_s], S[keep_s], tc[keep_c], C[keep_c]
    S[:, 2] = np.unwrap(S[:, 2])
    first = np.searchsorted(ts, tc[0], side="right") - 1  # the newest state at or before the first command
    t0 = float(ts[max(first, 0)])
    # the grid ends at the step of the last command (a command held past the end would be a guess)
    t_last = min(ts[-1], t0 + math.floor((tc[-1] - t0) / dt + 1e-6) * dt)
    n = int(math.floor((t_last - t0) / dt + 1e-9)) + 1
    if n < 1:
        raise InputError("the states and the commands do not overlap in time; check the topics or columns")
    k = np.arange(n)
    tg = t0 + k * dt
    # states: linear interpolation, never across a gap
    i = np.clip(np.searchsorted(ts, tg, side="right") - 1, 0, len(ts) - 2)
    exact = np.isclose(ts[i], tg, rtol=0, atol=1e-9) | np.isclose(ts[i + 1], tg, rtol=0, atol=1e-9)
    ok_state = (tg >= ts[0] - 1e-9) & (tg <= ts[-1] + 1e-9) & ((ts[i + 1] - ts[i] <= max_gap + 1e-9) | exact)
    w = np.clip((tg - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)[:, None]
    states = (1 - w) * S[i] + w * S[i + 1]
    # commands: the step each was published in, held until the next
    kc = np.floor((tc - t0) / dt + 1e-6).astype(np.int64)
    valid = kc >= 0
    kc, Cv = kc[valid], C[valid]
    j = np.searchsorted(kc, k, side="right") - 1  # the last command published in or before step k
    has = j >= 0
    age = np.where(has, (k - kc[np.clip(j, 0, None)]) * dt, np.inf)
    ok_cmd = has & (age < max_gap - 1e-9)
    ok = ok_state & ok_cmd
    if not ok.any():
        raise InputError("no control step has both a state and a command within --max-gap; check the topics or "
                         "columns, or raise --max-gap")
    thrust = Cv[np.clip(j, 0, None)]  # (the heading stays continuous, unwrapped, as a track log's is)
    data = pd.DataFrame(np.column_stack([k * dt, states, thrust])[ok], columns=["t", *STATE, *THRUST])
    kept = k[ok]
    segments = 1 + int(np.sum(np.diff(kept) > 1))
    return Resampled(data, t0, n, int(np.sum(~ok_state)), int(np.sum(ok_state & ~ok_cmd)), segments)


# ---- the command ------------------------------------------------------------------------------------------

@dataclass
class ImportResult:
    path: Path
    rows: int
    segments: int
    meta: dict


def import_log(source, out, *, odometry: str | None = None, thrust: str | None = None, mapping=None,
               gps: str | None = None, imu: str | None = None, heading: str | None = None, dt: float = 0.1,
               max_gap: float = 0.5,
               start: float | None = None, end: float | None = None, command: str | None = None) -> ImportResult:
    """Read ``source`` (a bag, or a CSV/Parquet table with ``mapping``), resample it, write the field log ``out``."""
    from . import checks
    from .logs import make_meta, write_log

    checks.number("dt", dt, low=0.001, high=10.0, unit="s")
    checks.number("max_gap", max_gap, low=dt, high=3600.0, unit="s")
    for name, value in (("start", start), ("end", end)):
        if value is not None:
            checks.number(name, value, low=0.0, high=1e7, unit="s")
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end {end:g} must be after --start {start:g}", argument="end")
    src = Path(source)
    if not src.exists():
        from .fileio import not_a_file

        raise InputError(f"{src} {not_a_file(src)}; pass a bag folder, an .mcap/.db3/.bag file or a CSV/Parquet table")
    checks.output_file(out)
    if Path(out).suffix.lower() != ".parquet":
        raise InputError(f"--out {out}: a field log is a Parquet file; name it .parquet", argument="out")
    spec = load_mapping(Path(checks.input_file(mapping, "mapping", "--mapping"))) if mapping is not None else {}
    thrust_table = _pwm_table(spec["thrust"], mapping) if "thrust" in spec else None
    if is_bag(src):
        if set(spec) - {"thrust"}:  # a bag's thrust topic in PWM or RPM: the mapping's [thrust] table, nothing else
            raise InputError(f"--mapping {mapping}: a bag takes only a [thrust] table (PWM/RPM -> N); its topics "
                             "are named by --odometry (or --gps/--imu) and --thrust", argument="mapping")
        rec = read_bag(src, odometry, thrust, gps, imu, heading)
    elif src.is_file() and src.suffix.lower() in (".csv", ".parquet", ".txt"):
        if any(v is not None for v in (odometry, thrust, gps, imu, heading)):
            raise InputError("--odometry, --gps, --imu, --heading and --thrust name a bag's topics; a table's columns "
                             "are named in --mapping")
        rec = read_table(src, spec, Path(mapping) if mapping is not None else None)
    else:
        raise InputError(f"{src}: not a bag (a folder with metadata.yaml, .mcap, .db3, .bag) nor a table "
                         "(.csv, .parquet)")
    if thrust_table is not None:  # PWM or RPM to N, linear between the rows, held at the ends
        rec.commands.values = np.column_stack([np.interp(c, *thrust_table) for c in rec.commands.values.T])
        rec.source["thrust_table"] = np.column_stack(thrust_table).tolist()
    res = resample(rec, dt, max_gap, start, end)
    if rec.pose_only:
        res.data = velocities_from_pose(res.data, dt)
    meta = make_meta(field_log=True, command=command, dt=dt, controller={"name": "unknown (imported)"},
                     imported={**rec.source, "source": str(src), "dt": dt, "max_gap": max_gap, "start": start,
                               "end": end, "t0_unix_ns": rec.origin_ns + int(round(res.t0 * 1e9)),
                               "grid_steps": res.steps, "rows": len(res.data), "segments": res.segments,
                               "dropped_steps": {"state_gap": res.dropped_state_gap,
                                                 "command_gap": res.dropped_command_gap}})
    path = write_log(out, res.data, meta)
    return ImportResult(path, len(res.data), res.segments, meta)
