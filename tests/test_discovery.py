"""The served node in the ROS 2 graph: a second participant, as ``ros2 node list`` would, reads the node's
``ros_discovery_info`` (rmw_dds_common/msg/ParticipantEntitiesInfo of ROS 2 Humble) and finds its name,
its namespace and the gids of its endpoints, which it matches against what DDS discovery itself says of
them (the builtin publication and subscription topics). Loopback DDS only (domain 98, no multicast),
bounded in time; no timing is asserted."""

import threading
import time

import pytest

from mjx_isli.deploy import dds, serve

DOMAIN = 98  # chosen here: no other test's


def _wait(fn, seconds: float):
    """``fn()`` until it gives something truthy, for at most ``seconds`` (wall); the last result."""
    give_up, got = time.monotonic() + seconds, None
    while time.monotonic() < give_up:
        got = fn()
        if got:
            break
        time.sleep(0.05)
    return got


def test_a_second_participant_finds_the_node_and_its_endpoints_in_ros_discovery_info():
    import cyclonedds.builtin as builtin
    import cyclonedds.core as core
    import cyclonedds.domain
    import cyclonedds.sub
    import cyclonedds.topic
    from test_serve import SWARM, FakePolicy

    from mjx_isli.deploy import ros_msgs as m

    node = serve.ProberNode(FakePolicy(2), 2, serve.ServeConfig(rate_hz=20.0), log=lambda line: None)
    dp = dds.participant(DOMAIN, dds.LOOPBACK)
    stats, steps = dds.ServeStats(), 3
    topics = dds.Topics(pose_array="/swarm", node_name="prober", namespace="/lab/arena")
    worker = threading.Thread(target=dds.serve, args=(node, dp, topics, stats, 4.0, steps), daemon=True)
    worker.start()
    # the graph's side: another participant, joining after the node announced itself (transient local)
    graph = cyclonedds.domain.DomainParticipant(DOMAIN)  # in the domain dds.participant configured: loopback
    policy = core.Policy
    qos = core.Qos(policy.Reliability.Reliable(0), policy.Durability.TransientLocal,
                   policy.History.KeepLast(1))
    topic = cyclonedds.topic.Topic(graph, "ros_discovery_info", m.ParticipantEntitiesInfo)
    infos = cyclonedds.sub.DataReader(graph, topic, qos)
    publications = builtin.BuiltinDataReader(graph, builtin.BuiltinTopicDcpsPublication)
    subscriptions = builtin.BuiltinDataReader(graph, builtin.BuiltinTopicDcpsSubscription)
    participants = builtin.BuiltinDataReader(graph, builtin.BuiltinTopicDcpsParticipant)

    got = _wait(lambda: [i for i in dds.take(infos) if i.node_entities_info_seq], 20.0)
    assert got, "no ros_discovery_info announcement within 20 s"
    info = got[-1]
    assert info.gid.data == dp.guid.bytes + bytes(8)  # the participant's GUID, zero-padded to 24 bytes
    [entry] = info.node_entities_info_seq
    assert (entry.node_namespace, entry.node_name) == ("/lab/arena", "prober")

    def endpoints(reader, topic_name):
        return [e for e in reader.take(N=256) if getattr(e, "topic_name", None) == topic_name]

    cmd_vel = _wait(lambda: endpoints(publications, "rt/cmd_vel"), 20.0)
    poses = _wait(lambda: endpoints(subscriptions, "rt/swarm"), 20.0)
    assert cmd_vel and poses, "DDS discovery did not report the node's endpoints within 20 s"
    assert cmd_vel[0].participant_key == dp.guid
    assert m.gid(cmd_vel[0].key) in entry.writer_gid_seq
    assert [g.data for g in entry.reader_gid_seq] == [m.gid(poses[0].key).data]  # the PoseArray's reader
    assert len(entry.writer_gid_seq) == 3  # cmd_vel, cmd_vel_stamped, leader_belief: no leader head
    mine = _wait(lambda: [p for p in participants.take(N=256) if getattr(p, "key", None) == dp.guid], 20.0)
    assert mine and mine[0].qos[core.Policy.Userdata].data == b"enclave=/;"  # as rmw_cyclonedds' own

    # poses, so that the loop ends; then the node leaves the graph: its participant without it
    writer = dds.writer(graph, "/swarm", m.PoseArray)
    k, give_up = 0, time.monotonic() + 60.0
    while worker.is_alive() and time.monotonic() < give_up:
        poses = [m.Pose(position=m.Point(x=x, y=y)) for x, y in SWARM]
        writer.write(m.PoseArray(header=m.Header(stamp=m.stamp(0.05 * k)), poses=poses))
        k += 1
        time.sleep(0.0125)
    worker.join(5.0)
    assert not worker.is_alive() and stats.policy_steps == steps
    left = _wait(lambda: dds.take(infos), 20.0)
    assert left and left[-1].gid == info.gid and left[-1].node_entities_info_seq == []


def test_node_names_and_namespaces_follow_rmw():
    dds.check_node_name("isli_prober", "/")
    dds.check_node_name("_p2", "/lab/arena_1")
    for name, namespace, flag in (("2p", "/", "--node-name"), ("", "/", "--node-name"),
                                  ("p" * 257, "/", "--node-name"), ("p", "lab", "--namespace"),
                                  ("p", "/lab/", "--namespace"), ("p", "//lab", "--namespace"),
                                  ("p", "/lab/1x", "--namespace"), ("p", "/la-b", "--namespace")):
        with pytest.raises(ValueError, match=f"^{flag} "):
            dds.check_node_name(name, namespace)
