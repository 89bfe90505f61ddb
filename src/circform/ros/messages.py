"""Messages to arrays and back, and ROS 2 message definitions for MCAP schemas.

Planar poses ``(x, y, theta)`` travel as ``geometry_msgs/Pose`` with the yaw in the quaternion
``(0, 0, sin(theta/2), cos(theta/2))``.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``theta`` about the vertical axis."""
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, in (-pi, pi]) of a unit quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def set_pose(pose: Any, x: float, y: float, theta: float) -> None:
    """Write a planar pose into a ``geometry_msgs/Pose``."""
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), 0.0
    q = pose.orientation
    q.x, q.y, q.z, q.w = yaw_quaternion(float(theta))


def pose_xyt(pose: Any) -> np.ndarray:
    """``(3,)`` ``[x, y, theta]`` of a ``geometry_msgs/Pose``."""
    q = pose.orientation
    return np.array([pose.position.x, pose.position.y, quaternion_yaw(q.x, q.y, q.z, q.w)])


def stamp_seconds(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + 1e-9 * stamp.nanosec


def set_stamp(stamp: Any, nanoseconds: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time``."""
    stamp.sec, stamp.nanosec = divmod(int(nanoseconds), 1_000_000_000)


# -- message definitions (the ``ros2msg`` schema encoding of MCAP) --------------------------------

PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
SEPARATOR = "=" * 80


def share_dir() -> Path:
    """Where the message wheels install their ``share/<package>/msg/*.msg`` files."""
    return Path(sys.prefix) / "share"


def _msg_text(full_name: str) -> str:
    package, name = full_name.split("/")
    path = share_dir() / package / "msg" / f"{name}.msg"
    return path.read_text()


def _field_types(text: str, package: str) -> list[str]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or re.match(r"^\S+\s+\w+\s*=", line):
            continue  # blank, or a constant
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        base = re.sub(r"<=\d+", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            out.append("std_msgs/Header")
        elif "/" in base:
            out.append(base.replace("/msg/", "/"))
        else:
            out.append(f"{package}/{base}")
    return out


def message_definition(full_name: str) -> str:
    """The full definition of ``pkg/Type`` with its dependencies, as ``ros2 bag`` stores it."""
    main = _msg_text(full_name)
    seen: list[str] = []
    todo = _field_types(main, full_name.split("/")[0])
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        todo.extend(_field_types(_msg_text(dep), dep.split("/")[0]))
    parts = [main.rstrip("\n")]
    for dep in seen:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{_msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def type_name(msg_type: Any) -> str:
    """``pkg/Type`` of an rclpy message class (e.g. ``geometry_msgs/Twist``)."""
    package = msg_type.__module__.split(".")[0]
    return f"{package}/{msg_type.__name__}"
