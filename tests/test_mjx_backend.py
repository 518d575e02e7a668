"""MJX backend (mjx_isli/physics/planar.py): agreement with MuJoCo C, physical sanity, friction and mass.

Every test reuses one of three compiled functions (module fixtures): the batched force-mode step, the
batched velocity-mode step, and a bare ``mjx.step``. Batches are B = 8 envs of N = 6 robots + prober.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_isli.config import default_config
from mjx_isli.physics import scene
from mjx_isli.physics.planar import MjxBackend, MjxParams, active_contacts

pytestmark = pytest.mark.slow  # every test here steps MJX (tests/fast_tier.py)

N = 6
B = 8
G = scene.GRAVITY


class Env:
    def __init__(self, actuation):
        self.cfg = default_config(N, **{"mjx.actuation": actuation})
        self.be = MjxBackend(self.cfg)
        self.step = jax.jit(jax.vmap(self.be.step))
        self.init = jax.vmap(self.be.init)

    def params(self, friction=None, mass=None, gain=None):
        """Batched params; ``mass`` (B,) sets robot 0's mass, ``friction`` (B,) the floor's."""
        p = self.be.default_params()
        mu = jnp.full((B,), p.floor_friction) if friction is None else jnp.asarray(friction, jnp.float32)
        m = jnp.tile(p.mass, (B, 1))
        if mass is not None:
            m = m.at[:, 0].set(jnp.asarray(mass, jnp.float32))
        g = jnp.tile(p.motor_gain, (B, 1)) if gain is None else jnp.asarray(gain, jnp.float32)
        return MjxParams(floor_friction=mu, mass=m, motor_gain=g,
                         roller_friction=jnp.full((B,), p.roller_friction),
                         stall_torque=jnp.tile(p.stall_torque, (B, 1)),
                         deadband=jnp.full((B,), p.deadband),
                         static_friction=jnp.full((B,), p.static_friction))

    def start(self, positions, params):
        keys = jax.random.split(jax.random.PRNGKey(0), B)
        return self.init(jnp.asarray(positions, jnp.float32), params, keys)

    def rollout(self, data, accel, params, steps):
        """Positions (steps + 1, B, N + 1, 2), final data; ``accel`` (B, N + 1, 2) or f(k) -> that."""
        out = [jax.vmap(self.be.positions)(data)]
        for k in range(steps):
            a = accel(k) if callable(accel) else accel
            data = self.step(data, jnp.asarray(a, jnp.float32), params)
            out.append(jax.vmap(self.be.positions)(data))
        return np.stack([np.asarray(o) for o in out]), data


def spread_positions():
    """(B, N + 1, 2) robots 1 m apart on a grid, far from each other and the walls."""
    grid = np.array([(x, y) for y in (-1.0, 0.0, 1.0) for x in (-1.5, -0.5, 0.5, 1.5)])[: N + 1]
    return np.tile(grid, (B, 1, 1))


@pytest.fixture(scope="module")
def force_env():
    return Env("force")


@pytest.fixture(scope="module")
def velocity_env():
    return Env("velocity")


@pytest.fixture(scope="module")
def mjx_step():
    return jax.jit(mjx.step)


def test_params_rescale_mass_derived_constants(force_env):
    """MuJoCo issue 1607: the quantities mj_setConst derives from mass follow the per-env mass."""
    be = force_env.be
    mass = np.full(N + 1, be.cfg.mjx.robot_mass, np.float32)
    mass[0], mass[3] = 1.2, 0.7
    p = be.default_params().replace(mass=jnp.asarray(mass), floor_friction=jnp.asarray(0.6, jnp.float32))
    mx = be.model_for(p)
    c = scene.build_model(be.cfg.with_overrides({"mjx.floor_friction": 0.6}))
    ratio = mass / be.cfg.mjx.robot_mass
    c.body_mass[be.index.body] = mass
    c.body_inertia[be.index.body] *= ratio[:, None]
    c.dof_frictionloss[be.index.dof_yaw] *= ratio
    mujoco.mj_setConst(c, mujoco.MjData(c))
    for name in ("body_mass", "body_inertia", "body_invweight0", "dof_invweight0", "body_subtreemass",
                 "dof_frictionloss"):
        np.testing.assert_allclose(np.asarray(getattr(mx, name)), getattr(c, name), rtol=1e-4, atol=1e-7,
                                   err_msg=name)


def _c_rollout(model, contact: bool, steps=20, seed=0):
    """MuJoCo C state after ``steps`` physics steps from a staged start, with random drive forces."""
    idx = scene.scene_index(model, N)
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    pos = spread_positions()[0].copy()
    vel = np.zeros_like(pos)
    force = rng.uniform(-1.0, 1.0, (N + 1, 2))
    if contact:
        half_w = model.geom("wall_px").pos[0]
        pos[0], vel[0], force[0] = (0.0, 0.05), (0.2, 0.0), (2.0, 0.0)  # 0 and 1 collide off-centre
        pos[1], vel[1], force[1] = (0.2, 0.0), (-0.2, 0.0), (-2.0, 0.0)
        pos[2], vel[2], force[2] = (half_w - 0.1, -1.0), (0.3, 0.0), (3.0, 0.5)  # 2 into the +x wall
    data.qpos[idx.qpos_xy] = pos
    data.qpos[idx.qpos_yaw] = rng.uniform(-0.3, 0.3, N + 1)
    data.qvel[idx.dof_xy] = vel
    data.ctrl[idx.drive] = force
    data.ctrl[idx.vref] = rng.uniform(-0.5, 0.5, (N + 1, 2))
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data


@pytest.mark.parametrize("contact", [False, True], ids=["free", "contact"])
def test_one_step_matches_mujoco_c(force_env, mjx_step, contact):
    model = force_env.be.mj_model
    data = _c_rollout(model, contact)
    if contact:
        assert (data.contact.dist[: data.ncon] < 0).sum() >= 2  # robot-robot and robot-wall touching
    else:
        assert data.ncon == 0
    d_mjx = mjx_step(force_env.be.model, mjx.put_data(model, data))
    mujoco.mj_step(model, data)
    np.testing.assert_allclose(np.asarray(d_mjx.qpos), data.qpos, atol=1e-4)
    np.testing.assert_allclose(np.asarray(d_mjx.qvel), data.qvel, atol=5e-3)
    np.testing.assert_allclose(np.asarray(d_mjx.act), data.act, atol=1e-5)


def test_random_episodes_stay_physical(force_env):
    """Random params and accelerations, robots crowded into a corner: finite, inside, shallow contacts."""
    env = force_env
    cfg = env.cfg
    rng = np.random.default_rng(1)
    half = np.array([cfg.arena.width / 2, cfg.arena.height / 2])
    corner = np.array([-1.0, -1.0]) * half
    grid = np.array([(x, y) for y in range(3) for x in range(3)])[: N + 1] * 0.22 + 0.12
    pos = corner + grid + rng.uniform(-0.01, 0.01, (B, N + 1, 2))
    params = env.params(friction=rng.uniform(0.5, 1.0, B), mass=rng.uniform(0.7, 1.2, B))
    params = params.replace(mass=jnp.asarray(rng.uniform(0.7, 1.2, (B, N + 1)), jnp.float32))
    data = env.start(pos, params)
    toward_corner = -np.sign(corner) * -1.0  # the corner's direction
    min_dist, touching = np.inf, 0
    for k in range(60):
        a = rng.normal(0.0, 0.3, (B, N + 1, 2)) + (0.3 * toward_corner if k < 30 else 0.0)
        a *= np.minimum(1.0, 0.5 / np.linalg.norm(a, axis=-1, keepdims=True))
        data = env.step(data, jnp.asarray(a, jnp.float32), params)
        q, v = np.asarray(data.qpos), np.asarray(data.qvel)
        assert np.isfinite(q).all() and np.isfinite(v).all()
        p = np.asarray(jax.vmap(env.be.positions)(data))
        assert (np.abs(p) < half - 0.095 + 0.005).all()  # wall guard radius 0.095 m, 5 mm slack
        dist = np.asarray(data._impl.contact.dist)
        min_dist = min(min_dist, dist.min())
        touching = max(touching, int(np.asarray(jax.vmap(active_contacts)(data)).max()))
    assert touching >= 3  # the test saw robot-robot and robot-wall contacts
    assert min_dist > -0.005  # penetration under 5 mm
    # planar joints: roll and pitch do not exist, so the robots are upright by construction
    planar = {mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE}
    assert set(env.be.mj_model.jnt_type.tolist()) == planar


def test_acceleration_follows_command_and_scales_with_inverse_mass(force_env):
    """Force mode: F = m_nom a, so a robot of mass m accelerates at m_nom a / m (within 5 %)."""
    env = force_env
    masses = np.array([0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 0.9, 0.9])
    params = env.params(mass=masses)
    accel = np.zeros((B, N + 1, 2))
    accel[:, 0] = (0.4, -0.2)
    steps = 10
    _, data = env.rollout(env.start(spread_positions(), params), accel, params, steps)
    measured = np.asarray(jax.vmap(env.be.velocities)(data))[:, 0] / (steps * env.cfg.episode.ctrl_dt)
    expected = env.cfg.mjx.robot_mass * accel[:, 0] / masses[:, None]
    np.testing.assert_allclose(measured, expected, rtol=0.05)
    np.testing.assert_allclose(measured[2], accel[2, 0], rtol=1e-3)  # nominal mass: faithful
    assert (np.asarray(jax.vmap(env.be.velocities)(data))[:, 1:] == 0).all()  # others untouched


def test_drive_beyond_friction_spins_wheels(force_env):
    """A command the floor cannot transmit saturates at mu g (traction circle), any direction."""
    env = force_env
    mu = np.array([0.02, 0.04, 0.08, 0.8, 0.02, 0.04, 0.08, 0.8])
    params = env.params(friction=mu)
    direction = np.where(np.arange(B)[:, None] < 4, [1.0, 0.0], [0.6, 0.8])
    accel = np.zeros((B, N + 1, 2))
    accel[:, 0] = 1.0 * direction
    steps = 10
    _, data = env.rollout(env.start(spread_positions(), params), accel, params, steps)
    v = np.asarray(jax.vmap(env.be.velocities)(data))[:, 0]
    measured = np.linalg.norm(v, axis=-1) / (steps * env.cfg.episode.ctrl_dt)
    np.testing.assert_allclose(measured, np.minimum(1.0, mu * G), rtol=0.02)
    np.testing.assert_allclose(v / np.linalg.norm(v, axis=-1, keepdims=True), direction, atol=1e-4)


def test_stopping_distance_depends_on_floor_friction(velocity_env):
    """Velocity mode: a robot pushed to 0.3 m/s with its wheels at rest brakes at min(mu g, F_motor/m)."""
    env = velocity_env
    mu = np.array([0.1, 0.15, 0.2, 0.3, 0.8, 0.1, 0.2, 0.8])
    params = env.params(friction=mu)
    data = env.start(spread_positions(), params)
    v0 = 0.3
    data = data.replace(qvel=data.qvel.at[:, env.be.index.dof_xy[0, 0]].set(v0))
    traj, data = env.rollout(data, np.zeros((B, N + 1, 2)), params, 30)
    assert np.abs(np.asarray(jax.vmap(env.be.velocities)(data))).max() < 1e-3  # stopped
    distance = traj[-1, :, 0, 0] - traj[0, :, 0, 0]
    decel = np.minimum(mu * G, env.cfg.mjx.motor_force / env.cfg.mjx.robot_mass)
    np.testing.assert_allclose(distance, v0**2 / (2 * decel), rtol=0.3)  # plus the servo's soft tail
    assert (np.diff(distance[:5]) < 0).all()  # more friction, shorter stop (until the motors limit)
    assert distance[0] > 2.5 * distance[3]


def test_push_stronger_than_friction_slides(velocity_env):
    """Velocity mode: a robot holding still resists an external push up to mu m g, then slides."""
    env = velocity_env
    mu = 0.2  # friction-limited (mu m g = 1.77 N < 3 N motor limit)
    factor = np.array([0.3, 0.6, 0.9, 1.2, 1.5, 2.0, 0.6, 1.5])
    mass = np.array([0.9] * 6 + [1.2, 1.2])
    params = env.params(friction=np.full(B, mu), mass=mass)
    data = env.start(spread_positions(), params)
    push = factor * mu * 0.9 * G  # N, relative to the nominal robot's friction limit
    body = env.be.index.body[0]
    data = data.replace(xfrc_applied=data.xfrc_applied.at[:, body, 0].set(push))
    traj, _ = env.rollout(data, np.zeros((B, N + 1, 2)), params, 20)
    moved = traj[-1, :, 0, 0] - traj[0, :, 0, 0]
    held, slid = moved[:3], moved[3:6]
    assert held.max() < 0.02  # creep of the velocity servo only (push / gain)
    assert slid.min() > 10 * held.max()
    expected = 0.5 * (push[3:6] - mu * 0.9 * G) / 0.9 * 1.0**2  # sliding under kinetic friction, 1 s
    np.testing.assert_allclose(slid, expected, rtol=0.15)
    assert moved[6] < 0.02 < moved[7] < moved[4]  # heavier robot: more friction, slides less


def test_off_centre_push_turns(force_env):
    """The prober (turned 90 deg) drives into robot 0's flat side: centred it pushes it straight,
    off-centre it also turns it, more with a longer lever and with less floor friction (yaw friction
    torque mu m g r). Low floors (mu 0.1, 0.05): at mu 0.8 a 0.3 m/s impact barely beats 0.63 N m."""
    env = force_env
    offset = np.array([0.0, 0.01, 0.02, -0.02, 0.0, 0.01, 0.02, -0.02])  # m, along the flat side
    mu = np.array([0.1] * 4 + [0.05] * 4)
    params = env.params(friction=mu)
    pos = spread_positions()
    pos[:, 0] = (0.0, 0.0)
    pos[:, N] = np.stack([offset, np.full(B, -0.23)], axis=1)  # 0.09 m gap between the bumpers
    data = env.start(pos, params)
    data = data.replace(qpos=data.qpos.at[:, env.be.index.qpos_yaw[N]].set(np.pi / 2))
    accel = np.zeros((B, N + 1, 2))
    accel[:, N] = (0.0, 0.5)  # about 0.3 m/s at impact
    traj, data = env.rollout(data, accel, params, 30)
    yaw = np.degrees(np.asarray(jax.vmap(env.be.yaw)(data))[:, 0])
    assert (traj[-1, :, 0, 1] > 0.1).all()  # the target was pushed
    assert np.abs(yaw[[0, 4]]).max() < 0.005
    assert (yaw[[1, 2, 5, 6]] > 0.03).all()  # turns (counter-clockwise for a push right of centre)
    assert yaw[2] > 2 * yaw[1] and yaw[6] > 2 * yaw[5]  # longer lever, more turn
    np.testing.assert_allclose(yaw[[3, 7]], -yaw[[2, 6]], rtol=0.02)  # mirrored push, mirrored turn
    assert yaw[6] > 1.5 * yaw[2]  # less floor friction, more turn


def test_velocity_mode_tracks_integrated_command(velocity_env):
    """Free motion: the chassis velocity equals the ZOH-integrated acceleration command."""
    env = velocity_env
    params = env.params()
    rng = np.random.default_rng(2)
    accel = rng.uniform(-0.5, 0.5, (5, B, N + 1, 2))
    traj, data = env.rollout(env.start(spread_positions(), params), lambda k: accel[k], params, 5)
    v_cmd = accel.sum(axis=0) * env.cfg.episode.ctrl_dt
    np.testing.assert_allclose(np.asarray(jax.vmap(env.be.velocities)(data)), v_cmd, atol=1e-4)
