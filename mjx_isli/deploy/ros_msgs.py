"""ROS 2 messages on plain DDS: the few types the prober node speaks, as Cyclone DDS IDL structs.

A ROS 2 node on Cyclone DDS (rmw_cyclonedds) maps topic ``/x`` to the DDS topic ``rt/x`` and message
``pkg/msg/Name`` to the DDS type ``pkg::msg::dds_::Name_``, serialised as plain (final, XCDR1) CDR with
the fields in the order of the ROS 2 IDL. The structs below follow that layout field for field
(builtin_interfaces, std_msgs, geometry_msgs and rmw_dds_common of ROS 2 Humble), so a ROS 2 graph on the
same domain reads and writes them as its own. Point, Vector3 and Quaternion begin alike and share a
private base (``_Xyz``: x, y, z), whose fields come first, as in their ROS 2 definitions (a base holds
plain defaults only: cyclonedds re-declares its fields in each subclass, and dataclasses then lose a
``default_factory``). Importing this module needs the ``deploy`` extra (``cyclonedds``). No ``from
__future__ import annotations`` here: cyclonedds resolves the field types at runtime.

The graph's own topic, ``ros_discovery_info`` (DISCOVERY_TOPIC, no ``rt/`` prefix: rmw creates it with
``avoid_ros_namespace_conventions``), carries ``rmw_dds_common/msg/ParticipantEntitiesInfo``: which ROS
nodes a participant holds and, for each, the gids of its readers and writers. It is what ``ros2 node
list`` reads. Humble's ``Gid`` is ``char[24] data`` (the 16 bytes of the entity's DDS GUID, then zeros:
rmw_cyclonedds' ``convert_guid_to_gid``); Iron and later shortened it to ``char[16]``, so a node of a
later distro reads this one's gids as another type.
"""


import uuid
from dataclasses import dataclass, field

try:
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import array, bounded_str, float32, float64, int32, sequence, uint8, uint32
except ImportError:
    raise ValueError("the DDS messages need the cyclonedds package: pip install -e \".[deploy]\"") from None

TOPIC_PREFIX = "rt"  # rmw_cyclonedds: ROS topic /x is DDS topic rt/x
DISCOVERY_TOPIC = "ros_discovery_info"  # rmw_dds_common's graph topic, a DDS topic name as it stands
GID_SIZE = 24  # bytes, rmw_dds_common/msg/Gid's data in ROS 2 Humble (16 from Iron on)
NAME_MAX = 256  # characters, NodeEntitiesInfo's string<=256 bounds on the node's name and namespace


def dds_topic(ros_topic: str) -> str:
    """The DDS topic name of a ROS 2 topic: ``/robot0/pose`` or ``robot0/pose`` -> ``rt/robot0/pose``."""
    return f"{TOPIC_PREFIX}/{ros_topic.lstrip('/')}"


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class _Xyz(IdlStruct):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(_Xyz, typename="geometry_msgs::msg::dds_::Point_"):
    """x, y, z: m."""


@dataclass
class Quaternion(_Xyz, typename="geometry_msgs::msg::dds_::Quaternion_"):
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PoseArray(IdlStruct, typename="geometry_msgs::msg::dds_::PoseArray_"):
    header: Header = field(default_factory=Header)
    poses: sequence[Pose] = field(default_factory=list)


@dataclass
class Vector3(_Xyz, typename="geometry_msgs::msg::dds_::Vector3_"):
    """x, y, z: the unit of what it carries (a Twist's: m/s, rad/s)."""


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: uint32 = 0


@dataclass
class Float32MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float32MultiArray_"):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: sequence[float32] = field(default_factory=list)


@dataclass
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: array[uint8, GID_SIZE] = bytes(GID_SIZE)


@dataclass
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: bounded_str[NAME_MAX] = "/"
    node_name: bounded_str[NAME_MAX] = ""
    reader_gid_seq: sequence[Gid] = field(default_factory=list)
    writer_gid_seq: sequence[Gid] = field(default_factory=list)


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: sequence[NodeEntitiesInfo] = field(default_factory=list)


def gid(guid: uuid.UUID) -> Gid:
    """The ROS 2 gid of a DDS entity whose GUID is ``guid`` (cyclonedds' ``Entity.guid``): its 16 bytes,
    prefix then entity id, zero-padded to GID_SIZE."""
    return Gid(data=guid.bytes.ljust(GID_SIZE, b"\0"))


def stamp(t: float) -> Time:
    """A time in seconds (>= 0) as builtin_interfaces/Time."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def seconds(time: Time) -> float:
    """builtin_interfaces/Time in seconds."""
    return time.sec + 1e-9 * time.nanosec
