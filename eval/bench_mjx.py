"""Throughput of the MJX backend (not a test): env steps/s vs batch size, MuJoCo C for reference.

One env step is one control step (ctrl_dt / sim_dt physics steps) under random accelerations (uniform
in the 0.5 m/s^2 disc, redrawn every control step), robots starting on the scene's 0.5 m grid. Reports,
per N and batch size: compile time of the jitted, scanned rollout, env steps/s and physics steps/s,
the mean number of active contacts (distance <= 0) and the candidate contacts MJX evaluates on every
step. MuJoCo C: mj_step on the same model, one thread, the same drive-force law
(``mjx_isli.bench.mujoco_c_throughput``, shared with ``isli bench``).

    python eval/bench_mjx.py eval/bench_mjx_cpu.json --n 6 30 --batch 16 64 256
"""

from __future__ import annotations

import argparse
import platform
import time
from importlib import metadata

import jax
import jax.numpy as jnp
import numpy as np

from mjx_isli.atomic import write_json
from mjx_isli.backends.mjx import MjxBackend, active_contacts, candidate_contacts
from mjx_isli.bench import mujoco_c_throughput
from mjx_isli.config import default_config

MAX_ACCEL = 0.5  # m/s^2, the controllers' clip (config swarm.max_accel)


def random_accel(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Uniform in the MAX_ACCEL disc, (..., 2)."""
    k1, k2 = jax.random.split(key)
    r = MAX_ACCEL * jnp.sqrt(jax.random.uniform(k1, shape[:-1]))
    th = jax.random.uniform(k2, shape[:-1], maxval=2 * jnp.pi)
    return jnp.stack([r * jnp.cos(th), r * jnp.sin(th)], axis=-1)


def make_rollout(be: MjxBackend, batch: int, steps: int):
    n_robots = be.n_robots

    def rollout(data, params, key):
        def body(d, k):
            d = jax.vmap(be.step, in_axes=(0, 0, None))(d, random_accel(k, (batch, n_robots, 2)), params)
            return d, jax.vmap(active_contacts)(d).mean()

        return jax.lax.scan(body, data, jax.random.split(key, steps))

    return jax.jit(rollout)


def bench_mjx(n: int, batch: int, steps: int) -> dict:
    cfg = default_config(n)
    be = MjxBackend(cfg)
    params = be.default_params()
    start = jnp.asarray(be.mj_model.key_qpos[0].reshape(-1, 3)[:, :2])
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    data = jax.vmap(be.init, in_axes=(None, None, 0))(start, params, keys)
    rollout = make_rollout(be, batch, steps)
    t0 = time.perf_counter()
    data, _ = jax.block_until_ready(rollout(data, params, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    data, contacts = jax.block_until_ready(rollout(data, params, jax.random.PRNGKey(2)))
    run_s = time.perf_counter() - t0
    env_steps = batch * steps
    return {
        "n_agents": n, "batch": batch, "control_steps": steps,
        "compile_plus_first_call_s": round(compile_s, 2),
        "env_steps_per_s": round(env_steps / run_s, 1),
        "physics_steps_per_s": round(env_steps * be.n_substeps / run_s, 1),
        "mean_active_contacts": round(float(np.mean(contacts)), 3),
        "candidate_contacts": candidate_contacts(be.mj_model),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="JSON output path")
    ap.add_argument("--n", type=int, nargs="+", default=[6, 30])
    ap.add_argument("--batch", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--steps", type=int, default=20, help="control steps per timed rollout")
    ap.add_argument("--c-steps", type=int, default=400, help="control steps for MuJoCo C")
    args = ap.parse_args()
    versions = {p: metadata.version(p) for p in ("mujoco", "mujoco-mjx", "jax", "jaxlib")}
    out = {
        "device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind,
        "platform": platform.platform(), "processor": platform.processor(), "versions": versions,
        "ctrl_dt_s": default_config().episode.ctrl_dt, "sim_dt_s": default_config().mjx.sim_dt,
        "mjx": [], "mujoco_c": [],
    }
    for n in args.n:
        out["mujoco_c"].append(mujoco_c_throughput(n, args.c_steps, repeats=1))
        print(out["mujoco_c"][-1], flush=True)
        for b in args.batch:
            out["mjx"].append(bench_mjx(n, b, args.steps))
            print(out["mjx"][-1], flush=True)
    write_json(args.out, out)


if __name__ == "__main__":
    main()
