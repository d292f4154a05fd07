"""The ROS 2 message types the node and the player exchange, as Cyclone DDS IDL structs.

Each struct carries the DDS type name ROS 2 gives the message
(``<package>::msg::dds_::<Type>_``), so a Cyclone DDS participant built from these is a peer of
any ROS 2 node: the payloads are plain CDR, byte-identical to what rosidl's type support (and
rosbags' ``serialize_cdr``) writes for the same message. Field order and types follow the .msg
definitions exactly; a message with no field carries ROS's ``structure_needs_at_least_one_member``
byte.

Service types for rmw_cyclonedds_cpp: a request or reply sample is the rmw's 16-byte request
header (``cdds_request_header_t``: the client's 64-bit id, the 64-bit sequence number, written
raw and little endian right after the encapsulation header) followed by the request or reply
body. The ``*_Wire`` structs below spell that layout with the same DDS type name as the plain
request/response types.

(No ``from __future__ import annotations`` here: Cyclone's IDL machinery resolves the field
annotations at class creation.)
"""

from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

# ---------------------------------------------------------------- builtin_interfaces, std_msgs


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Empty(IdlStruct, typename="std_msgs::msg::dds_::Empty_"):
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


# ---------------------------------------------------------------- geometry_msgs


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: t.array[t.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class PoseWithCovarianceStamped(
        IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"):
    header: Header = field(default_factory=Header)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: t.array[t.float64, 36] = field(default_factory=lambda: [0.0] * 36)


# ---------------------------------------------------------------- tf2, sensor, nav


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: t.sequence[TransformStamped] = field(default_factory=list)


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header = field(default_factory=Header)
    angle_min: t.float32 = 0.0
    angle_max: t.float32 = 0.0
    angle_increment: t.float32 = 0.0
    time_increment: t.float32 = 0.0
    scan_time: t.float32 = 0.0
    range_min: t.float32 = 0.0
    range_max: t.float32 = 0.0
    ranges: t.sequence[t.float32] = field(default_factory=list)
    intensities: t.sequence[t.float32] = field(default_factory=list)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: t.float32 = 0.0
    width: t.uint32 = 0
    height: t.uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: t.sequence[t.int8] = field(default_factory=list)


@dataclass
class Particle(IdlStruct, typename="nav2_msgs::msg::dds_::Particle_"):
    pose: Pose = field(default_factory=Pose)
    weight: t.float64 = 0.0


@dataclass
class ParticleCloud(IdlStruct, typename="nav2_msgs::msg::dds_::ParticleCloud_"):
    header: Header = field(default_factory=Header)
    particles: t.sequence[Particle] = field(default_factory=list)


# ---------------------------------------------------------------- diagnostics (health)


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = 0  # OK 0, WARN 1, ERROR 2, STALE 3
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


# ---------------------------------------------------------------- graph (rmw_dds_common)


@dataclass
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: t.array[t.uint8, 16] = field(default_factory=lambda: [0] * 16)  # Iron and later


@dataclass
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: str = "/"
    node_name: str = ""
    reader_gid_seq: t.sequence[Gid] = field(default_factory=list)
    writer_gid_seq: t.sequence[Gid] = field(default_factory=list)


@dataclass
class ParticipantEntitiesInfo(
        IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: t.sequence[NodeEntitiesInfo] = field(default_factory=list)


# ---------------------------------------------------------------- services (rmw_cyclonedds)


@dataclass
class EmptyRequestWire(IdlStruct, typename="std_srvs::srv::dds_::Empty_Request_"):
    client_id: t.uint64 = 0
    sequence: t.int64 = 0
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class EmptyResponseWire(IdlStruct, typename="std_srvs::srv::dds_::Empty_Response_"):
    client_id: t.uint64 = 0
    sequence: t.int64 = 0
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class SetInitialPoseRequestWire(
        IdlStruct, typename="nav2_msgs::srv::dds_::SetInitialPose_Request_"):
    client_id: t.uint64 = 0
    sequence: t.int64 = 0
    pose: PoseWithCovarianceStamped = field(default_factory=PoseWithCovarianceStamped)


@dataclass
class SetInitialPoseResponseWire(
        IdlStruct, typename="nav2_msgs::srv::dds_::SetInitialPose_Response_"):
    client_id: t.uint64 = 0
    sequence: t.int64 = 0
    structure_needs_at_least_one_member: t.uint8 = 0


# ROS type name (as rosbags spells it) of each message struct, for the wire checks.
ROS_TYPES = {
    Time: "builtin_interfaces/msg/Time", Header: "std_msgs/msg/Header",
    String: "std_msgs/msg/String",
    PoseWithCovarianceStamped: "geometry_msgs/msg/PoseWithCovarianceStamped",
    TransformStamped: "geometry_msgs/msg/TransformStamped", TFMessage: "tf2_msgs/msg/TFMessage",
    LaserScan: "sensor_msgs/msg/LaserScan", Odometry: "nav_msgs/msg/Odometry",
    OccupancyGrid: "nav_msgs/msg/OccupancyGrid", ParticleCloud: "nav2_msgs/msg/ParticleCloud",
    DiagnosticArray: "diagnostic_msgs/msg/DiagnosticArray",
    ParticipantEntitiesInfo: "rmw_dds_common/msg/ParticipantEntitiesInfo",
}
