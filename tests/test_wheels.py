"""The wheels robot (mjx_isli/physics/wheels.py): TurboPi-like robots driven through wheel-floor contact.

Validation of the model against the physics it claims: commanded moves tracked, traction limits of the
mecanum geometry that scale with grip, stopping through contact forces, mass through load and inertia,
the ideal limit equal to the planar velocity model, MJX against converged MuJoCo C, and mj_setConst's
derived constants. Most tests share one compiled batched step (``rig``): B = 4 envs of N = 2 swarm
robots + the prober, 1 m apart, each env with its own parameters.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_isli.config import WheelsConfig, default_config
from mjx_isli.physics import mecanum, scene
from mjx_isli.physics.planar import MjxBackend
from mjx_isli.physics.wheels import WheelsBackend, bumper_forces, segment_closest_points

N, K, B = 2, 3, 4  # swarm size, robots per env, envs per batch
G = scene.GRAVITY
SPEEDS = {"swarm.max_speed": 0.4, "prober.max_speed": 0.4}  # room above the 0.3 m/s commands
HELD = {"mjx.wheels.windup_margin": 1000.0}  # m/s: the rig's tests preset velocity commands and hold them
# (accel 0), which the anti-windup bound would pull back to the robots' speed; off there, tested on its own
# (test_a_blocked_robots_command_stays_within_the_windup_margin)
APART = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])  # (K, 2) m: far from each other and the walls
DT = 0.05  # s, control step


class Rig:
    """A compiled batched wheels step and helpers to start, drive and read B envs."""

    def __init__(self, **overrides):
        self.cfg = default_config(N, **{"mjx.robot": "wheels", **SPEEDS, **HELD, **overrides})
        self.be = WheelsBackend(self.cfg)
        self.step = jax.jit(jax.vmap(self.be.step))

    def params(self, **values):
        """Batched MjxParams; each keyword is a scalar or (B,) per env, for every robot of the env."""
        p = self.be.default_params()
        out = {}
        for name in ("floor_friction", "roller_friction", "mass", "motor_gain", "stall_torque", "deadband",
                     "static_friction"):
            leaf = getattr(p, name)
            value = values.get(name, leaf.reshape(-1)[0])
            per_env = jnp.broadcast_to(jnp.asarray(value, jnp.float32), (B,))
            out[name] = jnp.broadcast_to(per_env.reshape((B,) + (1,) * leaf.ndim), (B,) + leaf.shape)
        return p.replace(**out)

    def start(self, velocity_command=None, positions=APART):
        """B envs at rest at ``positions`` (K, 2), optionally already commanding (B, K, 2) m/s."""
        one = self.be.init(jnp.asarray(positions, jnp.float32), self.be.default_params(), None)
        state = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), one)
        if velocity_command is not None:
            state = state.replace(velocity_command=jnp.asarray(velocity_command, jnp.float32))
        return state

    def run(self, state, params, steps, accel=None):
        """The states after 0..steps control steps; ``accel`` (B, K, 2) m/s^2, held (default 0)."""
        a = jnp.zeros((B, K, 2), jnp.float32) if accel is None else jnp.asarray(accel, jnp.float32)
        out = [state]
        for _ in range(steps):
            state = self.step(state, a, params)
            out.append(state)
        return out

    def velocities(self, states) -> np.ndarray:
        """(T, B, K, 2) m/s."""
        return np.stack([np.asarray(s.robots.qvel[..., self.be.index.dof_xy]) for s in states])

    def positions(self, states) -> np.ndarray:
        """(T, B, K, 2) m."""
        return np.stack([np.asarray(s.robots.qpos[..., self.be.index.qpos_xy]) for s in states])

    def yaw(self, states) -> np.ndarray:
        """(T, B, K) rad."""
        return np.stack([np.asarray(s.robots.qpos[..., self.be.index.qpos_yaw]) for s in states])


@pytest.fixture(scope="module")
def rig():
    return Rig()


def every_robot(commands):
    """(B, 2) -> (B, K, 2): every robot of env b gets command b."""
    return np.repeat(np.asarray(commands, np.float64)[:, None], K, axis=1)


# -- pure functions and the model's constants: no compile ---------------------------------------------

@pytest.mark.slow
def test_robot_world_collides_wheels_with_the_floor_only():
    """Contacts of a robot world: 4 wheel-floor pairs (2 contacts each, at one point: friction [roller,
    grip]) and the wall guard against the 4 walls; the bumper touches nothing (robots meet through
    bumper_forces)."""
    cfg = default_config(N, **{"mjx.robot": "wheels"})
    model = scene.build_robot_world(cfg)
    idx = scene.world_index(model)
    np.testing.assert_allclose(model.pair_friction[idx.floor_pairs, :2],
                               [[cfg.mjx.wheels.roller_friction, cfg.mjx.floor_friction]] * 4)
    mx = mjx.put_model(model)
    geoms = np.asarray(jax.jit(mjx.forward)(mx, mjx.make_data(mx))._impl.contact.geom)
    names = {tuple(sorted(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in pair))
             for pair in geoms}
    assert len(geoms) == 8 + 4
    capsules = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"robot_roller_{w}")
                for w in mecanum.WHEELS]
    np.testing.assert_allclose(model.geom_size[capsules, 1], cfg.mjx.wheels.contact_half_length, rtol=1e-6)
    assert {n for pair in names for n in pair} == {"floor", "robot_roller_fl", "robot_roller_fr",
                                                   "robot_roller_rl", "robot_roller_rr", "robot_wall_guard",
                                                   "wall_px", "wall_nx", "wall_py", "wall_ny"}
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.nv == 3 + 4 * 2  # chassis x, y, yaw; per wheel a lift slider and a hinge


def test_inverse_weights_match_mj_setconst():
    """MuJoCo issue 1607: the constants mj_setConst derives from the mass, recomputed for any mass."""
    cfg = default_config(N, **{"mjx.robot": "wheels"})
    be = WheelsBackend(cfg)
    for mass in (0.7, 1.2):
        reference = scene.build_robot_world(cfg.with_overrides({"mjx.robot_mass": mass}))
        params = be.default_params().replace(mass=jnp.full((K,), mass, jnp.float32))
        body, dof = be.inverse_weights(be.chassis_scale(params)[0])
        np.testing.assert_allclose(body, reference.body_invweight0, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(dof, reference.dof_invweight0, rtol=1e-5)
        models = be.robot_models(params)
        np.testing.assert_allclose(models.body_mass[0], reference.body_mass, rtol=1e-6)
        np.testing.assert_allclose(models.dof_armature[0], reference.dof_armature, rtol=1e-6)


def test_params_reach_each_robot_world():
    cfg = default_config(N, **{"mjx.robot": "wheels"})
    be = WheelsBackend(cfg)
    p = be.default_params().replace(floor_friction=jnp.float32(0.3), roller_friction=jnp.float32(0.01),
                                    motor_gain=jnp.asarray([1.0, 0.5, 1.0]),
                                    stall_torque=jnp.asarray([0.1, 0.1, 0.2]))
    models, idx = be.robot_models(p), be.index
    np.testing.assert_allclose(models.pair_friction[:, idx.floor_pairs, :2], [[[0.01, 0.3]] * 4] * K,
                               rtol=1e-6)
    np.testing.assert_allclose(models.actuator_forcerange[:, 0, 1], [0.1, 0.05, 0.2], rtol=1e-6)
    kv = np.asarray(models.actuator_gainprm[:, 0, 0])
    np.testing.assert_allclose(kv, np.array([0.1, 0.1, 0.2]) / be.no_load_speed, rtol=1e-6)
    np.testing.assert_allclose(models.actuator_biasprm[:, 0, 2], -kv, rtol=1e-6)


def test_duties_below_the_deadband_drive_nothing():
    """As the reference robot's motors (reference.controls): |duty| below the deadband gives no setpoint,
    at and above it the gain times the duty's share of the no-load speed."""
    be = WheelsBackend(default_config(N, **{"mjx.robot": "wheels"}))
    duty = jnp.asarray([[4.0, -5.0, 9.0, -30.0]] * K)
    p = be.default_params().replace(motor_gain=jnp.asarray([1.0, 0.5, 1.0]))
    expected = np.asarray(p.motor_gain)[:, None] * np.asarray(duty) / 100 * be.no_load_speed
    np.testing.assert_allclose(be.duty_setpoints(duty, p), expected, rtol=1e-6)  # deadband 0: all drive
    live = np.asarray(be.duty_setpoints(duty, p.replace(deadband=jnp.float32(5.0))))
    assert np.all(live[:, 0] == 0) and np.all(live[:, 1:] != 0)  # 4 is off, -5 (the deadband) drives
    assert np.all(np.asarray(be.duty_setpoints(duty, p.replace(deadband=jnp.float32(31.0)))) == 0)


def test_gearbox_stiction_is_coulomb_friction_against_the_wheels_turn():
    from mjx_isli.physics.wheels import STICTION_SLIP, stiction_torque

    w = jnp.asarray([-10.0, -STICTION_SLIP, 0.0, 1.5, 10.0])
    t = np.asarray(stiction_torque(w, jnp.float32(0.002)))
    assert np.all(np.sign(t) == -np.sign(np.asarray(w)))  # against the turn, none at rest
    np.testing.assert_allclose(t[[0, 4]], [0.002, -0.002], rtol=2e-3)  # the full friction when turning
    np.testing.assert_allclose(t[1], 0.002 / np.sqrt(2), rtol=1e-6)  # regularised below the slip speed
    assert np.all(np.asarray(stiction_torque(w, jnp.float32(0.0))) == 0)
    with pytest.raises(ValueError, match="mjx.wheels.static_friction"):
        default_config(N, **{"mjx.robot": "wheels", "mjx.wheels.static_friction": 0.02})


def test_segment_closest_points_hand_cases():
    p, q = segment_closest_points(jnp.array([0.0, 0.0]), jnp.array([1.0, 0.0]),
                                  jnp.array([0.5, 1.0]), jnp.array([0.0, 1.0]))  # a T: closest at (0.5, 0)
    np.testing.assert_allclose(p, [0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(q, [0.5, 1.0], atol=1e-7)
    p, q = segment_closest_points(jnp.array([0.0, 0.0]), jnp.array([1.0, 0.0]),
                                  jnp.array([2.0, 1.0]), jnp.array([1.0, 0.0]))  # parallel, apart in x
    np.testing.assert_allclose(p, [1.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(q, [2.0, 1.0], atol=1e-7)


def test_bumper_forces_are_equal_opposite_and_spring_like():
    pos = jnp.array([[0.0, 0.0], [0.13, 0.0], [2.0, 2.0]])  # 1 cm of overlap between the first two
    zero = jnp.zeros(3)
    args = (0.025, 0.07, 0.5, 0.03)
    force, torque = bumper_forces(pos, zero, jnp.zeros((3, 2)), zero, jnp.full(3, 0.9), *args)
    m_red = 0.45
    expected = m_red / 0.03**2 * (2 * 0.07 - (0.13 - 0.05))  # end-to-end along x: the segments' tips meet
    np.testing.assert_allclose(force[1], [expected, 0.0], rtol=1e-5)
    np.testing.assert_allclose(force[0], -force[1], rtol=1e-6)
    np.testing.assert_allclose(force[2], 0.0)
    np.testing.assert_allclose(torque, 0.0, atol=1e-6)  # central: no lever
    # approaching adds damping; an off-centre, sliding contact adds friction and a torque on each
    vel = jnp.array([[0.2, 0.1], [0.0, 0.0], [0.0, 0.0]])
    pos_off = pos.at[1, 1].set(0.05)
    force2, torque2 = bumper_forces(pos_off, zero, vel, zero, jnp.full(3, 0.9), *args)
    np.testing.assert_allclose(force2.sum(0), 0.0, atol=1e-5)  # momentum is conserved
    assert abs(torque2[0]) > 1e-4 and abs(torque2[1]) > 1e-4
    assert force2[1, 0] > expected * 0.5  # pushed away along +x


# -- the compiled rig ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_moves_track_the_command_in_the_no_slip_regime(rig):
    """Forward, strafe, diagonal and a mixed move at the nominal grip hold the commanded velocity after
    2 s: within 4% forward and sideways (servo droop, roller drag), 9% on the diagonal, where two
    wheels stand still and their rollers drag along at full speed; direction within 2 degrees, 3 on the
    diagonal (where the drag steers: one of its robots drifted 2.46 degrees on an AVX-512 CPU, under 2
    on the CPU that first set the bound, the others under 0.8 on both)."""
    s = 0.3 / np.sqrt(2)
    commands = np.array([[0.3, 0.0], [0.0, 0.3], [s, s], [-0.2, -0.1]])
    states = rig.run(rig.start(every_robot(commands)), rig.params(), 40)
    v = rig.velocities(states)[-1]  # (B, K, 2)
    ratio = np.linalg.norm(v, axis=-1) / np.linalg.norm(commands, axis=-1)[:, None]
    assert np.all(ratio[[0, 1, 3]] > 0.96) and np.all(ratio[[0, 1, 3]] < 1.0), ratio
    assert np.all(ratio[2] > 0.91) and np.all(ratio[2] < 1.0), ratio
    heading = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(commands[:, 1], commands[:, 0])[:, None]
    assert np.abs(np.degrees(heading[[0, 1, 3]])).max() < 2.0, np.degrees(heading)
    assert np.abs(np.degrees(heading[2])).max() < 3.0, np.degrees(heading)
    assert np.abs(rig.yaw(states)).max() < 0.01  # the yaw hold keeps the chassis square


@pytest.mark.slow
def test_traction_limits_follow_the_mecanum_geometry_and_scale_with_grip(rig):
    """Full command from rest on a slick floor spins the wheels: the robot accelerates at the traction
    limit. Ideal mecanum wheels give 0.707 mu g along the body axes and 0.5 mu g on the diagonal (only two
    wheels push), a ratio of 1 : 1 : 0.71; the rollers' drag takes a little from each (here 0.005)."""
    grip = np.array([0.1, 0.1, 0.1, 0.2])
    d = 0.4 / np.sqrt(2)
    commands = np.array([[0.4, 0.0], [0.0, 0.4], [d, d], [0.4, 0.0]])
    params = rig.params(floor_friction=grip, roller_friction=0.005)
    v = rig.velocities(rig.run(rig.start(every_robot(commands)), params, 3))
    accel = np.linalg.norm(v[3] - v[1], axis=-1)[:, 0] / (2 * DT) / (grip * G)  # in units of mu g
    forward, strafe, diagonal, forward_grip2 = accel
    assert 0.64 < forward < 0.71 and abs(strafe / forward - 1) < 0.01, accel
    assert 0.64 < diagonal / forward < 0.74, accel
    assert abs(forward_grip2 / forward - 1) < 0.03, accel  # the limit scales with the grip


@pytest.mark.slow
def test_stopping_goes_through_contact_forces_and_grows_with_slickness(rig):
    """From 0.3 m/s, a zero command brakes the wheels: on slick floors the robot slides v^2 / (2 a) with
    a the traction limit (about 0.69 mu g), and the peak deceleration grows with the grip. What brakes it
    is the friction the floor contacts carry (efc_force), on the edge of their elliptic cones while the
    wheels slide. A sliding soft contact creeps open (MuJoCo's convex contact model, the same in C): for
    one physics step in about eight the wheels leave the floor, so a snapshot may find no load."""
    grip = np.array([0.05, 0.1, 0.3, 0.8])
    params = rig.params(floor_friction=grip)
    cruise = rig.run(rig.start(every_robot(np.tile([0.3, 0.0], (B, 1)))), params, 30)
    braking = rig.run(cruise[-1].replace(velocity_command=jnp.zeros((B, K, 2))), params, 30)
    x, v = rig.positions(braking)[..., 0, 0], rig.velocities(braking)[..., 0, 0]  # robot 0, along x
    distance = x[-1] - x[0]
    assert np.all(np.diff(distance) < 0), distance  # more grip, shorter stop
    ideal = v[0] ** 2 / (2 * 0.69 * grip * G)
    np.testing.assert_allclose(distance[:2], ideal[:2], rtol=0.1)  # slick floors: the traction limit
    peak = (-np.diff(v, axis=0) / DT).max(axis=0)
    assert np.all(np.diff(peak) > 0), peak
    loaded = 0
    for state in braking[1:10]:  # the slickest floor: env 0, robot 0
        data = jax.tree.map(lambda a: np.asarray(a[0, 0]), state.robots)
        force, normal, tangent_ratio = floor_contact_forces(data)
        if normal == 0:
            continue
        loaded += 1
        accel = data.qacc[rig.be.index.dof_xy[0]]
        np.testing.assert_allclose(force[0] / rig.cfg.mjx.robot_mass, accel, rtol=0.05)
        assert force[0] < 0 and 0.95 < tangent_ratio.min() and tangent_ratio.max() < 1.01, tangent_ratio
    assert loaded >= 5


def floor_contact_forces(data):
    """(world-frame net friction force (2,), total normal force, per contact ||(f1/mu1, f2/mu2)|| / f_n)
    of the floor contacts of one robot world's Data (NumPy leaves), from efc_force."""
    contact = data._impl.contact
    floor = contact.geom[:, 0] == 0
    net, normal, ratios = np.zeros(3), 0.0, []
    for c in np.nonzero(floor & (contact.dist < 0))[0]:
        f = data._impl.efc_force[contact.efc_address[c]:contact.efc_address[c] + 3]
        frame = contact.frame[c]
        net += frame.T @ f
        normal += f[0]
        mu1, mu2 = contact.friction[c, :2]
        ratios.append(np.hypot(f[1] / mu1, f[2] / mu2) / max(f[0], 1e-9))
    return net[:2], normal, np.asarray(ratios)


@pytest.mark.slow
def test_a_heavier_robot_accelerates_slower(rig):
    """The same full command from rest: acceleration falls with the mass (motor torque over a larger
    mass and a larger load on nothing that helps: the motors, not the grip, limit it at mu 0.8)."""
    params = rig.params(mass=np.array([0.7, 0.9, 1.2, 1.5]))
    v = rig.velocities(rig.run(rig.start(every_robot(np.tile([0.4, 0.0], (B, 1)))), params, 2))
    accel = (v[2] - v[0])[:, 0, 0] / (2 * DT)
    assert np.all(np.diff(accel) < 0), accel


@pytest.mark.slow
def test_an_off_centre_hit_turns_robots_and_the_yaw_hold_recovers(rig):
    """Two robots driven into each other off-centre: the bumpers stop them short of overlapping by more
    than a centimetre, the hit turns both, and once they back away from each other the heading
    controller brings them back square (pressed together, bumper friction holds them turned)."""
    positions = np.array([[-0.3, 0.0], [0.3, 0.08], [2.0, 1.5]])
    command = np.zeros((B, K, 2))
    command[:, 0, 0], command[:, 1, 0] = 0.2, -0.2
    states = rig.run(rig.start(command, positions), rig.params(), 30)
    pos, yaw = rig.positions(states)[:, 0], rig.yaw(states)[:, 0]  # env 0
    gap = np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1)
    assert gap.min() > 2 * 0.07 - 0.01  # stadium bumpers: at least 0.14 m between centres side by side
    assert np.abs(yaw[:, :2]).max() > 0.01  # the hit turned them
    recover = rig.run(states[-1].replace(velocity_command=-0.5 * jnp.asarray(command, jnp.float32)),
                      rig.params(), 40)
    assert np.abs(rig.yaw(recover)[-1, 0, :2]).max() < 0.03


@pytest.mark.slow
def test_ideal_wheels_follow_the_planar_velocity_model():
    """With rollers that hardly drag, stiff servos and continuous duties, the wheel model moves as the
    planar model's velocity servo does: within 1 cm over 2 s of accelerating and braking."""
    wheels = Rig(**{"mjx.wheels.roller_friction": 0.001, "mjx.wheels.stall_torque": 0.3,
                    "mjx.wheels.motor_lag": 0.005, "mjx.wheels.integer_duties": False})
    planar_cfg = default_config(N, **{**SPEEDS, "mjx.actuation": "velocity"})
    planar = MjxBackend(planar_cfg)
    p_params = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), planar.default_params())
    p_state = jax.vmap(planar.init, in_axes=(None, 0, None))(jnp.asarray(APART, jnp.float32), p_params,
                                                              None)
    p_step = jax.jit(jax.vmap(planar.step))
    accel = np.zeros((B, K, 2))
    accel[:, 0], accel[:, 1], accel[:, 2] = [0.15, 0.1], [0.1, -0.15], [-0.12, 0.05]
    w_state, w_params = wheels.start(), wheels.params()
    worst = 0.0
    for k in range(40):
        a = jnp.asarray(accel if k < 20 else -accel, jnp.float32)
        w_state = wheels.step(w_state, a, w_params)
        p_state = p_step(p_state, a, p_params)
        w_pos, p_pos = jax.vmap(wheels.be.positions)(w_state), jax.vmap(planar.positions)(p_state)
        diff = np.asarray(w_pos) - np.asarray(p_pos)
        worst = max(worst, float(np.abs(diff).max()))
    assert worst < 0.01, worst


@pytest.mark.slow
def test_mjx_agrees_with_converged_mujoco_c():
    """One robot world for 2 s (200 physics steps) of random command changes, driven into a wall: MJX
    at the configured solver settings (8 Newton iterations; first set at 4) against MuJoCo C at 100: within
    2 mm, 10 mrad and 0.2 rad/s (measured 5.7 mrad and 0.16 rad/s, a peak at a wall contact). MuJoCo C
    itself at 4 iterations is 22 mm, 105 mrad and 1.05 rad/s off here (docs/MECANUM.md): the C
    reference is the converged one."""
    cfg = default_config(N, **{"mjx.robot": "wheels"})
    model = scene.build_robot_world(cfg)
    converged = scene.build_robot_world(cfg.with_overrides(
        {"mjx.wheels.solver_iterations": 100, "mjx.wheels.ls_iterations": 50}))
    idx, load = scene.world_index(model), scene.chassis_load(cfg.mjx.robot_mass)
    rng = np.random.default_rng(1)
    steps, hold = 200, 5
    u = np.clip(np.cumsum(rng.uniform(-0.025, 0.025, (steps // hold, 3)), axis=0), -0.3, 0.3)
    u[:, 0] += 0.15
    u[:, 2] *= 3
    u[:8] = [0.3, 0.0, 0.5]  # into the +x wall, turning
    rims = np.asarray(mecanum.rim_speeds(u[:, 0], u[:, 1], u[:, 2])) / mecanum.WHEEL_RADIUS

    def start(m):
        d = mujoco.MjData(m)
        d.qpos[idx.qpos_xy[0]] = 2.1
        d.qfrc_applied[idx.lift_dofs] = -load
        return d

    ref, d = [], start(converged)
    for k in range(steps):
        d.ctrl[:] = rims[k // hold]
        mujoco.mj_step(converged, d)
        ref.append(np.r_[d.qpos[idx.qpos_xy], d.qpos[idx.qpos_yaw], d.qvel[idx.dof_yaw]])
    ref = np.array(ref)
    assert ref[:, 0].max() > cfg.arena.width / 2 - 0.1  # it reached the wall
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, start(model))
    step = jax.jit(lambda d, c: mjx.step(mx, d.replace(ctrl=c)))
    out = []
    for k in range(steps):
        dx = step(dx, jnp.asarray(rims[k // hold], jnp.float32))
        out.append(np.r_[np.asarray(dx.qpos)[idx.qpos_xy], float(dx.qpos[idx.qpos_yaw]),
                         float(dx.qvel[idx.dof_yaw])])
    out = np.array(out)
    assert np.abs(out[:, :2] - ref[:, :2]).max() < 2e-3  # m
    assert np.abs(out[:, 2] - ref[:, 2]).max() < 1e-2  # rad
    assert np.abs(out[:, 3] - ref[:, 3]).max() < 0.2  # rad/s, the yaw rate: peaks where the wall hits


# -- the corrections checked against the reference robot's behaviour (docs/MECANUM.md) -------------------

def test_turns_reach_the_commanded_rate():
    """Turning in place at 0.5, 1 and 2 rad/s (continuous duties, open loop), the model's robot world in
    MuJoCo C, converged (100 iterations: MJX at its configured ones follows it, the test below; C's own
    Newton at 8 is not converged and turns erratically): the yaw rate after 2 s is within 2% of the
    command (measured 0.992, 0.995, 0.996; the rest is servo droop and roller drag). The first model's
    6 mm contact capsules, whose two contacts 12 mm apart scrub across their grip, held the slowest turn
    to 0.78 of it: the band fails them."""

    def turn_fraction(cfg, omega):
        model = scene.build_robot_world(cfg)
        idx, data = scene.world_index(model), mujoco.MjData(model)
        data.qfrc_applied[idx.lift_dofs] = -scene.chassis_load(cfg.mjx.robot_mass)
        duty = mecanum.duties(mecanum.rim_speeds(0.0, 0.0, omega), cfg.mjx.max_wheel_speed, integer=False)
        data.ctrl[:] = duty / mecanum.DUTY_LIMIT * scene.no_load_speed(cfg)
        rates = []
        for _ in range(round(2.0 / model.opt.timestep)):
            mujoco.mj_step(model, data)
            rates.append(data.qvel[idx.dof_yaw])
        return np.mean(rates[-10:]) / omega

    cfg = default_config(N, **{"mjx.robot": "wheels", "mjx.wheels.solver_iterations": 100,
                               "mjx.wheels.ls_iterations": 50})
    for omega in (0.5, 1.0, 2.0):
        assert 0.98 < turn_fraction(cfg, omega) <= 1.0, omega
    assert turn_fraction(cfg.with_overrides({"mjx.wheels.contact_half_length": 0.006}), 0.5) < 0.9


@pytest.mark.slow
def test_a_blocked_robots_command_stays_within_the_windup_margin():
    """Robot 0 accelerates into the +x wall and stops there; robot 1 accelerates freely on the diagonal at
    the swarm's 0.5 m/s^2 clip. The blocked robot's velocity command never runs more than
    mjx.wheels.windup_margin ahead of its speed and ends at the margin, where the plain integral would
    reach the 0.4 m/s clip; the free robot's command is the plain integral (the bound is not met)."""
    margin = WheelsConfig().windup_margin
    rig = Rig(**{"mjx.wheels.windup_margin": margin})
    positions = np.array([[2.15, 0.0], [-1.5, -1.5], [0.0, 1.0]])  # robot 0: 0.19 m from its wall contact
    accel = np.zeros((B, K, 2))
    accel[:, 0] = [0.5, 0.0]
    accel[:, 1] = [0.5 / np.sqrt(2), 0.5 / np.sqrt(2)]
    states = rig.run(rig.start(positions=positions), rig.params(), 40, accel)
    cmd = np.stack([np.asarray(s.velocity_command) for s in states])[:, 0]  # (T, K, 2), env 0
    speed = np.linalg.norm(rig.velocities(states)[:, 0], axis=-1)  # (T, K)
    ahead = np.linalg.norm(cmd[1:, 0], axis=-1) - speed[:-1, 0]  # each command against the speed it saw
    assert ahead.max() <= margin + 1e-5, ahead.max()
    assert speed[-1, 0] < 0.01 and abs(np.linalg.norm(cmd[-1, 0]) - margin) < 0.01  # at the wall
    plain = np.minimum(0.5 * DT * np.arange(41), SPEEDS["prober.max_speed"])
    np.testing.assert_allclose(np.linalg.norm(cmd[:, 1], axis=-1), plain, atol=1e-5)


def c_twin(cfg, positions: np.ndarray, accel_of, steps: int) -> np.ndarray:
    """The wheels backend's step in MuJoCo C: K robot worlds of ``scene.build_robot_world(cfg)`` at
    ``positions`` (K, 2), the same command chain (mecanum.windup_bounded_command, command_chain) and the
    bumpers' forces between them at the start of every physics step; ``accel_of(v_cmd)`` (K, 2) m/s^2.
    (steps, K, 3): x, y (m), yaw (rad) after each control step."""
    be = WheelsBackend(cfg)
    model, idx, w = be.mj_model, be.index, cfg.mjx.wheels
    load = scene.chassis_load(cfg.mjx.robot_mass)
    worlds = []
    for p in positions:
        d = mujoco.MjData(model)
        d.qpos[idx.lift_qpos], d.qpos[idx.qpos_xy] = be._rest_qpos, p
        d.qfrc_applied[idx.lift_dofs] = -load
        worlds.append(d)
    bumpers = jax.jit(lambda *a: bumper_forces(*a, idx.bumper_half_length, idx.bumper_radius,
                                               cfg.mjx.bumper_friction, w.bumper_time_constant))
    mass = np.full(len(positions), cfg.mjx.robot_mass, np.float32)
    v_cmd, out = np.zeros((len(positions), 2)), []
    for _ in range(steps):
        vel = np.array([d.qvel[idx.dof_xy] for d in worlds])
        v_cmd = mecanum.windup_bounded_command(v_cmd, accel_of(v_cmd), cfg.episode.ctrl_dt, vel,
                                               np.asarray(be._max_speed), w.windup_margin)
        for d, v in zip(worlds, v_cmd, strict=True):
            duty = mecanum.command_chain(v[0], v[1], d.qpos[idx.qpos_yaw], w.heading_gain, w.max_turn_rate,
                                         cfg.mjx.max_wheel_speed, w.integer_duties)
            d.ctrl[:] = duty / mecanum.DUTY_LIMIT * be.no_load_speed
        for _ in range(be.n_substeps):
            qpos, qvel = np.array([d.qpos for d in worlds]), np.array([d.qvel for d in worlds])
            state = (qpos[:, idx.qpos_xy], qpos[:, idx.qpos_yaw], qvel[:, idx.dof_xy], qvel[:, idx.dof_yaw])
            force, torque = (np.asarray(x) for x in bumpers(*(s.astype(np.float32) for s in state), mass))
            for d, f, t in zip(worlds, force, torque, strict=True):
                d.xfrc_applied[idx.chassis, :2], d.xfrc_applied[idx.chassis, 5] = f, t
                mujoco.mj_step(model, d)
        out.append([np.r_[d.qpos[idx.qpos_xy], d.qpos[idx.qpos_yaw]] for d in worlds])
    return np.array(out)


@pytest.mark.slow
def test_robot_robot_contact_converges_at_the_configured_iterations():
    """Two robots driven into each other off-centre for 2 s (the task's command law, anti-windup on;
    continuous duties, so that float32 and float64 truncate no duty differently): MJX at the configured
    Newton iterations (8 / 8) against the same model in MuJoCo C converged (100 / 50), its bumper
    coupling included (``c_twin``): within 0.1 mm and 0.5 mrad (measured 0.004 mm, 0.003 mrad). At 4 / 4,
    the first setting, it is 0.97 mm and 6.1 mrad off (docs/MECANUM.md)."""
    overrides = {"mjx.wheels.integer_duties": False}
    cfg = default_config(N, **{"mjx.robot": "wheels", **SPEEDS, **overrides})
    converged = cfg.with_overrides({"mjx.wheels.solver_iterations": 100, "mjx.wheels.ls_iterations": 50})
    start = np.array([[-0.3, 0.0], [0.3, 0.08], [2.0, 1.5]])
    target = np.array([[0.2, 0.0], [-0.2, 0.0], [0.0, 0.0]])

    def accel_of(v_cmd):
        a = (target - v_cmd) / DT
        return a * np.minimum(1.0, 0.5 / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12))

    reference = c_twin(converged, start, accel_of, 40)
    assert np.linalg.norm(reference[:, 1, :2] - reference[:, 0, :2], axis=-1).min() < 0.2  # they met
    assert np.abs(reference[:, :2, 2]).max() > 0.02  # and turned
    be = WheelsBackend(cfg)
    step = jax.jit(be.step)
    state, params = be.init(jnp.asarray(start, jnp.float32), be.default_params(), None), be.default_params()
    out = []
    for _ in range(40):
        state = step(state, jnp.asarray(accel_of(np.asarray(state.velocity_command)), jnp.float32), params)
        out.append(np.c_[np.asarray(be.positions(state)), np.asarray(be.yaw(state))])
    out = np.array(out)
    assert np.abs(out[..., :2] - reference[..., :2]).max() < 1e-4
    assert np.abs(out[..., 2] - reference[..., 2]).max() < 5e-4


def test_floor_friction_below_twice_the_rollers_drag_is_refused():
    """Below 2 x roller friction the drive stalls (docs/MECANUM.md, "Where mecanum drive stops"): the
    wheels robot refuses such a floor, naming the field; the planar robot, which has no rollers, does not."""
    with pytest.raises(ValueError, match="mjx.floor_friction=0.03 .* >= 2 x mjx.wheels.roller_friction=0.02"):
        default_config(N, **{"mjx.robot": "wheels", "mjx.floor_friction": 0.03})
    default_config(N, **{"mjx.robot": "wheels", "mjx.floor_friction": 0.04})
    default_config(N, **{"mjx.robot": "wheels", "mjx.floor_friction": 0.02,
                         "mjx.wheels.roller_friction": 0.01})
    default_config(N, **{"mjx.floor_friction": 0.02})
    with pytest.raises(ValueError, match="mjx.wheels.contact_half_length"):
        default_config(N, **{"mjx.robot": "wheels", "mjx.wheels.contact_half_length": 0.02})
