"""Several processes under ``jax.distributed`` (one per host): the command-line flags, the start-up, and
the gathering of arrays split over every process's devices.

``isli train`` and ``isli eval`` take ``--distributed [--coordinator HOST:PORT --num-processes H
--process-id I] [--heartbeat-timeout S]`` (``add_distributed_args``); ``initialize(args)`` checks them
and calls ``jax.distributed.initialize`` before any other JAX call. ``jax.devices()`` then lists every
process's devices, so the 1-D meshes of the trainer and the eval runner span all of them; process 0 alone
writes (eval/PERFORMANCE.md, "Several GPUs").
"""

from __future__ import annotations

import argparse

import jax
import numpy as np
from jax.experimental import multihost_utils

# jax.distributed.initialize's default heartbeat_timeout_seconds in jax 0.10.2 and 0.11.2 (this project's
# CPU and GPU versions), for the help text; without --heartbeat-timeout jax's own default applies
JAX_HEARTBEAT_TIMEOUT_S = 100


def add_distributed_args(p: argparse.ArgumentParser, split: str) -> None:
    """``--distributed``, ``--coordinator``, ``--num-processes`` and ``--process-id`` on ``p``; ``split``
    names what is split over the devices in the help text (e.g. "the envs")."""
    p.add_argument("--distributed", action="store_true",
                   help=f"call jax.distributed.initialize() first: one process per host, {split} split over "
                        "every host's devices, process 0 writing (eval/PERFORMANCE.md); on SLURM, Open MPI "
                        "or Cloud TPU the three flags below are detected, elsewhere give them")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="with --distributed: process 0's address and a free port, the same for every process")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed: how many processes")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed: this one's, 0 .. H-1")
    p.add_argument("--heartbeat-timeout", type=int, default=None, metavar="S",
                   help="with --distributed: seconds without a heartbeat after which a process counts as "
                        "lost and the others stop, e.g. while they wait at a barrier for a process 0 that "
                        f"crashed (default: jax's, {JAX_HEARTBEAT_TIMEOUT_S} s)")


def initialize(args: argparse.Namespace) -> None:
    """With ``args.distributed``, ``jax.distributed.initialize`` from the three flags (what is not given,
    jax detects from the cluster) and ``--heartbeat-timeout``; call it before any other JAX call.
    ValueError naming the flags where they are given without --distributed, or naming
    --heartbeat-timeout where it is below 1 s."""
    cluster = {"coordinator_address": args.coordinator, "num_processes": args.num_processes,
               "process_id": args.process_id}
    heartbeat = args.heartbeat_timeout
    if not args.distributed:
        if any(v is not None for v in [*cluster.values(), heartbeat]):
            raise ValueError("--coordinator, --num-processes, --process-id and --heartbeat-timeout need "
                             "--distributed")
        return
    if heartbeat is not None:
        if heartbeat < 1:
            raise ValueError(f"--heartbeat-timeout must be a whole number of seconds >= 1, got {heartbeat}")
        cluster["heartbeat_timeout_seconds"] = heartbeat
    jax.distributed.initialize(**cluster)


def to_host(x: jax.Array | np.ndarray) -> np.ndarray:
    """``x`` whole, as a numpy array on this host. An array split over several processes' devices is
    gathered first (``process_allgather``: a collective, so every process must call this for the same
    arrays in the same order); on one process this is ``np.asarray``."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        x = multihost_utils.process_allgather(x, tiled=True)
    return np.asarray(x)
