"""``mjx_isli.deploy.ros_msgs``: each DDS type serialises byte for byte as ROS 2 (rosbags' CDR of the ROS 2
Humble message) and back, and names its ROS 2 type and topic as rmw_cyclonedds does."""

import uuid

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from mjx_isli.deploy import ros_msgs as m

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types


def ros_header(sec, nanosec, frame):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                    frame_id=frame)


def ros_pose(x, y, qz, qw):
    quaternion = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw)
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                       orientation=quaternion)


def ros_twist(u, v, w):
    vec = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=vec(x=u, y=v, z=0.0), angular=vec(x=0.0, y=0.0, z=w))


def ours_pose(x, y, qz, qw):
    return m.Pose(position=m.Point(x=x, y=y), orientation=m.Quaternion(z=qz, w=qw))


GUID = uuid.UUID("0110970c-3803-abc6-d9e1-c9fd000001c1")  # a Cyclone participant's: prefix, entity id 0x1c1
WRITER = uuid.UUID("0110970c-3803-abc6-d9e1-c9fd00000803")  # a writer of the same participant (kind 0x03)


def ros_gid(guid):
    return T["rmw_dds_common/msg/Gid"](data=np.frombuffer(guid.bytes + bytes(8), np.uint8))


CASES = [
    ("geometry_msgs/msg/PoseStamped",
     m.PoseStamped(header=m.Header(stamp=m.Time(sec=12, nanosec=5), frame_id="world"),
                   pose=ours_pose(1.5, -0.25, 0.6, 0.8)),
     T["geometry_msgs/msg/PoseStamped"](header=ros_header(12, 5, "world"),
                                        pose=ros_pose(1.5, -0.25, 0.6, 0.8))),
    ("geometry_msgs/msg/PoseArray",
     m.PoseArray(header=m.Header(frame_id="world"), poses=[ours_pose(1.0, 2.0, 0.0, 1.0),
                                                           ours_pose(-3.0, 0.5, 1.0, 0.0)]),
     T["geometry_msgs/msg/PoseArray"](header=ros_header(0, 0, "world"),
                                      poses=[ros_pose(1.0, 2.0, 0.0, 1.0), ros_pose(-3.0, 0.5, 1.0, 0.0)])),
    ("geometry_msgs/msg/Twist", m.Twist(linear=m.Vector3(x=0.1, y=-0.2), angular=m.Vector3(z=0.3)),
     ros_twist(0.1, -0.2, 0.3)),
    ("geometry_msgs/msg/TwistStamped",
     m.TwistStamped(header=m.Header(stamp=m.Time(sec=1, nanosec=500_000_000), frame_id="base_link"),
                    twist=m.Twist(linear=m.Vector3(x=0.1))),
     T["geometry_msgs/msg/TwistStamped"](header=ros_header(1, 500_000_000, "base_link"),
                                         twist=ros_twist(0.1, 0.0, 0.0))),
    ("std_msgs/msg/Float32MultiArray",
     m.Float32MultiArray(
         layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(label="robot", size=3, stride=3)]),
         data=[0.25, 0.5, 0.25]),
     T["std_msgs/msg/Float32MultiArray"](
         layout=T["std_msgs/msg/MultiArrayLayout"](
             dim=[T["std_msgs/msg/MultiArrayDimension"](label="robot", size=3, stride=3)], data_offset=0),
         data=np.array([0.25, 0.5, 0.25], np.float32))),
    ("rmw_dds_common/msg/ParticipantEntitiesInfo",
     m.ParticipantEntitiesInfo(gid=m.gid(GUID), node_entities_info_seq=[
         m.NodeEntitiesInfo(node_namespace="/lab", node_name="isli_prober", reader_gid_seq=[],
                            writer_gid_seq=[m.gid(WRITER)])]),
     T["rmw_dds_common/msg/ParticipantEntitiesInfo"](gid=ros_gid(GUID), node_entities_info_seq=[
         T["rmw_dds_common/msg/NodeEntitiesInfo"](node_namespace="/lab", node_name="isli_prober",
                                                  reader_gid_seq=[], writer_gid_seq=[ros_gid(WRITER)])])),
]


@pytest.mark.parametrize("ros_type, ours, theirs", CASES, ids=[c[0] for c in CASES])
def test_serialises_as_ros2(ros_type, ours, theirs):
    raw = ours.serialize()
    assert raw == bytes(STORE.serialize_cdr(theirs, ros_type))
    assert type(ours).deserialize(raw) == ours
    pkg, _, name = ros_type.split("/")
    assert type(ours).__idl_typename__ == f"{pkg}::msg::dds_::{name}_"


def test_topic_names_and_stamps():
    assert m.dds_topic("/robot0/pose") == m.dds_topic("robot0/pose") == "rt/robot0/pose"
    assert m.stamp(12.000000005) == m.Time(sec=12, nanosec=5)
    assert m.seconds(m.Time(sec=3, nanosec=250_000_000)) == 3.25


def test_a_gid_is_the_guid_then_zeros_to_humbles_24_bytes():
    """rmw_cyclonedds' convert_guid_to_gid: the 16 GUID bytes (prefix, then the entity id) first."""
    data = m.gid(WRITER).data
    assert len(data) == m.GID_SIZE == 24
    assert data[:16] == bytes.fromhex("0110970c3803abc6d9e1c9fd00000803") and data[16:] == bytes(8)
    assert m.dds_topic("/x") != m.DISCOVERY_TOPIC == "ros_discovery_info"  # the graph topic has no rt/
