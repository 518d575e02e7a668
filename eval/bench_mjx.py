"""Throughput of the MJX backend (not a test): env steps/s vs batch size, MuJoCo C for reference.

One env step is one control step (ctrl_dt / sim_dt physics steps) under random accelerations (uniform
in the 0.5 m/s^2 disc, redrawn every control step), robots starting on the scene's 0.5 m grid. Reports,
per N and batch size: compile time of the jitted, scanned rollout, env steps/s and physics steps/s,
the mean number of active contacts (distance <= 0) and the candidate contacts MJX evaluates on every
step. MuJoCo C: mj_step on the same model, one thread, the same drive-force law.

    python eval/bench_mjx.py eval/bench_mjx_cpu.json --n 6 30 --batch 16 64 256
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from importlib import metadata

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_isli.backends.mjx import MjxBackend, active_contacts, candidate_contacts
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


def bench_c(n: int, steps: int) -> dict:
    """MuJoCo C, one thread: the same model and drive law (force mode, F = m a clipped)."""
    cfg = default_config(n)
    be = MjxBackend(cfg)
    model, idx = be.mj_model, be.index
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(0)
    limit = min(cfg.mjx.motor_force, cfg.mjx.floor_friction * cfg.mjx.robot_mass * 9.81)
    ncon = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        r = MAX_ACCEL * np.sqrt(rng.uniform(size=be.n_robots))
        th = rng.uniform(0, 2 * np.pi, be.n_robots)
        force = cfg.mjx.robot_mass * np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
        norm = np.linalg.norm(force, axis=1, keepdims=True)
        data.ctrl[idx.drive] = force * np.minimum(1.0, limit / np.maximum(norm, 1e-9))
        for _ in range(be.n_substeps):
            mujoco.mj_step(model, data)
        ncon += data.ncon
    run_s = time.perf_counter() - t0
    return {"n_agents": n, "control_steps": steps, "env_steps_per_s": round(steps / run_s, 1),
            "physics_steps_per_s": round(steps * be.n_substeps / run_s, 1),
            "mean_active_contacts": round(ncon / steps, 3)}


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
        out["mujoco_c"].append(bench_c(n, args.c_steps))
        print(out["mujoco_c"][-1], flush=True)
        for b in args.batch:
            out["mjx"].append(bench_mjx(n, b, args.steps))
            print(out["mjx"][-1], flush=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
