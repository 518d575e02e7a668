"""The prober node on DDS: ``serve.ProberNode`` between ROS 2 topics, through Cyclone DDS (``isli serve``).

Topics (ROS 2 names; DDS topic ``rt/<name>``, types in deploy/ros_msgs.py):

    in   POSE_TOPIC (per robot)   geometry_msgs/PoseStamped   robot i's pose, i = 0 .. N-1 the swarm, N the
         or one POSE_ARRAY topic  geometry_msgs/PoseArray     prober; or all N + 1 in one array, as a
                                                              motion-capture bridge publishes, prober last
    out  CMD_TOPIC                geometry_msgs/Twist         the prober's body-frame command, every period
         CMD_STAMPED_TOPIC        geometry_msgs/TwistStamped  the same, stamped with the newest pose stamp it
                                                              was computed from (for latency measurements)
         BELIEF_TOPIC             std_msgs/Float32MultiArray  the belief over the leader, (N,), dim "robot"
         ESTIMATE_TOPIC           std_msgs/Float32MultiArray  an export with a leader head: its posterior
                                                              P(leader = i), (N,), dim "robot", once it has
                                                              stepped (no writer for one without the head)

Quality of service: writers reliable, keep last 10 (ROS 2's default profile); readers best effort, keep
last 10, so that they match a reliable publisher and a best-effort (sensor-data) motion-capture bridge
alike.

When it ticks (``ServeConfig.tick``, one of ``serve.TICK_MODES``; ``isli serve --tick``):

    pose   (the default) as a ROS 2 node that turns a sensor stream into commands does in its subscription
           callback: a complete set of poses stamped in a new period (``serve.PoseGate``: once a period of
           the poses' own clock, the first set after each boundary of a faster stream) starts the policy
           step at once, so a command follows its poses by the step and the transport. A period and a half
           (HOLD_AFTER) without such a set, and every period after, the node publishes its last command
           again without stepping (``ProberNode.hold``; zero once the poses are stale), so that the driver
           still hears from it and a stopped stream still stops the robot. A period of the poses' clock in
           which the policy did not step (a gap in the stream, or the node behind it) is a missed deadline.
    timer  a wall-clock timer at the rate, whatever the poses do: every period it takes what has arrived,
           ticks and publishes. Its first tick comes half a period after the first complete set of poses,
           so that a pose stream at the same rate is read mid-period, the farthest from its next fix; a
           command then follows its poses by half a period on average. A period skipped because a tick
           ran over a whole one is a missed deadline. For a pose stream without a steady rate, or a driver
           that wants commands at a fixed cadence.

Before the first complete set of poses both publish zero commands once a period, the loop never raises on
a message, and a tick never waits on one.

In the ROS 2 graph (``discovery_writer``, ``entities_info``): the participant carries rmw's user data
(``enclave=/;``) and publishes ``rmw_dds_common/msg/ParticipantEntitiesInfo`` on ``ros_discovery_info``
(reliable, transient local, keep last 1, as rmw_cyclonedds does), naming the node (``Topics.node_name``
in ``Topics.namespace``: NODE_NAME in NAMESPACE by default, ``--node-name``, ``--namespace``) with the
gids of its readers and writers, so that ``ros2 node list`` shows it and ``ros2 node info`` lists its
topics; when the loop ends it publishes the participant without the node.

Where the participant joins (``Network``, ``config_xml``): by default as Cyclone DDS configures itself
(its default interface, multicast discovery, or the file CYCLONEDDS_URI names); with an ``interface``
(a name such as ``eth0``, or an address) and unicast ``peers``, on that interface only, with multicast
off and discovery by the peers alone; ``LOOPBACK`` is that on 127.0.0.1 (interface ``lo``, the one peer
127.0.0.1: what the tests and ``isli hil`` use). With a ``security`` enclave (an SROS2 enclave folder,
``ENCLAVE_FILES``) the participant runs DDS Security: authentication, access control by the signed
governance and permissions, encryption as the governance says (docs/DEPLOY.md, "Security"); it needs a
Cyclone DDS built with security and its plugins, which the PyPI wheel is not, and ``participant`` says so in
one line. Importing this module needs the ``deploy`` extra (``cyclonedds``): ``participant`` says so in
one line where it is missing.
"""

from __future__ import annotations

import dataclasses
import os
import string
import time
from typing import Any
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from mjx_isli.deploy.serve import PoseGate, ProberNode, Tick, check_tick

POSE_TOPIC = "/robot{i}/pose"  # the rosbag2 logs' pose topic too (rosbag.POSE_TOPIC)
CMD_TOPIC = "/cmd_vel"
CMD_STAMPED_TOPIC = "/cmd_vel_stamped"
BELIEF_TOPIC = "/leader_belief"
ESTIMATE_TOPIC = "/leader_estimate"
FRAME_ID = "world"  # the poses' frame: the arena, origin at its centre, x along its width
QOS_DEPTH = 10  # samples kept per topic; ROS 2's default profile (rmw_qos_profile_default)
WAIT_POLL_S = 1e-3  # s (wall) between polls while the first poses are awaited (timer ticks); chosen here:
# the phase of the first tick is known to within it
HOLD_AFTER = 1.5  # periods after a step without a fresh set of poses before the pose-driven loop holds;
# chosen here: a stream at the rate may be half a period late before the node speaks without it
NODE_NAME = "isli_prober"  # the node's name in the ROS 2 graph (ros2 node list); chosen here
NAMESPACE = "/"  # its namespace; ROS 2's root
ENCLAVE = "/"  # the participant's SROS2 enclave name in its user data; rcl's default
_NAME_CHARS = set(string.ascii_letters + string.digits + "_")  # rmw's node-name and namespace-token alphabet
# an SROS2 enclave's files (ros2 security create_enclave), by their role in Cyclone's Security block
ENCLAVE_FILES = {"IdentityCA": "identity_ca.cert.pem", "IdentityCertificate": "cert.pem",
                 "PrivateKey": "key.pem", "PermissionsCA": "permissions_ca.cert.pem",
                 "Governance": "governance.p7s", "Permissions": "permissions.p7s"}
AUTHENTICATION = ("IdentityCA", "IdentityCertificate", "PrivateKey")
ACCESS_CONTROL = ("PermissionsCA", "Governance", "Permissions")


@dataclasses.dataclass(frozen=True)
class Network:
    """Where a participant joins: ``interface`` (a name or an address; None: Cyclone's own choice, or
    CYCLONEDDS_URI's), unicast ``peers`` (addresses; given, multicast is off and discovery goes to them
    only), and an SROS2 enclave folder ``security`` (None: no DDS Security)."""

    interface: str | None = None
    peers: tuple[str, ...] = ()
    security: str | None = None

    @property
    def default(self) -> bool:
        return self == Network()

    def describe(self) -> str:
        """One phrase for the start line: what the participant exposes."""
        where = (f"interface {self.interface}" if self.interface else "Cyclone's default interface")
        found = (f"unicast discovery of {', '.join(self.peers)}, no multicast" if self.peers
                 else "multicast discovery")
        guard = f"DDS Security (enclave {self.security})" if self.security else "no DDS Security"
        return f"{where}, {found}, {guard}"


LOOPBACK = Network(interface="lo", peers=("127.0.0.1",))


def check_network(network: Network) -> None:
    """ValueError naming the flag where ``network`` cannot be used: an empty interface or peer, or a
    security enclave that is not a folder holding every file of ``ENCLAVE_FILES``."""
    if network.interface is not None and not network.interface.strip():
        raise ValueError("--interface is empty: give an interface name (eth0) or address")
    for peer in network.peers:
        if not peer.strip() or any(c in peer for c in "<>\"&' "):
            raise ValueError(f"--peer {peer!r} is invalid: give a host name or an IP address")
    if network.security is not None:
        if not os.path.isdir(network.security):
            raise ValueError(f"--security {network.security!r} is not a folder (an SROS2 enclave: "
                             f"{', '.join(ENCLAVE_FILES.values())})")
        missing = [f for f in ENCLAVE_FILES.values() if not os.path.isfile(os.path.join(network.security, f))]
        if missing:
            raise ValueError(f"--security {network.security!r}: the enclave lacks {', '.join(missing)}")


def _files(folder: str, roles: tuple[str, ...]) -> str:
    """Cyclone's elements of ``roles``, each the file URI of its enclave file in ``folder``."""
    uris = {k: escape("file:" + os.path.abspath(os.path.join(folder, ENCLAVE_FILES[k]))) for k in roles}
    return "".join(f"<{k}>{uri}</{k}>" for k, uri in uris.items())


def config_xml(network: Network) -> str:
    """The Cyclone DDS configuration of ``network`` (``//CycloneDDS/Domain``: General, Discovery,
    Security), for any domain id."""
    general = ""
    if network.interface:
        general += f"<Interfaces><NetworkInterface {_interface_attr(network.interface)}/></Interfaces>"
    discovery = ""
    if network.peers:
        general += "<AllowMulticast>false</AllowMulticast>"
        peers = "".join(f"<Peer address={quoteattr(p)}/>" for p in network.peers)
        discovery = f"<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers>{peers}</Peers></Discovery>"
    security = ""
    if network.security:
        security = (f"<Security><Authentication>{_files(network.security, AUTHENTICATION)}</Authentication>"
                    f"<AccessControl>{_files(network.security, ACCESS_CONTROL)}</AccessControl></Security>")
    general = f"<General>{general}</General>" if general else ""
    return f'<CycloneDDS><Domain Id="any">{general}{discovery}{security}</Domain></CycloneDDS>'


def _interface_attr(interface: str) -> str:
    """An interface by address (digits, dots and colons: IPv4 or IPv6) or by name."""
    by_address = all(c in string.hexdigits + ".:" for c in interface) and any(c in ".:" for c in interface)
    return f"{'address' if by_address else 'name'}={quoteattr(interface)}"


def _cyclonedds():
    try:
        import cyclonedds.core
        import cyclonedds.domain
        import cyclonedds.internal
        import cyclonedds.pub
        import cyclonedds.sub
        import cyclonedds.topic
    except ImportError:
        raise ValueError("the DDS transport needs the cyclonedds package: "
                         "pip install -e \".[deploy]\"") from None
    return cyclonedds


def participant(domain_id: int, network: Network = Network()) -> Any:
    """A DomainParticipant on ``domain_id`` (0 .. 232, ROS_DOMAIN_ID's range) joined as ``network`` says
    (``LOOPBACK``: confined to 127.0.0.1; the default: configured as Cyclone DDS finds it, CYCLONEDDS_URI),
    with the user data ``enclave=/;`` that a ROS 2 graph reads off a participant of rmw_cyclonedds.
    ValueError naming what Cyclone DDS refused: a configuration it cannot apply (an interface this host
    lacks), or DDS Security where its build has none."""
    if not 0 <= domain_id <= 232:
        raise ValueError(f"--domain={domain_id} is invalid: a ROS 2 domain id is in [0, 232]")
    check_network(network)
    dds = _cyclonedds()
    qos = dds.core.Qos(dds.core.Policy.Userdata(f"enclave={ENCLAVE};".encode()))  # as rmw_cyclonedds' own
    if network.default:
        return dds.domain.DomainParticipant(domain_id, qos)
    try:
        dds.domain.Domain(domain_id, config_xml(network))  # kept by the participant that joins it
        return dds.domain.DomainParticipant(domain_id, qos)
    except dds.core.DDSException as e:
        if network.security:
            raise ValueError(f"--security {network.security!r}: Cyclone DDS refused its configuration ({e}); "
                             "the PyPI cyclonedds wheel is built without DDS Security: build Cyclone DDS "
                             "with -DENABLE_SECURITY=ON and cyclonedds-python against it (docs/DEPLOY.md, "
                             "Security)") from None
        raise ValueError(f"--interface {network.interface!r} / --peer {list(network.peers)}: Cyclone DDS "
                         f"refused the configuration ({e}; its own line above says why)") from None


def writer(dp: Any, ros_topic: str, msg_type: type) -> Any:
    """A reliable, keep-last writer of ``msg_type`` on the ROS 2 topic ``ros_topic``."""
    from mjx_isli.deploy.ros_msgs import dds_topic

    dds = _cyclonedds()
    qos = dds.core.Qos(dds.core.Policy.Reliability.Reliable(0), dds.core.Policy.History.KeepLast(QOS_DEPTH))
    return dds.pub.DataWriter(dp, dds.topic.Topic(dp, dds_topic(ros_topic), msg_type), qos)


def reader(dp: Any, ros_topic: str, msg_type: type) -> Any:
    """A best-effort, keep-last reader of ``msg_type`` on the ROS 2 topic ``ros_topic``."""
    from mjx_isli.deploy.ros_msgs import dds_topic

    dds = _cyclonedds()
    qos = dds.core.Qos(dds.core.Policy.Reliability.BestEffort, dds.core.Policy.History.KeepLast(QOS_DEPTH))
    return dds.sub.DataReader(dp, dds.topic.Topic(dp, dds_topic(ros_topic), msg_type), qos)


def take(r: Any) -> list:
    """Every sample waiting in reader ``r`` that carries data (a disposed writer's notices left out)."""
    invalid = _cyclonedds().internal.InvalidSample
    return [s for s in r.take(N=256) if not isinstance(s, invalid)]


def check_node_name(name: str, namespace: str) -> None:
    """ValueError naming --node-name or --namespace where rmw would refuse them (rmw_validate_node_name,
    rmw_validate_namespace): a name of letters, digits and underscores not starting with a digit; a
    namespace ``/`` or ``/`` followed by such tokens joined by ``/``; each at most NAME_MAX characters."""
    from mjx_isli.deploy.ros_msgs import NAME_MAX

    def token(t: str) -> bool:
        return bool(t) and set(t) <= _NAME_CHARS and not t[0].isdigit()

    if not token(name) or len(name) > NAME_MAX:
        raise ValueError(f"--node-name {name!r} is invalid: letters, digits and underscores, not starting "
                         f"with a digit, at most {NAME_MAX} characters (a ROS 2 node name)")
    tokens = namespace[1:].split("/") if namespace != "/" else []
    if not namespace.startswith("/") or not all(token(t) for t in tokens) or len(namespace) > NAME_MAX:
        raise ValueError(f"--namespace {namespace!r} is invalid: / or /a/b, each part letters, digits and "
                         f"underscores not starting with a digit, at most {NAME_MAX} characters")


def discovery_writer(dp: Any) -> Any:
    """The writer of ``ros_discovery_info`` on ``dp``: reliable, transient local, keep last 1 (rmw_cyclonedds'
    QoS for it), so a graph that joins later reads the last announcement."""
    from mjx_isli.deploy import ros_msgs as m

    dds = _cyclonedds()
    policy = dds.core.Policy
    qos = dds.core.Qos(policy.Reliability.Reliable(0), policy.Durability.TransientLocal,
                       policy.History.KeepLast(1),
                       policy.DurabilityService(0, policy.History.KeepLast(1), -1, -1, -1))
    topic = dds.topic.Topic(dp, m.DISCOVERY_TOPIC, m.ParticipantEntitiesInfo)
    return dds.pub.DataWriter(dp, topic, qos)


def entities_info(dp: Any, nodes: list[tuple[str, str, list, list]]) -> Any:
    """``dp``'s ParticipantEntitiesInfo: its gid, then each of ``nodes`` (name, namespace, readers, writers:
    DDS entities) with the gids of its endpoints."""
    from mjx_isli.deploy import ros_msgs as m

    return m.ParticipantEntitiesInfo(gid=m.gid(dp.guid), node_entities_info_seq=[
        m.NodeEntitiesInfo(node_namespace=namespace, node_name=name,
                           reader_gid_seq=[m.gid(r.guid) for r in readers],
                           writer_gid_seq=[m.gid(w.guid) for w in writers])
        for name, namespace, readers, writers in nodes])


@dataclasses.dataclass(frozen=True)
class Topics:
    """The node's names in the ROS 2 graph: its topics, and its own name and namespace."""

    pose_array: str | None = None  # a PoseArray topic, or None: one PoseStamped topic per robot
    pose: str = POSE_TOPIC
    cmd: str = CMD_TOPIC
    cmd_stamped: str = CMD_STAMPED_TOPIC
    belief: str = BELIEF_TOPIC
    estimate: str = ESTIMATE_TOPIC
    node_name: str = NODE_NAME
    namespace: str = NAMESPACE

    def pose_topics(self, n_agents: int) -> list[str]:
        """The per-robot pose topics of ``pose`` for robots 0 .. N (the prober); ValueError naming
        --pose-topic where the template is not a format string whose only field is ``{i}``."""
        try:
            fields = [f for _, f, _, _ in string.Formatter().parse(self.pose) if f is not None]
            if not fields or any(f != "i" for f in fields):
                raise ValueError(f"its fields are {fields}")
            return [self.pose.format(i=i) for i in range(n_agents + 1)]
        except (ValueError, KeyError, IndexError, AttributeError) as e:
            raise ValueError(f"--pose-topic {self.pose!r} is invalid ({e}): a topic with {{i}} where the "
                             "robot's index goes, e.g. /robot{i}/pose") from None


def percentiles(values_s: list[float]) -> dict[str, float]:
    """p50, p90, p99 and max of ``values_s`` (s) in ms; zeros for none."""
    a = 1e3 * np.asarray(values_s) if values_s else np.zeros(1)
    return {f"p{q}": float(np.percentile(a, q)) for q in (50, 90, 99)} | {"max": float(a.max())}


@dataclasses.dataclass
class ServeStats:
    """What the loop measured, filled as it runs (so an interrupted loop still reports)."""

    tick: str = ""  # what started the ticks (ServeConfig.tick; set when the loop starts)
    ticks: int = 0  # commands published: policy steps, zero commands and (pose) holds
    policy_steps: int = 0
    missed_deadlines: int = 0  # control periods without a policy step that the node should have made
    # (timer: periods skipped because a tick started over a period late; pose: periods of the poses' clock
    # in which no set was stepped on, counted at the next step: a gap in the stream, or the node behind it)
    compute_s: list = dataclasses.field(default_factory=list)  # wall s from a tick's start to its publish
    late_s: list = dataclasses.field(default_factory=list)  # wall s a timer-started tick (every tick of the
    # timer, the holds of the pose-driven loop) started after its deadline
    pose_age_s: list = dataclasses.field(default_factory=list)  # wall s from the DDS source timestamp of the
    # newest pose a policy step read to the step's start: what the loop waits before it acts (on one host;
    # across hosts the writers' clock offset too)
    last: Tick | None = None

    def summary(self, node: ProberNode) -> dict:
        last = self.last
        return {"tick": self.tick, "ticks": self.ticks, "policy_steps": self.policy_steps,
                "missed_deadlines": self.missed_deadlines, "compute_ms": percentiles(self.compute_s),
                "late_ms": percentiles(self.late_s), "pose_age_ms": percentiles(self.pose_age_s),
                "rejected": dict(node.rejected),
                "faults": dict(node.faults), "resynced": {str(r): k for r, k in node.resynced.items()},
                "counts": None if last is None else last.counts.tolist(),
                "belief": None if last is None else last.belief.tolist(),
                "estimate": None if last is None or last.estimate is None else last.estimate.tolist(),
                "committed_stamp": node.committed_stamp,
                "status": node.status}


def _pose_rows(msg: Any) -> np.ndarray:
    return np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                      p.orientation.z, p.orientation.w] for p in msg.poses], np.float64).reshape(-1, 7)


class _Served:
    """``serve``'s endpoints around ``node`` on ``dp``, announced as one ROS 2 node, and what both loops do
    with them: take the poses (``drain``); tick the node, count the tick and publish its messages
    (``step``)."""

    def __init__(self, node: ProberNode, dp: Any, topics: Topics, stats: ServeStats, time_scale: float):
        from mjx_isli.deploy import ros_msgs as m

        self.m, self.node, self.dp, self.stats, self.time_scale = m, node, dp, stats, time_scale
        n = node.n
        if topics.pose_array is not None:
            self.readers = [(None, reader(dp, topics.pose_array, m.PoseArray))]
        else:
            self.readers = [(i, reader(dp, t, m.PoseStamped)) for i, t in enumerate(topics.pose_topics(n))]
        self.cmd, self.cmd_stamped = writer(dp, topics.cmd, m.Twist), writer(dp, topics.cmd_stamped,
                                                                             m.TwistStamped)
        self.belief = writer(dp, topics.belief, m.Float32MultiArray)
        self.estimate = writer(dp, topics.estimate, m.Float32MultiArray) if node.policy.leader_head else None
        self.layout = m.MultiArrayLayout(dim=[m.MultiArrayDimension(label="robot", size=n, stride=n)])
        writers = [w for w in (self.cmd, self.cmd_stamped, self.belief, self.estimate) if w is not None]
        self.graph = discovery_writer(dp)
        endpoints = (topics.node_name, topics.namespace, [r for _, r in self.readers], writers)
        self.graph.write(entities_info(dp, [endpoints]))
        self.newest_ns = 0  # the DDS source timestamp (ns) of the newest pose taken
        self.start = time.monotonic()

    def clock(self) -> float:
        """The node's clock: s since the start, scaled."""
        return (time.monotonic() - self.start) * self.time_scale

    def drain(self) -> None:
        m, node = self.m, self.node
        for robot, r in self.readers:
            for msg in take(r):
                now = self.clock()
                if robot is None:
                    taken = node.on_pose_array(m.seconds(msg.header.stamp), _pose_rows(msg), now) > 0
                else:
                    o = msg.pose.orientation
                    taken = node.on_pose(robot, m.seconds(msg.header.stamp), msg.pose.position.x,
                                         msg.pose.position.y, (o.x, o.y, o.z, o.w), now)
                if taken:
                    self.newest_ns = max(self.newest_ns, msg.sample_info.source_timestamp)

    def step(self, t0: float, hold: bool = False) -> None:
        """Tick the node (``hold``: ``ProberNode.hold``), publish and count it; ``t0``: its start (wall s)."""
        stats, m = self.stats, self.m
        age = time.time() - 1e-9 * self.newest_ns
        tick = self.node.hold(self.clock()) if hold else self.node.tick(self.clock())
        stats.ticks += 1  # counted before it is published: an interrupt between leaves no step uncounted
        stats.policy_steps += tick.stepped
        stats.last = tick
        if tick.stepped:
            stats.pose_age_s.append(age)
        u, v, omega = tick.twist
        twist = m.Twist(linear=m.Vector3(x=u, y=v), angular=m.Vector3(z=omega))
        self.cmd.write(twist)
        header = m.Header(stamp=m.stamp(max(tick.stamp, 0.0)), frame_id="base_link")
        self.cmd_stamped.write(m.TwistStamped(header=header, twist=twist))
        self.belief.write(m.Float32MultiArray(layout=self.layout, data=[float(b) for b in tick.belief]))
        if self.estimate is not None and tick.estimate is not None:
            self.estimate.write(m.Float32MultiArray(layout=self.layout,
                                                    data=[float(p) for p in tick.estimate]))
        stats.compute_s.append(time.monotonic() - t0)

    def leave(self) -> None:
        """Announce the participant without the node (rmw does so when a node is destroyed)."""
        self.graph.write(entities_info(self.dp, []))


def serve(node: ProberNode, dp: Any, topics: Topics, stats: ServeStats, time_scale: float = 1.0,
          steps: int | None = None) -> ServeStats:
    """Run ``node`` on participant ``dp`` until ``steps`` policy steps are done (None: until interrupted),
    the wall clock ``time_scale`` times faster than the node's (``isli hil``'s faster than real time),
    ticking as its ``cfg.tick`` says, announced to the ROS 2 graph as ``topics`` names it."""
    check_tick(node.cfg.tick)
    check_node_name(topics.node_name, topics.namespace)
    stats.tick = node.cfg.tick
    served = _Served(node, dp, topics, stats, time_scale)
    try:
        (_pose_loop if node.cfg.tick == "pose" else _timer_loop)(served, steps)
    finally:
        served.leave()
    return stats


def _skip(served: _Served, deadline: float, period: float, t0: float) -> float:
    """The deadline after ``deadline`` (wall s), past the periods a tick started at ``t0`` ran over (counted,
    the first logged)."""
    deadline += period
    behind = time.monotonic() - deadline
    if behind > period:
        skipped = int(behind // period)
        if not served.stats.missed_deadlines:
            served.node.log(f"tick took {1e3 * (time.monotonic() - t0):.1f} ms, over the "
                            f"{1e3 * period:.1f} ms period: {skipped} period(s) skipped (further misses are "
                            "counted, not logged)")
        served.stats.missed_deadlines += skipped
        deadline += skipped * period
    return deadline


def _timer_loop(served: _Served, steps: int | None) -> None:
    node, stats = served.node, served.stats
    period = node.cfg.period / served.time_scale  # wall s
    deadline, anchored = served.start, False
    while steps is None or stats.policy_steps < steps:
        if not anchored:  # poll finely, so the first tick is half a period after the poses came
            served.drain()
            if np.isfinite(node.received).all():
                anchored, deadline = True, time.monotonic() + period / 2
                continue
            pause = deadline - time.monotonic()
            if pause > 0:
                time.sleep(min(pause, WAIT_POLL_S))
                continue
            t0 = time.monotonic()
        else:
            pause = deadline - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            t0 = time.monotonic()
            served.drain()
        stats.late_s.append(max(0.0, t0 - deadline))
        served.step(t0)
        deadline = _skip(served, deadline, period, t0)


def _pose_loop(served: _Served, steps: int | None) -> None:
    core = _cyclonedds().core
    node, stats = served.node, served.stats
    period = node.cfg.period / served.time_scale  # wall s
    waitset = core.WaitSet(served.dp)
    mask = core.SampleState.Any | core.ViewState.Any | core.InstanceState.Any
    conditions = [core.ReadCondition(r, mask) for _, r in served.readers]
    for c in conditions:
        waitset.attach(c)
    gate = PoseGate(node.cfg.period)
    deadline = served.start  # wall s: the next hold (the zero commands while the first poses are awaited)
    while steps is None or stats.policy_steps < steps:
        pause = deadline - time.monotonic()
        if pause > 0:
            waitset.wait(max(1, int(pause * 1e9)))  # until a pose comes, or the hold is due
        t0 = time.monotonic()
        served.drain()
        if gate.due(node.stamp):
            if gate.skipped and not stats.missed_deadlines:
                node.log(f"no set of poses in {gate.skipped} period(s) of their clock before the one stamped "
                         f"{gate.taken:.3f} s: the policy did not step in them (a gap in the stream, or the "
                         "node behind it; further misses are counted, not logged)")
            stats.missed_deadlines += gate.skipped
            served.step(t0)
            deadline = t0 + HOLD_AFTER * period
        elif t0 >= deadline:
            stats.late_s.append(t0 - deadline)
            served.step(t0, hold=True)
            deadline += period
            if time.monotonic() - deadline > period:  # the hold itself ran over: the cadence from now
                deadline = time.monotonic() + period
