"""MJX backend, wheels robot: TurboPi-like mecanum robots that move through wheel-floor contact.

``--backend mjx --set mjx.robot=wheels`` (docs/MECANUM.md). Each robot is a chassis resting on four
mecanum wheels under gravity (assets/turbopi_wheels.xml): the floor carries its weight, the wheels'
speed-servoed gearmotors turn them, and MuJoCo's wheel-floor contact, with pair friction ``floor_friction``
along the rolling direction and ``roller_friction`` along the rollers' free one, moves the robot.

Per control step (ctrl_dt) every robot runs the command chain of a real TurboPi:

    velocity command   v_cmd <- clip(v_cmd + a ctrl_dt, v_max),       zero-order-hold integral of the
                       held within windup_margin of the measured     commanded acceleration (paper IV),
                       velocity                                      with anti-windup
                                                                      (mecanum.windup_bounded_command)
    body frame         (u, v) = R(-psi) v_cmd, psi the measured heading
    yaw hold           omega = clip(-k_psi wrap(psi), +-omega_max)     (the task never turns a robot)
    SDK mapping        rim speeds, duties int(100 w / w_max) in +-100  (mjx_isli/physics/mecanum.py)
    deadband           a duty below the motors' deadband (MjxParams.deadband) drives nothing
    stiction           each wheel joint resists with Coulomb friction f (MjxParams.static_friction),
                       regularised: -f w / sqrt(w^2 + STICTION_SLIP^2) (``stiction_torque``)
    motors             wheel speed setpoints g duty / 100 w_0, held over the control step; torque
                       kv (w_set - w) within +-g tau_stall, after a first-order lag (physics/scene.py)

v_max is the agent's speed clip (swarm.max_speed, prober.max_speed), g the robot's motor gain (supply
voltage: it scales the no-load speed w_0 = max_wheel_speed / R and the stall torque).

Per physics step (mjx.wheels.sim_dt) every robot steps in its own MuJoCo world (scene.build_robot_world:
floor, walls, that robot), vmapped over robots and envs. One world for all N + 1 robots would cost
MJX's dense Newton step nefc x nv^2 (about 300 x 56^2 at N = 6) on every iteration; worlds of one robot
(36 x 11^2 each) cost a fraction and keep wheel-floor and wall contacts inside MuJoCo. Robots touch each
other through their bumpers (the planar model's stadium: a capsule of half length 0.025 m and radius
0.07 m along the chassis x axis), as a critically damped spring-dashpot with Coulomb friction
(``bumper_forces``), evaluated at the start of each physics step from both robots' poses and velocities
and applied to both chassis through ``xfrc_applied``: equal and opposite, so momentum is conserved. Its
period tau = mjx.wheels.bumper_time_constant (stiffness m_red / tau^2, damping 2 m_red / tau, m_red the
pair's reduced mass) is MuJoCo's default soft-contact response (solref 0.02 1) slowed to three physics
steps: explicit, it is stable while tau >= 2 sim_dt.

Per-robot parameters (``MjxParams``: mass, motor gain, stall torque; friction and deadband per env) are
written into a per-robot copy of the mjx.Model's affected fields (``robot_models``), batched with vmap. The
mass changes what mj_setConst derived at compile time (MuJoCo issue 1607); the inverse weights are recomputed
here exactly as mj_setConst does (``inverse_weights``), from the mass matrix at qpos0, which is affine in the
chassis mass (its mass, inertia and the wheel sliders' armature, scene.build_robot_world).
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjx_isli.config import ScenarioConfig
from mjx_isli.physics import mecanum, scene
from mjx_isli.physics.planar import MjxParams, draw_params, nominal_params

STICTION_SLIP = 0.5  # rad/s of wheel speed (16 mm/s of rim speed) below which the gearbox's Coulomb
# friction is regularised to viscous; chosen here: the explicit torque is stable while f dt / (slip I) < 2
# (f the friction, I the wheel's inertia with the rotor's, 1.2e-4 kg m^2, dt = mjx.wheels.sim_dt), which
# 0.5 rad/s keeps up to f = 0.012 N m at dt = 0.01 s, twice reference.static_friction_range's top; and at
# the slowest rim speed the program commands (0.05 m/s, 1.5 rad/s) the friction is 95% of f. Not
# MuJoCo's dof frictionloss: in MJX (mujoco-mjx 3.17) its rows at the wheels model's 8 Newton
# iterations changed the robot's speeds by 10-30% even at 1e-9 N m and locked the wheel at exactly 0
# (measured, docs/MECANUM.md)
FRICTION_SLIP = 1e-3  # m/s, bumper friction is regularised as mu f_n v_t / sqrt(|v_t|^2 + this^2); chosen
# here: below the duty resolution (5 mm/s of rim speed), so sliding friction is full at any visible slip


@struct.dataclass
class WheelsState:
    """Physics state of the wheels robots."""

    robots: mjx.Data  # one robot world per robot: every leaf has a leading (N + 1) axis
    velocity_command: jax.Array  # (N + 1, 2) float32, m/s, world frame: the ZOH integral of the commands


def segment_closest_points(p1: jax.Array, d1: jax.Array, p2: jax.Array, d2: jax.Array):
    """Closest points of segments p1 + s d1 and p2 + t d2, s, t in [0, 1], batched over leading axes
    (..., 2); d1 and d2 nonzero. Ericson, Real-Time Collision Detection (2005), section 5.1.9."""
    r = p1 - p2
    a, e = jnp.sum(d1 * d1, -1), jnp.sum(d2 * d2, -1)
    b, c, f = jnp.sum(d1 * d2, -1), jnp.sum(d1 * r, -1), jnp.sum(d2 * r, -1)
    denom = a * e - b * b
    parallel = denom <= 1e-12 * a * e
    s = jnp.where(parallel, 0.0, jnp.clip((b * f - c * e) / jnp.where(parallel, 1.0, denom), 0, 1))
    t = (b * s + f) / e
    s = jnp.where(t < 0, jnp.clip(-c / a, 0, 1), jnp.where(t > 1, jnp.clip((b - c) / a, 0, 1), s))
    t = jnp.clip(t, 0, 1)
    return p1 + s[..., None] * d1, p2 + t[..., None] * d2


def stiction_torque(wheel_speed: jax.Array, friction: jax.Array) -> jax.Array:
    """The gearbox's Coulomb friction on wheels turning at ``wheel_speed`` (..., rad/s): -f w /
    sqrt(w^2 + STICTION_SLIP^2), N m, f = ``friction`` (N m, broadcast), the reference robot's wheel-joint
    frictionloss as an explicit, regularised torque (STICTION_SLIP says why)."""
    return -friction * wheel_speed / jnp.sqrt(wheel_speed * wheel_speed + STICTION_SLIP**2)


def bumper_forces(pos: jax.Array, yaw: jax.Array, vel: jax.Array, yaw_rate: jax.Array, mass: jax.Array,
                  half_length: float, radius: float, friction: float, time_constant: float):
    """Contact forces between every pair of bumpers: (force (K, 2) N, torque (K,) N m) on each robot.

    pos (K, 2) m, yaw (K,) rad, vel (K, 2) m/s, yaw_rate (K,) rad/s, mass (K,) kg. A bumper is the segment
    pos +- half_length (cos yaw, sin yaw) swept by ``radius``. For overlap delta of a pair, normal n from
    i to j and normal approach speed v_n at the contact point (the midpoint of the closest points):
    f_n = max(0, k delta - c v_n), k = m_red / tau^2, c = 2 m_red / tau; friction mu f_n along the
    tangential relative velocity (regularised, FRICTION_SLIP). Robot i gets -f_n n + f_t, robot j the
    opposite; torques about each robot's centre.
    """
    k = pos.shape[0]
    axis = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], -1) * half_length  # (K, 2)
    start, seg = pos - axis, 2 * axis
    pi, pj = segment_closest_points(start[:, None], seg[:, None], start[None, :], seg[None, :])  # (K, K, 2)
    gap = pj - pi
    dist = jnp.linalg.norm(gap, axis=-1)
    overlap = 2 * radius - dist
    touching = (overlap > 0) & ~jnp.eye(k, dtype=bool)
    normal = gap / jnp.where(dist > 1e-9, dist, 1.0)[..., None]  # from i to j
    point = 0.5 * (pi + pj)

    def point_velocity(idx_axis: int):  # velocity of robot i (axis 0) or j (axis 1) at the contact point
        c = pos[:, None] if idx_axis == 0 else pos[None, :]
        v = vel[:, None] if idx_axis == 0 else vel[None, :]
        w = yaw_rate[:, None] if idx_axis == 0 else yaw_rate[None, :]
        arm = point - c
        return v + w[..., None] * jnp.stack([-arm[..., 1], arm[..., 0]], -1)

    v_rel = point_velocity(1) - point_velocity(0)
    v_n = jnp.sum(v_rel * normal, -1)
    m_red = mass[:, None] * mass[None, :] / (mass[:, None] + mass[None, :])
    f_n = jnp.maximum(0.0, m_red / time_constant**2 * overlap - 2 * m_red / time_constant * v_n)
    f_n = jnp.where(touching, f_n, 0.0)
    v_t = v_rel - v_n[..., None] * normal
    f_t = friction * f_n[..., None] * v_t / jnp.sqrt(jnp.sum(v_t * v_t, -1, keepdims=True) + FRICTION_SLIP**2)
    f_on_i = -f_n[..., None] * normal + f_t  # (K, K, 2): on robot i from robot j
    arm = point - pos[:, None]
    torque = arm[..., 0] * f_on_i[..., 1] - arm[..., 1] * f_on_i[..., 0]
    return f_on_i.sum(1), torque.sum(1)


class WheelsBackend:
    """The ``Backend`` protocol (mjx_isli/env/types.py) for the wheels robot; physics state
    ``WheelsState``."""

    name = "mjx"

    def __init__(self, cfg: ScenarioConfig):
        self.cfg = cfg
        w = cfg.mjx.wheels
        self.n_robots = cfg.swarm.n_agents + 1
        self.mj_model = scene.build_robot_world(cfg)
        self.model = mjx.put_model(self.mj_model)
        self.index = scene.world_index(self.mj_model)
        self.n_substeps = int(round(cfg.episode.ctrl_dt / w.sim_dt))
        self.no_load_speed = scene.no_load_speed(cfg)  # rad/s at full duty
        n = cfg.swarm.n_agents
        self._max_speed = jnp.asarray(np.r_[np.full(n, cfg.swarm.max_speed), cfg.prober.max_speed],
                                      jnp.float32)  # (N + 1,) m/s, the ZOH integral's clip
        self._precompute_inertia()
        self._rest_qpos = self._settle()
        self._model_axes = jax.tree.map(lambda _: None, self.model).tree_replace(
            {name: 0 for name in self._PER_ROBOT})

    _PER_ROBOT = ("body_mass", "body_inertia", "body_subtreemass", "body_invweight0", "dof_invweight0",
                  "dof_armature", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange",
                  "pair_friction")

    def _precompute_inertia(self) -> None:
        """The mass matrix at qpos0 as M_rest + s M_chassis (s: chassis mass / its nominal value) and the
        bodies' Jacobians at their centres of mass, for ``inverse_weights``; float64, from MuJoCo C."""
        m = self.mj_model
        chassis = self.index.chassis

        def full_m(model: mujoco.MjModel) -> np.ndarray:
            d = mujoco.MjData(model)
            mujoco.mj_forward(model, d)
            out = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, d, out)
            return out

        doubled = copy.deepcopy(m)  # everything that scales with the chassis mass, doubled
        doubled.body_mass[chassis] *= 2
        doubled.body_inertia[chassis] *= 2
        doubled.dof_armature[self.index.lift_dofs] *= 2
        m_nominal, m_doubled = full_m(m), full_m(doubled)
        self._m_chassis = m_doubled - m_nominal
        self._m_rest = m_nominal - self._m_chassis
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        self._moving_bodies = np.arange(1, m.nbody)  # every body but the world moves (the robot's)
        jac = np.zeros((len(self._moving_bodies), 6, m.nv))
        for row, body in enumerate(self._moving_bodies):
            mujoco.mj_jacBodyCom(m, d, jac[row, :3], jac[row, 3:], body)
        self._body_jac = jac
        self._chassis_mass0 = float(m.body_mass[chassis])
        self._chassis_inertia0 = np.asarray(m.body_inertia[chassis])
        self._lift_armature0 = np.asarray(m.dof_armature[self.index.lift_dofs])

    def _settle(self, seconds: float = 1.0) -> np.ndarray:
        """qpos of a robot at rest on the floor at the nominal mass (MuJoCo C, ``seconds`` of settling from
        wheels just touching): the start of every episode, so that no robot begins by sinking into the
        floor while it drives (the sinkage is about 0.2 mm; other masses settle from it within steps)."""
        m, d = self.mj_model, mujoco.MjData(self.mj_model)
        for _ in range(int(seconds / m.opt.timestep)):
            d.qfrc_applied[self.index.lift_dofs] = -scene.chassis_load(self.cfg.mjx.robot_mass)
            mujoco.mj_step(m, d)
        return d.qpos[self.index.lift_qpos].copy()

    def default_params(self) -> MjxParams:
        return nominal_params(self.cfg)

    def draw_params(self, key: jax.Array) -> MjxParams:
        return draw_params(self.cfg, key)

    def chassis_scale(self, params: MjxParams) -> jax.Array:
        """(N + 1,) each robot's chassis mass over the template's (the wheels' mass is fixed)."""
        return (params.mass - 4 * scene.WHEEL_MASS) / self._chassis_mass0

    def inverse_weights(self, scale: jax.Array) -> tuple[jax.Array, jax.Array]:
        """mj_setConst's body_invweight0 (nbody, 2) and dof_invweight0 (nv,) for chassis scale ``scale``
        (): the mean diagonal of J_com M^-1 J_com^T (translation, rotation) of every moving body, and the
        diagonal of M^-1, at qpos0 (MuJoCo engine_setconst.c, general-body branch)."""
        rest, chassis = (jnp.asarray(x, jnp.float32) for x in (self._m_rest, self._m_chassis))
        mass_matrix = rest + scale * chassis
        inv = jnp.linalg.inv(mass_matrix)
        jac = jnp.asarray(self._body_jac, jnp.float32)
        a = jnp.einsum("bin,nm,bjm->bij", jac, inv, jac)
        diag = jnp.diagonal(a, axis1=1, axis2=2)
        body = jnp.zeros((self.mj_model.nbody, 2), jnp.float32).at[self._moving_bodies].set(
            jnp.stack([diag[:, :3].mean(-1), diag[:, 3:].mean(-1)], -1))
        return body, jnp.diagonal(inv)

    def robot_models(self, params: MjxParams) -> mjx.Model:
        """The mjx.Model with ``params`` written in, its per-robot fields (``_PER_ROBOT``) batched (N + 1)."""
        model, idx, k = self.model, self.index, self.n_robots
        scale = self.chassis_scale(params)  # (N + 1,)
        chassis_mass = scale * self._chassis_mass0

        def tile(x: jax.Array) -> jax.Array:
            return jnp.broadcast_to(x, (k,) + x.shape)

        body_mass = tile(model.body_mass).at[:, idx.chassis].set(chassis_mass)
        inertia = tile(model.body_inertia).at[:, idx.chassis].set(
            scale[:, None] * jnp.asarray(self._chassis_inertia0, jnp.float32))
        subtree = tile(model.body_subtreemass).at[:, idx.chassis].set(params.mass).at[:, 0].set(params.mass)
        body_invweight, dof_invweight = jax.vmap(self.inverse_weights)(scale)
        armature = tile(model.dof_armature).at[:, idx.lift_dofs].set(
            scale[:, None] * jnp.asarray(self._lift_armature0, jnp.float32))
        kv = scene.motor_gain_kv(params.stall_torque, self.no_load_speed)  # (N + 1,)
        gain = tile(model.actuator_gainprm).at[:, :, 0].set(kv[:, None])
        bias = tile(model.actuator_biasprm).at[:, :, 2].set(-kv[:, None])
        torque = (params.motor_gain * params.stall_torque)[:, None]
        forcerange = jnp.stack([-torque, torque], -1) * jnp.ones((1, self.mj_model.nu, 1))
        friction = model.pair_friction.at[idx.floor_pairs, 0].set(params.roller_friction).at[
            idx.floor_pairs, 1].set(params.floor_friction)
        return model.tree_replace({
            "body_mass": body_mass, "body_inertia": inertia, "body_subtreemass": subtree,
            "body_invweight0": body_invweight, "dof_invweight0": dof_invweight, "dof_armature": armature,
            "actuator_gainprm": gain, "actuator_biasprm": bias, "actuator_forcerange": forcerange,
            "pair_friction": tile(friction),
        })

    def init(self, positions: jax.Array, params: MjxParams, key: jax.Array) -> WheelsState:
        """Robots at rest at ``positions`` (N + 1, 2), m, yaw 0 (facing +x), wheels on the floor, no command.

        ``key`` is unused: the start is deterministic. The wheels start sunk into the floor as far as the
        robot's weight presses them at rest (``_settle``)."""
        del key, params
        data = mjx.make_data(self.model)
        robots = jax.tree.map(lambda x: jnp.broadcast_to(x, (self.n_robots,) + x.shape), data)
        qpos = robots.qpos.at[:, self.index.lift_qpos].set(jnp.asarray(self._rest_qpos, robots.qpos.dtype))
        qpos = qpos.at[:, self.index.qpos_xy].set(positions.astype(robots.qpos.dtype))
        return WheelsState(robots=robots.replace(qpos=qpos),
                           velocity_command=jnp.zeros((self.n_robots, 2), jnp.float32))

    def wheel_setpoints(self, state: WheelsState, accel: jax.Array, params: MjxParams):
        """The command chain of one control step: (new velocity command (N + 1, 2), wheel speed setpoints
        (N + 1, 4) rad/s, duties (N + 1, 4))."""
        w, dt = self.cfg.mjx.wheels, self.cfg.episode.ctrl_dt
        v_cmd = mecanum.windup_bounded_command(state.velocity_command, accel, dt, self.velocities(state),
                                               self._max_speed, w.windup_margin)
        duty = mecanum.command_chain(v_cmd[:, 0], v_cmd[:, 1], self.yaw(state), w.heading_gain,
                                     w.max_turn_rate, self.cfg.mjx.max_wheel_speed, w.integer_duties)
        return v_cmd, self.duty_setpoints(duty, params), duty

    def duty_setpoints(self, duty: jax.Array, params: MjxParams) -> jax.Array:
        """(N + 1, 4) wheel speed setpoints, rad/s, of SDK duties (N + 1, 4): g duty / 100 w_0, zero where
        |duty| < the deadband (the reference robot's ``controls``: a motor below its start duty stays off)."""
        live = jnp.where(jnp.abs(duty) >= params.deadband, duty, 0.0)
        return params.motor_gain[:, None] * live / mecanum.DUTY_LIMIT * self.no_load_speed

    def step(self, state: WheelsState, accel: jax.Array, params: MjxParams) -> WheelsState:
        """One control step: ``accel`` (N + 1, 2), m/s^2, through the command chain, then ctrl_dt / sim_dt
        physics steps of every robot's world with the bumpers' forces between them (``drive``)."""
        v_cmd, setpoint, _ = self.wheel_setpoints(state, accel.astype(jnp.float32), params)
        return self.drive(state.replace(velocity_command=v_cmd), setpoint, params)

    def drive(self, state: WheelsState, setpoint: jax.Array, params: MjxParams) -> WheelsState:
        """The robots alone, without the command chain: ctrl_dt / sim_dt physics steps of every robot's
        world with wheel speed setpoints (N + 1, 4) rad/s held, the bumpers' forces between them; the
        velocity command is carried over as it is. What a validation against another robot model drives
        with the same duties (``duty_setpoints``)."""
        models = self.robot_models(params)
        idx, m = self.index, self.cfg.mjx
        step_one = jax.vmap(mjx.step, in_axes=(self._model_axes, 0))

        def physics_step(robots: mjx.Data, _):
            force, torque = bumper_forces(
                robots.qpos[:, idx.qpos_xy], robots.qpos[:, idx.qpos_yaw], robots.qvel[:, idx.dof_xy],
                robots.qvel[:, idx.dof_yaw], params.mass, idx.bumper_half_length, idx.bumper_radius,
                m.bumper_friction, m.wheels.bumper_time_constant)
            xfrc = jnp.zeros_like(robots.xfrc_applied)
            xfrc = xfrc.at[:, idx.chassis, :2].set(force).at[:, idx.chassis, 5].set(torque)
            return step_one(models, robots.replace(ctrl=setpoint, xfrc_applied=xfrc,
                                                   qfrc_applied=forces(robots))), None

        load = jnp.zeros_like(state.robots.qfrc_applied).at[:, idx.lift_dofs].set(
            -scene.chassis_load(params.mass)[:, None])

        def forces(robots: mjx.Data) -> jax.Array:  # the load on the lift joints, stiction on the wheels
            return load.at[:, idx.wheel_dofs].set(
                stiction_torque(robots.qvel[:, idx.wheel_dofs], params.static_friction))

        robots, _ = jax.lax.scan(physics_step, state.robots, None, length=self.n_substeps)
        return state.replace(robots=robots)

    def positions(self, state: WheelsState) -> jax.Array:
        """(N + 1, 2) chassis positions, m, world frame."""
        return state.robots.qpos[:, self.index.qpos_xy]

    def velocities(self, state: WheelsState) -> jax.Array:
        """(N + 1, 2) chassis velocities, m/s, world frame."""
        return state.robots.qvel[:, self.index.dof_xy]

    def yaw(self, state: WheelsState) -> jax.Array:
        """(N + 1,) chassis headings, rad (0 = facing +x)."""
        return state.robots.qpos[:, self.index.qpos_yaw]
