"""A system-identification run on the reference robot: the lab's recorded drive that ``isli fit`` reads.

What a lab does before fitting: drive its robots through a velocity program and record motion capture
and the commands sent. Here the robots are the reference robot (physics/reference.py) with the hidden
parameters of ``reference.hidden_seed``, so that the fit can be scored against a truth it did not see.

    program   per robot, a piecewise-constant velocity setpoint (world frame, the robots hold heading 0):
              a block of ``hold_steps`` control steps at a random velocity (uniform direction, norm uniform
              in [0.3, 1] x ``max_speed``), then a block at its negative, so that each robot stays near its
              start and every second block is a full reversal, the manoeuvre in which the motors' stall
              torque can exceed the floor's traction (what makes friction visible in the motion); then
              ``rest_steps`` at rest, every robot at once, so that the fit can cut the run at the rests
              and simulate each piece from its own start (sysid.rest_segments): a 60 s drive replayed in
              one piece drifts by centimetres on any model error, and the drift, not the parameters,
              would dominate the fit
    transport each command reaches its robot ``latency`` control steps after it was sent (stamped), the
              delay a fit should find; drawn with the other hidden values from the seed (``truth``)
    capture   every control step, every robot's pose plus Gaussian noise ``noise`` m per axis

The bag (``write``) holds one PoseArray (``/mocap/poses``, the motion-capture bridge's form, real yaw)
and a TwistStamped per robot (``/robot{i}/cmd_vel``, body frame, stamped when sent), the forms that
records/rosbag.py reads. ``truth`` gives the hidden values the reduced models share: floor friction, the
motor gain (each robot's mean over its four motors, and their mean), the deadband, the latency; and the
rest of the draw for the record.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from mjx_isli.config import ScenarioConfig

POSE_TOPIC = "/mocap/poses"
COMMAND_TOPIC = "/robot{i}/cmd_vel"
MAX_LATENCY = 3  # control steps, the largest transport delay drawn; chosen here (0.15 s at ctrl_dt 0.05 s:
# motion capture over ROS 2 Wi-Fi to a TurboPi, tens to 150 ms)
LATENCY_SALT = 0x5157  # folded into the hidden seed for the latency's draw, so that adding it changed no
# earlier hidden value (reference.draw_hidden draws from the seed itself); chosen here
SPACING = 0.5  # m, grid pitch of the robots' starts; chosen here: robots 0.2 m long driving +-0.1 m apart


@dataclasses.dataclass(frozen=True)
class RunConfig:
    robots: int = 4  # robots driven at once, at least 3 (the scenario's smallest world: 2 agents, a prober)
    steps: int = 1200  # control steps (60 s at ctrl_dt 0.05 s)
    max_speed: float = 0.2  # m/s, the program's largest setpoint (the swarm's speed clip, swarm.max_speed)
    hold_steps: int = 10  # control steps a setpoint is held (0.5 s); chosen here: long enough to settle
    rest_steps: int = 10  # control steps at rest after each reversal (0.5 s); chosen here: past the
    # longest transport delay drawn (MAX_LATENCY) by sysid.REST_STEPS' margin for the robots to stop
    noise: float = 0.001  # m, motion-capture noise per axis (OptiTrack: sub-millimetre to 1 mm)
    program_seed: int = 0  # seed of the velocity program


def hidden_latency(hidden_seed: int) -> int:
    """The transport delay of the lab of ``hidden_seed``, control steps, uniform in 0..MAX_LATENCY."""
    return int(np.random.default_rng([hidden_seed, LATENCY_SALT]).integers(0, MAX_LATENCY + 1))


def velocity_program(rc: RunConfig) -> np.ndarray:
    """(steps, R, 2) m/s, world frame: the setpoints sent (module docstring, program)."""
    rng = np.random.default_rng(rc.program_seed)
    period = 2 * rc.hold_steps + rc.rest_steps
    blocks = -(-rc.steps // period)
    angle = rng.uniform(0.0, 2 * np.pi, (blocks, rc.robots))
    norm = rng.uniform(0.3, 1.0, (blocks, rc.robots)) * rc.max_speed
    v = norm[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)  # (blocks, R, 2)
    held = np.repeat(np.stack([v, -v], axis=1), rc.hold_steps, axis=1)  # (blocks, 2 hold, R, 2)
    rest = np.zeros((blocks, rc.rest_steps, rc.robots, 2))
    return np.concatenate([held, rest], axis=1).reshape(blocks * period, rc.robots, 2)[:rc.steps]


def starts(robots: int) -> np.ndarray:
    """(R, 2) m: a grid of pitch SPACING centred on the arena's centre."""
    cols = int(np.ceil(np.sqrt(robots)))
    grid = np.array([(i % cols, i // cols) for i in range(robots)], np.float64) * SPACING
    return grid - grid.mean(axis=0)


def run_config(cfg: ScenarioConfig, rc: RunConfig, hidden_seed: int) -> ScenarioConfig:
    """The scenario whose reference robots are the lab's: ``rc.robots`` robots (swarm.n_agents = R - 1),
    hidden parameters from ``hidden_seed``, every robot's speed clip at least the program's."""
    if rc.robots < 3:
        raise ValueError(f"robots={rc.robots}: a run drives at least 3 robots (swarm.n_agents >= 2 and a "
                         "prober)")
    speed = max(cfg.swarm.max_speed, rc.max_speed)
    return cfg.with_overrides({"swarm.n_agents": rc.robots - 1, "reference.hidden_seed": hidden_seed,
                               "swarm.max_speed": speed,
                               "prober.max_speed": max(cfg.prober.max_speed, speed)})


def truth(cfg: ScenarioConfig, rc: RunConfig, hidden_seed: int) -> dict[str, Any]:
    """The hidden values of the lab of ``hidden_seed`` (module docstring)."""
    from mjx_isli.physics.reference_backend import hidden_params

    p = hidden_params(run_config(cfg, rc, hidden_seed))
    gains = np.asarray(p.motor_gain).mean(axis=1)
    return {"floor_friction": p.floor_friction, "motor_gain": float(gains.mean()),
            "motor_gain_per_robot": gains.tolist(), "latency": hidden_latency(hidden_seed),
            "motor_gain_spread": p.motor_gain_spread, "deadband": p.deadband,
            "static_friction": p.static_friction, "contact_time_constant": p.contact_time_constant,
            "contact_damping_ratio": p.contact_damping_ratio, "hidden_seed": hidden_seed}


def record(cfg: ScenarioConfig, rc: RunConfig, hidden_seed: int) -> dict[str, np.ndarray]:
    """The run on the reference robot: {"t" (T,), "positions" (T, R, 2), "yaw" (T, R), "setpoints"
    (T, R, 2)}, the poses as captured (noisy) before each step's command, the setpoints as sent."""
    import jax
    import jax.numpy as jnp

    from mjx_isli.physics.reference_backend import ReferenceBackend

    run_cfg = run_config(cfg, rc, hidden_seed)
    dt, latency = run_cfg.episode.ctrl_dt, hidden_latency(hidden_seed)
    backend = ReferenceBackend(run_cfg)
    sent = velocity_program(rc)
    state = backend.init(jnp.asarray(starts(rc.robots), jnp.float32), {}, jax.random.PRNGKey(0))
    step = jax.jit(lambda s, a: backend.step(s, a, {}))
    rng = np.random.default_rng([hidden_seed, rc.program_seed])
    poses = []
    try:
        for k in range(rc.steps):
            poses.append(np.asarray(state.pose, np.float64))
            arrived = sent[k - latency] if k >= latency else np.zeros_like(sent[0])
            # the acceleration that moves the setpoint onto the arrived command in one step
            accel = (arrived - np.asarray(state.velocity_command, np.float64)) / dt
            state = step(state, jnp.asarray(accel, jnp.float32))
    finally:
        backend.close()
    poses = np.array(poses)
    noisy = poses[..., :2] + rc.noise * rng.standard_normal(poses[..., :2].shape)
    return {"t": np.arange(rc.steps) * dt, "positions": noisy, "yaw": poses[..., 2], "setpoints": sent}


def write(path: str, run: dict[str, np.ndarray]) -> None:
    """The run as a rosbag2 folder at ``path`` (module docstring)."""
    from mjx_isli.records import rosbag

    rosbag.write_bag(path, run["t"], run["positions"], run["setpoints"], pose_topic=POSE_TOPIC,
                     command_topic=COMMAND_TOPIC, command_type=rosbag.TWIST_STAMPED_TYPE, yaw=run["yaw"])


def score(fit: dict[str, Any], hidden: dict[str, Any]) -> dict[str, Any]:
    """Each fitted parameter against the truth: its relative error; the latency's difference in control
    steps; the deadband's in duty units against the whole-number deadband that switches off the same
    duties as the truth does, ceil(truth) (the SDK's duties are whole numbers: sysid's module docstring)."""
    out = {}
    for name, value in fit["fitted"].items():
        if name == "latency":
            out[name] = {"fitted": value, "truth": hidden[name], "error_steps": value - hidden[name]}
        elif name == "deadband":
            equivalent = math.ceil(hidden[name])
            out[name] = {"fitted": value, "truth": hidden[name], "equivalent_truth": equivalent,
                         "error_duty": value - equivalent}
        elif name in hidden:
            out[name] = {"fitted": value, "truth": hidden[name],
                         "relative_error": (value - hidden[name]) / hidden[name],
                         "standard_error": fit["standard_error"].get(name)}
    if "per_robot" in fit:
        gains, truths = fit["per_robot"]["motor_gain"], hidden["motor_gain_per_robot"]
        errors = [(g - t) / t for g, t in zip(gains, truths, strict=True)]
        out["motor_gain_per_robot"] = {"fitted": gains, "truth": truths, "relative_error": errors}
    return out
