"""Domain-randomisation sweeps: ``isli sweep``, one prober evaluated over a grid of physical parameters.

    isli sweep --checkpoint models/mjx-n6 --axis floor_friction=0.4,0.6,0.8,1.0 --axis mass=0.7,0.9,1.2
               [--axis mass_spread=0,0.2] [--episodes 1000] [--seed 0] [--max-batch 16384] [--out DIR]

The axes are the MJX backend's per-env parameters (``physics.planar.MjxParams``; config.PHYSICAL_AXES, the
same as the ranges that ``--set randomise.NAME=[lo,hi]`` draws per episode in training):

    floor_friction      the wheel-floor sliding friction coefficient (wheels: along the rolling direction)
    mass                every robot's true mass, kg (the controller keeps assuming mjx.robot_mass)
    motor_gain          every robot's actual / commanded drive (planar: force; wheels: motor voltage)
    mass_spread         s: each robot's mass drawn uniformly from mass x [1 - s, 1 + s]
    motor_gain_spread   the same for each robot's motor gain
    roller_friction     wheels only: friction along the rollers' free direction
    stall_torque        wheels only: every motor's stall torque, N m
    deadband            wheels only: the duty (of 100) below which a motor does not drive
    static_friction     wheels only: every wheel joint's Coulomb friction (gearbox stiction), N m

The real-robot loop's fields (config.LOOP_AXES, docs/LOOP.md) are axes too, on either backend:
``--axis obs_latency=0,1,2 --axis position_noise=0,0.01,0.02``. A loop point changes the env's program,
so each combination of loop values compiles its own evaluation, over the same episodes; the physical
points under it are batched as above.

An axis not given stays at the scenario's value (``mjx.floor_friction``, ``mjx.robot_mass``, gain 1, no
spread, ``mjx.wheels.roller_friction``, ``mjx.wheels.stall_torque``, ``mjx.wheels.deadband``); the grid is the
Cartesian product of the axes, in the order given. Every point runs the same episodes (common random numbers):
episode i has the same initial positions and leader, and the same per-robot draws in [-1, 1] behind the
spreads, at every point, so two points differ only in physics and their accuracies are compared pairwise (the
exact McNemar test against the nominal point, the one at every scenario value, where the grid holds it). A
sampled prober's action noise is not shared between points, and no trajectory is shared bit for bit with a run
of another batch shape: float32 rounding differs with the shape and the dynamics amplify it over an episode
(docs/MECANUM.md). The point-mass backend has no physical parameter (eqs 1-2 exactly); a prober trained on it
is swept on MJX with ``--transfer``.

All points run in as few batched calls as ``--max-batch`` envs allow (``max_batch // episodes`` points a
call, the last call padded with its last point, so one compile serves them all), each call sharded over
every device (``runner.make_runner``). Writes, atomically, ``sweep.json`` (per point: its parameters,
``runner.summarise``'s figures and the paired test) and ``sweep.npz`` (``identified`` and ``return``,
(points, episodes)) and ``sweep.png`` (accuracy against the first axis, a line per combination of the
others) into ``--out``.
"""

from __future__ import annotations

import itertools
import os
import time

import numpy as np

from mjx_isli.config import LOOP_AXES, PHYSICAL_AXES, WHEEL_AXES, axis_bound, loop_bound
from mjx_isli.records.atomic import atomic_write, write_json

AXES = (*PHYSICAL_AXES, *LOOP_AXES)  # every --axis name: the MJX robots' parameters, then the loop's


def parse_axes(items: list[str] | None) -> dict[str, list[float]]:
    """``--axis NAME=V1,V2,...`` strings -> {name: values}, in the order given; ValueError naming the axis
    on an unknown name, a repeated one, an empty or non-numeric list or a value out of range."""
    axes: dict[str, list[float]] = {}
    for item in items or []:
        name, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--axis expects NAME=V1,V2,..., got {item!r}")
        if name not in AXES:
            raise ValueError(f"--axis {name!r} is not a swept parameter; one of {list(AXES)}")
        if name in axes:
            raise ValueError(f"--axis {name} is given twice")
        try:
            values = [float(v) for v in raw.split(",")]
        except ValueError:
            raise ValueError(f"--axis {name}={raw!r}: values must be numbers, comma-separated") from None
        bound, ok = axis_bound(name) if name in PHYSICAL_AXES else loop_bound(name)
        for v in values:
            if not ok(v):
                raise ValueError(f"--axis {name}={v!r} is invalid: must be {bound}")
        if len(set(values)) != len(values):
            raise ValueError(f"--axis {name}={raw!r} repeats a value")
        axes[name] = values
    if not axes:
        raise ValueError(f"give at least one --axis NAME=V1,V2,... (NAME one of {list(AXES)})")
    return axes


def grid_points(axes: dict[str, list[float]], nominal: dict[str, float]) -> list[dict[str, float]]:
    """The Cartesian product of ``axes`` (first axis slowest), every point filled in from ``nominal``."""
    combos = itertools.product(*axes.values())
    return [dict(nominal, **dict(zip(axes, combo, strict=True))) for combo in combos]


def nominal_values(cfg) -> dict[str, float]:
    """Every axis at the scenario's value: the physics that training saw, and the scenario's loop."""
    return {"floor_friction": float(cfg.mjx.floor_friction), "mass": float(cfg.mjx.robot_mass),
            "motor_gain": 1.0, "mass_spread": 0.0, "motor_gain_spread": 0.0,
            "roller_friction": float(cfg.mjx.wheels.roller_friction),
            "stall_torque": float(cfg.mjx.wheels.stall_torque),
            "deadband": float(cfg.mjx.wheels.deadband),
            "static_friction": float(cfg.mjx.wheels.static_friction),
            **{name: float(getattr(cfg.loop, name)) for name in LOOP_AXES}}


def loop_env(env, point: dict[str, float]):
    """``env`` itself where ``point``'s loop values are its scenario's, else an env of the same scenario
    and backend with them (the loop's integer fields as integers)."""
    from mjx_isli.env.env import make_env

    values = {f"loop.{n}": (int(point[n]) if LOOP_AXES[n][3] else point[n]) for n in LOOP_AXES}
    if all(getattr(env.cfg.loop, n) == point[n] for n in LOOP_AXES):
        return env
    return make_env(env.cfg.with_overrides(values), backend=env.backend)


def episode_draws(seed: int, episodes: int, n_robots: int) -> np.ndarray:
    """(2, episodes, n_robots) uniform draws in [-1, 1]: per episode and robot, the mass's and the motor
    gain's, shared by every grid point (the spreads scale them)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (2, episodes, n_robots))


def point_params(points: list[dict[str, float]], draws: np.ndarray):
    """``MjxParams`` of (len(points), episodes, ...) float32 arrays for the run of
    ``runner.make_runner``."""
    from mjx_isli.physics.planar import MjxParams

    u_mass, u_gain = draws
    episodes = u_mass.shape[0]

    def col(name: str) -> np.ndarray:
        return np.asarray([p[name] for p in points], np.float64)[:, None, None]

    mass = col("mass") * (1.0 + col("mass_spread") * u_mass[None])
    gain = col("motor_gain") * (1.0 + col("motor_gain_spread") * u_gain[None])
    stall = np.broadcast_to(col("stall_torque"), mass.shape)

    def per_env(name: str) -> np.ndarray:
        return np.broadcast_to(col(name)[:, :, 0], (len(points), episodes)).astype(np.float32)

    return MjxParams(floor_friction=per_env("floor_friction"), mass=mass.astype(np.float32),
                     motor_gain=gain.astype(np.float32), roller_friction=per_env("roller_friction"),
                     stall_torque=stall.astype(np.float32), deadband=per_env("deadband"),
                     static_friction=per_env("static_friction"))


def plan(n_points: int, episodes: int, max_batch: int) -> tuple[int, int]:
    """(points per call, calls) for ``n_points`` points of ``episodes`` each in calls of <= ``max_batch``
    envs; ValueError naming the flag where no call can hold one point."""
    if episodes < 1:
        raise ValueError(f"--episodes={episodes} is invalid: must be >= 1")
    if max_batch < episodes:
        raise ValueError(f"--max-batch={max_batch} is invalid: must be >= --episodes={episodes} (one point a "
                         "call at least)")
    per_call = min(n_points, max_batch // episodes)
    return per_call, -(-n_points // per_call)


def loop_groups(points: list[dict[str, float]], axes: dict[str, list[float]]) -> dict[tuple, list[int]]:
    """The indices of ``points`` under each combination of the loop axes' values, in grid order (one
    group when no loop field is swept)."""
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(points):
        groups.setdefault(tuple(p[a] for a in axes if a in LOOP_AXES), []).append(i)
    return groups


def schedule(axes: dict[str, list[float]], episodes: int, max_batch: int) -> tuple[int, int]:
    """(physical points per call, calls) of a sweep over ``axes``: each loop combination's physical
    points batched by ``plan``, or one call each where no physical axis is swept."""
    points = grid_points(axes, {})
    groups = loop_groups(points, axes)
    per_call, _ = plan(max(len(g) for g in groups.values()), episodes, max_batch)
    if not any(a in PHYSICAL_AXES for a in axes):
        return 1, len(groups)
    return per_call, sum(-(-len(g) // per_call) for g in groups.values())


def sweep(env, prober, axes: dict[str, list[float]], episodes: int, seed: int = 0, max_batch: int = 16_384,
          chunk: int = 64, progress=None) -> tuple[dict, dict]:
    """Evaluate ``prober`` in ``env`` (MJX) at every point of ``axes``; returns (summary, arrays), the
    arrays (points, episodes). ``progress(steps)`` advances over every call's steps."""
    import jax

    from mjx_isli.evaluation.runner import make_runner, summarise
    from mjx_isli.evaluation.stats import discordant, mcnemar_exact
    from mjx_isli.records.provenance import device_info, package_versions

    physical = [a for a in axes if a in PHYSICAL_AXES]
    if physical and env.backend != "mjx":
        raise ValueError(f"--axis {physical[0]}: --backend={env.backend!r} has no physical parameter to "
                         "sweep (the point mass follows eqs 1-2 exactly); sweep --backend mjx (with "
                         "--transfer for a point-mass prober), or sweep the loop's fields")
    if env.randomised:
        raise ValueError(f"--set randomise.{sorted(env.cfg.randomise.physical)[0]}: a sweep sets every "
                         "point's physics itself; sweep the axes with --axis instead")
    planar_only = [a for a in axes if a in WHEEL_AXES and env.cfg.mjx.robot != "wheels"]
    if planar_only:
        raise ValueError(f"--axis {planar_only[0]} is a parameter of the wheels robot only; add --set "
                         "mjx.robot=wheels (the planar robot has none)")
    nominal = nominal_values(env.cfg)
    points = grid_points(axes, nominal)
    groups = loop_groups(points, axes)
    per_call, calls = schedule(axes, episodes, max_batch)
    draws = episode_draws(seed, episodes, env.n_agents + 1)
    key = jax.random.PRNGKey(seed)
    results: list[dict | None] = [None] * len(points)
    start = time.perf_counter()
    for members in groups.values():
        runner = make_runner(loop_env(env, points[members[0]]), prober, chunk=chunk)
        if not physical:  # the scenario's physics: one point, the runner's own reset
            results[members[0]] = runner(key, episodes, progress=progress)
            continue
        for c in range(-(-len(members) // per_call)):
            batch = [points[i] for i in members[c * per_call:(c + 1) * per_call]]
            padded = batch + [batch[-1]] * (per_call - len(batch))  # the last call keeps the compiled shape
            out = runner(key, episodes, progress=progress, params=point_params(padded, draws))
            for j, i in enumerate(members[c * per_call:(c + 1) * per_call]):
                results[i] = {k: v[j * episodes:(j + 1) * episodes] for k, v in out.items()}
    wall = time.perf_counter() - start
    ctrl_dt = env.cfg.episode.ctrl_dt
    home = next((i for i, p in enumerate(points) if p == nominal), None)
    rows = []
    for p, r in zip(points, results, strict=True):
        row = {"params": p, "nominal": p == nominal, **summarise(r, ctrl_dt)}
        if home is not None:
            only_point, only_nominal = discordant(r["identified"], results[home]["identified"])
            row["paired_vs_nominal"] = {"only_point": only_point, "only_nominal": only_nominal,
                                        "p": mcnemar_exact(only_point, only_nominal)}
        rows.append(row)
    summary = {"axes": axes, "nominal": nominal, "points": rows, "prober": prober.name,
               "backend": env.backend, "n_agents": env.n_agents, "episodes_per_point": episodes, "seed": seed,
               "leader": env.cfg.swarm.leader, "episode_length": env.cfg.episode.length,
               "max_batch": max_batch, "points_per_call": per_call, "calls": calls, "wall_time_s": wall,
               "device": device_info(),
               "versions": package_versions()}
    arrays = {"identified": np.stack([r["identified"] for r in results]),
              "return": np.stack([r["return"] for r in results]),
              "leader": np.stack([r["leader"] for r in results])}
    return summary, arrays


def write_sweep(out: str, summary: dict, arrays: dict) -> None:
    """``sweep.json``, ``sweep.npz`` and ``sweep.png`` into ``out``, each atomically."""
    from mjx_isli.evaluation import plots

    os.makedirs(out, exist_ok=True)
    write_json(os.path.join(out, "sweep.json"), summary)
    atomic_write(os.path.join(out, "sweep.npz"), lambda f: np.savez_compressed(f, **arrays), binary=True)
    plots.sweep_accuracy(summary, os.path.join(out, "sweep.png"), title=title(summary))


def title(summary: dict) -> str:
    """What was swept: the prober (its checkpoint's folder name), the backend, N and how it acted."""
    from mjx_isli.records.provenance import backend_label, sampling_label

    checkpoint = summary.get("checkpoint")
    name = os.path.basename(checkpoint.rstrip("/")) if checkpoint else summary["prober"]
    transfer = " (trained on point masses)" if summary.get("transfer") else ""
    return (f"{name}{transfer}, {backend_label(summary)}, N = {summary['n_agents']}, "
            f"{sampling_label(summary) or 'greedy'}")


def format_table(summary: dict) -> str:
    """One line per point: the swept values, accuracy [95% interval], mean return, and the paired p."""
    names = list(summary["axes"])
    head = "  ".join(f"{n:>17}" for n in names) + "  accuracy [95% CI]       return   p vs nominal"
    lines = [head]
    for row in summary["points"]:
        lo, hi = row["accuracy_ci95"]
        paired = row.get("paired_vs_nominal")
        p = "nominal" if row["nominal"] else ("-" if paired is None else f"{paired['p']:.3g}")
        values = "  ".join(f"{row['params'][n]:>17g}" for n in names)
        lines.append(f"{values}  {row['accuracy']:.4f} [{lo:.4f}, {hi:.4f}]  {row['return_mean']:8.1f}   {p}")
    return "\n".join(lines)
