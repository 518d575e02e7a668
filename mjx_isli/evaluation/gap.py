"""The sim-to-real gap matrix: probers x real-robot loop conditions (``isli gap``).

Each cell evaluates one prober under one condition, a set of ``loop.*`` overrides (mjx_isli/env/loop.py) on
top of the run's scenario, over the same episodes: every cell of a row runs the seed's episodes with the
same starts and leaders (the loop's draws are folded out of the episode key, so a condition changes no
other draw): common random numbers. So each cell is paired against its prober's nominal cell: the
accuracy change, the exact McNemar p-value on the episodes only one of the two identified, and the
median time to identification (misses counted as never) beside the nominal one.

The conditions are the ones a deployment meets first (the paper's loop: 10 Hz under motion capture
through ROS 2, section IV); ``CONDITIONS`` says what each sets. "latency k" is k control steps of
end-to-end delay split between sensing and actuation (obs k // 2, act k - k // 2), because a ROS 2 loop
delays both (the fix's transport to the node, the command's to the robot). An ``isli fit`` result adds
the column "fitted" (``fitted_condition``): the robots as the fit found them.

A row compiles once: ``ConditionEnv`` holds every condition's env and starts an episode of any of them
from the condition's index, a traced value, and one env with the loop steps them all (a condition sets
only ``loop.*`` and ``randomise.*``, what the env draws at reset into ``EnvState.loop`` and
``EnvState.params``; the step reads those, never the static ``loop`` block). So one runner per prober
runs every cell, each cell still the condition's own env's episodes, bit for bit (tests/test_gap.py).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

CONDITIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "10hz": {"loop.control_period": 2},  # the paper's loop rate at ctrl_dt 0.05 s
    "latency1": {"loop.act_latency": 1},
    "latency2": {"loop.obs_latency": 1, "loop.act_latency": 1},
    "latency3": {"loop.obs_latency": 1, "loop.act_latency": 2},
    "noise1cm": {"loop.position_noise": 0.01},
    "noise2cm": {"loop.position_noise": 0.02},
    "noise3cm": {"loop.position_noise": 0.03},
    "dropout10": {"loop.dropout": 0.1},
    "stopped1": {"loop.stopped_robots": 1, "loop.stop_window": [5.0, 25.0]},  # one robot, early to mid
    "hetero": {"loop.speed_spread": 0.2, "loop.gain_spread": 0.2},  # +-20% per robot
    "deployed": {"loop.control_period": 2, "loop.obs_latency": 1, "loop.act_latency": 1,
                 "loop.position_noise": 0.01, "loop.dropout": 0.05, "loop.speed_spread": 0.1,
                 "loop.gain_spread": 0.1},  # all of the above at once, at their mild settings
}


CONDITION_FIELDS = ("loop.", "randomise.")  # what a condition may set: drawn at reset, read by the step


class ConditionEnv:
    """The envs of a row's conditions as one env: ``reset_with_params(rng, index)`` starts condition
    ``index``'s episode of ``rng`` (its env's ``reset``: starts, leader, physics and loop draws, first
    observation), ``step`` is the step of an env with the loop (the first condition's that has one), and
    every other attribute is that env's. ``index`` is a traced int32, so the runner
    (``runner.make_runner``, given it as per-slot ``params``) compiles once for every condition.

    The step reads the loop only through ``EnvState.loop`` (``loop.LoopParams`` and the rings) and the
    physics only through ``EnvState.params``, which is why one step serves every condition; a condition
    without the loop (the nominal one) gets the loop at its ideal values, with which the env is the one
    without it bit for bit (env/loop.py). The rings are widened to the largest latency of the row: a
    fresh ring holds the first fix in every slot and zero commands (``loop.init``), so the widened one
    holds the same.
    """

    def __init__(self, envs: list):
        from mjx_isli.env import loop

        self.envs = envs
        looped = [e for e in envs if e.loop]
        self.stepper = looped[0] if looped else envs[0]
        self.cfg = self.stepper.cfg
        self._slots = (max(loop.slots(e.cfg)[0] for e in envs), max(loop.slots(e.cfg)[1] for e in envs))

    def __getattr__(self, name: str):
        return getattr(self.stepper, name)

    def step(self, state, action):
        return self.stepper.step(state, action)

    def reset_with_params(self, rng, index):
        import jax

        return jax.lax.switch(index, [functools.partial(self._reset, e) for e in self.envs], rng)

    def _reset(self, env, rng):
        import jax
        import jax.numpy as jnp

        from mjx_isli.env import loop

        state = env.reset(rng)
        if not self.stepper.loop:
            return state
        es = state.pipeline_state
        ls = es.loop if es.loop is not None else loop.init(env.cfg, jax.random.fold_in(rng, loop.LOOP_SALT),
                                                           es.positions, es.velocities)
        obs_slots, act_slots = self._slots
        ls = ls.replace(fix_pos=jnp.broadcast_to(ls.fix_pos[:1], (obs_slots, *ls.fix_pos.shape[1:])),
                        fix_vel=jnp.broadcast_to(ls.fix_vel[:1], (obs_slots, *ls.fix_vel.shape[1:])),
                        commands=jnp.zeros((act_slots, *ls.commands.shape[1:]), ls.commands.dtype))
        return state.replace(pipeline_state=es.replace(loop=ls))


def parse_conditions(names: str | None, table: dict[str, dict] | None = None) -> list[str]:
    """``--conditions a,b,...`` -> names (all of ``table``, CONDITIONS by default, if None); "nominal" is
    always run first."""
    table = CONDITIONS if table is None else table
    chosen = list(table) if names is None else [c.strip() for c in names.split(",") if c.strip()]
    unknown = [c for c in chosen if c not in table]
    if unknown or not chosen:
        raise ValueError(f"--conditions {names!r}: unknown condition(s) {unknown}; valid: {list(table)}")
    return ["nominal", *[c for c in dict.fromkeys(chosen) if c != "nominal"]]


def fitted_condition(result: dict[str, Any]) -> dict[str, Any]:
    """The "fitted" condition of an ``isli fit`` result (fit.json): its actuation latency as
    ``loop.act_latency`` and each physical parameter as a ``randomise`` range of that one value, the true
    physics while the controllers keep assuming the scenario's (as domain randomisation does); the
    physical ones need the MJX backend."""
    fitted = result.get("fitted")
    if not isinstance(fitted, dict) or not fitted:
        raise ValueError("--fitted: not an isli fit result (no 'fitted' values)")
    out: dict[str, Any] = {}
    for name, value in fitted.items():
        if name == "latency":
            out["loop.act_latency"] = int(value)
        else:
            out[f"randomise.{name}"] = [float(value), float(value)]
    return out


def cell(summary: dict, result: dict, nominal: dict | None) -> dict:
    """One cell from ``evaluate``'s summary and per-episode result, paired against the nominal cell's
    result (``nominal``: its per-episode arrays; None for the nominal cell itself)."""
    from mjx_isli.evaluation.stats import discordant, mcnemar_exact

    hit = np.asarray(result["identified"], bool)
    out = {"accuracy": summary["accuracy"], "accuracy_ci95": summary["accuracy_ci95"],
           "time_to_identification_s": summary["time_to_identification_s"],
           "time_to_identification_median_s": summary["time_to_identification_median_s"],
           "return_mean": summary["return_mean"], "episodes": summary["episodes"]}
    if nominal is not None:
        only_nominal, only_here = discordant(nominal["identified"], hit)
        out.update(accuracy_change=float(hit.mean() - np.mean(nominal["identified"])),
                   only_nominal=only_nominal, only_here=only_here,
                   p_value_vs_nominal=mcnemar_exact(only_nominal, only_here))
    return out


def matrix(cfg, backend: str, probers: list[str], conditions: list[str], episodes: int, seed: int = 0,
           chunk: int = 64, progress=None, table: dict[str, dict] | None = None) -> tuple[dict, dict]:
    """Evaluate every prober (a baseline's name, else a checkpoint path; a checkpoint of the other
    backend runs with --transfer's leave) under every condition over ``episodes`` episodes of ``seed``:
    (summary with its "rows", arrays "identified" and "time_to_identification" of shape (probers,
    conditions, episodes)). A row compiles one runner (``ConditionEnv``): its cells differ by the
    condition's index alone."""
    from mjx_isli.env.env import make_env
    from mjx_isli.evaluation.evaluate import evaluate, make_prober
    from mjx_isli.evaluation.runner import make_runner
    from mjx_isli.probers.baselines import BASELINES

    table = CONDITIONS if table is None else table
    conditions = parse_conditions(",".join(conditions), table)
    for name in conditions:  # every condition's scenario, checked before the first cell runs
        outside = [k for k in table[name] if not k.startswith(CONDITION_FIELDS)]
        if outside:
            raise ValueError(f"condition {name}: {outside[0]} is not a loop.* or randomise.* field")
        physical = cfg.with_overrides(table[name]).randomise.physical
        if physical and backend != "mjx":
            raise ValueError(f"condition {name}: randomise.{sorted(physical)[0]} is a physical parameter of "
                             "the MJX robots: run it with --backend mjx")
    env = ConditionEnv([make_env(cfg.with_overrides(table[name]), backend=backend) for name in conditions])
    rows, hits, ttis = [], [], []
    for spec in probers:
        policy, checkpoint = (spec, None) if spec in BASELINES else (None, spec)
        transfer = checkpoint is not None and _backend_of(checkpoint) != backend
        prober = make_prober(env, policy, checkpoint, transfer=transfer)
        runner = make_runner(env, prober, chunk=chunk)  # compiled at its first cell, reused by the others
        cells, nominal, row_hits, row_ttis = {}, None, [], []
        for index, name in enumerate(conditions):
            run = functools.partial(runner, params=np.full((1, episodes), index, np.int32))
            summary, result = evaluate(env, prober, episodes, seed, chunk, progress=progress, runner=run)
            cells[name] = cell(summary, result, nominal)
            nominal = nominal or result
            row_hits.append(result["identified"])
            row_ttis.append(result["time_to_identification"])
        rows.append({"prober": prober.name, "source": spec, "transfer": transfer, "cells": cells})
        hits.append(row_hits)
        ttis.append(row_ttis)
    summary = {"conditions": conditions, "condition_overrides": {c: table[c] for c in conditions},
               "backend": backend, "n_agents": cfg.swarm.n_agents, "episodes": episodes, "seed": seed,
               "rows": rows}
    arrays = {"identified": np.asarray(hits, bool), "time_to_identification": np.asarray(ttis)}
    return summary, arrays


def _backend_of(checkpoint: str) -> str:
    from mjx_isli.ppo.checkpoint import load_meta, require_checkpoint

    return load_meta(require_checkpoint(checkpoint))["backend"]


def format_table(summary: dict) -> str:
    """The matrix as a Markdown table: a row per prober, a column per condition, each cell accuracy
    [95% interval] and, off nominal, the change with its McNemar p-value."""
    conds = summary["conditions"]
    lines = ["| prober | " + " | ".join(conds) + " |", "|---|" + "---:|" * len(conds)]
    for row in summary["rows"]:
        cells = []
        for c in conds:
            x = row["cells"][c]
            lo, hi = x["accuracy_ci95"]
            text = f"{x['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]"
            if "accuracy_change" in x:
                text += f" ({100 * x['accuracy_change']:+.1f} pt, p={x['p_value_vs_nominal']:.2g})"
            cells.append(text)
        lines.append(f"| {row['source']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)

