"""``isli fit``: the MJX robots' parameters fitted to a logged run (evaluation/sysid.py)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from mjx_isli.cli.args import add_json_arg, check_out, creation_record, parse_overrides
from mjx_isli.evaluation import sysid
from mjx_isli.records.atomic import write_json


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("fit", help="system identification: MJX robot parameters fitted to a log",
                              description=sysid.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log", required=True, help="the logged run: .npz (t, positions, commands), .csv "
                                                f"({','.join(sysid.CSV_COLUMNS)}) or a rosbag2 folder")
    p.add_argument("--pose-topic", metavar="TOPIC",
                   help="a rosbag2 log's poses: a PoseArray topic (pose i = robot i) or a pattern with {i} "
                        "of PoseStamped topics (default: the bag's one PoseArray topic, else /robot{i}/pose)")
    p.add_argument("--command-topic", metavar="TOPIC",
                   help="a rosbag2 log's commands, AccelStamped (world frame) or Twist / TwistStamped "
                        "(body frame): a pattern with {i}, or one topic for one robot (--command-robot) "
                        "(default: /robot{i}/cmd_accel, else the bag's one topic of those types, as isli "
                        "hil's /cmd_vel)")
    p.add_argument("--command-robot", type=int, metavar="N",
                   help="the pose row that a single --command-topic commands (default: the last, the "
                        "prober, as isli hil records it); robots without commands are not fitted")
    p.add_argument("--params", required=True, metavar="A,B,...",
                   help=f"the parameters to fit: {', '.join(sysid.PARAMETERS)} (wheels robot only: "
                        f"{', '.join(sysid.WHEELS_ONLY)})")
    p.add_argument("--bounds", action="append", metavar="NAME=LO,HI",
                   help="a parameter's search bounds (default: " + "; ".join(
                       f"{k} {lo:g}-{hi:g}"
                       for k, ((lo, hi), _) in {**sysid.CONTINUOUS, **sysid.INTEGER}.items()) + ")")
    p.add_argument("--per-robot-gain", action="store_true",
                   help="fit each robot's motor gain (a lab's robots run on their own batteries); the "
                        "result's motor_gain is their mean, per_robot lists them")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a scenario field, e.g. --set mjx.robot=wheels (arena, control and physics steps)")
    p.add_argument("--popsize", type=int, default=16, help="differential evolution's population factor")
    p.add_argument("--maxiter", type=int, default=30, help="differential evolution's generations at most")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of differential evolution's initial population (default: %(default)s)")
    p.add_argument("--out", help="file for the result as JSON (fit.json)")
    add_json_arg(p, "the result (less code and device, which --out records)")
    p.set_defaults(func=run)
    return p


def parse_bounds(items: list[str] | None) -> dict[str, tuple[float, float]]:
    """``--bounds NAME=LO,HI`` -> {name: (lo, hi)}; ValueError naming a bad one."""
    out = {}
    for item in items or []:
        name, _, raw = item.partition("=")
        try:
            lo, hi = (float(v) for v in raw.split(","))
        except ValueError:
            raise ValueError(f"--bounds {item!r}: expected NAME=LO,HI") from None
        if name not in sysid.PARAMETERS or not lo < hi:
            raise ValueError(f"--bounds {item!r}: NAME one of {list(sysid.PARAMETERS)} and LO < HI")
        out[name] = (lo, hi)
    return out


def run(args: argparse.Namespace) -> int:
    from mjx_isli.config import from_dict

    cfg = from_dict(parse_overrides(args.set))
    names = sysid.check_names([n.strip() for n in args.params.split(",") if n.strip()], cfg.mjx.robot)
    bounds = parse_bounds(args.bounds)
    check_out(args.out, "file")
    log = sysid.read_log(args.log, cfg.episode.ctrl_dt, cfg.arena, args.pose_topic, args.command_topic,
                         args.command_robot)  # before anything compiles
    text = sys.stderr if args.json else sys.stdout  # with --json, stdout carries the JSON alone
    note = sysid.uncommanded_note(args.log, log)
    if note:
        print(note, file=text)
    def progress(generation: int, rms: float) -> None:
        print(f"generation {generation}/{args.maxiter}: rms position error {1000 * rms:.2f} mm",
              file=sys.stderr, flush=True)

    result = sysid.fit(cfg, log, names, bounds, args.seed, args.popsize, args.maxiter,
                       args.per_robot_gain, progress)  # finite, or refused
    result.update(log=os.path.basename(os.path.normpath(args.log)), log_robots=log["robots"].tolist(),
                  overrides=list(args.set or []), **creation_record(args))
    print(sysid.format_result(result), file=text)
    if args.out:
        try:
            write_json(args.out, result)
        except OSError as e:  # its own name, not the temporary file's that the write went through
            raise ValueError(f"--out {args.out!r} could not be written: {e.strerror or e}") from None
        print(f"wrote {args.out}", file=text)
    if args.json:
        shown = {k: v for k, v in result.items() if k not in ("code", "device")}
        print(json.dumps(shown, indent=2, allow_nan=False))
    return 0
