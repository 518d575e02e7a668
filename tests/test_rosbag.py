"""rosbag2 logs (mjx_isli/records/rosbag.py): poses from a PoseArray or PoseStamped topics per robot,
commands from AccelStamped, Twist or TwistStamped, each topic's type read from the bag; round trips, the
body-to-world turn by the interpolated yaw, the committed ``isli hil`` bags, and the refusals."""

import numpy as np
import pytest

from mjx_isli.records import rosbag

DT = 0.05  # s, the scenario's control step (config.EpisodeConfig.ctrl_dt)
HIL_BAGS = {"results/hil/2026-12-22-71fc495/bag": 7, "results/hil/2026-12-24-90347f7/bag": 31}  # pose rows


def _track(steps: int = 41, robots: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t (s), positions (T, R, 2) m, commands (T, R, 2) held over each control step, yaw (T, R) rad that
    turns through +-pi, all sampled at the control step."""
    rng = np.random.default_rng(0)
    t = np.arange(steps) * DT
    positions = rng.uniform(-1.5, 1.5, (steps, robots, 2))
    commands = rng.normal(0.0, 0.2, (steps, robots, 2))
    yaw = np.angle(np.exp(1j * (2.5 + np.outer(t, np.arange(1, robots + 1)))))  # wrapped into (-pi, pi]
    return t, positions, commands, yaw


@pytest.mark.parametrize("pose_topic, command_topic, command_type", [
    (rosbag.POSE_TOPIC, rosbag.COMMAND_TOPIC, rosbag.COMMAND_TYPE),
    ("/mocap/poses", "/robot{i}/cmd_vel", rosbag.TWIST_STAMPED_TYPE),
    ("/mocap/poses", "/robot{i}/cmd_vel", rosbag.TWIST_TYPE)])
def test_a_bag_reads_back_as_written(tmp_path, pose_topic, command_topic, command_type):
    """Per-robot PoseStamped + AccelStamped, PoseArray + TwistStamped, PoseArray + Twist: the positions
    and the world-frame commands back within 1e-9 (the CDR's float64; a Twist is written in the body frame
    of a robot whose yaw turns through +-pi and turned back by the logged yaw)."""
    t, positions, commands, yaw = _track()
    bag = str(tmp_path / "run")
    rosbag.write_bag(bag, t, positions, commands, pose_topic, command_topic, command_type, yaw)
    flags = {} if pose_topic == rosbag.POSE_TOPIC else {"command_topic": command_topic}
    log = rosbag.read_bag(bag, DT, **flags)
    assert log["kind"] == rosbag.COMMAND_TYPES[command_type] and log["commanded"].all()
    np.testing.assert_allclose(log["t"], t, atol=1e-9)
    np.testing.assert_allclose(log["positions"], positions, atol=1e-9)
    np.testing.assert_allclose(log["commands"], commands, atol=1e-9)


def test_a_single_command_topic_commands_the_last_pose_row_or_the_one_named(tmp_path):
    t, positions, commands, yaw = _track()
    bag = str(tmp_path / "run")
    rosbag.write_bag(bag, t, positions, commands, "/mocap/poses", "/cmd_vel", rosbag.TWIST_TYPE, yaw)
    log = rosbag.read_bag(bag, DT)  # defaults: the one PoseArray, the one command-typed topic, row R - 1
    assert log["commanded"].tolist() == [False, False, True]
    np.testing.assert_allclose(log["commands"][:, 2], commands[:, 2], atol=1e-9)
    np.testing.assert_array_equal(log["commands"][:, :2], 0.0)
    named = rosbag.read_bag(bag, DT, command_robot=0)  # the same Twists, said to be robot 0's
    assert named["commanded"].tolist() == [True, False, False]


def _serialised(store, kind: str, **fields):
    return store.serialize_cdr(store.types[kind](**fields), kind)


def test_a_twist_is_turned_by_the_yaw_interpolated_to_its_time(tmp_path):
    """Poses at 0 and 1 s heading 3.0 and 3.0 + (2 pi - 6) rad (logged wrapped, -3.0: the short way
    crosses pi); a Twist of 1 m/s forward at 0.5 s, between them: heading pi there, so (-1, 0) m/s in the
    world, held from the control step at 0.5 s."""
    _, _, store = rosbag._rosbags()
    ty = store.types
    header, stamp = ty["std_msgs/msg/Header"], ty["builtin_interfaces/msg/Time"]

    def pose_array(sec: float, yaw: float) -> bytes:
        q = ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))
        pose = ty["geometry_msgs/msg/Pose"](position=ty["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                            orientation=q)
        h = header(stamp=stamp(sec=int(sec), nanosec=0), frame_id="world")
        return _serialised(store, rosbag.POSE_ARRAY_TYPE, header=h, poses=[pose])

    vector = ty["geometry_msgs/msg/Vector3"]
    twist = _serialised(store, rosbag.TWIST_TYPE, linear=vector(x=1.0, y=0.0, z=0.0),
                        angular=vector(x=0.0, y=0.0, z=0.0))
    bag = str(tmp_path / "run")
    rosbag.write_messages(bag, {"/poses": rosbag.POSE_ARRAY_TYPE, "/cmd_vel": rosbag.TWIST_TYPE},
                          [("/poses", 0, pose_array(0, 3.0)), ("/poses", 10**9, pose_array(1, -3.0)),
                           ("/cmd_vel", 5 * 10**8, twist)])
    log = rosbag.read_bag(bag, DT)
    np.testing.assert_allclose(log["commands"][10:, 0], np.tile([-1.0, 0.0], (11, 1)), atol=1e-9)
    np.testing.assert_array_equal(log["commands"][:10, 0], 0.0)


@pytest.mark.parametrize("bag, rows", HIL_BAGS.items())
def test_the_committed_hil_bags_read_without_flags(bag, rows):
    """isli hil's /mocap/poses (PoseArray, the prober last) and /cmd_vel (the prober's Twist, heading 0):
    51.15 s at the 0.05 s control step, only the prober commanded, its commands velocities within the
    prober's 0.3 m/s speed clip (config.ProberConfig.max_speed)."""
    log = rosbag.read_bag(bag, DT)
    assert log["positions"].shape == (1024, rows, 2) and log["kind"] == "velocity"
    assert np.flatnonzero(log["commanded"]).tolist() == [rows - 1]
    speed = np.linalg.norm(log["commands"][:, -1], axis=-1)
    assert 0.05 < speed.max() <= 0.3 + 1e-6


def test_bad_topics_are_refused_naming_the_flag(tmp_path):
    bag = "results/hil/2026-12-22-71fc495/bag"
    cases = [
        (dict(pose_topic="/mocap/nothing"), r"--pose-topic '/mocap/nothing': no such topic"),
        (dict(pose_topic="/robot{i}/pose"), r"--pose-topic '/robot\{i\}/pose': no topic matches"),
        (dict(pose_topic="/cmd_vel"), r"--pose-topic '/cmd_vel': topic /cmd_vel carries "
                                      r"geometry_msgs/msg/Twist"),
        (dict(command_topic="/leader_belief"), r"--command-topic '/leader_belief': topic /leader_belief "
                                               r"carries std_msgs/msg/Float32MultiArray"),
        (dict(command_topic="/cmd"), r"--command-topic '/cmd': no topic matches"),
        (dict(command_robot=7), r"--command-robot 7: no such robot; the poses hold robots 0 .. 6"),
        (dict(command_robot=-1), r"--command-robot -1: no such robot"),
    ]
    for flags, message in cases:
        with pytest.raises(ValueError, match=message):
            rosbag.read_bag(bag, DT, **flags)
    t, positions, commands, _ = _track()
    per_robot = str(tmp_path / "run")
    rosbag.write_bag(per_robot, t, positions, commands)
    with pytest.raises(ValueError, match=r"--command-robot 1: only for a command topic without \{i\}"):
        rosbag.read_bag(per_robot, DT, command_robot=1)


def test_default_topics_that_are_ambiguous_or_absent_are_refused_naming_the_flag(tmp_path):
    t, positions, commands, _ = _track()
    several = str(tmp_path / "several")
    rosbag.write_bag(several, t, positions, commands, command_topic="/robot{i}/cmd_vel")
    with pytest.raises(ValueError, match=r"3 topics of a command type .* name one with --command-topic"):
        rosbag.read_bag(several, DT)
    assert rosbag.read_bag(several, DT, command_topic="/robot{i}/cmd_vel")["commanded"].all()
    other = str(tmp_path / "other")
    rosbag.write_bag(other, t, positions, commands, pose_topic="/robot{i}/odom")
    with pytest.raises(ValueError, match=r"no pose topic .* name one with --pose-topic"):
        rosbag.read_bag(other, DT)
