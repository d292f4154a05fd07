"""Message types, topics and names shared by the bag readers and the writer."""

from __future__ import annotations

from typing import NamedTuple

LASERSCAN_TYPES = frozenset({"sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan"})
ODOMETRY_TYPES = frozenset({"nav_msgs/msg/Odometry", "nav_msgs/Odometry"})
TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage", "tf/msg/tfMessage",
                      "tf/tfMessage"})
TF_TOPICS = ("/tf", "tf")
TF_STATIC_TOPICS = ("/tf_static", "tf_static")
WRITE_FORMATS = ("ros1", "sqlite3", "mcap")

TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"
NS = 1_000_000_000


class SeqConnection(NamedTuple):
    id: int
    topic: str
    msgtype: str
    msgdef: str
    md5sum: str
    msgcount: int


def normalize_msgtype(name: str) -> str:
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def normalize_topic(name: str) -> str:
    lead = "/" if name.startswith("/") else ""
    return lead + "/".join(x for x in name.split("/") if x)



def first_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0]
