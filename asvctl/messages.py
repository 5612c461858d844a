"""The message and key contract with a boat (docs/deploy.md): ROS 2 types in CDR over Zenoh keys.

``nav_msgs/msg/Odometry`` comes in (pose in ENU, twist in FLU, header stamp = acquisition time) on
``asvctl/odom``; a four-value ``std_msgs/msg/Float64MultiArray`` of thrusts [N], in asvctl's order,
goes out on ``asvctl/thrust``. The payloads are exactly what a ROS 2 bag stores and what
``zenoh-bridge-ros2dds`` (or ``rmw_zenoh``) carries for a ROS 2 topic, serialised with ``rosbags``.
Both need the ``field`` extra.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np

from .errors import InputError
from .ingest import FIELD_EXTRA, from_ros, to_ros, yaw_from_quaternion

ODOM_KEY = "asvctl/odom"
THRUST_KEY = "asvctl/thrust"


@lru_cache(maxsize=1)
def _types():
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(f"ROS 2 messages need the field extra: {FIELD_EXTRA}") from None
    return get_typestore(Stores.ROS2_HUMBLE)


def encode_odometry(stamp_ns: int, q: np.ndarray, frame_id: str = "odom", child: str = "base_link") -> bytes:
    """asvctl's state ``q`` (x, y, psi, u, v, r; NED/FRD) as a CDR ``nav_msgs/msg/Odometry`` (ENU/FLU)."""
    ts = _types()
    T = ts.types
    xe, ye, yaw, u, v, r = to_ros(q)[0]
    stamp = T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    msg = T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(xe), y=float(ye), z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=float(u), y=float(v), z=0.0),
                                               angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(r))),
            covariance=np.zeros(36)))
    return bytes(ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def decode_odometry(data: bytes) -> tuple[int, np.ndarray]:
    """A CDR ``nav_msgs/msg/Odometry``: its header stamp [ns] and the state in asvctl's frames."""
    m = _types().deserialize_cdr(data, "nav_msgs/msg/Odometry")
    p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    q = from_ros(p.x, p.y, yaw_from_quaternion(o.x, o.y, o.z, o.w), tw.linear.x, tw.linear.y, tw.angular.z)[0]
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec), q


def encode_thrust(f: np.ndarray) -> bytes:
    """Four thrusts [N] as a CDR ``std_msgs/msg/Float64MultiArray``."""
    ts = _types()
    T = ts.types
    msg = T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                                              data=np.asarray(f, dtype=float).reshape(4))
    return bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


def decode_thrust(data: bytes) -> np.ndarray:
    """The four thrusts of a CDR ``std_msgs/msg/Float64MultiArray`` (a message of another length is refused)."""
    f = np.asarray(_types().deserialize_cdr(data, "std_msgs/msg/Float64MultiArray").data, dtype=float)
    if f.shape != (4,):
        raise ValueError(f"a thrust message has {f.size} values, not 4")
    return f


def check_endpoint(endpoint: str, flag: str) -> str:
    """``tcp/HOST:PORT`` (or ``udp/...``), the Zenoh locator form; refused with the form otherwise."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    if proto not in ("tcp", "udp") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"{flag} {endpoint!r} is not a Zenoh endpoint; write it as tcp/HOST:PORT, e.g. "
                         "tcp/127.0.0.1:7447")
    return endpoint


def open_session(*, listen: str | None = None, connect: str | None = None):
    """A Zenoh peer session on the given endpoint, multicast scouting off (nothing beyond the endpoint)."""
    try:
        import zenoh
    except ImportError:
        raise InputError(f"talking to a boat over Zenoh needs the field extra: {FIELD_EXTRA}") from None
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh raises its own error for an endpoint in use or unreachable
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        where = listen or connect
        raise InputError(f"cannot open a Zenoh session on {where} ({first}); is the port in use, or the "
                         "address wrong?") from None
