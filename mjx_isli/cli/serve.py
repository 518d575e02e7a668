"""``isli serve``: an exported prober as a long-running node on ROS 2 topics through Cyclone DDS
(deploy/serve.py, deploy/dds.py; docs/DEPLOY.md). Runs without JAX: ``isli`` imports neither JAX nor brax
for it. Its log (the start line, input faults, state changes) goes to stderr; when it stops, one line of
JSON on stdout counts its ticks, policy steps, missed deadlines, rejected messages and faults
(``--stats-out`` writes the whole record)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from typing import Any

from mjx_isli.cli.args import check_out
from mjx_isli.deploy import dds, serve
from mjx_isli.deploy.numpy_policy import CommitPolicy, NumpyPolicy
from mjx_isli.records.atomic import write_json
from mjx_isli.records.provenance import cpu_device, creation_record


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("serve", help="run an exported prober as a ROS 2-compatible DDS node",
                              description=dds.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--export", required=True, help="the policy .npz written by isli export")
    p.add_argument("--n", type=int, default=None, help="swarm size N (default: the export's)")
    p.add_argument("--rate", type=float, default=serve.RATE_HZ,
                   help="command rate, Hz (default: %(default)s)")
    p.add_argument("--tick", default=serve.TICK, metavar="{" + ",".join(serve.TICK_MODES) + "}",
                   help="what starts a policy step: pose, a set of poses stamped in a new period (once a "
                        "period of the poses' clock; the command follows its poses by the step), or timer, "
                        "a wall-clock timer at --rate whatever the poses do (default: %(default)s)")
    p.add_argument("--node-name", default=dds.NODE_NAME,
                   help="the node's name in the ROS 2 graph, ros2 node list (default: %(default)s)")
    p.add_argument("--namespace", default=dds.NAMESPACE,
                   help="the node's namespace in the ROS 2 graph; the topics stay as given "
                        "(default: %(default)s)")
    p.add_argument("--commit", type=float, default=None, metavar="P",
                   help="an export with a leader head: once its posterior names a leader at probability P "
                        "or more, stop probing and shadow that robot (isli eval --commit's rule)")
    p.add_argument("--stale-after", type=float, default=serve.STALE_AFTER_S,
                   help="s without a robot's pose after which the command is zero (default: %(default)s)")
    p.add_argument("--max-clock-ahead", type=float, default=serve.MAX_CLOCK_AHEAD_S,
                   help="s a pose's stamp may be ahead of this host's clock; later ones are dropped "
                        "(default: %(default)s)")
    p.add_argument("--domain", type=int, default=None,
                   help="DDS domain id (default: ROS_DOMAIN_ID, else 0)")
    net = p.add_argument_group("network and security (docs/DEPLOY.md, Security; default: Cyclone DDS's own "
                               "configuration, CYCLONEDDS_URI: its default interface, multicast discovery)")
    net.add_argument("--loopback", action="store_true",
                     help="confine DDS to 127.0.0.1: interface lo, no multicast, the peer 127.0.0.1 (tests, "
                          "isli hil)")
    net.add_argument("--interface", default=None, metavar="NAME|ADDRESS",
                     help="join on this network interface only (eth0, or its address)")
    net.add_argument("--peer", action="append", default=None, metavar="ADDRESS",
                     help="discover this host by unicast (repeat for each); given, multicast is off")
    net.add_argument("--security", default=None, metavar="ENCLAVE",
                     help="run DDS Security with this SROS2 enclave folder (identity_ca.cert.pem, cert.pem, "
                          "key.pem, permissions_ca.cert.pem, governance.p7s, permissions.p7s); needs a "
                          "Cyclone DDS built with security")
    p.add_argument("--pose-array", default=None, metavar="TOPIC",
                   help="read all N + 1 poses from one PoseArray topic, prober last (default: per robot)")
    p.add_argument("--pose-topic", default=dds.POSE_TOPIC,
                   help="per-robot PoseStamped topic, {i} the robot, N the prober (default: %(default)s)")
    p.add_argument("--cmd-topic", default=dds.CMD_TOPIC, help="Twist output (default: %(default)s)")
    p.add_argument("--cmd-stamped-topic", default=dds.CMD_STAMPED_TOPIC,
                   help="TwistStamped twin of the command (default: %(default)s)")
    p.add_argument("--belief-topic", default=dds.BELIEF_TOPIC,
                   help="Float32MultiArray belief output (default: %(default)s)")
    p.add_argument("--estimate-topic", default=dds.ESTIMATE_TOPIC,
                   help="Float32MultiArray output of an export's leader-head posterior, where it has one "
                        "(default: %(default)s)")
    p.add_argument("--steps", type=int, default=None, help="stop after this many policy steps (default: run)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="run the clock this many times faster than real time (isli hil; default 1)")
    p.add_argument("--stats-out", default=None,
                   help="write the loop's measurements here (JSON) on exit; checked at the start")
    p.set_defaults(func=run)
    return p


def _stop(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def domain_id(flag: int | None) -> int:
    """``--domain`` where given, else ROS_DOMAIN_ID as ROS 2 reads it (unset or empty: 0); ValueError
    naming ROS_DOMAIN_ID where it is no integer. Read here, when the command runs, so that a bad value
    stops only the command that joins DDS."""
    if flag is not None:
        return flag
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID={raw!r} is invalid: a ROS 2 domain id is an integer in [0, 232] "
                         "(unset it, or give --domain)") from None


def network_from_args(args: argparse.Namespace) -> dds.Network:
    """The participant's ``dds.Network`` of --loopback, --interface, --peer and --security."""
    if args.loopback and (args.interface or args.peer):
        raise ValueError("--loopback is --interface lo --peer 127.0.0.1: give it or those, not both")
    base = dds.LOOPBACK if args.loopback else dds.Network(interface=args.interface,
                                                          peers=tuple(args.peer or ()))
    return dds.Network(base.interface, base.peers, args.security)


def run(args: argparse.Namespace) -> int:
    for name in ("rate", "stale_after", "time_scale", "max_clock_ahead"):
        value = getattr(args, name)
        if not (value > 0 and value < float("inf")):
            raise ValueError(f"--{name.replace('_', '-')}={value} is invalid: must be a finite number > 0")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps={args.steps} is invalid: must be an integer >= 1")
    domain = domain_id(args.domain)
    network = network_from_args(args)
    dds.check_network(network)
    serve.check_tick(args.tick)
    dds.check_node_name(args.node_name, args.namespace)
    check_out(args.stats_out, "file", "--stats-out")  # before the node starts: it is written at its end
    policy = NumpyPolicy.load(args.export)
    if args.commit is not None:  # velocities over the node's own period, the rate it sees the poses at
        policy = CommitPolicy(policy, args.commit, dt=1.0 / args.rate)
    n = policy.n_agents if args.n is None else args.n
    cfg = serve.ServeConfig(rate_hz=args.rate, stale_after_s=args.stale_after,
                            max_clock_ahead_s=args.max_clock_ahead, tick=args.tick)
    node = serve.ProberNode(policy, n, cfg)
    topics = dds.Topics(pose_array=args.pose_array, pose=args.pose_topic, cmd=args.cmd_topic,
                        cmd_stamped=args.cmd_stamped_topic, belief=args.belief_topic,
                        estimate=args.estimate_topic, node_name=args.node_name, namespace=args.namespace)
    if args.pose_array is None:
        topics.pose_topics(n)
    serve.check_rate(serve.step_times(policy, n), args.rate, args.time_scale)
    dp = dds.participant(domain, network)
    node_path = args.namespace.rstrip("/") + "/" + args.node_name
    print(f"serving {args.export} (N={n}) as node {node_path} at {args.rate} Hz, ticked by {args.tick}, "
          f"on domain {domain} ({network.describe()}): poses from {args.pose_array or args.pose_topic}, "
          f"commands on {args.cmd_topic}", file=sys.stderr, flush=True)
    stats = dds.ServeStats()
    signal.signal(signal.SIGTERM, _stop)
    try:
        dds.serve(node, dp, topics, stats, args.time_scale, args.steps)
    except KeyboardInterrupt:
        pass
    summary = stats.summary(node)
    if args.stats_out:
        # the device without JAX: the node runs on the robot's CPU
        record = creation_record(args.argv, args.code, device=cpu_device())
        try:
            write_json(args.stats_out, dict(summary, **record))
        except OSError as e:  # its own name, not the temporary file's that the write went through
            why = e.strerror or e
            raise ValueError(f"--stats-out {args.stats_out!r} could not be written: {why}") from None
    keys = ("ticks", "policy_steps", "missed_deadlines", "rejected", "faults")
    print(json.dumps({k: summary[k] for k in keys}), flush=True)  # stdout: the command's one result
    return 0
