"""``isli eval``: a trained checkpoint or a baseline prober by name over many episodes (evaluate.py).

``--distributed`` (one process per host): the episodes are split over every process's devices and the
results gathered to each; process 0 alone shows the progress bar, writes ``--out`` and prints, and no
process returns before process 0 has written.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import jax
from jax.experimental import multihost_utils

from mjx_isli.cli.args import (
    add_episode_args,
    add_prober_args,
    add_scenario_args,
    check_out,
    prober_from_args,
    progress_bar,
    run_record,
    scenario_from_args,
    start_distributed,
)
from mjx_isli.env import make_env
from mjx_isli.evaluate import evaluate, write_results
from mjx_isli.rollout import make_runner


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("eval", help="evaluate a checkpoint or a baseline prober over many episodes")
    add_scenario_args(p)
    add_prober_args(p)
    add_episode_args(p, 10_000, None, "directory for summary.json, episodes.npz and plots")
    p.add_argument("--plots", action="store_true", help="also write the evaluation figures (PNG) to --out")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    if args.plots and not args.out:
        raise ValueError("--plots needs --out DIR")
    check_out(args.out, "folder")
    start_distributed(args)  # before any other JAX call
    lead = jax.process_index() == 0
    cfg = scenario_from_args(args)
    env = make_env(cfg, backend=args.backend)
    prober = prober_from_args(args, env)
    desc = f"eval {prober.name} x{args.episodes}"
    with progress_bar(cfg.episode.length, desc, lead and not args.no_progress) as bar:
        summary, result = evaluate(env, prober, args.episodes, args.seed, args.chunk, progress=bar.update)
    summary.update(run_record(args, prober, env))
    one = None  # the belief figure's episode; every process runs it (a collective under jax.distributed)
    if args.plots:
        one = make_runner(env, prober, record_belief=True)(jax.random.PRNGKey(args.seed), 1)
    if lead:
        if args.out:
            write_results(args.out, summary, result, one, f"{prober.name}, {env.backend}, N={env.n_agents}",
                          cfg.episode.ctrl_dt)
        print(json.dumps({k: v for k, v in summary.items() if k != "versions"}, indent=2))
    if jax.process_count() > 1:  # no process returns before process 0 has written
        multihost_utils.sync_global_devices("isli eval: results written")
    return 0
