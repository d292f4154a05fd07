"""The QoS profiles nav2_amcl uses, as Cyclone DDS QoS (see nav2_ros_common/qos_profiles.hpp
and rclcpp's defaults).

- sensor data: best effort, volatile, keep last N (rclcpp's SensorDataQoS has 5, nav2's 10);
- standard topics (/tf, /initialpose, services): reliable, volatile, keep last 10 (/tf 100);
- latched (/tf_static, /map, /amcl_pose): reliable, transient local, keep last 1 (readers of
  /map keep 3, as nav2's map subscription).

Every profile restricts the data representation to XCDR1 (plain CDR), the only one ROS 2's
type support writes and reads.
"""

from __future__ import annotations

from cyclonedds.core import Policy
from cyclonedds.qos import Qos
from cyclonedds.util import duration

_XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
_RELIABLE = Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))


def sensor_data(depth: int = 5) -> Qos:
    return Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile,
               Policy.History.KeepLast(depth), _XCDR1)


def reliable(depth: int = 10) -> Qos:
    return Qos(_RELIABLE, Policy.Durability.Volatile, Policy.History.KeepLast(depth), _XCDR1)


def latched(depth: int = 1) -> Qos:
    return Qos(_RELIABLE, Policy.Durability.TransientLocal, Policy.History.KeepLast(depth),
               _XCDR1)


def with_user_data(qos: Qos, text: str) -> Qos:
    """``qos`` plus USER_DATA ``text`` (rmw_cyclonedds's ``serviceid=...;`` of services)."""
    return Qos(*qos, Policy.Userdata(text.encode()))
