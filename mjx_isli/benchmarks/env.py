"""The env section: env steps/s of ``jax.vmap(env.step)`` over B envs, T steps scanned in one jit, per env
model (``ENV_MODELS``), N and B: the real swarm controller, random prober actions, no resets. The
planar and the wheels robot are measured as a pair, their calls alternating, and the row gives the wheels
robot's cost per env step over the planar one's (``paired_throughput``)."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from typing import Any

import jax

from mjx_isli.benchmarks.profiles import Measurement, Profile, coarse_to_fine
from mjx_isli.benchmarks.timing import aot_compile, median, timed

ENV_MODELS = {"pointmass": ("pointmass", {}), "mjx": ("mjx", {}), "wheels": ("mjx", {"mjx.robot": "wheels"})}
# env section label -> (backend, scenario overrides)


def _prepared(model: str, n: int, batch: int, steps: int, key: jax.Array):
    """(call(key) that steps B envs T times and blocks, compile seconds): swarm controller and random
    prober actions; ``model`` a key of ENV_MODELS. The state is donated and carried from call to call."""
    from mjx_isli.config import default_config
    from mjx_isli.env.env import make_env
    from mjx_isli.probers.baselines import make_baseline

    backend, overrides = ENV_MODELS[model]
    cfg = default_config(n, **overrides)
    env = make_env(cfg, backend)
    prober = make_baseline("random", cfg)
    step = jax.vmap(env.step)

    def rollout(state, key):
        def body(s, k):
            _, action = prober.act(None, s.obs, None, s.pipeline_state, k)
            return step(s, action), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    compiled, compile_s = aot_compile(jax.jit(rollout, donate_argnums=0), state, key)
    box = [state]

    def call(k):
        box[0] = jax.block_until_ready(compiled(box[0], k))

    return call, compile_s


def _row(model: str, n: int, batch: int, steps: int, compile_s: float, first_s: float,
         times: list[float]) -> dict[str, Any]:
    med = median(times)
    return {"backend": model, "n_agents": n, "batch": batch, "steps": steps, "compile_s": compile_s,
            "first_call_s": first_s, "times_s": times, "median_s": med,
            "env_steps_per_s": batch * steps / med, "ns_per_env_step": 1e9 * med / (batch * steps)}


def env_throughput(model: str, n: int, batch: int, steps: int, repeats: int) -> dict[str, Any]:
    """env steps/s of B envs stepped T times in one jit: swarm controller and random prober actions;
    ``model`` a key of ENV_MODELS."""
    keys = jax.random.split(jax.random.PRNGKey(1), repeats + 1)
    call, compile_s = _prepared(model, n, batch, steps, keys[0])
    first_s = timed(lambda: call(keys[0]))
    times = [timed(lambda k=k: call(k)) for k in keys[1:]]
    return _row(model, n, batch, steps, compile_s, first_s, times)


PAIR = ("mjx", "wheels")  # the planar and the wheels robot, measured as a pair (``paired_throughput``)


def paired_throughput(n: int, batch: int, steps: int, repeats: int) -> dict[str, Any]:
    """The planar and the wheels robot at the same N, B and T, their timed calls alternating (planar,
    wheels, planar, ...), so that a shared machine's load, which drifts over minutes, weighs on both alike:
    each model's row (as ``env_throughput``'s) and ``wheels_cost_over_planar``, the median over the
    rounds of the wheels call's time over the planar call's just before it (cost per env step)."""
    keys = jax.random.split(jax.random.PRNGKey(1), repeats + 1)
    prepared = {m: _prepared(m, n, batch, steps, keys[0]) for m in PAIR}
    first = {m: timed(lambda c=call: c(keys[0])) for m, (call, _) in prepared.items()}
    times: dict[str, list[float]] = {m: [] for m in PAIR}
    for k in keys[1:]:
        for m, (call, _) in prepared.items():
            times[m].append(timed(lambda c=call, k=k: c(k)))
    rows = {m: _row(m, n, batch, steps, prepared[m][1], first[m], times[m]) for m in PAIR}
    ratios = [w / p for p, w in zip(times["mjx"], times["wheels"], strict=True)]
    return {"backend": "+".join(PAIR), "n_agents": n, "batch": batch, "steps": steps, "models": rows,
            "wheels_cost_over_planar": median(ratios), "round_ratios": ratios}


def measurements(p: Profile) -> Iterator[Measurement]:
    """The point masses' batches (``batch``) by each N, then the MJX robots' (``mjx_batch``) by each N: the
    planar and the wheels robot as one paired measurement where both are asked for
    (``paired_throughput``), any other MJX model on its own."""
    if "pointmass" in p.env_backends:
        for b in coarse_to_fine(p.batch):
            for n in coarse_to_fine(p.n_agents):
                yield ({"backend": "pointmass", "n_agents": n, "batch": b},
                       functools.partial(env_throughput, "pointmass", n, b, p.steps, p.repeats))
    paired = all(m in p.env_backends for m in PAIR)
    robots = [m for m in p.env_backends if m != "pointmass" and not (paired and m in PAIR)]
    for b in coarse_to_fine(p.mjx_batch):
        for n in coarse_to_fine(p.n_agents):
            if paired:
                yield ({"backend": "+".join(PAIR), "n_agents": n, "batch": b},
                       functools.partial(paired_throughput, n, b, p.mjx_steps, p.repeats))
            for backend in robots:
                yield ({"backend": backend, "n_agents": n, "batch": b},
                       functools.partial(env_throughput, backend, n, b, p.mjx_steps, p.repeats))
