"""``mjx_isli.deploy.serve`` (the prober node's loop without a transport) against hand-computed cases, its
bad-input
handling, ``isli serve``'s refusals, and one short node run over loopback DDS (deploy/dds.py). No timing is
asserted."""

import itertools
import json
import math
import platform
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from mjx_isli.cli import main
from mjx_isli.config import default_config
from mjx_isli.deploy import dds, serve
from mjx_isli.deploy.numpy_policy import EXPORT_FORMAT, EXPORT_KIND, NumpyPolicy, array_shapes
from mjx_isli.env import interaction
from mjx_isli.env.observations import observation_bounds
from mjx_isli.evaluation import calibration
from mjx_isli.physics import mecanum

A = 0.25  # m/s^2, the fake policy's acceleration along world x
QUARTER_TURN = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # yaw +90 degrees (facing +y)


class FakePolicy:
    """NumpyPolicy's interface with a fixed action: accelerate along world x at A m/s^2; records its calls."""

    leader_head = False

    def __init__(self, n_agents: int = 2, any_n: bool = False):
        low, high = observation_bounds(default_config(n_agents))
        self.meta = {"ctrl_dt": 0.05, "prober_max_speed": 0.3, "obs_high": high.tolist()}
        self.n_agents, self.any_n, self.name = n_agents, any_n, "'fake.npz'"
        self.calls = []

    def init_carry(self):
        return ()

    def act(self, carry, obs, first):
        self.calls.append((np.array(obs), first))
        return carry, np.zeros(2, np.int32)

    def act_with_estimate(self, carry, obs, first):
        return (*self.act(carry, obs, first), None)

    def accel(self, action):
        return np.array([A, 0.0], np.float32)

    velocity_command = NumpyPolicy.velocity_command


def feed(node, now, positions, stamp=None, quaternion=(0.0, 0.0, 0.0, 1.0)):
    for i, (x, y) in enumerate(positions):
        node.on_pose(i, now if stamp is None else stamp, x, y, quaternion, now)


SWARM = [(1.0, 1.0), (-1.0, 0.5), (0.0, 0.0)]  # two swarm robots, then the prober at the centre


def test_yaw_of_hand_computed_quaternions():
    assert serve.yaw_of(0.0, 0.0, 0.0, 1.0) == 0.0
    assert serve.yaw_of(*QUARTER_TURN) == pytest.approx(math.pi / 2)
    assert serve.yaw_of(*(2.0 * q for q in QUARTER_TURN)) == pytest.approx(math.pi / 2)  # any scale
    assert serve.yaw_of(0.0, 0.0, 1.0, 0.0) == pytest.approx(math.pi)
    assert math.isnan(serve.yaw_of(0.0, 0.0, 0.0, 0.0)) and math.isnan(serve.yaw_of(math.nan, 0, 0, 1))


def test_body_frame_of_a_robot_facing_y():
    """World +x is to the right of a robot facing +y: forward 0, left -v; to_world undoes it."""
    np.testing.assert_allclose(serve.to_world(0.0, -0.1, math.pi / 2), [0.1, 0.0], atol=1e-7)
    np.testing.assert_allclose(serve.to_world(*mecanum.world_to_body(0.3, -0.2, 0.7), 0.7), [0.3, -0.2],
                               atol=1e-7)


def test_softmax_and_choice_are_the_jax_belief():
    counts = np.array([3, 0, 7, 7, 1])
    belief = np.asarray(interaction.leader_belief(counts))
    np.testing.assert_allclose(calibration.softmax(counts), belief, rtol=1e-6)
    assert calibration.unique_argmax(counts) == int(interaction.choice(counts)) == -1
    assert calibration.unique_argmax(counts[:3]) == int(interaction.choice(counts[:3])) == 2


def test_a_tick_integrates_the_acceleration_and_turns_it_into_the_body_frame():
    policy = FakePolicy()
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=10.0), log=lambda line: None)
    feed(node, 0.0, SWARM[:2] + [(0.0, 0.0)])
    node.on_pose(2, 0.0, 0.0, 0.0, QUARTER_TURN, 0.0)  # same stamp: dropped as a repeat
    tick = node.tick(0.05)
    assert tick.stepped and tick.status == "ok" and policy.calls[0][1] is True
    np.testing.assert_allclose(policy.calls[0][0], [[1.0, 1.0], [-1.0, 0.5], [0.0, 0.0]])  # relative, prober
    np.testing.assert_allclose(tick.velocity, [A * 0.1, 0.0], rtol=1e-6)  # v = a T, T = 0.1 s at 10 Hz
    assert tick.twist == pytest.approx((A * 0.1, 0.0, 0.0))
    # the prober turned to face +y: the same world velocity is now to its right, and the heading hold
    # turns it back at -gain x pi/2 = -3.14 rad/s, clipped to -max_turn_rate = -1 rad/s (cfg.mjx.wheels)
    feed(node, 0.1, SWARM[:2] + [(0.0, 0.0)], quaternion=QUARTER_TURN)
    tick = node.tick(0.15)
    assert policy.calls[1][1] is False
    assert tick.twist == pytest.approx((0.0, -2 * A * 0.1, -1.0), abs=1e-7)
    # rims at duty scale 100 / 0.5 m/s: strafing right at 0.05 m/s is (+, -, -, +) 0.05 m/s, turning
    # clockwise at 1 rad/s adds (+, -, +, -) L = 0.126 m/s: (0.176, -0.176, 0.076, -0.076) m/s -> duties
    np.testing.assert_array_equal(tick.duties, [35, -35, 15, -15])


def test_the_speed_clip_and_the_reachable_set_bound_the_command():
    policy = FakePolicy()
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=10.0), log=lambda line: None)
    for k in range(20):  # 20 x 0.025 m/s = 0.5 m/s asked, clipped at 0.3 (prober_max_speed)
        feed(node, 0.1 * k, SWARM)
        tick = node.tick(0.1 * k + 0.05)
    assert np.linalg.norm(tick.velocity) == pytest.approx(0.3, rel=1e-6)
    slow = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(max_wheel_speed=0.02), log=lambda line: None)
    feed(slow, 0.0, SWARM)
    u, v, omega = slow.tick(0.05).twist  # 0.025 m/s forward asked; the wheels reach 0.02
    assert (u, v, omega) == pytest.approx((0.02, 0.0, 0.0))


def test_the_command_stops_at_the_arena_wall():
    """A prober 1 mm inside the margin, asked to move out at 0.025 m/s: allowed 1 mm in one 0.1 s period."""
    policy = FakePolicy()
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=10.0), log=lambda line: None)
    x = node.half[0] - serve.WALL_MARGIN - 0.001
    feed(node, 0.0, SWARM[:2] + [(float(x), 0.0)])
    np.testing.assert_allclose(node.tick(0.05).velocity, [0.01, 0.0], rtol=1e-3)


def test_counts_and_belief_follow_the_interaction_radius():
    node = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(), log=lambda line: None)
    feed(node, 0.0, [(0.2, 0.0), (0.0, 0.3), (0.0, 0.0)])  # robot 0 within R = 0.25 m, robot 1 outside
    tick = node.tick(0.05)
    np.testing.assert_array_equal(tick.counts, [1, 0])
    np.testing.assert_allclose(tick.belief, [math.e / (math.e + 1), 1 / (math.e + 1)], rtol=1e-6)


def test_missing_and_stale_poses_give_a_zero_command_with_one_line():
    lines = []
    policy = FakePolicy()
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=10.0, stale_after_s=0.5), log=lines.append)
    node.on_pose(0, 0.0, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.0)
    for now in (0.0, 0.1):
        tick = node.tick(now)
        assert tick.twist == (0.0, 0.0, 0.0) and not tick.stepped
    assert lines == ["command zero: no pose yet from robots [1, 2]"]
    feed(node, 0.2, SWARM)
    node.tick(0.25)
    node.tick(0.35)
    assert np.linalg.norm(node.velocity) > 0
    for now in (0.8, 0.9, 1.0):  # 0.6 s and more since the poses: stale
        tick = node.tick(now)
        assert tick.twist == (0.0, 0.0, 0.0) and not tick.stepped
    assert len(lines) == 3 and lines[1] == "poses fresh: commanding" and lines[2].startswith(
        "command zero: stale poses: robots [0, 1, 2]")
    assert np.all(node.velocity == 0)  # the integral restarts from rest
    feed(node, 1.05, SWARM)
    tick = node.tick(1.1)
    assert tick.stepped and policy.calls[-1][1] is False  # the episode goes on: not a first step
    np.testing.assert_allclose(tick.velocity, [A * 0.1, 0.0], rtol=1e-6)


def test_bad_poses_are_dropped_held_and_counted():
    lines = []
    node = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(), log=lines.append)
    feed(node, 2.0, SWARM, stamp=1.0)
    assert not node.on_pose(0, 2.0, math.nan, 0.0, (0.0, 0.0, 0.0, 1.0), 2.0)
    assert not node.on_pose(0, 2.1, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0), 2.1)  # no quaternion
    assert not node.on_pose(1, 0.5, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0), 2.2)  # older than the held 1.0
    assert not node.on_pose(3, 2.3, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0), 2.3)  # robot 3 of a 0 .. 2 swarm
    assert node.on_pose_array(2.4, np.zeros((4, 7)), 2.4) == 0  # 4 poses for N + 1 = 3
    np.testing.assert_array_equal(node.pose[:, :2], SWARM)  # every robot's last good pose held
    assert node.rejected == {"nan 0": 2, "order 1": 1, "robot 3": 1, "array size": 1}
    assert len(lines) == 4  # one line per kind: the second non-finite pose of robot 0 is counted only
    assert all(line.startswith("dropped ") for line in lines)
    rows = np.zeros((3, 7))
    rows[:, 6] = 1.0
    rows[:, :2] = [(0.5, 0.5), (0.1, 0.2), (0.3, 0.4)]
    assert node.on_pose_array(3.0, rows, 3.0) == 3
    np.testing.assert_array_equal(node.pose[:, :2], rows[:, :2])


def test_poses_beyond_float32_or_far_outside_the_arena_are_dropped_and_counted():
    """The arena is 4.88 x 4.27 m (half extents 2.4384 x 2.1336 m, the export's obs_high): a pose up to
    ARENA_MARGIN = 0.3 m past a wall is taken, one farther out (or past float32's 3.4e38) is dropped."""
    lines = []
    node = serve.ProberNode(FakePolicy(), 2, log=lines.append)
    feed(node, 1.0, SWARM)
    assert not node.on_pose(0, 1.1, 3.5e38, 0.0, (0.0, 0.0, 0.0, 1.0), 1.1)  # finite in float64 only
    assert not node.on_pose(1, 1.1, 0.0, -(2.1336 + 0.31), (0.0, 0.0, 0.0, 1.0), 1.1)
    assert node.on_pose(2, 1.1, 2.4384 + 0.29, 0.0, (0.0, 0.0, 0.0, 1.0), 1.1)
    assert node.rejected == {"arena 0": 1, "arena 1": 1}
    assert len(lines) == 2 and "0.3 m outside the arena" in lines[0]
    np.testing.assert_array_equal(node.pose[:2, :2], SWARM[:2])  # the last good poses held


def test_a_pose_beyond_float32_does_not_stop_the_node(tiny_export):
    """The pose that made the export's float32 cast raise: dropped, and the node commands on."""
    node = serve.ProberNode(NumpyPolicy.load(tiny_export), 2, log=lambda line: None)
    feed(node, 0.0, SWARM)
    node.on_pose(1, 0.05, -3.5e38, 0.0, (0.0, 0.0, 0.0, 1.0), 0.05)
    tick = node.tick(0.1)
    assert tick.stepped and np.isfinite(tick.velocity).all() and node.rejected == {"arena 1": 1}


def test_a_future_stamp_is_dropped_and_honest_poses_keep_flowing():
    """With this host's clock at 100 s, a pose stamped 2e9 s is refused (limit MAX_CLOCK_AHEAD_S = 1 s);
    the robot's honest poses after it are taken, not dropped as older."""
    lines = []
    clock = [100.0]  # s, this host's clock (time.time in the node)
    node = serve.ProberNode(FakePolicy(), 2, log=lines.append, ros_time=lambda: clock[0])
    feed(node, 0.0, SWARM, stamp=99.9)
    assert not node.on_pose(0, 2e9, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.05)
    assert not node.on_pose(0, 101.01, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.05)  # just past the bound
    assert node.on_pose(0, 100.99, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.05)  # within it
    for k in range(1, 4):
        clock[0] = 100.0 + 0.1 * k
        feed(node, 0.05 + 0.1 * k, SWARM, stamp=100.99 + 0.1 * k)
        assert node.stamp[0] == pytest.approx(100.99 + 0.1 * k)
        assert node.tick(0.1 + 0.1 * k).stepped
    assert node.rejected == {"future 0": 2} and "ahead of this host's clock" in lines[0]


def test_a_robot_held_back_by_a_stamp_ahead_of_its_stream_resynchronises_once_stale():
    """A stamp far ahead of the stream that the clock bound lets through (a graph on simulated time,
    stamps behind the system clock): the honest poses after it are dropped as older only until the robot
    goes stale (stale_after_s = 0.5 s), then taken again."""
    lines = []
    node = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(stale_after_s=0.5), log=lines.append)
    feed(node, 0.0, SWARM, stamp=10.0)
    assert node.on_pose(0, 1e6, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.1)
    assert not node.on_pose(0, 10.2, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.2)  # fresh: held back
    assert not node.on_pose(0, 10.6, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.6)  # 0.5 s since: still fresh
    assert node.on_pose(0, 10.7, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.7)  # 0.6 s: stale, resynchronised
    assert node.on_pose(0, 10.8, 1.0, 1.0, (0.0, 0.0, 0.0, 1.0), 0.8)  # and in order from there
    assert node.stamp[0] == 10.8 and node.resynced == {0: 1} and node.rejected == {"order 0": 2}
    assert any(line.startswith("robot 0 resynchronised") for line in lines)


class FaultyPolicy(FakePolicy):
    """Raises on its second step, returns a NaN acceleration on its third, then acts."""

    def act(self, carry, obs, first):
        carry, action = super().act(carry, obs, first)
        if len(self.calls) == 2:
            raise ValueError("obs has non-finite entries")
        return carry, action

    def accel(self, action):
        return np.array([math.nan if len(self.calls) == 3 else A, 0.0], np.float32)


def test_a_policy_fault_is_a_counted_zero_command_and_the_node_goes_on():
    lines = []
    node = serve.ProberNode(FaultyPolicy(), 2, serve.ServeConfig(rate_hz=10.0), log=lines.append)
    ticks = []
    for k in range(4):
        feed(node, 0.1 * k, SWARM)
        ticks.append(node.tick(0.1 * k + 0.05))
    assert [t.stepped for t in ticks] == [True, False, False, True]
    assert ticks[1].twist == ticks[2].twist == (0.0, 0.0, 0.0) and ticks[1].status.startswith("policy fault")
    assert node.faults == {"ValueError": 1, "non-finite command": 1}
    np.testing.assert_allclose(ticks[3].velocity, [A * 0.1, 0.0], rtol=1e-6)  # the integral restarted
    assert sum(line.startswith("command zero: policy fault") for line in lines) == 1  # one line per run


def test_the_twist_carries_the_heading_hold_of_the_measured_yaw():
    """At yaw 0.3 rad the node turns at heading_hold(0.3) = -2 x 0.3 = -0.6 rad/s (cfg.mjx.wheels gain 2
    1/s, limit 1 rad/s) and commands the world velocity in the body frame (mecanum.world_to_body)."""
    yaw = 0.3
    quaternion = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    node = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(rate_hz=10.0), log=lambda line: None)
    feed(node, 0.0, SWARM, quaternion=quaternion)
    u, v, omega = node.tick(0.05).twist
    assert omega == pytest.approx(-0.6) and omega == pytest.approx(float(mecanum.heading_hold(yaw, 2.0, 1.0)))
    assert (u, v) == pytest.approx(mecanum.world_to_body(A * 0.1, 0.0, yaw))
    level = serve.ProberNode(FakePolicy(), 2, log=lambda line: None)
    feed(level, 0.0, SWARM)
    assert level.tick(0.05).twist[2] == 0.0  # heading 0 held: no turn


def test_the_pose_gate_steps_once_a_period_of_the_poses_clock():
    """At 10 Hz (0.1 s): a stream at the rate steps on every set despite 40 ms of jitter; one three times
    as fast on every third; a set whose oldest pose is not in a new period (a robot still behind, or one
    stamped ahead of the rest) does not step; a gap is counted in periods; a stream gone back starts anew."""
    def steps(gate, stamps):
        return [k for k, t in enumerate(stamps) if gate.due(np.array([t, t, t]))]

    jitter = [0.0, 0.04, -0.04, 0.03, -0.01, 0.04]
    at_rate = [10.0 + 0.1 * k + j for k, j in enumerate(jitter)]
    assert steps(serve.PoseGate(0.1), at_rate) == [0, 1, 2, 3, 4, 5]
    assert steps(serve.PoseGate(0.1), [10.0 + k / 30 for k in range(10)]) == [0, 2, 5, 8]  # the first each
    # period after the boundaries 10.05, 10.15, ...: 10.0, then 10.067, 10.167, 10.267
    gate = serve.PoseGate(0.1)
    assert not gate.due(np.array([10.0, -np.inf, 10.0]))  # a robot never seen
    assert gate.due(np.array([10.0, 10.0, 10.0])) and gate.skipped == 0
    assert not gate.due(np.array([10.1, 10.0, 10.1]))  # robot 1's pose of the next frame not yet in
    assert not gate.due(np.array([10.9, 10.0, 10.0]))  # one pose stamped ahead moves nothing
    assert gate.due(np.array([10.1, 10.1, 10.1])) and gate.skipped == 0
    assert not gate.due(np.array([10.1, 10.1, 10.1]))  # the same set twice
    assert gate.due(np.array([10.4, 10.4, 10.4])) and gate.skipped == 2  # 10.2 and 10.3 never came
    assert gate.due(np.array([3.0, 3.0, 3.0])) and gate.skipped == 0  # the stream restarted: a new grid
    assert not gate.due(np.array([3.04, 3.04, 3.04])) and gate.due(np.array([3.1, 3.1, 3.1]))


def test_a_hold_repeats_the_last_command_without_stepping_until_the_poses_are_stale():
    policy = FakePolicy()
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=10.0), log=lambda line: None)
    assert node.hold(0.0).status == "no pose yet from robots [0, 1, 2]"
    feed(node, 0.0, SWARM)
    assert node.hold(0.01).twist == (0.0, 0.0, 0.0) and node.status == "no step"  # nothing to hold yet
    stepped = node.tick(0.02)
    held = node.hold(0.12)
    assert stepped.stepped and not held.stepped and len(policy.calls) == 1
    assert held.twist == stepped.twist != (0.0, 0.0, 0.0) and held.status == "ok"
    np.testing.assert_array_equal(held.velocity, node.velocity)  # the integral unchanged
    stale = node.hold(0.6)  # 0.6 s after the poses: past stale_after (0.5 s)
    assert stale.twist == (0.0, 0.0, 0.0) and stale.status.startswith("stale poses")
    assert not node.velocity.any() and len(policy.calls) == 1
    feed(node, 0.7, SWARM)  # fresh again: nothing held from before the zero command
    assert node.hold(0.71).status == "poses fresh, no policy step since the command was zero"
    assert node.tick(0.72).stepped and node.hold(0.8).status == "ok"


def test_swarm_size_and_rate_checks():
    with pytest.raises(ValueError, match="N=2 only"):
        serve.ProberNode(FakePolicy(2), 3)
    serve.ProberNode(FakePolicy(2, any_n=True), 5)  # an attention-pooled export takes any N
    serve.check_rate(np.full(20, 1e-3), 10.0)  # 1 ms of a 100 ms period
    with pytest.raises(ValueError, match="--rate=10.0 Hz .x20.0 time scale. cannot be kept"):
        serve.check_rate(np.full(20, 3e-3), 10.0, time_scale=20.0)  # 3 ms of a 5 ms period
    with pytest.raises(ValueError, match="--rate=0.0 is invalid"):
        serve.check_rate(np.full(20, 1e-3), 0.0)


TINY_NETWORK = {"memory": True, "embedding": "grid", "n_buckets": 64, "embed_dim": 4, "d_model": 16,
                "ssm_size": 16, "n_layers": 2, "actor_hidden": [16], "pooling": "flatten"}
LEADER_NETWORK = {**TINY_NETWORK, "pooling": "relational", "token_dim": 8, "n_queries": 2, "n_heads": 2,
                  "relation_blocks": 1, "displacement_scale": 0.02, "leader_head": True, "evidence_dim": 4}


def _tiny_export(folder, network: dict) -> str:
    """A small random S5 export for N = 2, built in NumPy from the file layout (numpy_policy.array_shapes):
    its actions are arbitrary, the node and its transport are what is tested."""
    cfg = default_config(2)
    low, high = observation_bounds(cfg)
    meta = {"kind": EXPORT_KIND, "format": EXPORT_FORMAT, "n_agents": 2, "obs_low": low.tolist(),
            "obs_high": high.tolist(), "action_mode": "discrete", "action_bins": cfg.prober.action_bins,
            "accel_bins": np.linspace(-0.3, 0.3, cfg.prober.action_bins).tolist(), "max_accel": 0.3,
            "prober_max_speed": 0.3, "ctrl_dt": 0.05, "source": {"checkpoint": None}, "network": network}
    rng = np.random.default_rng(0)
    arrays = {k: rng.uniform(-0.3, 0.3, shape).astype(np.float32) for k, shape in array_shapes(meta).items()}
    for layer in range(2):  # |lambda_bar| < 1: a stable recurrence
        arrays[f"encoder.layers_{layer}.lambda_bar"] = np.full((8, 2), 0.5, np.float32)
    if network.get("leader_head"):
        arrays["leader.decay"] = np.full(4, 0.5, np.float32)  # a decay in (0, 1), as sigmoid gives
    path = str(folder / f"{network['pooling']}.npz")
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    NumpyPolicy.load(path)
    return path


@pytest.fixture(scope="module")
def tiny_export(tmp_path_factory):
    return _tiny_export(tmp_path_factory.mktemp("export"), TINY_NETWORK)


@pytest.fixture(scope="module")
def leader_export(tmp_path_factory):
    """The same with a relational network and a leader head (any N)."""
    return _tiny_export(tmp_path_factory.mktemp("export"), LEADER_NETWORK)


def test_the_node_gives_the_leader_heads_posterior_and_holds_it_while_stopped(tiny_export, leader_export):
    policy = NumpyPolicy.load(leader_export)
    node = serve.ProberNode(policy, 3, log=lambda line: None)  # another N than the export's
    assert node.tick(0.0).estimate is None  # waiting for poses: the policy has not stepped
    feed(node, 0.0, [(1.0, 1.0), (-1.0, 0.5), (0.5, -0.5), (0.0, 0.0)])
    tick = node.tick(0.0)
    _, _, want = policy.act_with_estimate(policy.init_carry(), np.array([[1.0, 1.0], [-1.0, 0.5], [0.5, -0.5],
                                                                     [0.0, 0.0]], np.float32), True)
    assert tick.stepped and tick.estimate.shape == (3,) and abs(float(tick.estimate.sum()) - 1) < 1e-5
    np.testing.assert_array_equal(tick.estimate, want)
    stopped = node.tick(10.0)  # stale poses: the command is zero, the estimate held
    assert not stopped.stepped and np.array_equal(stopped.estimate, tick.estimate)
    plain = serve.ProberNode(NumpyPolicy.load(tiny_export), 2, log=lambda line: None)
    feed(plain, 0.0, SWARM)
    assert plain.tick(0.0).estimate is None


def test_the_serve_path_imports_no_jax(tiny_export):
    code = ("import sys; from mjx_isli.cli import build_parser; build_parser(('serve',)); "
            "import mjx_isli.deploy.dds, mjx_isli.deploy.ros_msgs, mjx_isli.deploy.serve; "
            "from mjx_isli.deploy.numpy_policy import NumpyPolicy; "
            f"p = NumpyPolicy.load({tiny_export!r}); mjx_isli.deploy.serve.ProberNode(p, 2).tick(0.0); "
            "assert 'jax' not in sys.modules and 'brax' not in sys.modules, 'jax imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


@pytest.mark.parametrize("argv, message", [
    (["--n", "3"], "--n=3: the export"), (["--rate", "0"], "--rate=0.0 is invalid"),
    (["--domain", "300"], "--domain=300 is invalid"), (["--steps", "0"], "--steps=0 is invalid"),
    (["--tick", "timers"], "--tick 'timers' is invalid"), (["--node-name", "9lives"], "--node-name '9lives'"),
    (["--node-name", "a-b"], "--node-name 'a-b' is invalid"), (["--namespace", "lab"], "--namespace 'lab'"),
    (["--namespace", "/lab/"], "--namespace '/lab/' is invalid")])
def test_isli_serve_refuses_bad_flags_in_one_line(tiny_export, capsys, argv, message):
    assert main(["serve", "--export", tiny_export, "--loopback", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_bad_ros_domain_id_stops_only_the_command_that_joins_dds(tiny_export, capsys, monkeypatch):
    from mjx_isli.cli import build_parser
    from mjx_isli.cli.serve import domain_id

    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    build_parser(("serve", "fit"))  # parsed while the parser was built, this raised for every command
    assert main(["serve", "--export", tiny_export, "--loopback"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ROS_DOMAIN_ID='seven' is invalid" in err[0], err
    assert domain_id(5) == 5  # --domain wins
    monkeypatch.setenv("ROS_DOMAIN_ID", " ")
    assert domain_id(None) == 0  # empty reads as unset, as ROS 2's rcl reads it
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert domain_id(None) == 42


@pytest.mark.parametrize("argv, message", [
    (["--pose-topic", "/robot{j}/pose"], "--pose-topic '/robot{j}/pose' is invalid"),
    (["--pose-topic", "/robot/pose"], "--pose-topic '/robot/pose' is invalid"),
    (["--interface", "eth0"], "--loopback is --interface lo --peer 127.0.0.1"),
    (["--max-clock-ahead", "0"], "--max-clock-ahead=0.0 is invalid")])
def test_isli_serve_checks_its_topics_and_network_at_the_start(tiny_export, capsys, argv, message):
    assert main(["serve", "--export", tiny_export, "--loopback", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_isli_serve_checks_stats_out_at_the_start(tiny_export, tmp_path, capsys):
    """A folder there, or a parent that is a file: refused before the node starts, naming --stats-out."""
    (tmp_path / "plain").write_text("")
    cases = ((tmp_path, "is a folder, not a file"), (tmp_path / "plain" / "s.json", "is a file"))
    for path, message in cases:
        assert main(["serve", "--export", tiny_export, "--loopback", "--stats-out", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"--stats-out {str(path)!r}" in err[0] and message in err[0], err
        assert "serving" not in err[0]


def test_the_cyclone_configuration_of_a_network_by_hand(tmp_path):
    assert dds.config_xml(dds.LOOPBACK) == (
        '<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
        "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
        '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')
    by_address = dds.config_xml(dds.Network(interface="192.168.1.20", peers=("192.168.1.5", "mocap")))
    assert '<NetworkInterface address="192.168.1.20"/>' in by_address
    assert '<Peer address="192.168.1.5"/><Peer address="mocap"/>' in by_address
    assert "<AllowMulticast>false</AllowMulticast>" in by_address
    assert "Multicast" not in dds.config_xml(dds.Network(interface="eth0"))  # no peers: Cyclone's discovery
    enclave = str(tmp_path)
    secure = dds.config_xml(dds.Network(interface="lo", peers=("127.0.0.1",), security=enclave))
    for role, name in dds.ENCLAVE_FILES.items():
        assert f"<{role}>file:{tmp_path / name}</{role}>" in secure
    assert secure.index("<Authentication>") < secure.index("<IdentityCA>") < secure.index("</Authentication>")
    assert secure.index("<AccessControl>") < secure.index("<Governance>") < secure.index("</AccessControl>")
    assert dds.Network().default and "no DDS Security" in dds.Network().describe()


def test_isli_serve_security_names_a_missing_enclave_file_or_a_build_without_security(tiny_export, tmp_path,
                                                                                      capsys):
    for name in list(dds.ENCLAVE_FILES.values())[:-1]:
        (tmp_path / name).write_text("placeholder")
    argv = ["serve", "--export", tiny_export, "--loopback", "--domain", "93", "--security", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the enclave lacks permissions.p7s" in err[0], err
    (tmp_path / "permissions.p7s").write_text("placeholder")
    assert main(argv) == 2  # placeholders: refused by a Cyclone DDS with security, unknown to one without
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("isli serve")]
    assert len(err) == 1 and f"--security {str(tmp_path)!r}: Cyclone DDS refused" in err[0], err


def test_an_interface_this_host_lacks_is_one_error_naming_the_flags():
    refused = r"--interface 'nosuch0' / --peer \['127.0.0.1'\]: Cyclone DDS refused"
    with pytest.raises(ValueError, match=refused):
        dds.participant(96, dds.Network(interface="nosuch0", peers=("127.0.0.1",)))
    with pytest.raises(ValueError, match="--peer 'a b' is invalid"):
        dds.participant(96, dds.Network(interface="lo", peers=("a b",)))


def test_a_participant_on_an_interface_by_address_talks_to_its_peer():
    """``--interface 127.0.0.1 --peer 127.0.0.1`` (domain 94; no multicast): a pose written is read back,
    bounded by 20 s."""
    from mjx_isli.deploy import ros_msgs as m

    dp = dds.participant(94, dds.Network(interface="127.0.0.1", peers=("127.0.0.1",)))
    w, r = dds.writer(dp, "/probe", m.PoseStamped), dds.reader(dp, "/probe", m.PoseStamped)
    got, give_up = [], time.monotonic() + 20.0
    while not got and time.monotonic() < give_up:
        w.write(m.PoseStamped(pose=m.Pose(position=m.Point(x=1.5))))
        time.sleep(0.05)
        got = dds.take(r)
    assert got and got[0].pose.position.x == 1.5


def test_isli_serve_commit_needs_a_leader_head_and_a_probability(tiny_export, leader_export, capsys):
    for export, value, message in ((tiny_export, "0.8", "--commit needs an export with a leader head"),
                                   (leader_export, "1.5", "--commit=1.5 is invalid: a probability in")):
        assert main(["serve", "--export", export, "--loopback", "--commit", value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


def test_a_committing_node_shadows_its_estimate_once_sure(leader_export):
    """The node runs a ``CommitPolicy`` as it runs an export: before the head is sure, the policy's
    command; at a threshold reached at once, the tracking law's, with velocities over the node's period."""
    from mjx_isli.deploy.numpy_policy import CommitPolicy

    policy = NumpyPolicy.load(leader_export)
    positions = [[(1.0, 1.0), (-1.0, 0.5), (0.0, 0.0)], [(1.02, 1.0), (-1.0, 0.52), (0.0, 0.01)]]
    ticks, nodes = {}, {}
    for name, wrapped in (("policy", policy), ("never", CommitPolicy(policy, 1.0, dt=0.1)),
                          ("at once", CommitPolicy(policy, 1e-3, dt=0.1))):
        node = nodes[name] = serve.ProberNode(wrapped, 2, log=lambda line: None)
        ticks[name] = []
        for k, swarm in enumerate(positions):
            feed(node, 0.1 * k, swarm)
            ticks[name].append(node.tick(0.1 * k))
    # the stamp of the poses it committed on: none for a policy that does not commit or never did
    assert [nodes[name].committed_stamp for name in ticks] == [None, None, ticks["at once"][0].stamp]
    assert [t.twist for t in ticks["never"]] == [t.twist for t in ticks["policy"]]
    assert all(np.array_equal(a.estimate, b.estimate) for a, b in zip(ticks["never"], ticks["policy"],
                                                                      strict=True))
    # by hand: the same steps of CommitPolicy, each action held for the node's period from rest
    ours, velocity = CommitPolicy(policy, 1e-3, dt=0.1), np.zeros(2, np.float32)
    carry = ours.init_carry()
    for k, (swarm, tick) in enumerate(zip(positions, ticks["at once"], strict=True)):
        prober = swarm[-1]
        obs = np.array([(x - prober[0], y - prober[1]) for x, y in swarm[:-1]] + [prober], np.float32)
        carry, action, _ = ours.act_with_estimate(carry, obs, k == 0)
        velocity = policy.velocity_command(velocity, action, 0.1)
        assert ours.committed(carry) and tick.stepped
        np.testing.assert_allclose(tick.velocity, velocity, atol=1e-6)  # far from the walls, yaw 0
    assert not np.allclose(ticks["at once"][-1].velocity, ticks["policy"][-1].velocity)


def test_isli_serve_refuses_a_file_that_is_no_export(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    assert main(["serve", "--export", str(bad)]) == 2
    assert "is not an isli policy export" in capsys.readouterr().err


@pytest.mark.parametrize("tick", serve.TICK_MODES)
def test_the_node_serves_over_loopback_dds(tiny_export, tick):
    """Poses per robot in, Twist, TwistStamped and belief out, on loopback DDS (domain 91), ticked by the
    poses or by the timer: 20 policy steps at 20 Hz with the clock 4 times faster, bounded by a 60 s
    join."""
    from mjx_isli.deploy import ros_msgs as m

    policy = NumpyPolicy.load(tiny_export)
    node = serve.ProberNode(policy, 2, serve.ServeConfig(rate_hz=20.0, tick=tick), log=lambda line: None)
    dp = dds.participant(91, dds.LOOPBACK)
    writers = [dds.writer(dp, dds.POSE_TOPIC.format(i=i), m.PoseStamped) for i in range(3)]
    twists = dds.reader(dp, dds.CMD_TOPIC, m.Twist)
    stamped = dds.reader(dp, dds.CMD_STAMPED_TOPIC, m.TwistStamped)
    beliefs = dds.reader(dp, dds.BELIEF_TOPIC, m.Float32MultiArray)
    stats = dds.ServeStats()
    worker = threading.Thread(target=dds.serve, args=(node, dp, dds.Topics(), stats, 4.0, 20), daemon=True)
    worker.start()
    got, stamps, last = [], [], None
    give_up = time.monotonic() + 60.0
    k = 0
    while worker.is_alive() and time.monotonic() < give_up:
        for i, w in enumerate(writers):  # robot 0 inside R of the prober at the origin, robot 1 outside
            pose = m.Pose(position=m.Point(x=[0.1, 2.0, 0.0][i], y=0.0))
            w.write(m.PoseStamped(header=m.Header(stamp=m.stamp(0.05 * k)), pose=pose))
        k += 1
        time.sleep(0.0125)
        got += dds.take(twists)
        stamps += [m.seconds(s.header.stamp) for s in dds.take(stamped)]
        last = (dds.take(beliefs) or [last])[-1]
    worker.join(5.0)
    assert not worker.is_alive() and stats.policy_steps == 20
    assert got and all(math.isfinite(t.linear.x) and t.angular.z == 0.0 for t in got)
    assert stamps == sorted(stamps) and max(stamps) > 0
    assert last is not None and last.layout.dim[0].label == "robot" and len(last.data) == 2
    assert last.data[0] > last.data[1]  # only robot 0 was ever within R
    summary = stats.summary(node)
    assert json.dumps(summary) and summary["tick"] == tick  # the measurements serialise
    assert summary["estimate"] is None  # this export has no leader head
    assert len(stats.pose_age_s) == 20 and summary["pose_age_ms"]["p50"] >= 0  # one a policy step


def test_a_pose_driven_node_holds_then_stops_when_the_poses_stop():
    """Pose ticks on loopback DDS (domain 90), 20 Hz with the clock 4 times faster, the fake policy
    accelerating along x: five PoseArrays, then none for 0.3 s of wall time (1.2 s of the node's, past
    stale_after), then one stamped five periods later: between, the node holds its command, then commands
    zero; the gap counts as five missed deadlines. Bounded by a 60 s join."""
    from mjx_isli.deploy import ros_msgs as m

    node = serve.ProberNode(FakePolicy(), 2, serve.ServeConfig(rate_hz=20.0, tick="pose"),
                            log=lambda line: None)
    dp = dds.participant(90, dds.LOOPBACK)
    writer = dds.writer(dp, "/swarm", m.PoseArray)
    twists = dds.reader(dp, dds.CMD_STAMPED_TOPIC, m.TwistStamped)
    stats = dds.ServeStats()
    worker = threading.Thread(target=dds.serve, args=(node, dp, dds.Topics(pose_array="/swarm"), stats, 4.0,
                                                      6), daemon=True)
    worker.start()
    poses = [m.Pose(position=m.Point(x=x, y=y)) for x, y in SWARM]

    def send(k):
        writer.write(m.PoseArray(header=m.Header(stamp=m.stamp(1.0 + 0.05 * k)), poses=poses))

    give_up = time.monotonic() + 60.0
    while not dds.take(twists) and time.monotonic() < give_up:  # the node is up: zero commands come
        time.sleep(0.01)
    time.sleep(0.2)  # wall s: its reader matches this writer
    for k in range(5):
        send(k)
        time.sleep(0.0125)
    while stats.policy_steps < 5 and time.monotonic() < give_up:
        time.sleep(0.01)
    dds.take(twists)
    between, pause = [], time.monotonic() + 0.3
    while time.monotonic() < pause:  # often: the reader keeps the last 10 only
        between += dds.take(twists)
        time.sleep(0.01)
    send(10)
    worker.join(max(0.0, give_up - time.monotonic()))
    assert not worker.is_alive() and stats.policy_steps == 6
    assert stats.missed_deadlines == 5  # the stamps 1.25 .. 1.45 s never came
    commands = [(t.twist.linear.x, t.twist.linear.y, m.seconds(t.header.stamp)) for t in between]
    assert len(commands) >= 10 and all(stamp == pytest.approx(1.2) for _, _, stamp in commands)
    assert commands[0][:2] == pytest.approx((5 * A * 0.05, 0.0))  # held: five steps' integral
    assert commands[-1][:2] == (0.0, 0.0)  # then stopped
    assert stats.ticks >= stats.policy_steps + len(commands) and len(stats.late_s) >= len(commands)


def _hostile_poses(rng: np.random.Generator, now: float):
    """One hostile PoseStamped field set (robot, stamp s, x, y, quaternion) after another, each invalid by
    construction, of eight kinds in turn: non-finite positions, the float32 overflow (3.5e38 m, stamped
    just ahead), far outside the arena (3 m to 1e6 m), stamped 2e9 s, stamped ahead by 2 s to 1e5 s,
    replays of the honest pose stamped older, quaternions with no direction, and Cauchy noise times 1e10 in
    every field."""
    honest = [(0.1, 0.0), (2.0, 0.0), (0.0, 0.0)]
    level = (0.0, 0.0, 0.0, 1.0)
    pointless = [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, 1e200, 1e200)]  # no direction
    for k in itertools.count():
        robot, sign, t = int(rng.integers(3)), float(rng.choice([-1.0, 1.0])), now()
        x, y = honest[robot]
        kind = k % 8
        if kind == 0:
            yield robot, t, float(rng.choice([math.nan, math.inf, -math.inf])), y, level
        elif kind == 1:
            yield robot, t + 0.01, sign * 3.5e38, y, level
        elif kind == 2:
            yield robot, t, x, sign * float(10 ** rng.uniform(0.5, 6)), level
        elif kind == 3:
            yield robot, 2e9, x, y, level
        elif kind == 4:
            yield robot, t + float(10 ** rng.uniform(0.3, 5)), x, y, level
        elif kind == 5:
            yield robot, t - float(10 ** rng.uniform(0, 6)), x, y, level
        elif kind == 6:
            yield robot, t, x, y, pointless[k % 3]
        else:
            c = 1e10 * rng.standard_cauchy(6)
            yield robot, t, float(c[0]), float(c[1]), tuple(float(v) for v in c[2:])


@pytest.mark.slow
def test_the_node_serves_through_thousands_of_hostile_poses_over_loopback_dds(tiny_export):
    """5,000 hostile poses (``_hostile_poses``: the two that stopped or locked the node among them) beside
    honest ones stamped with the system clock, on loopback DDS (domain 95), 150 policy steps at 20 Hz in
    real time, bounded by a 120 s join: the node serves throughout, answers the honest poses (robot 0
    always within R of the prober, robot 1 never), and its measurements are complete."""
    from mjx_isli.deploy import ros_msgs as m

    node = serve.ProberNode(NumpyPolicy.load(tiny_export), 2, serve.ServeConfig(rate_hz=20.0),
                            log=lambda line: None)
    dp = dds.participant(95, dds.LOOPBACK)
    writers = [dds.writer(dp, dds.POSE_TOPIC.format(i=i), m.PoseStamped) for i in range(3)]
    twists = dds.reader(dp, dds.CMD_TOPIC, m.Twist)

    def pose(stamp, x, y, q=(0.0, 0.0, 0.0, 1.0)):
        ns = int(stamp * 1e9)
        header = m.Header(stamp=m.Time(sec=ns // 10**9, nanosec=ns % 10**9))
        return m.PoseStamped(header=header, pose=m.Pose(position=m.Point(x=x, y=y),
                                                        orientation=m.Quaternion(*q)))

    stats, steps = dds.ServeStats(), 150
    worker = threading.Thread(target=dds.serve, args=(node, dp, dds.Topics(), stats, 1.0, steps), daemon=True)
    worker.start()
    hostile, sent, got = _hostile_poses(np.random.default_rng(0), time.time), 0, []
    give_up = time.monotonic() + 120.0
    while worker.is_alive() and time.monotonic() < give_up:
        for w, (x, y) in zip(writers, [(0.1, 0.0), (2.0, 0.0), (0.0, 0.0)], strict=True):
            w.write(pose(time.time(), x, y))
        for _ in range(20 if sent < 5000 else 0):
            robot, stamp, x, y, q = next(hostile)
            writers[robot].write(pose(stamp, x, y, q))
            sent += 1
        time.sleep(0.01)
        got += dds.take(twists)
    worker.join(5.0)
    assert not worker.is_alive() and stats.policy_steps == steps and sent == 5000
    summary = stats.summary(node)
    assert json.dumps(summary, allow_nan=False) and summary["faults"] == {} and summary["status"] == "ok"
    assert set(summary) >= {"ticks", "missed_deadlines", "compute_ms", "late_ms", "rejected", "resynced",
                            "counts", "belief", "estimate", "committed_stamp"}
    kinds = {kind.split()[0] for kind in summary["rejected"]}
    assert kinds >= {"nan", "arena", "future", "order"}, summary["rejected"]
    assert summary["counts"] == [steps, 0]  # every step: robot 0 within R, robot 1 never
    np.testing.assert_array_equal(node.pose[:, :2], [(0.1, 0.0), (2.0, 0.0), (0.0, 0.0)])
    commands = np.array([(t.linear.x, t.linear.y, t.angular.z) for t in got])
    assert len(commands) and np.isfinite(commands).all()
    assert np.hypot(commands[:, 0], commands[:, 1]).max() <= serve.ServeConfig().max_wheel_speed


@pytest.mark.slow
def test_the_node_serves_through_oversized_and_wrong_type_pose_arrays_over_loopback_dds(tiny_export):
    """A PoseArray node (domain 97) beside honest arrays stamped with the system clock: 1,000 hostile
    arrays of the wrong length (0 to 2,000 poses) or of the right length with non-finite, float32-overflowing
    or far-off rows or a 2e9 s stamp, and 500 Twists published on the same topic by another participant
    (a wrong type, which DDS does not match); 100 policy steps at 20 Hz in real time, bounded by a 120 s
    join. The node serves throughout and answers the honest poses."""
    import cyclonedds.domain

    from mjx_isli.deploy import ros_msgs as m

    node = serve.ProberNode(NumpyPolicy.load(tiny_export), 2, serve.ServeConfig(rate_hz=20.0),
                            log=lambda line: None)
    dp = dds.participant(97, dds.LOOPBACK)
    arrays = dds.writer(dp, "/swarm", m.PoseArray)
    wrong = dds.writer(cyclonedds.domain.DomainParticipant(97), "/swarm", m.Twist)
    honest = [(0.1, 0.0), (2.0, 0.0), (0.0, 0.0)]

    def pose_array(stamp, rows):
        ns = int(stamp * 1e9)
        poses = [m.Pose(position=m.Point(x=x, y=y)) for x, y in rows]
        return m.PoseArray(header=m.Header(stamp=m.Time(sec=ns // 10**9, nanosec=ns % 10**9)), poses=poses)

    rng = np.random.default_rng(1)
    stats, steps = dds.ServeStats(), 100
    worker = threading.Thread(target=dds.serve, args=(node, dp, dds.Topics(pose_array="/swarm"), stats, 1.0,
                                                      steps), daemon=True)
    worker.start()
    sent, twists, give_up = 0, 0, time.monotonic() + 120.0
    while worker.is_alive() and time.monotonic() < give_up:
        arrays.write(pose_array(time.time(), honest))
        for _ in range(5 if sent < 1000 else 0):
            kind, t = sent % 5, time.time()
            if kind == 0:  # the wrong length, up to 2,000 poses
                rows = rng.uniform(-2.0, 2.0, (int(rng.choice([0, 1, 2, 4, 64, 2000])), 2))
            else:  # the right length, one row (or the stamp) hostile
                rows, bad = [list(r) for r in honest], int(rng.integers(3))
                rows[bad][0] = [math.nan, 3.5e38, 1e6, rows[bad][0]][kind - 1]
                t = 2e9 if kind == 4 else t
            arrays.write(pose_array(t, rows))
            sent += 1
        for _ in range(2 if twists < 500 else 0):
            wrong.write(m.Twist(linear=m.Vector3(x=1.0)))
            twists += 1
        time.sleep(0.01)
    worker.join(5.0)
    assert not worker.is_alive() and stats.policy_steps == steps and (sent, twists) == (1000, 500)
    summary = stats.summary(node)
    assert json.dumps(summary, allow_nan=False) and summary["faults"] == {} and summary["status"] == "ok"
    kinds = {kind.split()[0] for kind in summary["rejected"]}
    assert kinds >= {"array", "nan", "arena", "future"}, summary["rejected"]
    assert summary["counts"] == [steps, 0]
    np.testing.assert_array_equal(node.pose[:, :2], honest)


def test_the_node_publishes_the_leader_heads_posterior_over_loopback_dds(leader_export):
    """An export with a leader head adds its posterior on ESTIMATE_TOPIC (domain 92): 10 policy steps at
    20 Hz with the clock 4 times faster, bounded by a 60 s join."""
    from mjx_isli.deploy import ros_msgs as m

    node = serve.ProberNode(NumpyPolicy.load(leader_export), 2, serve.ServeConfig(rate_hz=20.0),
                            log=lambda line: None)
    dp = dds.participant(92, dds.LOOPBACK)
    writer = dds.writer(dp, "/swarm", m.PoseArray)
    estimates = dds.reader(dp, dds.ESTIMATE_TOPIC, m.Float32MultiArray)
    stats = dds.ServeStats()
    topics = dds.Topics(pose_array="/swarm")
    worker = threading.Thread(target=dds.serve, args=(node, dp, topics, stats, 4.0, 10), daemon=True)
    worker.start()
    got, k = [], 0
    give_up = time.monotonic() + 60.0
    while worker.is_alive() and time.monotonic() < give_up:
        poses = [m.Pose(position=m.Point(x=x, y=0.0)) for x in (0.1 + 0.01 * k, 2.0, 0.0)]
        writer.write(m.PoseArray(header=m.Header(stamp=m.stamp(0.05 * k)), poses=poses))
        k += 1
        time.sleep(0.0125)
        got += dds.take(estimates)
    worker.join(5.0)
    got += dds.take(estimates)
    assert not worker.is_alive() and stats.policy_steps == 10
    assert got and all(len(e.data) == 2 and abs(sum(e.data) - 1) < 1e-5 for e in got)
    assert got[-1].layout.dim[0].label == "robot"
    np.testing.assert_allclose(got[-1].data, stats.last.estimate, rtol=1e-6)


def test_the_served_probers_device_record_needs_no_jax():
    """``provenance.cpu_device``, the device record of ``isli serve --stats-out`` and
    scripts/experiments/bench_serve.py: this CPU by name, in creation_record's form, from a process where JAX
    cannot be imported."""
    code = ("import sys, json; sys.modules['jax'] = None; "
            "from mjx_isli.records.provenance import cpu_device; print(json.dumps(cpu_device()))")
    out = subprocess.run([sys.executable, "-c", code], check=True, timeout=60, capture_output=True, text=True)
    device = json.loads(out.stdout)
    assert device["platform"] == "cpu" and device["device_kind"] and device["cores"] >= 1
    assert device["device_count"] == 1 and device["machine"] == platform.machine()
