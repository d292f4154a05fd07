"""ROS 1 ``.bag`` and ROS 2 (sqlite3 / mcap) bag reading and writing.

This package is the only place in the project that imports ``rosbags``. Readers yield the ROS-free
stream of :mod:`mcl.recording`: scans (sensor_msgs/LaserScan) with the odometry pose of the base
interpolated at each scan stamp, from /tf (``odom -> ... -> base``) or nav_msgs/Odometry, and the
laser mount from /tf_static.

ROS 1 bags whose index is missing or damaged (a recording that was killed, a ``.bag.active``
file, a truncated copy) are read record by record from the start; the stream then ends with a
:class:`~mcl.errors.RecordingError` at the point where the data stops.

Modules: :mod:`.reader` (RosbagRecording, open_rosbag), :mod:`.writer` (write_rosbag),
:mod:`.tf` (transforms and the /tf graph), :mod:`.ros1_raw` (ROS 1 bags without an index),
:mod:`.ros2_salvage` and :mod:`.mcap_raw` (truncated mcap / sqlite3 bags), :mod:`.storage`
(which bag a path names; the rosbags reader), :mod:`.common` (names shared by them).
"""

from __future__ import annotations

from .reader import RosbagRecording, open_rosbag
from .writer import write_rosbag

__all__ = ["RosbagRecording", "open_rosbag", "write_rosbag"]
