"""What ``isli bench`` measures and how large: the sizes of each measurement (``Profile``, one per machine
in ``PROFILES``), the order in which a list of sizes is measured, and what one measurement is."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

EVAL_EPISODES_TARGET = 10_000  # episodes of the evaluation target (docs/PERFORMANCE.md, "Targets")
# a measurement: its label (what it measures, as the JSON row names it) and the call that measures it
Measurement = tuple[dict[str, Any], Callable[[], dict[str, Any]]]


@dataclasses.dataclass(frozen=True)
class Profile:
    """How large each measurement is. Every field can be overridden with ``--set FIELD=VALUE``."""

    n_agents: tuple[int, ...]  # swarm sizes N of the env and mjc sections
    batch: tuple[int, ...]  # point-mass batch sizes B of the env section
    mjx_batch: tuple[int, ...]  # MJX batch sizes
    steps: int  # control steps T per timed point-mass call
    mjx_steps: int  # control steps T per timed MJX call
    repeats: int  # timed calls per measurement; the median is reported
    env_backends: tuple[str, ...]  # env models of the env section, keys of env.ENV_MODELS
    mjc_steps: int  # control steps per timed MuJoCo C run
    presets: tuple[str, ...]  # PPO presets of the train and flops sections
    train_backends: tuple[str, ...]
    train_updates: int  # PPO updates per timed Trainer.run call
    train_calls: int  # timed Trainer.run calls after the warm-up call
    eval_backends: tuple[str, ...]
    eval_episodes: int  # point-mass episodes per eval run
    mjx_eval_episodes: int  # MJX episodes per eval run
    eval_policy: str  # the baseline prober of the eval section
    eval_network: str  # the preset whose (fresh) network the S5 prober of the eval section has
    eval_repeats: int  # timed eval runs after the warm-up run
    latency_calls: int  # timed policy steps
    latency_networks: tuple[tuple[str, int], ...]  # (pooling, N) of each policy the latency section times
    flops_batch: int  # batch at which the act and env steps are counted
    matmul_size: int  # n of the n x n x n matmuls that measure the device's matrix rate
    copy_mib: int  # MiB of the array whose copy measures the memory bandwidth
    max_seconds: float  # the run's deadline, seconds after its start: no measurement starts later


_GPU_BATCHES = tuple(128 * 2**k for k in range(8))  # 128 .. 16384, doubling
# the paper's flattened network at N = 6 (the target's row), and the attention-pooled one, whose cost grows
# with N, at the smallest and largest N of the shipped probers
_LATENCY_NETWORKS = (("flatten", 6), ("attention", 6), ("attention", 30))

PROFILES: dict[str, Profile] = {
    "quick": Profile(n_agents=(6,), batch=(16, 64), mjx_batch=(8,), steps=32, mjx_steps=4, repeats=3,
                     env_backends=("pointmass", "mjx"), mjc_steps=100, presets=("smoke",),
                     train_backends=("pointmass",), train_updates=1, train_calls=2,
                     eval_backends=("pointmass",), eval_episodes=16, mjx_eval_episodes=4,
                     eval_policy="oracle", eval_network="smoke", eval_repeats=1, latency_calls=200,
                     latency_networks=(("flatten", 6),), flops_batch=64, matmul_size=512, copy_mib=64,
                     max_seconds=600.0),
    "cpu": Profile(n_agents=(6, 10, 20, 30), batch=(16, 64, 256, 1024), mjx_batch=(16, 64), steps=64,
                   mjx_steps=8, repeats=3, env_backends=("pointmass", "mjx", "wheels"), mjc_steps=400,
                   presets=("smoke", "paper"), train_backends=("pointmass",), train_updates=1, train_calls=2,
                   eval_backends=("pointmass", "mjx"), eval_episodes=256, mjx_eval_episodes=16,
                   eval_policy="oracle", eval_network="paper", eval_repeats=1, latency_calls=2000,
                   latency_networks=_LATENCY_NETWORKS, flops_batch=256, matmul_size=2048, copy_mib=256,
                   max_seconds=3600.0),
    "gpu": Profile(n_agents=(6, 10, 20, 30), batch=_GPU_BATCHES, mjx_batch=_GPU_BATCHES, steps=256,
                   mjx_steps=16, repeats=5, env_backends=("pointmass", "mjx", "wheels"), mjc_steps=500,
                   presets=("fast", "paper"), train_backends=("pointmass", "mjx"), train_updates=2,
                   train_calls=2, eval_backends=("pointmass", "mjx"), eval_episodes=EVAL_EPISODES_TARGET,
                   mjx_eval_episodes=2048, eval_policy="oracle", eval_network="paper", eval_repeats=2,
                   latency_calls=2000, latency_networks=_LATENCY_NETWORKS, flops_batch=4096, matmul_size=8192,
                   copy_mib=1024, max_seconds=240.0),
}


def coarse_to_fine(xs: Sequence[Any]) -> list[Any]:
    """The ends first, then midpoints of ever finer intervals: a time cut leaves an even spread."""
    xs = list(xs)
    if len(xs) <= 2:
        return xs
    order, intervals = [0, len(xs) - 1], [(0, len(xs) - 1)]
    while intervals:
        lo, hi = intervals.pop(0)
        if hi - lo > 1:
            mid = (lo + hi) // 2
            order.append(mid)
            intervals += [(lo, mid), (mid, hi)]
    return [xs[i] for i in order]
