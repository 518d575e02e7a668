"""System identification: the MJX robots' parameters fitted to a logged run (``isli fit``).

A log holds, per control step k (time t_k = t_0 + k ctrl_dt) and robot, the measured planar position and
the command the robot was sent over the following step: a world-frame acceleration, m/s^2, the command
that the env's controllers give a backend (``Backend.step``) and that the robot's command chain turns
into motion (docs/MECANUM.md). The robots start at rest at the first fixes. The fit simulates the log's
robots (``mjx.robot`` planar or wheels, in the scenario's arena) under the logged commands and minimises
the mean squared distance between simulated and logged positions over the chosen parameters:

    floor_friction, mass, motor_gain, roller_friction, stall_torque,  continuous, every robot alike
    static_friction
    deadband                                                           whole duty units (wheels robot)
    latency                                                            whole control steps of actuation

The deadband is searched in whole duty units because the SDK's duties are whole numbers: a deadband D
switches off the same duties as every value in (D - 1, D], so the log can tell D and no finer.

Search: scipy's differential evolution (Storn and Price 1997; ``scipy.optimize.differential_evolution``) over
the bounds, with the latency and the deadband integer dimensions (``integrality``) and each generation's
population simulated in one vmapped call (``vectorized=True``). Derivative-free, because the latency is
discrete and the loss of a friction that never binds is flat. Then, at the optimum with the integers fixed,
MJX's differentiability gives each continuous parameter's standard error: the Gauss-Newton covariance s^2 (J^T
J)^-1 of the residuals (J by ``jax.jacfwd`` through the simulation), s^2 the residual variance; a parameter
the log does not excite shows as a large or infinite error (a friction whose traction limit the commands never
reach), which is how the fit says what the log cannot tell.

Log files: NPZ with arrays ``t`` (T,), ``positions`` (T, R, 2) and ``commands`` (T, R, 2); or CSV with
the header ``t,robot,x,y,ax,ay`` and one row per time and robot (``write_log`` writes both forms); or a
rosbag2 folder, resampled to the control step (mjx_isli/records/rosbag.py, which reads each topic's type
from the bag): poses from one PoseArray (``isli hil``'s /mocap/poses) or PoseStamped topics per robot,
commands from AccelStamped (world-frame accelerations) or Twist / TwistStamped (body-frame velocities,
turned to the world frame by the logged yaw), per robot or, on one topic such as ``isli hil``'s
/cmd_vel, for one robot (``--command-robot``, default the last pose row: the prober). A velocity command
becomes the acceleration whose zero-order-hold integral from rest it is, (v_k - v_{k-1}) / ctrl_dt
(``accel_of_velocity``): the setpoint a backend integrates is then the commanded one. Only robots with
commands are fitted (``bag_log``): a hil bag's swarm ran its own controller, so its rows are left out and
the prober is fitted alone. Positions are metres in the arena's frame (origin at its centre): given the
arena, ``read_log`` refuses a position more than ``LOG_ARENA_MARGIN`` outside it (another unit or frame
would fit without complaint, to parameters that mean nothing), and ``fit`` refuses to return a result
that is not finite (an unexcited parameter's standard error, infinite, is recorded as None and named in
``not_excited``), so a fit's JSON holds finite numbers only.
"""

from __future__ import annotations

import csv
import math
import os
import zipfile
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_isli.config import ArenaConfig, ScenarioConfig

CONTINUOUS = {  # name -> (default search bounds, unit): bounds chosen here, around the config's ranges
    "floor_friction": ((0.02, 1.2), ""),
    "mass": ((0.5, 1.5), "kg"),
    "motor_gain": ((0.5, 1.5), ""),
    "roller_friction": ((0.002, 0.1), ""),
    "stall_torque": ((0.02, 0.4), "N m"),
    "static_friction": ((0.0, 0.01), "N m"),  # past reference.static_friction_range's 0.006
}
MAX_FIT_LATENCY = 5  # control steps searched for the latency; chosen here (0.25 s at ctrl_dt 0.05 s)
INTEGER = {  # name -> (default search bounds, unit): searched in whole numbers, no standard error
    "deadband": ((0, 25), "duty units"),  # chosen here: past reference.deadband_range's 15
    "latency": ((0, MAX_FIT_LATENCY), "control steps"),
}
WHEELS_ONLY = ("roller_friction", "stall_torque", "static_friction", "deadband")
PARAMETERS = (*CONTINUOUS, *INTEGER)
CSV_COLUMNS = ("t", "robot", "x", "y", "ax", "ay")
LOG_ARENA_MARGIN = 0.3  # m, how far outside the arena's walls a logged position may lie; chosen here, as
# the served node's (deploy/serve.py ARENA_MARGIN): a robot's centre stays 0.1 m inside a wall and motion
# capture errs by millimetres, so a position this far out is in another unit or frame


def check_names(names: list[str], robot: str) -> list[str]:
    """The parameters to fit, in PARAMETERS' order; ValueError naming an unknown or inapplicable one."""
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown or not names:
        raise ValueError(f"--params {','.join(names)!r}: unknown parameter(s) {unknown}; valid: "
                         f"{list(PARAMETERS)}")
    wrong = [n for n in names if n in WHEELS_ONLY and robot != "wheels"]
    if wrong:
        raise ValueError(f"--params {wrong[0]}: a parameter of the wheels robot only "
                         "(--set mjx.robot=wheels)")
    return [n for n in PARAMETERS if n in names]


def _fail(path: str, what: str) -> None:
    raise ValueError(f"log {path}: {what}")


def read_log(path: str, ctrl_dt: float, arena: ArenaConfig | None = None, pose_topic: str | None = None,
             command_topic: str | None = None, command_robot: int | None = None) -> dict[str, np.ndarray]:
    """The log at ``path`` (.npz, .csv or a rosbag2 folder) as {"t" (T,), "positions" (T, R, 2),
    "commands" (T, R, 2)} float64, and "robots" (R,), the log's rows these are, and "uncommanded", the
    rows left out (a bag's robots without commands: ``bag_log``); ValueError naming the file and what is
    wrong: a file that is no archive or no UTF-8 text, a missing or non-numeric array or column, unequal
    lengths, time that does not advance by ``ctrl_dt`` (the env's control step) at every step,
    non-finite values, fewer than 3 steps or no robot, and, given the ``arena``, a position more than
    ``LOG_ARENA_MARGIN`` outside it. ``pose_topic``, ``command_topic``, ``command_robot``: a bag's topics
    (``records.rosbag.read_bag``; ValueError naming the flag for another format)."""
    if os.path.isdir(path):  # a rosbag2 folder (mjx_isli/records/rosbag.py)
        log = bag_log(path, ctrl_dt, pose_topic, command_topic, command_robot)
    else:
        given = [f for f, v in (("--pose-topic", pose_topic), ("--command-topic", command_topic),
                                ("--command-robot", command_robot)) if v is not None]
        if given:
            raise ValueError(f"{given[0]}: only for a rosbag2 log, and {path} is no folder")
        if path.endswith(".npz"):
            log = _read_npz(path)
        elif path.endswith(".csv"):
            log = _read_csv(path)
        else:
            _fail(path, "unknown format: expected .npz, .csv or a rosbag2 folder")
        if log["positions"].ndim == 3:
            log.update(robots=np.arange(log["positions"].shape[1]), uncommanded=np.arange(0))
    t, pos, cmd = log["t"], log["positions"], log["commands"]
    if t.ndim != 1 or pos.ndim != 3 or pos.shape[-1] != 2 or cmd.shape != pos.shape:
        _fail(path, f"shapes t {t.shape}, positions {pos.shape}, commands {cmd.shape}: expected (T,), "
                    "(T, R, 2) and (T, R, 2)")
    if len(t) != len(pos):
        _fail(path, f"unequal lengths: t has {len(t)} steps, positions {len(pos)}")
    if len(t) < 3 or pos.shape[1] < 1:
        _fail(path, f"{len(t)} steps of {pos.shape[1]} robots: at least 3 steps of 1 robot needed")
    for name, x in log.items():
        if not np.all(np.isfinite(x)):
            _fail(path, f"non-finite values in {name}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        _fail(path, f"time is not increasing at step {int(np.argmax(dt <= 0)) + 1}")
    if np.max(np.abs(dt - ctrl_dt)) > 1e-3 * ctrl_dt:
        _fail(path, f"time steps of {dt.min():g} to {dt.max():g} s: expected episode.ctrl_dt={ctrl_dt:g} s "
                    "at every step (resample the log to the control rate)")
    if arena is not None:
        _check_in_arena(path, pos, arena)
    return log


def bag_log(path: str, ctrl_dt: float, pose_topic: str | None = None, command_topic: str | None = None,
            command_robot: int | None = None) -> dict[str, np.ndarray]:
    """A rosbag2 folder (``records.rosbag.read_bag``) as ``read_log``'s dict: the commanded robots only,
    their velocity commands, if the bag holds velocities, as ``accel_of_velocity``'s accelerations.

    A robot whose commands the bag does not hold (in an ``isli hil`` bag, the swarm: it ran its own
    flocking controller, and only the prober's Twist is recorded) cannot be simulated, so it is left out
    (its row in "uncommanded"); what it did to the commanded robots (a bump) is then unexplained motion."""
    from mjx_isli.records import rosbag

    raw = rosbag.read_bag(path, ctrl_dt, pose_topic, command_topic, command_robot)
    robots = np.flatnonzero(raw["commanded"])
    commands = raw["commands"][:, robots]
    if raw["kind"] == "velocity":
        commands = accel_of_velocity(commands, ctrl_dt)
    return {"t": raw["t"], "positions": raw["positions"][:, robots], "commands": commands, "robots": robots,
            "uncommanded": np.flatnonzero(~raw["commanded"])}


def accel_of_velocity(velocity: np.ndarray, ctrl_dt: float) -> np.ndarray:
    """World-frame velocity commands (T, R, 2), m/s, each held over its control step -> the accelerations
    (T, R, 2), m/s^2, whose zero-order-hold integral from rest they are: a_k = (v_k - v_{k-1}) / ctrl_dt,
    v_{-1} = 0. So a backend that integrates its own setpoint (wheels, planar velocity mode) holds
    exactly the commanded velocity, and a force-mode robot gets the acceleration that ``isli serve``
    integrated into it (NumpyPolicy.velocity_command). Chosen over (v_k - v_meas_k) / ctrl_dt, v_meas
    by finite differences of the logged positions (``isli hil``'s law on the true velocity), by
    measurement (docs/LOOP.md): that one replays open loop on measured velocities, so a mismatch or the
    fixes' noise accumulates."""
    previous = np.concatenate([np.zeros_like(velocity[:1]), velocity[:-1]], axis=0)
    return (velocity - previous) / ctrl_dt


def uncommanded_note(path: str, log: dict[str, np.ndarray]) -> str | None:
    """A line saying which of a log's robots were left out for want of commands (``bag_log``), or None."""
    if not len(log["uncommanded"]):
        return None
    return (f"log {path}: fitting robot(s) {log['robots'].tolist()} only; robot(s) "
            f"{_ranges(log['uncommanded'])} have no commands in it (in an isli hil bag, the swarm ran "
            "its own controller)")


def _ranges(rows: np.ndarray) -> str:
    """[0, 1, 2, 5] -> "0-2, 5"."""
    out, rows = [], [int(r) for r in rows]
    start = prev = rows[0]
    for r in [*rows[1:], None]:
        if r is not None and r == prev + 1:
            prev = r
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if r is not None:
            start = prev = r
    return ", ".join(out)


def _read_npz(path: str) -> dict[str, np.ndarray]:
    """The three arrays of an NPZ log; ValueError naming the file where it is no archive of them."""
    try:
        f = np.load(path, allow_pickle=False)
        if not isinstance(f, np.lib.npyio.NpzFile):
            raise ValueError("one .npy array, not an archive of them")
        with f:
            raw = {k: f[k] for k in f.files}
    except (EOFError, zipfile.BadZipFile) as e:  # empty, or cut short
        _fail(path, f"not an npz archive, or a truncated one ({type(e).__name__}: {e})")
    except ValueError as e:  # object arrays, a damaged header
        _fail(path, f"not an npz archive of numeric arrays ({e})")
    missing = [k for k in ("t", "positions", "commands") if k not in raw]
    if missing:
        _fail(path, f"missing array(s) {missing} (has {sorted(raw)})")
    out = {}
    for k in ("t", "positions", "commands"):
        a = raw[k]
        if a.dtype.kind not in "biuf":
            _fail(path, f"array {k!r} is {a.dtype}, not numeric")
        out[k] = np.asarray(a, np.float64)
    return out


def _check_in_arena(path: str, positions: np.ndarray, arena: ArenaConfig) -> None:
    """ValueError naming the file, the robot and the step of the first position more than
    ``LOG_ARENA_MARGIN`` outside ``arena`` (centred on the origin)."""
    reach = np.array([arena.width, arena.height]) / 2 + LOG_ARENA_MARGIN
    outside = np.argwhere(np.any(np.abs(positions) > reach, axis=-1))
    if len(outside):
        k, i = outside[0]
        x, y = positions[k, i]
        _fail(path, f"positions: robot {i} at step {k} is at ({x:.6g}, {y:.6g}) m, more than "
                    f"{LOG_ARENA_MARGIN} m outside the {arena.width:.3f} x {arena.height:.3f} m arena "
                    "(arena.width, arena.height; origin at its centre): positions must be metres in the "
                    "arena's frame")


def _read_csv(path: str) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                _fail(path, f"missing column(s) {missing} (header {reader.fieldnames})")
            rows = list(reader)
    except UnicodeDecodeError as e:
        _fail(path, f"not UTF-8 text ({e})")
    except csv.Error as e:
        _fail(path, f"not a CSV table ({e})")
    try:
        values = {c: np.array([float(r[c]) for r in rows]) for c in CSV_COLUMNS}
    except (TypeError, ValueError) as e:
        _fail(path, f"a value that is not a number ({e})")
    robots = np.unique(values["robot"])
    times = np.unique(values["t"])
    if len(rows) != len(robots) * len(times):
        _fail(path, f"unequal lengths: {len(rows)} rows for {len(robots)} robots at {len(times)} times")
    order = np.lexsort((values["robot"], values["t"]))  # time-major, robots in order
    grid = {c: values[c][order].reshape(len(times), len(robots)) for c in CSV_COLUMNS}
    if not np.all(grid["robot"] == robots):
        _fail(path, "unequal lengths: some robot lacks a row at some time")
    return {"t": times, "positions": np.stack([grid["x"], grid["y"]], -1),
            "commands": np.stack([grid["ax"], grid["ay"]], -1)}


def write_log(path: str, t: np.ndarray, positions: np.ndarray, commands: np.ndarray) -> None:
    """A log in the form ``read_log`` reads (.npz, or .csv with one row per time and robot)."""
    if path.endswith(".npz"):
        np.savez(path, t=t, positions=positions, commands=commands)
        return
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for k, tk in enumerate(t):
            for i in range(positions.shape[1]):
                w.writerow([f"{tk:.6f}", i, *(f"{v:.9g}" for v in (*positions[k, i], *commands[k, i]))])


MIN_SIM_ROBOTS = 3  # the scenario's smallest world: swarm.n_agents >= 2 plus the prober


class Simulator:
    """The log's robots in the scenario's MJX world: positions under commands, for batches of parameter
    sets. ``cfg`` gives the robot model, arena, control and physics steps; its swarm size is the log's
    robot count less one (the prober's row is just another robot here). A log of fewer than
    MIN_SIM_ROBOTS robots gets the rest parked at rest in the arena's corners, 0.3 m from the walls,
    commanded nothing and left out of the positions returned."""

    def __init__(self, cfg: ScenarioConfig, n_robots: int, steps: int):
        from mjx_isli.env.env import make_backend

        self.n_sim = max(n_robots, MIN_SIM_ROBOTS)
        self.cfg = cfg.with_overrides({"swarm.n_agents": self.n_sim - 1})
        self.backend = make_backend("mjx", self.cfg)
        self.steps = steps
        self.n_robots = n_robots
        half = np.array([cfg.arena.width, cfg.arena.height]) / 2 - 0.3
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        self.parked = jnp.asarray(corners[:self.n_sim - n_robots], jnp.float32)

    def params(self, values: dict[str, jax.Array]):
        """MjxParams with ``values`` over the nominal ones: a scalar is every robot's value; a per-robot
        field may also be (R,), the log's robots' own values (the parked robots keep the nominal one)."""
        base = self.backend.default_params()
        per_robot = {"mass", "motor_gain", "stall_torque"}

        def field(k: str, v: jax.Array) -> jax.Array:
            v = jnp.asarray(v, jnp.float32)
            if k not in per_robot:
                return v
            if v.ndim == 0:
                return jnp.full((self.n_sim,), v, jnp.float32)
            return getattr(base, k).at[:self.n_robots].set(v)

        return base.replace(**{k: field(k, v) for k, v in values.items()})

    def run(self, pos0: jax.Array, commands: jax.Array, values: dict[str, jax.Array],
            latency: jax.Array) -> jax.Array:
        """(steps, R, 2) positions after each of the first ``steps`` - 1 commands, the start first; the
        robots receive command k - ``latency`` at step k (zeros before the first)."""
        params = self.params(values)
        extra = self.n_sim - self.n_robots
        physics = self.backend.init(jnp.concatenate([pos0, self.parked]), params, jax.random.PRNGKey(0))

        def body(phys, k):
            accel = jnp.where(k >= latency, commands[jnp.maximum(k - latency, 0)], 0.0)
            phys = self.backend.step(phys, jnp.pad(accel, ((0, extra), (0, 0))), params)
            return phys, self.backend.positions(phys)[:self.n_robots]

        _, track = jax.lax.scan(body, physics, jnp.arange(self.steps - 1))
        return jnp.concatenate([pos0[None], track], axis=0)


REST_STEPS = MAX_FIT_LATENCY + 3  # control steps of zero velocity command after which every robot is at
# rest: the longest delay searched, then 0.15 s for the robots to stop (the wheels robot stops from
# 0.3 m/s within 0.1 s at the nominal stall torque, docs/MECANUM.md); chosen here
IDLE_SPEED = 1e-6  # m/s, a velocity command below this is zero (the integral of a velocity log's
# differences recovers it to float rounding)


def rest_segments(commands: np.ndarray, ctrl_dt: float, rest: int = REST_STEPS) -> list[tuple[int, int]]:
    """The log's pieces [start, stop) (control steps) between rests: a piece starts at 0 and at every step
    where the robots' velocity command (the zero-order-hold integral of ``commands`` (T, R, 2), m/s^2,
    from rest) leaves zero after at least ``rest`` steps at zero for every robot. Each piece starts with
    every robot at rest and no command in flight (for any latency up to ``rest``), so it can be simulated
    from its own first fixes. A log without such rests is one piece."""
    v = np.cumsum(np.asarray(commands, np.float64) * ctrl_dt, axis=0)
    idle = np.all(np.linalg.norm(v, axis=-1) < IDLE_SPEED, axis=1)  # (T,)
    run = np.zeros(len(idle), int)  # idle steps in a row, ending at each step
    for k, i in enumerate(idle):
        run[k] = (run[k - 1] + 1 if k else 1) if i else 0
    starts = [0] + [k for k in range(1, len(idle)) if not idle[k] and run[k - 1] >= rest]
    return list(zip(starts, starts[1:] + [len(idle)], strict=True))


def fit(cfg: ScenarioConfig, log: dict[str, np.ndarray], names: list[str],
        bounds: dict[str, tuple[float, float]] | None = None, seed: int = 0, popsize: int = 16,
        maxiter: int = 30, per_robot_gain: bool = False, progress=None) -> dict[str, Any]:
    """Fit ``names`` (``check_names``) to ``log`` (``read_log``); the others keep the scenario's values.
    Returns the fitted values, each continuous one's standard error, the root-mean-square position error
    at the fit and at the scenario's nominal values, and the search's settings.

    The log is cut at its rests (``rest_segments``) and every piece simulated from its own first fixes,
    the pieces in one batch. ``per_robot_gain``: each robot's motor gain is its own parameter (a lab's
    robots run on their own batteries); ``fitted.motor_gain`` is then their mean, with its standard
    error, and ``per_robot.motor_gain`` lists them. ``progress(generation, rms_m)``, if given, hears of
    each generation of the search: its count and the best root-mean-square position error so far."""
    from scipy.optimize import differential_evolution

    names = check_names(names, cfg.mjx.robot)
    if per_robot_gain and "motor_gain" not in names:
        raise ValueError("--per-robot-gain needs motor_gain among --params")
    bounds = {**{k: v[0] for k, v in {**CONTINUOUS, **INTEGER}.items()}, **(bounds or {})}
    positions, commands = np.asarray(log["positions"], np.float64), np.asarray(log["commands"], np.float64)
    n_robots = positions.shape[1]
    pieces = rest_segments(commands, cfg.episode.ctrl_dt)
    length = max(stop - start for start, stop in pieces)

    def padded(x: np.ndarray) -> jax.Array:  # (pieces, length, R, 2), zeros past each piece's end
        out = np.zeros((len(pieces), length) + x.shape[1:])
        for i, (start, stop) in enumerate(pieces):
            out[i, :stop - start] = x[start:stop]
        return jnp.asarray(out, jnp.float32)

    pos, cmd = padded(positions), padded(commands)
    valid = np.flatnonzero(np.asarray(padded(np.ones_like(positions))))  # the residuals that are real
    # fixes, a static index
    sim = Simulator(cfg, n_robots, length)
    # the search's dimensions: (name, robot) with robot None for a value every robot shares; the
    # continuous ones first, the whole-number ones after them
    dims = [(n, r) for n in names if n not in INTEGER
            for r in (range(n_robots) if per_robot_gain and n == "motor_gain" else [None])]
    n_continuous = len(dims)
    dims += [(n, None) for n in names if n in INTEGER]

    def unpack(x: jax.Array) -> tuple[dict[str, jax.Array], jax.Array]:
        values: dict[str, jax.Array] = {}
        for i, (n, r) in enumerate(dims):
            v = jnp.round(x[i]) if n in INTEGER else x[i]
            values[n] = v if r is None else values.get(n, jnp.zeros(n_robots)).at[r].set(v)
        latency = values.pop("latency", jnp.float32(0)).astype(jnp.int32)
        return values, latency

    def residuals(x: jax.Array) -> jax.Array:
        values, latency = unpack(x)
        track = jax.vmap(lambda p0, c: sim.run(p0, c, values, latency))(pos[:, 0], cmd)
        return (track - pos).reshape(-1)[valid]

    batch_loss = jax.jit(jax.vmap(lambda x: jnp.mean(residuals(x) ** 2)))

    def objective(population: np.ndarray) -> np.ndarray:  # (D, S) -> (S,), scipy's vectorized form
        return np.asarray(batch_loss(jnp.asarray(population.T, jnp.float32)), np.float64)

    def report(intermediate_result) -> None:  # scipy's callback, by this parameter name
        if progress is not None:
            progress(int(intermediate_result.nit), float(np.sqrt(intermediate_result.fun)))

    result = differential_evolution(
        objective, [bounds[n] for n, _ in dims], seed=seed, popsize=popsize, maxiter=maxiter, tol=1e-8,
        polish=False, vectorized=True, updating="deferred",
        integrality=[n in INTEGER for n, _ in dims], callback=report)
    best = np.asarray(result.x, np.float64)
    covariance = _covariance(residuals, best, n_continuous)
    fitted: dict[str, Any] = {}
    standard: dict[str, float] = {}
    for n in names:
        idx = [i for i, (m, _) in enumerate(dims) if m == n]
        if n in INTEGER:
            fitted[n] = int(round(best[idx[0]]))
            continue
        fitted[n] = float(best[idx].mean())  # one value, or the robots' mean
        weights = np.full(len(idx), 1.0 / len(idx))
        standard[n] = float(np.sqrt(weights @ covariance[np.ix_(idx, idx)] @ weights))
    # the nominal parameters as a whole population, the batch shape the search compiled for (scipy's
    # population: max(5, popsize x dimensions)), so that their error costs no second compile
    nominal = np.array([_nominal(cfg, n) for n, _ in dims], np.float64)
    probe = np.repeat(nominal[:, None], max(5, popsize * len(dims)), axis=1)
    rms_nominal = float(np.sqrt(objective(probe)[0]))
    out = {
        "parameters": names, "fitted": fitted,
        "standard_error": {n: e if math.isfinite(e) else None for n, e in standard.items()},
        "not_excited": [n for n, e in standard.items() if not math.isfinite(e)],
        "rms_error_m": float(np.sqrt(result.fun)), "rms_error_at_nominal_m": rms_nominal,
        "nominal": {n: _nominal(cfg, n) for n in names}, "bounds": {n: list(bounds[n]) for n in names},
        "robot": cfg.mjx.robot, "robots": int(n_robots), "steps": int(positions.shape[0]),
        "pieces": len(pieces),
        "search": {"method": "scipy.optimize.differential_evolution", "popsize": popsize,
                   "maxiter": maxiter, "seed": seed, "evaluations": int(result.nfev),
                   "generations": int(result.nit)},
    }
    if per_robot_gain:
        idx = [i for i, (m, _) in enumerate(dims) if m == "motor_gain"]
        errors = np.sqrt(np.diag(covariance)[idx])
        out["per_robot"] = {"motor_gain": best[idx].tolist(),
                            "standard_error": [e if math.isfinite(e) else None for e in errors.tolist()]}
    check_finite(out)
    return out


def check_finite(result: Any, field: str = "") -> None:
    """ValueError naming the first number of ``result`` (nested dicts and lists) that is not finite: a fit
    whose simulation overflowed (positions or commands far beyond what the robots do) is no result."""
    if isinstance(result, dict):
        for k, v in result.items():
            check_finite(v, f"{field}.{k}" if field else str(k))
    elif isinstance(result, list | tuple):
        for i, v in enumerate(result):
            check_finite(v, f"{field}[{i}]")
    elif isinstance(result, float) and not math.isfinite(result):
        raise ValueError(f"the fit gave {field}={result}, not a finite number; nothing is written (the "
                         "log's positions or commands overflow the simulation: metres and m/s^2?)")


def _nominal(cfg: ScenarioConfig, name: str) -> float:
    """The scenario's value of parameter ``name`` (``sweep.nominal_values``; latency 0)."""
    from mjx_isli.evaluation.sweep import nominal_values

    return 0 if name == "latency" else nominal_values(cfg)[name]


def _standard_errors(residuals, best: np.ndarray, n_continuous: int) -> list[float]:
    """Gauss-Newton standard errors of the continuous parameters (the first ``n_continuous`` of ``best``):
    the square roots of ``_covariance``'s diagonal."""
    return [float(np.sqrt(v)) for v in np.diag(_covariance(residuals, best, n_continuous))]


def _covariance(residuals, best: np.ndarray, n_continuous: int) -> np.ndarray:
    """(n_continuous, n_continuous) Gauss-Newton covariance of the continuous parameters (the first
    ``n_continuous`` of ``best``) at the optimum, the integer ones held: s^2 (J^T J)^+, s^2 = |r|^2 / (m - p);
    inf in the row and column of a parameter with a share of J^T J's null space (eigenvalues below 1e-10
    of the largest): the log does not excite it, alone or against another one."""
    if n_continuous == 0:
        return np.zeros((0, 0))
    x = jnp.asarray(best, jnp.float32)
    r = np.asarray(residuals(x), np.float64)
    jac = np.asarray(jax.jit(jax.jacfwd(lambda c: residuals(x.at[:n_continuous].set(c))))(x[:n_continuous]),
                     np.float64)
    if not np.all(np.isfinite(jac)):  # MJX's derivatives through the wheels robot's contacts come out NaN
        jac = _central_differences(residuals, best, n_continuous)  # (measured): the slopes by differences
    dof = max(r.size - n_continuous, 1)
    s2 = float(r @ r) / dof
    jtj = jac.T @ jac
    eigval, eigvec = np.linalg.eigh(jtj)
    null = eigval <= (eigval.max() * 1e-10 if eigval.max() > 0 else np.inf)
    kept = eigvec[:, ~null]
    covariance = s2 * (kept / eigval[~null]) @ kept.T
    unexcited = (eigvec[:, null] ** 2).sum(axis=1) > 1e-2
    covariance[unexcited, :] = np.inf
    covariance[:, unexcited] = np.inf
    return covariance


FD_RELATIVE_STEP = 0.01  # relative step of the central differences, of max(|x|, FD_MIN_STEP_SCALE);
FD_MIN_STEP_SCALE = 0.1  # chosen here: 1% of a friction or gain moves positions by far more than float32's
# rounding of them (1e-7 m at 1 m), and the slope over +-1% is the local one for these smooth losses


def _central_differences(residuals, best: np.ndarray, n_continuous: int) -> np.ndarray:
    """(M, n_continuous) d residuals / d x by central differences, every perturbed point in one vmapped
    call; the integer parameters (after the continuous ones) held."""
    h = FD_RELATIVE_STEP * np.maximum(np.abs(best[:n_continuous]), FD_MIN_STEP_SCALE)
    points = np.repeat(best[None], 2 * n_continuous, axis=0)
    for i in range(n_continuous):
        points[2 * i, i] += h[i]
        points[2 * i + 1, i] -= h[i]
    out = np.asarray(jax.jit(jax.vmap(residuals))(jnp.asarray(points, jnp.float32)), np.float64)
    return ((out[0::2] - out[1::2]) / (2 * h[:, None])).T


def excitation(n_robots: int, steps: int, max_accel: float, seed: int = 0,
               hold_steps: int = 10) -> np.ndarray:
    """(steps, R, 2) commands for a system-identification run: a random acceleration per robot held for
    ``hold_steps`` steps, then its negative (so each robot stays near its start), of a uniform direction
    and a norm uniform in [0.2, 1] ``max_accel`` (so a traction limit below ``max_accel`` binds on some
    blocks and not on others); the standard piecewise-constant excitation."""
    rng = np.random.default_rng(seed)
    blocks = -(-steps // (2 * hold_steps))
    angle = rng.uniform(0.0, 2 * np.pi, (blocks, n_robots))
    norm = rng.uniform(0.2, 1.0, (blocks, n_robots)) * max_accel
    a = norm[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    pairs = np.stack([a, -a], axis=1).reshape(2 * blocks, n_robots, 2)  # a block, then its negative
    return np.repeat(pairs, hold_steps, axis=0)[:steps]


def synthetic_log(cfg: ScenarioConfig, truth: dict[str, float], starts: np.ndarray, steps: int,
                  max_accel: float, noise: float, seed: int = 0) -> dict[str, np.ndarray]:
    """A log that the simulator itself generates: ``truth`` (parameter values, "latency" included) under
    ``excitation`` commands from ``starts`` (R, 2), with Gaussian position noise ``noise`` (m)."""
    n_robots = len(starts)
    sim = Simulator(cfg, n_robots, steps)
    cmd = excitation(n_robots, steps, max_accel, seed)
    values = {k: jnp.float32(v) for k, v in truth.items() if k != "latency"}  # a deadband as it is: the
    # simulator's comparison |duty| >= D takes any value
    track = jax.jit(sim.run)(jnp.asarray(starts, jnp.float32), jnp.asarray(cmd, jnp.float32), values,
                             jnp.int32(truth.get("latency", 0)))
    rng = np.random.default_rng(seed + 1)
    pos = np.asarray(track, np.float64) + noise * rng.standard_normal((steps, n_robots, 2))
    return {"t": np.arange(steps) * cfg.episode.ctrl_dt, "positions": pos, "commands": cmd}


def format_result(result: dict[str, Any]) -> str:
    """A line per parameter: fitted value +- standard error (nominal), then the position errors."""
    lines = []
    for n in result["parameters"]:
        v = result["fitted"][n]
        se = result["standard_error"].get(n)
        err = (" +- inf (not excited)" if n in result["not_excited"] else "" if se is None
               else f" +- {se:.3g}")
        unit = {**CONTINUOUS, **INTEGER}[n][1]
        lines.append(f"{n}: {v:.4g}{err} {unit} (nominal {result['nominal'][n]:g})".replace("  ", " "))
    lines.append(f"rms position error {1000 * result['rms_error_m']:.2f} mm "
                 f"(nominal parameters: {1000 * result['rms_error_at_nominal_m']:.2f} mm), "
                 f"{result['robots']} robots x {result['steps']} steps")
    return "\n".join(lines)

