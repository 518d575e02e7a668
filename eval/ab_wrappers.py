"""A/B timing of two versions of ``mjx_isli/wrappers.py`` in one process (alternating repeats).

    git show 9687691:mjx_isli/wrappers.py > /tmp/wrappers_old.py      # the version before the pool
    python eval/ab_wrappers.py mjx 64 64 32 5 1 old=/tmp/wrappers_old.py new=mjx_isli/wrappers.py

Arguments: backend, batch B, episode length L, steps T per timed call, repeats, stagger (1/0), then
name=path pairs. Each version's ``TrainingWrapper.step`` is scanned T steps in one jit with fixed
actions, compiled and run once first; the calls then alternate between versions and the median is
printed as JSON per version (env steps/s, steps with a finished episode, the pool's refresh count).
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from mjx_isli.config import default_config
from mjx_isli.env import make_env


def load(path: str, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def main(argv: list[str]) -> None:
    backend, batch, length, steps, reps = argv[0], int(argv[1]), int(argv[2]), int(argv[3]), int(argv[4])
    stagger = argv[5] == "1"
    versions = {k: load(v, "wrappers_" + k) for k, v in (p.split("=", 1) for p in argv[6:])}
    env = make_env(default_config(6, **{"episode.length": length}), backend)
    act = jnp.full((batch, 2), 5, jnp.int32)
    runs, states, times, ends = {}, {}, {k: [] for k in versions}, dict.fromkeys(versions, 0)
    for k, module in versions.items():
        w = module.TrainingWrapper(env, stagger=stagger)
        states[k] = jax.jit(w.reset)(jax.random.split(jax.random.PRNGKey(0), batch))
        runs[k] = jax.jit(lambda s, w=w: jax.lax.scan(lambda s, _: (w.step(s, act), s.done.sum()), s, None,
                                                      length=steps))
        states[k], _ = jax.block_until_ready(runs[k](states[k]))
    for _ in range(reps):
        for k in versions:
            t0 = time.perf_counter()
            states[k], done = jax.block_until_ready(runs[k](states[k]))
            times[k].append(time.perf_counter() - t0)
            ends[k] += int((done > 0).sum())
    out = {"backend": backend, "batch": batch, "episode_length": length, "steps": steps, "stagger": stagger,
           "device": jax.devices()[0].device_kind}
    for k in versions:
        med = statistics.median(times[k])
        out[k] = {"env_steps_per_s": round(batch * steps / med),
                  "steps_with_an_end": f"{ends[k]}/{reps * steps}"}
        if "pool" in states[k].info:
            out[k]["refreshes"] = int(states[k].info["pool"].refreshes[0])
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
