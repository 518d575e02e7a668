"""``isli hil``: hardware in the loop without the hardware: the simulator here, the served prober
(``isli serve``) in a process of its own, over loopback DDS (deploy/hil.py; docs/DEPLOY.md)."""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from typing import Any

import numpy as np

from mjx_isli.cli.args import (
    add_json_arg,
    add_scenario_args,
    check_out,
    creation_record,
    module_doc,
    scenario_from_args,
)
from mjx_isli.config import check_commit
from mjx_isli.deploy.numpy_policy import CommitPolicy, NumpyPolicy
from mjx_isli.records.atomic import write_json

DOMAIN = 77  # DDS domain id of the loop; chosen here: away from ROS 2's default 0, in [0, 232]
SERVE_EXIT_S = 10.0  # wall s the served prober gets to write its measurements once told to stop


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("hil", help="hardware in the loop: the simulator and the served prober, DDS",
                              description=module_doc("deploy.hil"),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--export", required=True, help="the policy .npz written by isli export")
    add_scenario_args(p, backend_default="pointmass")
    p.add_argument("--episodes", type=int, default=1, help="episodes, each with a fresh served prober")
    p.add_argument("--seed", type=int, default=0, help="episode i runs from seed + i")
    p.add_argument("--steps", type=int, default=None,
                   help="control steps per episode (default: the episode's length)")
    p.add_argument("--speed", type=float, default=1.0, help="times faster than real time (default: 1)")
    p.add_argument("--latency", type=float, default=0.0, help="s added to every command (sim clock)")
    p.add_argument("--jitter", type=float, default=0.0, help="s, uniform [0, J] added per command")
    p.add_argument("--commit", type=float, default=None, metavar="P",
                   help="an export with a leader head: serve it with isli serve --commit P (probe until the "
                        "head names a leader at probability P, then shadow it), and run the same rule in "
                        "process")
    p.add_argument("--domain", type=int, default=DOMAIN, help="DDS domain id (default: %(default)s)")
    p.add_argument("--out", required=True, help="folder: summary.json, the served prober's logs, the bag")
    add_json_arg(p, "the run's summary (what --out/summary.json holds)")
    p.set_defaults(func=run)
    return p


def serve_command(args: argparse.Namespace, n: int, rate: float, stats: str) -> list[str]:
    """The served prober's command line: ``isli serve`` on loopback DDS, poses as one PoseArray."""
    from mjx_isli.deploy import hil

    commit = [] if args.commit is None else ["--commit", repr(args.commit)]
    return [sys.executable, "-m", "mjx_isli.cli", "serve", "--export", args.export, "--n", str(n),
            "--loopback", "--domain", str(args.domain), "--pose-array", hil.POSE_ARRAY_TOPIC,
            "--rate", repr(rate), "--time-scale", repr(args.speed), "--stats-out", stats, *commit]


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(SERVE_EXIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run(args: argparse.Namespace) -> int:
    from mjx_isli.deploy import dds, hil

    for name in ("latency", "jitter"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"--{name}={value} is invalid: must be a finite number of seconds >= 0")
    if args.commit is not None:
        check_commit(args.commit)
    check_out(args.out, "folder")
    policy = NumpyPolicy.load(args.export)
    if args.commit is not None:  # the export has a leader head, before any process starts
        policy = CommitPolicy(policy, args.commit)
    if args.n is None:
        args.n = policy.n_agents
    cfg = scenario_from_args(args)
    steps = cfg.episode.length if args.steps is None else args.steps
    if not 1 <= steps <= cfg.episode.length:
        raise ValueError(f"--steps={steps} is invalid: must be in [1, {cfg.episode.length}] (episode.length)")
    dt = cfg.episode.ctrl_dt
    hc = hil.HilConfig(steps=steps, speed=args.speed, latency_s=args.latency, jitter_s=args.jitter,
                       domain=args.domain, mocap_noise=cfg.loop.position_noise,
                       mocap_dropout=cfg.loop.dropout)
    env = hil.sim_env(cfg, args.backend)
    os.makedirs(args.out, exist_ok=True)
    dp = dds.participant(args.domain, dds.LOOPBACK)
    rng = np.random.default_rng(args.seed)
    # the DDS loop's own delay is at most one step when a command misses its deadline
    latencies = list(range(math.ceil((args.latency + args.jitter) / dt - 1e-9) + 2))
    episodes = []
    for i in range(args.episodes):
        seed, stats = args.seed + i, os.path.join(args.out, f"serve_{i}.json")
        with open(os.path.join(args.out, f"serve_{i}.log"), "w") as log:
            proc = subprocess.Popen(serve_command(args, cfg.swarm.n_agents, 1.0 / dt, stats), stdout=log,
                                    stderr=subprocess.STDOUT)
            try:
                bag = os.path.join(args.out, "bag") if i == 0 else None
                ep = hil.run_episode(env, seed, hc, dp, rng, bag=bag,
                                     alive=lambda p=proc: p.poll() is None)
            except ValueError as e:
                raise ValueError(f"{e} (its log: {log.name})") from None
            finally:
                _stop(proc)
        with open(stats) as f:
            ep["serve"] = json.load(f)
        twins = [hil.in_process(policy, cfg, args.backend, seed, steps, lat) for lat in latencies]
        ep["in_process"] = {"act_latency": latencies, "choice": [t["choice"] for t in twins]}
        ep["matches_in_process"] = ep["choice"] in ep["in_process"]["choice"]
        if args.commit is not None:  # the control step each committed at, served and in process
            stamp = ep["serve"]["committed_stamp"]
            ep["committed_at"] = None if stamp is None else round(stamp / dt)
            ep["in_process"]["committed_at"] = [t["committed_at"] for t in twins]
        episodes.append(ep)
        committed = "" if args.commit is None else (
            f", committed at step {ep['committed_at']} (in process: {ep['in_process']['committed_at']})")
        print(f"episode {i}: leader {ep['leader']}, served prober's choice {ep['choice']} (in process at "
              f"{latencies} steps of latency: {ep['in_process']['choice']}){committed}, "
              f"{ep['held_steps']} of {steps} steps without a fresh command, pose-to-command latency p50 "
              f"{ep['latency_sim_ms']['p50']:.1f} ms p99 {ep['latency_sim_ms']['p99']:.1f} ms (sim clock)",
              file=sys.stderr if args.json else sys.stdout)
        if ep["sim_behind_steps"]:
            print(f"episode {i}: the simulator fell behind at {ep['sim_behind_steps']} of {steps} steps "
                  f"(its step p50 {ep['sim_step_ms']['p50']:.1f} ms of wall time against a "
                  f"{1e3 * dt / args.speed:.1f} ms period): a lower --speed measures the served prober, not "
                  "the simulator", file=sys.stderr)
    summary = {"export": args.export, "export_source": policy.meta["source"], "backend": args.backend,
               "n_agents": cfg.swarm.n_agents,
               "seed": args.seed, "episodes": len(episodes), "steps": steps, "ctrl_dt": dt,
               "speed": args.speed,
               "latency_s": args.latency, "jitter_s": args.jitter, "commit": args.commit,
               "overrides": list(args.set or []),
               "accuracy": float(np.mean([e["identified"] for e in episodes])),
               "matches_in_process": int(sum(e["matches_in_process"] for e in episodes)),
               "held_steps": int(sum(e["held_steps"] for e in episodes)),
               "serve_missed_deadlines": int(sum(e["serve"]["missed_deadlines"] for e in episodes)),
               "episode_results": episodes, **creation_record(args)}
    summary_path = os.path.join(args.out, "summary.json")
    try:
        write_json(summary_path, summary)
    except OSError as e:  # its own name, not the temporary file's that the write went through
        raise ValueError(f"{summary_path} could not be written: {e.strerror or e}") from None
    print(f"wrote {args.out}: accuracy {summary['accuracy']:.3f} over {len(episodes)} episodes, "
          f"{summary['matches_in_process']} matching the in-process run",
          file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(summary, indent=1))
    return 0
