"""MJX backend: TurboPi-like mecanum robots with contact and friction (docs/MECANUM.md).

Each robot moves on planar joints (slide x, slide y in the world frame, hinge yaw). Per physics step
the backend computes every robot's world-frame drive force, the force its wheels transmit to the floor:

    force mode:     F = g_i m_nom a                                    (mass x commanded acceleration)
    velocity mode:  F = g_i (m_nom a + m_nom / tau (v_ref - v))       (servo on the ZOH-integrated command)
    both:           F <- F min(1, F_max_i / |F|),  F_max_i = min(g_i F_motor, mu m_i g)

with m_nom = cfg.mjx.robot_mass (what the controller assumes), m_i the robot's true mass, g_i its motor
gain and mu the floor friction (per-env parameters, ``MjxParams``). The friction limit is the traction
circle of the four wheels: a command beyond it spins the wheels and the robot accelerates at mu g only.
The yaw hinge carries frictionloss mu m_i g r (r the wheels' distance from the centre): yaw is not
driven; an off-centre push whose torque beats the floor friction turns the robot. v_ref lives in
mjData.act (integrator actuators robot{i}_vx_ref / vy_ref, clamped at cfg.mjx.max_wheel_speed).

Per-env parameters are written into the mjx.Model inside ``step`` (so vmap batches them). Mass also
scales what mj_setConst derived at compile time (MuJoCo issue 1607): body inertia (x m/m0), the bodies'
and dofs' inverse weights (x m0/m, they set constraint softness) and the subtree masses; geometry is
fixed, so those scale exactly (tests/test_mjx_backend.py checks them against mj_setConst).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjx_isli.config import ScenarioConfig
from mjx_isli.physics import scene


@struct.dataclass
class MjxParams:
    """Per-env physical parameters of the MJX robots (the domain-randomisation pytree), both models.

    The planar model reads floor_friction, mass and motor_gain; roller_friction, stall_torque, deadband and
    static_friction exist on the wheels model only (physics/wheels.py), and config validation refuses to vary
    them on the planar one.
    """

    floor_friction: jax.Array  # () float32, wheel-floor sliding friction (wheels: along the rolling one)
    mass: jax.Array  # (N + 1,) float32, kg, each robot's true mass
    motor_gain: jax.Array  # (N + 1,) float32, actual / commanded drive (1 = nominal motors)
    roller_friction: jax.Array  # () float32, wheels: sliding friction along the rollers' free direction
    stall_torque: jax.Array  # (N + 1,) float32, N m, wheels: each robot's motors' stall torque
    deadband: jax.Array  # () float32, duty units, wheels: |duty| below it drives nothing
    static_friction: jax.Array  # () float32, N m, wheels: each wheel joint's Coulomb friction (stiction)


def nominal_params(cfg: ScenarioConfig) -> MjxParams:
    """Every parameter at the scenario's value (cfg.mjx), for the N + 1 robots."""
    m, n = cfg.mjx, cfg.swarm.n_agents + 1
    return MjxParams(
        floor_friction=jnp.asarray(m.floor_friction, jnp.float32),
        mass=jnp.full((n,), m.robot_mass, jnp.float32),
        motor_gain=jnp.ones((n,), jnp.float32),
        roller_friction=jnp.asarray(m.wheels.roller_friction, jnp.float32),
        stall_torque=jnp.full((n,), m.wheels.stall_torque, jnp.float32),
        deadband=jnp.asarray(m.wheels.deadband, jnp.float32),
        static_friction=jnp.asarray(m.wheels.static_friction, jnp.float32),
    )


def draw_params(cfg: ScenarioConfig, key: jax.Array) -> MjxParams:
    """One episode's parameters drawn from ``cfg.randomise`` (config.RandomiseConfig): a field without a
    range keeps its nominal value; per robot, mass = m (1 + s_m u_m) and gain = g (1 + s_g u_g), u uniform
    in [-1, 1], as in ``isli sweep``'s grid points (sweep.point_params)."""
    r, nominal, n = cfg.randomise, nominal_params(cfg), cfg.swarm.n_agents + 1
    keys = jax.random.split(key, 7)  # the planar model's seven draws, as before the wheels fields
    wheel_keys = tuple(jax.random.fold_in(key, i) for i in (7, 8, 9, 10))  # the wheels model's four more

    def draw(k: jax.Array, rng: tuple[float, float] | None, value: jax.Array | float) -> jax.Array:
        if rng is None:
            return jnp.asarray(value, jnp.float32)
        return jax.random.uniform(k, (), jnp.float32, rng[0], rng[1])

    friction = draw(keys[0], r.floor_friction, nominal.floor_friction)
    mass, gain = draw(keys[1], r.mass, cfg.mjx.robot_mass), draw(keys[2], r.motor_gain, 1.0)
    mass_spread, gain_spread = draw(keys[3], r.mass_spread, 0.0), draw(keys[4], r.motor_gain_spread, 0.0)
    u_mass = jax.random.uniform(keys[5], (n,), jnp.float32, -1.0, 1.0)
    u_gain = jax.random.uniform(keys[6], (n,), jnp.float32, -1.0, 1.0)
    roller = draw(wheel_keys[0], r.roller_friction, nominal.roller_friction)
    stall = draw(wheel_keys[1], r.stall_torque, cfg.mjx.wheels.stall_torque)
    deadband = draw(wheel_keys[2], r.deadband, nominal.deadband)
    stiction = draw(wheel_keys[3], r.static_friction, nominal.static_friction)
    return MjxParams(floor_friction=friction, mass=mass * (1.0 + mass_spread * u_mass),
                     motor_gain=gain * (1.0 + gain_spread * u_gain), roller_friction=roller,
                     stall_torque=jnp.full((n,), stall, jnp.float32), deadband=deadband,
                     static_friction=stiction)


def clip_norm(f: jax.Array, limit: jax.Array) -> jax.Array:
    """Rows of ``f`` (K, 2) scaled down to norm at most ``limit`` (K,). The norm of a zero row is taken
    where its derivative is finite (the double-where form), so that a zero command, e.g. before the first
    of a delayed log (evaluation/sysid.py), keeps derivatives through the robots finite."""
    squared = jnp.sum(f * f, axis=-1)
    nonzero = squared > 0
    norm = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)
    scale = jnp.minimum(1.0, limit / jnp.maximum(norm, 1e-9))
    return f * scale[:, None]


class MjxBackend:
    """The ``Backend`` protocol (mjx_isli/env/types.py) on MJX; physics state is an ``mjx.Data``."""

    name = "mjx"

    def __init__(self, cfg: ScenarioConfig):
        self.cfg = cfg
        self.n_robots = cfg.swarm.n_agents + 1
        self.mj_model = scene.build_model(cfg)
        self.model = mjx.put_model(self.mj_model)
        self.index = scene.scene_index(self.mj_model, cfg.swarm.n_agents)
        self.n_substeps = int(round(cfg.episode.ctrl_dt / cfg.mjx.sim_dt))
        self.velocity_mode = cfg.mjx.actuation == "velocity"
        idx = self.index
        self._robot_dofs = np.concatenate([idx.dof_xy, idx.dof_yaw[:, None]], axis=1)  # (N + 1, 3)
        m = self.mj_model
        self._inertia0 = np.asarray(m.body_inertia[idx.body])  # (N + 1, 3), kg m^2 at robot_mass
        self._body_invweight0 = np.asarray(m.body_invweight0[idx.body])  # (N + 1, 2)
        self._dof_invweight0 = np.asarray(m.dof_invweight0[self._robot_dofs])  # (N + 1, 3)
        self._static_mass = float(m.body_subtreemass[0] - m.body_mass[idx.body].sum())  # kg, 0 here

    def default_params(self) -> MjxParams:
        return nominal_params(self.cfg)

    def draw_params(self, key: jax.Array) -> MjxParams:
        return draw_params(self.cfg, key)

    def model_for(self, params: MjxParams) -> mjx.Model:
        """The mjx.Model with ``params`` written in (mass-derived constants rescaled, MuJoCo issue 1607)."""
        idx, model = self.index, self.model
        ratio = params.mass / self.cfg.mjx.robot_mass  # (N + 1,)
        yaw_friction = params.floor_friction * params.mass * scene.GRAVITY * scene.YAW_FRICTION_RADIUS
        subtree = model.body_subtreemass.at[idx.body].set(params.mass)
        subtree = subtree.at[0].set(self._static_mass + params.mass.sum())
        return model.replace(
            body_mass=model.body_mass.at[idx.body].set(params.mass),
            body_inertia=model.body_inertia.at[idx.body].set(self._inertia0 * ratio[:, None]),
            body_invweight0=model.body_invweight0.at[idx.body].set(self._body_invweight0 / ratio[:, None]),
            dof_invweight0=model.dof_invweight0.at[self._robot_dofs].set(
                self._dof_invweight0 / ratio[:, None]),
            body_subtreemass=subtree,
            dof_frictionloss=model.dof_frictionloss.at[idx.dof_yaw].set(yaw_friction),
        )

    def init(self, positions: jax.Array, params: MjxParams, key: jax.Array) -> mjx.Data:
        """Robots at rest at ``positions`` (N + 1, 2), m, yaw 0 (the chassis facing +x).

        ``key`` is unused: the start is deterministic (yaw 0, velocity command 0)."""
        del key, params  # the state does not depend on the parameters; step writes them in
        data = mjx.make_data(self.model)
        qpos = data.qpos.at[self.index.qpos_xy].set(positions.astype(data.qpos.dtype))
        return data.replace(qpos=qpos)

    def drive_force(self, data: mjx.Data, accel: jax.Array, params: MjxParams) -> jax.Array:
        """(N + 1, 2) world-frame drive forces, N, for commanded accelerations ``accel`` (N + 1, 2)."""
        m = self.cfg.mjx
        force = m.robot_mass * accel
        if self.velocity_mode:
            v_ref = data.act[self.index.act_vref]
            force = force + m.robot_mass / m.velocity_time_constant * (v_ref - self.velocities(data))
        traction = params.floor_friction * params.mass * scene.GRAVITY  # (N + 1,), N, mu m g
        limit = jnp.minimum(params.motor_gain * m.motor_force, traction)
        return clip_norm(params.motor_gain[:, None] * force, limit)

    def step(self, data: mjx.Data, accel: jax.Array, params: MjxParams) -> mjx.Data:
        """One control step: ``accel`` (N + 1, 2), m/s^2, held over ctrl_dt / sim_dt physics steps."""
        model = self.model_for(params)
        accel = accel.astype(data.qvel.dtype)
        idx = self.index

        def physics_step(d: mjx.Data, _):
            ctrl = d.ctrl.at[idx.drive].set(self.drive_force(d, accel, params)).at[idx.vref].set(accel)
            return mjx.step(model, d.replace(ctrl=ctrl)), None

        data, _ = jax.lax.scan(physics_step, data, None, length=self.n_substeps)
        return data

    def positions(self, data: mjx.Data) -> jax.Array:
        """(N + 1, 2) chassis positions, m, world frame."""
        return data.qpos[self.index.qpos_xy]

    def velocities(self, data: mjx.Data) -> jax.Array:
        """(N + 1, 2) chassis velocities, m/s, world frame."""
        return data.qvel[self.index.dof_xy]

    def yaw(self, data: mjx.Data) -> jax.Array:
        """(N + 1,) chassis headings, rad (0 = facing +x)."""
        return data.qpos[self.index.qpos_yaw]


def active_contacts(data: mjx.Data) -> jax.Array:
    """Number of candidate contacts within reach (distance <= 0, penetrating or touching)."""
    return jnp.sum(data._impl.contact.dist <= 0.0)


def candidate_contacts(mj_model: mujoco.MjModel) -> int:
    """Contacts MJX evaluates on every step for ``mj_model`` (fixed at compile time)."""
    return int(mjx.make_data(mj_model)._impl.contact.dist.shape[0])
