"""Arguments that several ``isli`` subcommands share: the scenario, the prober, an evaluation's episodes,
``--distributed``, and how a summary records the choices they made."""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from mjx_isli.records import provenance

# The names that parsers offer as choices, here so that a parser is built without importing the
# modules that define them (JAX, MuJoCo): tests/test_cli.py holds each to its source
BACKEND_NAMES = ("mjx", "pointmass", "reference")  # env/env.py BACKENDS
BASELINE_NAMES = ("centre", "front-runner", "observer", "oracle", "probe-in-turn", "random")  # BASELINES
PRESET_NAMES = ("fast", "paper", "smoke")  # ppo/config.py PRESETS
# jax.distributed.initialize's default heartbeat_timeout_seconds in jax 0.10.2 and 0.11.2 (this project's
# CPU and GPU versions), for the help text; without --heartbeat-timeout jax's own default applies
JAX_HEARTBEAT_TIMEOUT_S = 100


MAX_SEED = 2**32 - 1  # jax.random.PRNGKey takes a seed in uint32's range


def module_doc(name: str) -> str | None:
    """The docstring of the package's module ``name`` ("deploy.hil"), read from its source without
    importing it: a parser's description, where the module imports JAX."""
    path = Path(__file__).resolve().parents[1].joinpath(*name.split(".")).with_suffix(".py")
    return ast.get_docstring(ast.parse(path.read_text()), clean=False)


def check_flags(args: argparse.Namespace) -> None:
    """ValueError naming the flag of a value that no command can use, before any work: --seed outside
    [0, MAX_SEED], a count below 1 (--episodes, --max-batch, --steps, --popsize, --maxiter), a rate that
    is not a finite number > 0 (--speed, --fps) or a budget that is not one >= 0 (--max-minutes,
    --max-seconds)."""
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise ValueError(f"--seed={seed} is invalid: must be an integer in [0, {MAX_SEED}]")
    for name in ("episodes", "max_batch", "steps", "popsize", "maxiter"):  # --chunk: make_runner checks it
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')}={value} is invalid: must be an integer >= 1")
    for name in ("speed", "fps", "max_minutes", "max_seconds"):
        value = getattr(args, name, None)
        rate = name in ("speed", "fps")  # a rate must be > 0; a budget may be 0 (nothing, or one call)
        if value is not None and not (math.isfinite(value) and (value > 0 if rate else value >= 0)):
            flag, bound = "--" + name.replace("_", "-"), "> 0" if rate else ">= 0"
            raise ValueError(f"{flag}={value} is invalid: must be a finite number {bound}")


def check_out(path: str | None, kind: str, flag: str = "--out") -> None:
    """ValueError, before any work, where ``flag``'s ``path`` cannot take what a command writes:
    ``kind`` "folder" (it must not be a file) or "file" (it must not be a folder); and the nearest folder
    that exists on its way must be writable."""
    if path is None:
        return
    if kind == "folder" and os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a file, not a folder")
    if kind == "file" and os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a folder, not a file")
    parent = os.path.abspath(path if kind == "folder" else os.path.dirname(os.path.abspath(path)))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ValueError(f"{flag} {path!r} cannot be created: {parent!r} is a file")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"{flag} {path!r} cannot be written: {parent!r} is not writable")


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``--set swarm.max_speed=0.25`` pairs -> dotted-key dict; values parsed as JSON where possible."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def add_scenario_args(p: argparse.ArgumentParser,
                      backend_default: str = "the checkpoint's, else pointmass") -> None:
    p.add_argument("--backend", default=None, metavar="{pointmass,mjx,reference}",
                   help="physics backend: pointmass, mjx (the MJX robots, --set mjx.robot=planar|wheels) or "
                        "reference (the roller-level TurboPi in MuJoCo C, evaluation only; "
                        f"docs/REFERENCE_ROBOT.md) (default: {backend_default})")
    p.add_argument("--n", type=int, default=None,
                   help="swarm size N, leader included (default: the checkpoint's, else 6)")
    p.add_argument("--leader", type=int, default=None, help="fix the leader's index (default: random)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario field, e.g. --set prober.interaction_radius=0.3")


def add_prober_args(p: argparse.ArgumentParser) -> None:
    """--checkpoint PATH | --policy NAME (exactly one), --sample, --temperature, --transfer and --commit."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="run directory or checkpoint folder of a trained prober")
    src.add_argument("--policy", choices=BASELINE_NAMES, help="a baseline prober by name")
    p.add_argument("--sample", action="store_true", help="sample a checkpoint's actions, not the argmax")
    p.add_argument("--temperature", type=float, metavar="T",
                   help="sample a checkpoint's actions at temperature T > 0 (logits / T; 1 is --sample)")
    p.add_argument("--transfer", action="store_true",
                   help="accept a checkpoint trained on the other backend (point mass <-> MJX transfer)")
    p.add_argument("--commit", type=float, metavar="P",
                   help="a checkpoint with a leader head: once the head's posterior names a leader at "
                        "probability P or more, stop probing and shadow that agent to the episode's end")


def add_distributed_args(p: argparse.ArgumentParser, split: str) -> None:
    """``--distributed``, ``--coordinator``, ``--num-processes``, ``--process-id`` and
    ``--heartbeat-timeout`` on ``p``; ``split`` names what is split over the devices in the help text."""
    p.add_argument("--distributed", action="store_true",
                   help=f"call jax.distributed.initialize() first: one process per host, {split} split over "
                        "every host's devices, process 0 writing (docs/PERFORMANCE.md); on SLURM, Open MPI "
                        "or Cloud TPU the three flags below are detected, elsewhere give them")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="with --distributed: process 0's address and a free port, the same for every process")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed: how many processes")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed: this one's, 0 .. H-1")
    p.add_argument("--heartbeat-timeout", type=int, default=None, metavar="S",
                   help="with --distributed: seconds without a heartbeat after which a process counts as "
                        "lost and the others stop, e.g. while they wait at a barrier for a process 0 that "
                        f"crashed (default: jax's, {JAX_HEARTBEAT_TIMEOUT_S} s)")


def start_distributed(args: argparse.Namespace) -> None:
    """With ``--distributed``, ``distributed.initialize`` from the flags (call it before any other JAX call);
    ValueError naming the flags where they are given without --distributed, or naming --heartbeat-timeout
    where it is below 1 s."""
    given = [args.coordinator, args.num_processes, args.process_id, args.heartbeat_timeout]
    if not args.distributed:
        if any(v is not None for v in given):
            raise ValueError("--coordinator, --num-processes, --process-id and --heartbeat-timeout need "
                             "--distributed")
        return
    if args.heartbeat_timeout is not None and args.heartbeat_timeout < 1:
        raise ValueError(f"--heartbeat-timeout must be a whole number of seconds >= 1, got "
                         f"{args.heartbeat_timeout}")
    from mjx_isli import distributed

    distributed.initialize(args.coordinator, args.num_processes, args.process_id, args.heartbeat_timeout)


def add_episode_args(p: argparse.ArgumentParser, episodes: int, episodes_help: str | None,
                     out_help: str) -> None:
    """The flags of an evaluation over many episodes (``isli eval``, ``isli sweep``): --episodes, --seed,
    --out, --chunk, --no-progress and the --distributed group."""
    p.add_argument("--episodes", type=int, default=episodes,
                   help=f"{episodes_help or 'episodes'}, batched (default: %(default)s)")
    add_seed_arg(p)
    p.add_argument("--out", help=out_help)
    p.add_argument("--chunk", type=int, default=64,
                   help="steps per compiled chunk, the progress bar's granularity (default: %(default)s)")
    add_progress_arg(p)
    add_distributed_args(p, "the episodes")


def add_seed_arg(p: argparse.ArgumentParser, what: str = "episode i of seed s is the same start and "
                 "leader for every prober (not env.reset(PRNGKey(s)): docs/BRAX.md)") -> None:
    p.add_argument("--seed", type=int, default=0, help=f"PRNG seed, 0 .. {MAX_SEED}: {what} (default: 0)")


def add_progress_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar on stderr (none is drawn anyway when stderr is not a terminal)")


def add_json_arg(p: argparse.ArgumentParser, what: str = "the summary") -> None:
    p.add_argument("--json", action="store_true",
                   help=f"print {what} as JSON on stdout and nothing else there (human text: stderr)")


def scenario_from_args(args: argparse.Namespace):
    """The scenario of --n, --leader and --set; fills in --n, --backend and the MJX robot model where
    they were not given: from ``--checkpoint``'s metadata if there is one (the robot model only when the
    backend is the checkpoint's: a prober trained on the wheels robot is evaluated on it), else N = 6 on
    the point-mass backend."""
    from mjx_isli.config import from_dict

    meta: dict = {}
    checkpoint = getattr(args, "checkpoint", None)
    if checkpoint is not None:
        from mjx_isli.ppo.checkpoint import load_meta, require_checkpoint, resolve_checkpoint

        meta = load_meta(require_checkpoint(checkpoint))
        meta_file = os.path.join(resolve_checkpoint(checkpoint), "meta.json")
    if args.n is None:
        args.n = int(meta.get("n_agents", 6))
    if args.backend is None:
        args.backend = meta.get("backend", "pointmass")
    overrides = parse_overrides(args.set)
    if args.leader is not None:
        overrides["swarm.leader"] = args.leader
    if args.backend == meta.get("backend") and "mjx.robot" not in overrides:
        robot = _trained_robot(meta, meta_file) if meta.get("backend") == "mjx" else None
        if robot is not None:
            overrides["mjx.robot"] = robot
    return from_dict({"swarm.n_agents": args.n, **overrides})  # a --set key n_agents is unknown there


def _trained_robot(meta: dict[str, Any], meta_file: str) -> str | None:
    """The MJX robot model that an MJX checkpoint's ``scenario.mjx.robot`` records (None: the block
    records none, the default model); ValueError naming ``meta_file`` and the field where the scenario is
    null (a run made through the library without one: the model is unknown) or a block is not an object."""
    scenario = meta["scenario"]
    if scenario is None:
        raise ValueError(f"{meta_file}: field 'scenario' is null: the MJX robot model this prober was "
                         "trained on is not recorded; give it with --set mjx.robot=planar|wheels")
    mjx = scenario.get("mjx", {})
    if not isinstance(mjx, dict):
        raise ValueError(f"{meta_file}: field 'scenario.mjx' is {type(mjx).__name__}, expected an object")
    robot = mjx.get("robot")
    if robot is not None and not isinstance(robot, str):
        raise ValueError(f"{meta_file}: field 'scenario.mjx.robot' is {robot!r}, expected a string")
    return robot


def prober_from_args(args: argparse.Namespace, env: Any, transfer: bool | None = None):
    """The prober of --checkpoint or --policy with --sample, --temperature, --transfer and --commit
    (``transfer`` instead of --transfer where given)."""
    from mjx_isli.evaluation.evaluate import make_prober

    return make_prober(env, args.policy, args.checkpoint, args.sample,
                       args.transfer if transfer is None else transfer, args.temperature, args.commit)


def creation_record(args: argparse.Namespace) -> dict[str, Any]:
    """What a result records when it is written: the command (``portable_argv`` of ``args.argv``, the
    arguments as ``cli.main`` received them), the code (``args.code``: ``provenance.code_identity`` as
    ``cli.main`` took it when the command started: commit, whether the tree was dirty, a hash of the
    package's sources) and the device (``provenance.creation_record``)."""
    return provenance.creation_record(args.argv, args.code)


def run_record(args: argparse.Namespace, prober: Any, env: Any) -> dict[str, Any]:
    """How a summary's prober and scenario were chosen: its checkpoint, whether it ran on the other
    backend, whether it sampled (as ``make_prober`` chose) and at which temperature, its --commit
    threshold, the --set overrides, and the MJX robot model (``mjx.robot``; None on the point-mass
    backend), which a checkpoint's own scenario may set without any override; and ``creation_record``."""
    sample = args.checkpoint is not None and not prober.greedy
    return {"checkpoint": args.checkpoint, "transfer": bool(args.transfer and args.checkpoint),
            "sample": sample, "temperature": prober.temperature if sample else None,
            "commit": args.commit,
            "overrides": list(args.set or []),
            "robot": env.cfg.mjx.robot if env.backend == "mjx" else None, **creation_record(args)}


def progress_bar(total: int, desc: str, enabled: bool):
    """A tqdm bar on stderr, drawn only when ``enabled`` (no --no-progress) and stderr is a terminal: a
    redirected log gets no carriage-return lines."""
    from tqdm import tqdm

    shown = enabled and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="step", disable=not shown, file=sys.stderr, leave=False)
