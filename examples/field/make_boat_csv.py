"""Write ``boat.csv`` and ``boat-mapping.toml``: a boat's own logger, as `asvctl import` meets it.

A simulated 60 s multilevel excitation run under ``paper`` (the Roboat, seed 7), written the way a ROS
boat's logger might: ENU positions [m], yaw in degrees counter-clockwise from east, FLU body velocities in
knots, yaw rate in deg/s, millisecond Unix stamps, and the thrusters' PWM (1100-1900 us, a linear ESC
from -6 N to +6 N). Regenerate with ``python examples/field/make_boat_csv.py``; then
``asvctl import examples/field/boat.csv --mapping examples/field/boat-mapping.toml --out logs/boat.parquet``
gives the run back in asvctl's frames and units (tests/test_ingest.py checks the same conversion).
"""

from pathlib import Path

import numpy as np
import pandas as pd

from asvctl.controllers import make_controller
from asvctl.evaluate import run_tracking
from asvctl.logs import to_field_log
from asvctl.trajectories import make_trajectory

HERE = Path(__file__).resolve().parent
KNOT = 1852.0 / 3600.0

log = to_field_log(run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"),
                                scenario="paper", seed=7, duration=60)).data
pwm = 1500 + log[["f1", "f2", "f3", "f4"]].to_numpy() / 6.0 * 400
table = pd.DataFrame({
    "stamp_ms": 1765800000000 + np.round(log.t.to_numpy() * 1000).astype(np.int64),
    "east_m": log.y.round(5), "north_m": log.x.round(5),
    "yaw_deg": np.degrees(np.pi / 2 - log.psi).round(4),
    "surge_kn": (log.u / KNOT).round(5), "sway_kn": (-log.v / KNOT).round(5),
    "yaw_rate_dps": np.degrees(-log.r).round(4),
    **{f"esc{i}_us": pwm[:, i - 1].round(2) for i in range(1, 5)}})
table.to_csv(HERE / "boat.csv", index=False)
(HERE / "boat-mapping.toml").write_text("""\
# how `asvctl import` reads examples/field/boat.csv (docs/deploy.md, "Tables")
[time]
column = "stamp_ms"
unit = "ms"

[columns]   # asvctl's name = the table's column
x = "east_m"
y = "north_m"
psi = "yaw_deg"
u = "surge_kn"
v = "sway_kn"
r = "yaw_rate_dps"
f1 = "esc1_us"
f2 = "esc2_us"
f3 = "esc3_us"
f4 = "esc4_us"

[units]
psi = "deg"
u = "knots"
v = "knots"
r = "deg/s"

[frames]    # the logger's: ROS's ENU world and FLU body
world = "enu"
body = "flu"

[thrust]    # the ESC's calibration, PWM [us] -> thrust [N], linear between rows
table = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]
""")
print(f"wrote {HERE / 'boat.csv'} ({len(table)} rows) and {HERE / 'boat-mapping.toml'}")
