"""Hardware in the loop without the hardware (``isli hil``): the simulator stands in for the robots and
the motion capture, the served prober (``isli serve``, another process) for itself, over DDS.

One episode, control step k = 0 .. steps-1, each ``ctrl_dt / speed`` wall seconds (``speed`` 1: real time):

    publish   every robot's motion-capture fix as one PoseArray (the motion-capture bridge's form),
              stamped k ctrl_dt s: the true position plus Gaussian noise of ``loop.position_noise`` (m),
              or, with probability ``loop.dropout``, the robot's last fix held (``Mocap``); the yaw is the
              robot's own where the backend has one (MJX robots, the reference robot; a point mass has
              none: yaw 0), as quaternion (0, 0, sin yaw/2, cos yaw/2)
    listen    until the next step's time: each Twist on cmd_vel is held back ``latency`` + U[0, ``jitter``]
              (s of the sim clock: the injected transport delay), the first TwistStamped answering each
              step's poses (its stamp names them) gives the pose-to-command latency, each belief (and
              an export's leader-head estimate) is recorded
    actuate   the newest released Twist, turned to the world frame by the prober's true yaw, becomes the
              acceleration that moves the robot's velocity setpoint to it in one step, (v_cmd - v) /
              ctrl_dt, the env's continuous action a / max_accel (clipped to +-1): v is the backend's
              setpoint (``velocity_command``, the ZOH integral of the commands, of the wheels and reference
              robots: a TurboPi takes a Twist as its setpoint, so the setpoint, not the measured velocity,
              is what the next command replaces), or the velocity where the backend integrates none (point
              masses, the planar robot); no Twist released since the last step is a missed deadline
              (the robot holds the last command, as a TurboPi does); a step whose simulation ends over
              half a period past its time counts as the sim falling behind (``speed`` too high for it)

The env is the scenario's own with ``episode.action_mode`` continuous, which moves nothing but how the
prober's acceleration is given (actions.to_accel), and without the loop's sensing fields
(``loop.position_noise``, ``loop.dropout``): those act on the motion-capture stream that the served
prober reads, and the swarm's robots, which run their flocking on the robot side, read true positions.
``--backend reference`` runs the roller-level robot (physics/reference.py) as the robots: hardware in the
loop on the hardware stand-in, its hidden parameters from ``reference.hidden_seed``.

``in_process`` runs the same episode (the same key) with the exported policy in this process, optionally
with ``loop.act_latency`` steps of actuation delay, which is what the DDS loop adds to it: the served
identification should match one of those. With
``--commit P`` the served prober runs ``isli serve --commit P`` and the in-process one the same rule
(numpy_policy.CommitPolicy); each reports the control step it committed at.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from mjx_isli.config import ScenarioConfig
from mjx_isli.deploy import dds, serve
from mjx_isli.deploy.numpy_policy import CommitPolicy, NumpyPolicy
from mjx_isli.env.env import make_env
from mjx_isli.evaluation import calibration
from mjx_isli.records import rosbag

POSE_ARRAY_TOPIC = "/mocap/poses"
CONNECT_TIMEOUT_S = 60.0  # wall s to wait for the served prober's first command; chosen here: its start
# (loading the export, timing the rate, DDS discovery) takes seconds on a busy 2-core CPU
POLL_S = 5e-4  # wall s between polls of the readers while a step waits; chosen here, 1/25 of a 12.5 ms period
BAG_TYPES = {POSE_ARRAY_TOPIC: "geometry_msgs/msg/PoseArray", dds.CMD_TOPIC: "geometry_msgs/msg/Twist",
             dds.BELIEF_TOPIC: "std_msgs/msg/Float32MultiArray",
             dds.ESTIMATE_TOPIC: "std_msgs/msg/Float32MultiArray"}


@dataclasses.dataclass(frozen=True)
class HilConfig:
    steps: int  # control steps of the episode
    speed: float = 1.0  # wall clock runs this many times faster than the sim's (1: real time)
    latency_s: float = 0.0  # s of sim time, added to every command
    jitter_s: float = 0.0  # s of sim time, uniform [0, jitter] added on top, per command
    domain: int = 0  # DDS domain id
    mocap_noise: float = 0.0  # m, std of the published fixes per axis (the scenario's loop.position_noise)
    mocap_dropout: float = 0.0  # probability per robot and step that a fix is lost (loop.dropout)


def sim_env(cfg: ScenarioConfig, backend: str):
    """The scenario's env with the prober's acceleration given as a continuous action, its loop without
    the sensing fields that ``Mocap`` applies to the published stream instead."""
    episode = dataclasses.replace(cfg.episode, action_mode="continuous")
    loop = dataclasses.replace(cfg.loop, position_noise=0.0, dropout=0.0)
    return make_env(dataclasses.replace(cfg, episode=episode, loop=loop), backend=backend)


class Mocap:
    """The motion-capture bridge's fixes, (R, 3) x m, y m, yaw rad: true poses plus Gaussian position
    noise of ``noise`` m per axis, each robot's fix dropped with probability ``dropout`` per step and its
    last one held (a rigid body lost for a frame), as env/loop.py's sense stage does."""

    def __init__(self, noise: float, dropout: float, rng: np.random.Generator):
        self.noise, self.dropout, self.rng = noise, dropout, rng
        self.last: np.ndarray | None = None

    def fix(self, poses: np.ndarray) -> np.ndarray:
        out = np.array(poses, np.float64)
        out[:, :2] += self.noise * self.rng.standard_normal((len(out), 2))
        if self.last is not None:
            dropped = self.rng.random(len(out)) < self.dropout
            out[dropped] = self.last[dropped]
        self.last = out
        return out


def true_poses(env: Any, state: Any) -> np.ndarray:
    """(R, 3) x, y (m) and yaw (rad) of every robot; yaw 0 on a backend without one (point masses)."""
    pos = np.asarray(state.pipeline_state.positions, np.float64)
    yaw_of = getattr(env.physics, "yaw", None)
    yaw = np.zeros(len(pos)) if yaw_of is None else np.asarray(yaw_of(state.pipeline_state.physics))
    return np.concatenate([pos, yaw[:, None]], axis=1)


def prober_setpoint(state: Any, n: int) -> np.ndarray:
    """(2,) m/s, world frame: the prober's velocity setpoint, which a Twist replaces (module docstring,
    actuate): the backend's ``velocity_command`` where it keeps one, else its velocity."""
    physics = state.pipeline_state.physics
    held = getattr(physics, "velocity_command", None)
    return np.asarray(state.pipeline_state.velocities if held is None else held)[n]


def in_process(policy: NumpyPolicy | CommitPolicy, cfg: ScenarioConfig, backend: str, seed: int, steps: int,
               act_latency: int = 0) -> dict[str, Any]:
    """The episode of ``seed`` run here: the export's greedy actions in the scenario's own env, the
    commands delayed ``act_latency`` control steps (loop.act_latency). -> leader, choice, counts (N,), and
    for a ``CommitPolicy`` the step it committed at (None if it never did)."""
    if act_latency:
        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, act_latency=act_latency))
    env = make_env(cfg, backend=backend)
    state, step = env.reset(jax.random.PRNGKey(seed)), jax.jit(env.step)
    carry, committed_at = policy.init_carry(), None
    for k in range(steps):
        carry, action = policy.act(carry, np.asarray(state.obs), k == 0)
        if isinstance(policy, CommitPolicy) and committed_at is None and policy.committed(carry):
            committed_at = k
        state = step(state, action)
    counts = np.asarray(state.pipeline_state.counts)
    out = {"leader": int(state.pipeline_state.leader), "choice": int(calibration.unique_argmax(counts)),
           "counts": counts.tolist()}
    if isinstance(policy, CommitPolicy):
        out["committed_at"] = committed_at
    return out


def _pose_array(m: Any, poses_xyyaw: np.ndarray, t: float) -> Any:
    poses = [m.Pose(position=m.Point(x=float(x), y=float(y)),
                    orientation=m.Quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
             for x, y, yaw in poses_xyyaw]
    return m.PoseArray(header=m.Header(stamp=m.stamp(t), frame_id=dds.FRAME_ID), poses=poses)


def run_episode(env: Any, seed: int, hc: HilConfig, dp: Any, rng: np.random.Generator,
                bag: str | None = None, alive: Callable[[], bool] = lambda: True) -> dict[str, Any]:
    """One episode of ``env`` (``sim_env``) from ``seed`` against the prober served on ``dp``'s domain;
    ``bag``: record it as a rosbag2 folder there; ``alive``: whether the served prober's process still
    runs. ValueError when no served command comes within ``CONNECT_TIMEOUT_S``, or the process ends first."""
    from mjx_isli.deploy import ros_msgs as m

    poses_w = dds.writer(dp, POSE_ARRAY_TOPIC, m.PoseArray)
    cmd_r = dds.reader(dp, dds.CMD_TOPIC, m.Twist)
    stamped_r = dds.reader(dp, dds.CMD_STAMPED_TOPIC, m.TwistStamped)
    belief_r = dds.reader(dp, dds.BELIEF_TOPIC, m.Float32MultiArray)
    estimate_r = dds.reader(dp, dds.ESTIMATE_TOPIC, m.Float32MultiArray)
    give_up = time.monotonic() + CONNECT_TIMEOUT_S
    while not dds.take(cmd_r):  # the node publishes zero commands until poses come: it is up and matched
        if not alive():
            raise ValueError("the served prober exited before its first command")
        if time.monotonic() > give_up:
            raise ValueError(f"no command on {dds.CMD_TOPIC} within {CONNECT_TIMEOUT_S} s: is the served "
                             f"prober running on domain {hc.domain}?")
        time.sleep(0.05)
    time.sleep(0.2)  # wall s: the node's readers match this writer (discovery runs both ways at once)

    n, dt = env.n_agents, env.cfg.episode.ctrl_dt
    max_accel = env.cfg.prober.max_accel
    state, step = env.reset(jax.random.PRNGKey(seed)), jax.jit(env.step)
    # compile before the clock starts, for the reset state and for a stepped one: the MJX env's jitted step
    # compiles once for each (its cache holds two entries after two calls, measured), and a compile inside
    # the episode stalls it (MJX on this CPU: 23 s)
    jax.block_until_ready(step(step(state, np.zeros(2, np.float32)), np.zeros(2, np.float32)))
    for r in (cmd_r, stamped_r, belief_r, estimate_r):  # the node's zero commands while it waited for poses
        dds.take(r)
    period = dt / hc.speed
    queue: list[tuple[float, tuple[float, float, float]]] = []  # (release wall s, twist)
    twist, published, latency, messages = (0.0, 0.0, 0.0), {}, {}, []
    held, sim_s, behind = 0, [], 0
    start = time.monotonic()

    def sim_time(wall: float) -> float:
        return (wall - start) * hc.speed

    mocap = Mocap(hc.mocap_noise, hc.mocap_dropout, rng)
    for k in range(hc.steps):
        true = true_poses(env, state)
        msg = _pose_array(m, mocap.fix(true), k * dt)
        poses_w.write(msg)
        published[k] = time.monotonic()
        if bag:
            messages.append((POSE_ARRAY_TOPIC, round(k * dt * 1e9), msg.serialize()))
        boundary = start + (k + 1) * period
        while True:
            now = time.monotonic()
            for cmd in dds.take(cmd_r):
                delay = (hc.latency_s + hc.jitter_s * rng.random()) / hc.speed
                queue.append((now + delay, (cmd.linear.x, cmd.linear.y, cmd.angular.z)))
                if bag:
                    messages.append((dds.CMD_TOPIC, round(sim_time(now) * 1e9), cmd.serialize()))
            for s in dds.take(stamped_r):
                answered = round(m.seconds(s.header.stamp) / dt)
                if answered in published and answered not in latency:  # its first answer only
                    latency[answered] = now - published[answered]
            for topic, reader in ((dds.BELIEF_TOPIC, belief_r), (dds.ESTIMATE_TOPIC, estimate_r)):
                for b in dds.take(reader):
                    if bag:
                        messages.append((topic, round(sim_time(now) * 1e9), b.serialize()))
            if now >= boundary:
                break
            time.sleep(min(POLL_S, boundary - now))
        released = [c for c in queue if c[0] <= now]
        if released:
            twist = released[-1][1]
            queue = [c for c in queue if c[0] > now]
        else:
            held += 1
        v_cmd = serve.to_world(twist[0], twist[1], float(true[n, 2]))
        action = np.clip((v_cmd - prober_setpoint(state, n)) / dt / max_accel, -1.0, 1.0).astype(np.float32)
        t0 = time.monotonic()
        state = jax.block_until_ready(step(state, action))
        sim_s.append(time.monotonic() - t0)
        behind += time.monotonic() > boundary + period / 2  # the next poses go out over half a period late
    counts = np.asarray(state.pipeline_state.counts)
    if bag:  # the topics that carried messages: the estimate only from an export with a leader head
        carried = {topic for topic, _, _ in messages}
        rosbag.write_messages(bag, {t: kind for t, kind in BAG_TYPES.items() if t in carried}, messages)
    chosen = int(calibration.unique_argmax(counts))
    return {"seed": seed, "leader": int(state.pipeline_state.leader), "choice": chosen,
            "counts": counts.tolist(), "identified": chosen == int(state.pipeline_state.leader),
            "held_steps": held, "sim_step_ms": dds.percentiles(sim_s), "sim_behind_steps": behind,
            "latency_wall_ms": dds.percentiles(list(latency.values())),
            "latency_sim_ms": dds.percentiles([x * hc.speed for x in latency.values()]),
            "answered": len(latency)}
