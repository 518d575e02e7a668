"""Evaluation harness: ``isli eval`` over a trained checkpoint or a baseline prober by name.

All episodes run side by side in one batched, jitted rollout (``rollout.make_runner``); the host only
advances the progress bar between chunks of steps. Writes ``summary.json`` (headline figures, with the
device and package versions) and ``episodes.npz`` (per-episode arrays), and on request the paper's
evaluation figures (``plots.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import jax
import numpy as np

from mjx_isli.atomic import atomic_write, write_json
from mjx_isli.baselines import make_baseline
from mjx_isli.env import IsliEnv, make_env
from mjx_isli.ppo.checkpoint import package_versions
from mjx_isli.rollout import make_runner, summarise


def device_info() -> dict[str, Any]:
    d = jax.devices()[0]
    return {"platform": d.platform, "device_kind": d.device_kind, "device_count": jax.device_count()}


def make_prober(env: IsliEnv, policy: str | None, checkpoint: str | None, sample: bool = False,
                transfer: bool = False):
    """A baseline by name, or the trained policy of a checkpoint (greedy unless ``sample``; ``transfer``:
    the checkpoint may come from the other backend)."""
    if (policy is None) == (checkpoint is None):
        raise ValueError("give exactly one of --policy NAME or --checkpoint PATH")
    if policy is not None:
        return make_baseline(policy, env.cfg)
    from mjx_isli.ppo.checkpoint import require_checkpoint
    from mjx_isli.ppo.prober import load_prober

    return load_prober(require_checkpoint(checkpoint), env, greedy=not sample, transfer=transfer)


def evaluate(env: IsliEnv, prober, episodes: int, seed: int = 0, chunk: int = 64, record_belief: bool = False,
             progress=None) -> tuple[dict, dict]:
    """Run ``episodes`` episodes; returns (summary dict, per-episode result dict)."""
    if episodes < 1:
        raise ValueError(f"--episodes={episodes} is invalid: must be >= 1")
    runner = make_runner(env, prober, chunk=chunk, record_belief=record_belief)
    start = time.perf_counter()
    result = runner(jax.random.PRNGKey(seed), episodes, progress=progress)
    wall = time.perf_counter() - start
    summary = summarise(result, env.cfg.episode.ctrl_dt)
    summary["agent_mean_distance_last_half"] = np.mean(result["agent_mean_distance"], axis=0).tolist()
    summary.update(prober=prober.name, backend=env.backend, n_agents=env.n_agents, seed=seed,
                   leader=env.cfg.swarm.leader, episode_length=env.cfg.episode.length, wall_time_s=wall,
                   device=device_info(), versions=package_versions())
    return summary, result


def add_eval_parser(subparsers: Any) -> argparse.ArgumentParser:
    from mjx_isli.cli import add_prober_args, add_scenario_args

    p = subparsers.add_parser("eval", help="evaluate a checkpoint or a baseline prober over many episodes")
    add_scenario_args(p)
    add_prober_args(p)
    p.add_argument("--episodes", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="directory for summary.json, episodes.npz and plots")
    p.add_argument("--plots", action="store_true", help="also write the evaluation figures (PNG) to --out")
    p.add_argument("--chunk", type=int, default=64, help="steps per compiled chunk (progress granularity)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=eval_command)
    return p


def eval_command(args: argparse.Namespace) -> int:
    from mjx_isli.cli import progress_bar, scenario_from_args

    if args.plots and not args.out:
        raise ValueError("--plots needs --out DIR")
    cfg = scenario_from_args(args)
    env = make_env(cfg, backend=args.backend)
    prober = make_prober(env, args.policy, args.checkpoint, args.sample, args.transfer)
    desc = f"eval {prober.name} x{args.episodes}"
    with progress_bar(cfg.episode.length, desc, not args.no_progress) as bar:
        summary, result = evaluate(env, prober, args.episodes, args.seed, args.chunk, progress=bar.update)
    summary["checkpoint"] = args.checkpoint
    summary["transfer"] = bool(args.transfer and args.checkpoint)
    summary["sample"] = bool(args.sample and args.checkpoint)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        write_json(os.path.join(args.out, "summary.json"), summary)
        atomic_write(os.path.join(args.out, "episodes.npz"), lambda f: np.savez_compressed(f, **result),
                     binary=True)
        if args.plots:
            from mjx_isli import plots

            plots.distance_histograms(result, os.path.join(args.out, "distance_histogram.png"),
                                      title=f"{prober.name}, {env.backend}, N={env.n_agents}")
            one = make_runner(env, prober, record_belief=True)(jax.random.PRNGKey(args.seed), 1)
            plots.belief_over_time(one, cfg.episode.ctrl_dt, os.path.join(args.out, "belief.png"))
    print(json.dumps({k: v for k, v in summary.items() if k != "versions"}, indent=2))
    return 0
