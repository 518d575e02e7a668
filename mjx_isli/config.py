"""Scenario configuration: one frozen-dataclass tree, SI units, a source on every number.

Sources used in the comments:
  "paper"      Bachoumas and Artemiadis, ICRA 2025 (equation or section named).
  "precursor"  the first author's earlier public code (stergiosba/PaxRL, branch env_change): an 800 x 800
               box, dt 0.05. Its lengths are scaled to SI by ``PRECURSOR_UNIT`` (the 800-unit box side
               mapped onto the arena's 16 ft side).
  "O-S 2006"   Olfati-Saber, "Flocking for multi-agent dynamic systems", IEEE TAC 2006.
  "chosen here" a value this project picked, with the reason next to it.

Every config is immutable; derive variants with ``with_overrides`` (nested dict or dotted keys), which
validates the result. Bad values raise ``ValueError`` naming the field and its allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

FOOT = 0.3048  # m
PRECURSOR_UNIT = 16 * FOOT / 800.0  # m per precursor length unit (800-unit box side -> 16 ft arena side)


@dataclasses.dataclass(frozen=True)
class ArenaConfig:
    width: float = 16 * FOOT  # m, x extent; paper, real-robot arena 16 ft
    height: float = 14 * FOOT  # m, y extent; paper, real-robot arena 14 ft
    corner_margin: float = 0.6  # m, distance of the swarm's spawn centre and goal from each wall;
    # precursor spawns 100 units (0.61 m) from the walls


@dataclasses.dataclass(frozen=True)
class SwarmConfig:
    n_agents: int = 6  # swarm size N, leader included; paper, real-robot experiment
    leader: int | None = None  # fixed leader index in [0, N); None draws it uniformly per episode (paper)
    spawn_spacing: float = 0.35  # m, grid pitch of the spawn formation; chosen here: above the robot's
    # 0.2 m footprint diagonal so robots never spawn in contact
    spawn_jitter: float = 0.05  # m, uniform jitter on each spawn grid point; chosen here
    max_speed: float = 0.2  # m/s, speed clip (norm) of swarm agents; chosen here: a modest TurboPi
    # speed (the precursor's clip, 10*sqrt(2) units/s per axis = 0.12 m/s, leaves no time to probe)
    max_accel: float = 0.5  # m/s^2, acceleration clip (norm) of the swarm controller; chosen here,
    # the precursor clips the leader's force at 40 units/s^2 = 0.24 m/s^2


@dataclasses.dataclass(frozen=True)
class FlockingConfig:
    """Olfati-Saber alpha-lattice with one physical leader as gamma-agent (paper III-B, eqs 3-5).

    The alpha term is evaluated in ``length_unit`` (decimetres): O-S's constants assume inter-agent
    distances of several units, and in metres the sigma-norm flattens distances so that the lattice
    term loses to the navigation term (measured in a probe at d = 0.5 m, eps = 0.1: ||0.5 m||_s = 0.124,
    |phi_alpha| < 0.6, and the swarm collapsed onto its leader; in decimetres the lattice held).
    """

    length_unit: float = 0.1  # m per flocking unit; chosen here (decimetres, see docstring)
    spacing: float = 0.5  # m, lattice distance d; chosen here: twice the interaction radius R so
    # that the prober can touch one agent without touching its neighbours
    range_ratio: float = 1.2  # r / d, interaction range of the lattice; O-S 2006 (r = 1.2 d)
    sigma_eps: float = 0.1  # sigma-norm epsilon; O-S 2006
    phi_a: float = 5.0  # action function a; O-S 2006
    phi_b: float = 5.0  # action function b; O-S 2006
    bump_h: float = 0.2  # bump function h for alpha-agents; O-S 2006
    w_alpha: float = 1.0  # weight of the alpha (lattice) term, paper eqs 3-4; chosen here
    c_alpha: float = 0.5  # 1/s, velocity-consensus gain on a_ij (p_j - p_i); chosen here
    w_leader: float = 1.0  # weight of the leader (gamma) term on followers, paper eq 3; chosen here
    c1_leader: float = 0.1  # m/s^2, position gain of the followers' navigation term (bounded form
    # -c1 sigma_1(q_i - q_l), O-S 2006 algorithm 2), SUMMED over the N - 1 followers: each gets
    # c1 / (N - 1). Chosen here: the lattice passes the followers' summed pull on to the leader as a
    # push, so it must stay below the leader's goal force, or the followers pin the leader against a
    # wall (seen in tuning at 0.15 per follower)
    c2_leader: float = 0.6  # 1/s, velocity gain of the follower's navigation term; chosen here
    k_lp: float = 0.2  # 1/s^2, leader PI proportional gain K_lp, paper eq 5; chosen here
    k_li: float = 0.01  # 1/s^3, leader PI integral gain K_li, paper eq 5; chosen here
    integral_limit: float = 2.0  # m*s, anti-windup clamp on the integral of eq 5; chosen here
    k_la: float = 0.1  # 1/s^2, leader pull to the swarm centroid K_l_alpha, paper eq 5; chosen here
    k_lv: float = 1.5  # 1/s, leader velocity damping; chosen here: eq 5 has no derivative term and a
    # double integrator under PI control alone oscillates about the goal; 0 gives the paper's law
    leader_speed: float = 0.15  # m/s, speed clip of the leader's own navigation (eq 5 terms), so that
    # followers can keep up; chosen here


@dataclasses.dataclass(frozen=True)
class ProberConfig:
    sensing_radius: float = 0.5  # m, prober neighbourhood r_p of eq 7; chosen here (2 R)
    repulsion_gain: float = 0.02  # m^2/s^2, gain on (p_i - p_p)/||p_i - p_p||^2 of eq 8; chosen
    # here: 0.08 m/s^2 at R = 0.25 m, strong enough to disturb, weaker than the flocking clip
    repulsion_min_distance: float = 0.05  # m, eq 8 is evaluated at max(d, this) to keep it finite
    interaction_radius: float = 0.25  # m, R of eq 5 (counting); paper, real-robot experiment
    max_speed: float = 0.3  # m/s, speed clip (norm) of the prober; chosen here, 1.5 x the swarm's as
    # in the precursor (15 sqrt 2 vs 10 sqrt 2)
    max_accel: float = 50 * PRECURSOR_UNIT  # m/s^2, a in {-a..a}; paper a = 50 units/s^2 (0.305)
    action_bins: int = 11  # values per axis of the discrete action; paper ({-50..50} step 10)
    spawn_half_width: float = 25 * PRECURSOR_UNIT  # m, prober spawns uniform in a square of this
    # half width at the arena centre; precursor [375, 425]^2 of 800


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Paper Table I: r1 = N Q(l) - 1, r2 = (v_p . v_l) 1[d <= R_r], r3 = ||x_p - x_l||,
    r4 = ||u_p(t-1) - u_p(t)||_1 1[d <= R_r]."""

    w_belief: float = 1.0  # paper Table I
    w_alignment: float = 1.0  # paper Table I
    w_distance: float = -0.1  # paper Table I; the distance is taken in the paper's length units
    # (PRECURSOR_UNIT, 6.1 mm), where the weights were tuned (mjx_isli/env/rewards.py)
    w_smoothness: float = -0.001  # paper Table I; the L1 change is taken in the paper's action units
    # (+-50 per axis) so that the weight keeps its meaning
    reward_radius: float = 100 * PRECURSOR_UNIT  # m, R_r; paper R_r = 100 units (0.61 m)


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    ctrl_dt: float = 0.05  # s, control step; precursor dt 0.05
    length: int = 1024  # control steps per episode; precursor (the paper's 512 = 50%)
    action_mode: str = "discrete"  # "discrete" (paper, two 11-way heads) or "continuous" (Gaussian PPO)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """The loop between the software and the robots (mjx_isli/env/loop.py): what a real deployment adds to the
    ideal env, on every backend. The paper's robots ran at 10 Hz under motion capture (section IV); the
    defaults are the ideal loop (commands every control step, exact and instant fixes, identical robots),
    with which the env is bit for bit the one without this block. Each value is one episode's, or drawn per
    episode from ``randomise.NAME`` where that range is set."""

    control_period: int = 1  # control steps per controller update, commands held between (zero-order
    # hold): 1 = every step (20 Hz at ctrl_dt 0.05 s), 2 = the paper's 10 Hz loop (section IV)
    obs_latency: int = 0  # control steps from a position fix to its use (observation, controllers, counts)
    act_latency: int = 0  # control steps from a command to its effect at the motors
    position_noise: float = 0.0  # m, std of the Gaussian error of each fix, per robot and axis; chosen
    # here as a scale: motion capture ~0.001 m, overhead-camera tracking 0.01-0.03 m
    dropout: float = 0.0  # probability per robot and control step that a fix is missing (the last is held)
    speed_spread: float = 0.0  # relative per-robot spread s of the speed clip: max_speed x (1 + s u), u
    # uniform in [-1, 1] per robot and episode
    gain_spread: float = 0.0  # relative per-robot spread of the actuation gain: the applied acceleration
    # is the command x (1 + s u), u uniform in [-1, 1] per robot and episode (kinematic, any backend)
    stopped_robots: int = 0  # swarm robots (any of the N, the leader included) that stop responding once
    # per episode: they brake to rest and stay, an obstacle whose interaction count is kept
    stop_window: tuple[float, float] = (0.0, 0.0)  # s, each stopped robot stops at a time uniform in this
    # window of the episode

    @property
    def ideal(self) -> bool:
        """True for the defaults: the env skips the loop entirely."""
        return self == LoopConfig()


@dataclasses.dataclass(frozen=True)
class WheelsConfig:
    """The wheel-level robot (``mjx.robot = "wheels"``, mjx_isli/physics/wheels.py, docs/MECANUM.md).

    Each robot's chassis rests on four mecanum wheels under gravity; the wheels are speed-servoed DC
    gearmotors and drive the robot through MuJoCo's wheel-floor contact (anisotropic pair friction:
    ``mjx.floor_friction`` along the rolling direction, ``roller_friction`` along the rollers' free one).
    Commands go through the TurboPi's chain (mjx_isli/physics/mecanum.py). Each robot is simulated in its own
    MuJoCo world (floor, walls, one robot), vmapped; robots touch through a spring-dashpot on their
    bumpers (physics/wheels.py says why).
    """

    sim_dt: float = 0.01  # s, physics step; ctrl_dt must be a whole multiple; chosen here: MuJoCo's rule
    # of at least two steps per contact time constant (default solref 0.02 s) allows 0.01, and the bumper
    # spring below stays inside its explicit stability bound (docs/MECANUM.md)
    solver_iterations: int = 8  # Newton iterations (elliptic cones); chosen by measurement at robot-robot
    # contact (docs/MECANUM.md, "Solver and step"): two robots driven into each other off-centre for 2 s
    # end 0.05 mm / 0.13 mrad from MJX at 50 iterations at 8, 4.5 mm / 3.7 mrad at 4 (the bumpers' force
    # on a chassis the wheel contacts hold); driving into a wall was converged at 4 already
    ls_iterations: int = 8  # line-search iterations; chosen with the above
    contact_half_length: float = 1e-5  # m, half length of each wheel's contact capsule along its virtual
    # axle; chosen by measurement: MuJoCo's capsule-plane collider puts a contact at each end, and two
    # contacts 2 x this apart grip the floor against the wheel's turning about the vertical (yaw scrub):
    # at 6 mm (the first model) turns reached 0.78 / 0.88 / 0.93 of 0.5 / 1 / 2 rad/s, at 1e-5 m the two
    # coincide (0.992 / 0.995 / 0.996; docs/MECANUM.md)
    roller_friction: float = 0.02  # sliding friction along a roller's free direction, the rollers'
    # rolling resistance; assumption (Ekumen-OS/lekiwi's omniwheel pairs use 0.05; range 0.005-0.05)
    stall_torque: float = 0.1  # N m at the wheel, one motor at full duty and standstill; assumption
    # (TurboPi motor data unpublished; small 1:48 DC gearmotors stall at 0.05-0.3 N m)
    motor_lag: float = 0.02  # s, first-order lag from a duty to the motor's drive (driver and winding);
    # assumption
    armature: float = 1e-4  # kg m^2, rotor inertia reflected through the gearbox, per wheel; assumption
    # (a 1e-7 kg m^2 rotor through a 1:30 to 1:48 gear: 1e-4 to 2.3e-4)
    heading_gain: float = 2.0  # 1/s, yaw hold: commanded turn rate = -gain x heading error; chosen here
    # (a 0.5 s correction, 10 control steps)
    max_turn_rate: float = 1.0  # rad/s, clip of the yaw-hold command; chosen here (126 mm/s of rim
    # speed, a quarter of full duty)
    bumper_time_constant: float = 0.03  # s, robot-robot contact: a critically damped spring-dashpot
    # of this period (stiffness m_red / tau^2); chosen here: MuJoCo's default contact response
    # (solref 0.02 1) slowed to 3 physics steps, inside the explicit coupling's stability bound
    wall_friction: float = 0.1  # robot-wall sliding friction; chosen here: low, as the planar model's
    # frictionless walls (MJX's elliptic cones refuse frictionless condim-1 contacts)
    windup_margin: float = 0.07  # m/s, anti-windup of the velocity command: held within this of the
    # measured velocity (mecanum.windup_bounded_command); chosen by measurement (docs/MECANUM.md): above
    # the command's largest lag in free driving at the task's accelerations (0.063 m/s on the diagonal at
    # the swarm's 0.5 m/s^2 clip, 0.045 m/s forward), so that only a blocked or slowed robot meets it
    integer_duties: bool = True  # True: the SDK's whole-number duties (its resolution, 1% of full speed);
    # False: continuous duties, the ideal chain (for validation, and to measure what resolution costs)
    deadband: float = 0.0  # duty units (of 100): a motor whose |duty| is below this does not drive (the
    # driver's minimum pulse and the motor's start voltage), as the reference robot's motors
    # (reference.deadband; small DC gearmotors on PWM drivers start at 5-20% duty). 0 here: the shipped
    # probers trained without it; a fit (isli fit --params deadband) or randomise.deadband sets it
    static_friction: float = 0.0  # N m, Coulomb friction of each wheel joint (gearbox stiction: a load
    # the motor must overcome; physics/wheels.py stiction_torque), as the reference robot's
    # (reference.static_friction, 0.002 nominal: 2% of the stall torque). It costs a constant wheel speed,
    # the friction over the servo's gain (0.010 m/s of rim speed at 0.002 N m), which the proportional
    # drive cannot make up; the reference robot loses about 0.015 m/s at every commanded speed
    # (docs/MECANUM.md). 0 here, as deadband


@dataclasses.dataclass(frozen=True)
class MjxConfig:
    """MJX robot backend (TurboPi-like mecanum robots): two robot models, ``robot``.

    ``planar`` (mjx_isli/physics/planar.py): planar joints (slide x, slide y, hinge yaw); the drive force is
    mass x acceleration (force mode) or a velocity servo with feedforward (velocity mode), clipped in
    norm to min(motor_force, floor_friction x mass x g); the yaw joint resists with friction torque.
    ``wheels`` (mjx_isli/physics/wheels.py, block ``wheels``): the robots drive through wheel-floor
    contact. Fields marked "planar" apply to the planar model only. docs/MECANUM.md has both.
    """

    robot: str = "planar"  # robot model, "planar" or "wheels"
    sim_dt: float = 0.005  # s, planar: physics step; ctrl_dt must be a whole multiple; chosen here
    robot_mass: float = 0.9  # kg, chassis + wheels; assumption (no published mass; range 0.7-1.2 kg)
    floor_friction: float = 0.8  # wheel-floor sliding friction coefficient (wheels: along the rolling
    # direction), rubber floor mats (paper, section IV); assumption (0.5-1.0)
    solver_iterations: int = 4  # planar: MJX constraint solver iterations; chosen here (validated vs
    # MuJoCo C)
    ls_iterations: int = 4  # planar: MJX line-search iterations; chosen here
    actuation: str = "force"  # planar: "force" (mass x acceleration) or "velocity" (ZOH-integrated command)
    motor_force: float = 3.0  # N, planar: saturation of one robot's planar drive force (norm); assumption:
    # TurboPi motor data unpublished, 3 N = 3.3 m/s^2 at 0.9 kg, 6x the controllers' 0.5 m/s^2 clip
    velocity_time_constant: float = 0.01  # s, planar velocity mode: servo gain = robot_mass / this; chosen
    # here (2 physics steps: stiff, and stable for the explicit force update, gain x sim_dt / m = 0.5)
    max_wheel_speed: float = 0.5  # m/s, wheel rim speed at full duty (wheels: the SDK's duty 100; planar
    # velocity mode: clamp of the integrated velocity command); assumption (TurboPi top speed
    # unpublished), above the prober's 0.3 m/s clip
    bumper_friction: float = 0.5  # robot-robot sliding friction, plastic on plastic; assumption
    contact_pairs_per_robot: int = 4  # planar: robot-robot pairs kept by MJX's broad phase (max_geom_pairs
    # = this x (N + 1)); a planar contact graph has < 3 (N + 1) edges (docs/MECANUM.md); chosen here
    solver: str = "newton"  # constraint solver, "newton" or "cg" (MJX has no PGS); MuJoCo's default.
    # CG at 4 iterations halves the N = 30 constraint solve on CPU but leaves ~12% error in crowded
    # contact forces (measured, docs/PERFORMANCE.md): an opt-in for throughput sweeps, not the default
    jacobian: str = "auto"  # mass-matrix layout, "auto" (sparse from nv >= 60, i.e. N >= 20), "dense" or
    # "sparse"; MuJoCo's default. MJX's constraint Jacobian is dense whatever this says
    wheels: WheelsConfig = WheelsConfig()


@dataclasses.dataclass(frozen=True)
class RandomiseConfig:
    """Per-episode domain randomisation of the MJX robots' physics (``physics.planar.MjxParams``).

    Each field is None (the nominal value, every episode) or a range [lo, hi] drawn uniformly once per
    episode, in ``IsliEnv.reset``, from the episode's own key (so an episode's starts and leader are those
    of the nominal episode of the same key). The axes are those of ``isli sweep``: ``mass`` and
    ``motor_gain`` are every robot's value, and a robot's own value is that times (1 + s u), u uniform in
    [-1, 1] per robot and episode and s the episode's draw of ``mass_spread`` / ``motor_gain_spread``.
    The swarm controller and the prober's force law keep assuming ``mjx.robot_mass`` (the mismatch is what
    ``isli sweep`` measured, docs/RESULTS.md). All None (the default) draws nothing: the env is the nominal
    one, bit for bit. Only the MJX backend has these parameters; the point-mass backend refuses a range.
    Chosen here, after MuJoCo Playground's per-env model randomisation, but redrawn every episode rather
    than fixed per env slot for the whole run, so that no slot trains on one physics only.
    """

    floor_friction: tuple[float, float] | None = None  # wheel-floor friction coefficient; e.g. [0.3, 1.0]
    mass: tuple[float, float] | None = None  # kg, every robot's mass; e.g. [0.7, 1.2] (the TurboPi range
    # assumed in MjxConfig.robot_mass)
    motor_gain: tuple[float, float] | None = None  # actual / commanded drive (planar: force; wheels: supply
    # voltage, scaling the motors' no-load speed and stall torque); e.g. [0.8, 1.2]
    mass_spread: tuple[float, float] | None = None  # relative per-robot spread s of the mass, in [0, 1)
    motor_gain_spread: tuple[float, float] | None = None  # relative per-robot spread of the motor gain
    roller_friction: tuple[float, float] | None = None  # wheels only: friction along the rollers' free
    # direction; e.g. [0.005, 0.05]
    stall_torque: tuple[float, float] | None = None  # N m, wheels only: every motor's stall torque; e.g.
    # [0.05, 0.2]
    deadband: tuple[float, float] | None = None  # duty units, wheels only: every motor's deadband; e.g.
    # [0, 15]
    static_friction: tuple[float, float] | None = None  # N m, wheels only: every wheel joint's Coulomb
    # friction (gearbox stiction); e.g. [0, 0.006]
    # The loop's fields (LoopConfig, any backend), drawn per episode in the same way; an integer field's
    # draw is uniform over the whole numbers of its range, both ends included
    control_period: tuple[float, float] | None = None  # control steps; e.g. [1, 2] (20 Hz or 10 Hz)
    obs_latency: tuple[float, float] | None = None  # control steps; e.g. [0, 2]
    act_latency: tuple[float, float] | None = None  # control steps; e.g. [0, 2]
    position_noise: tuple[float, float] | None = None  # m; e.g. [0, 0.02]
    dropout: tuple[float, float] | None = None  # probability per robot and step; e.g. [0, 0.1]
    speed_spread: tuple[float, float] | None = None  # relative; e.g. [0, 0.2]
    gain_spread: tuple[float, float] | None = None  # relative; e.g. [0, 0.2]
    stopped_robots: tuple[float, float] | None = None  # robots that stop, at most swarm.n_agents; e.g. [0, 1]

    @property
    def active(self) -> dict[str, tuple[float, float]]:
        """The randomised fields and their ranges (empty: the nominal physics and loop)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}

    @property
    def physical(self) -> dict[str, tuple[float, float]]:
        """The randomised physical fields (PHYSICAL_AXES, the MJX robots' parameters) and their ranges."""
        return {k: v for k, v in self.active.items() if k in PHYSICAL_AXES}

    @property
    def loop(self) -> dict[str, tuple[float, float]]:
        """The randomised loop fields (LOOP_AXES) and their ranges."""
        return {k: v for k, v in self.active.items() if k in LOOP_AXES}


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """The reference robot (mjx_isli/physics/reference.py): a MuJoCo C model of the TurboPi that stands in
    for the hardware in sim-to-sim checks (docs/REFERENCE_ROBOT.md): a
    free-jointed rigid chassis on four mecanum wheels whose passive rollers are joints, DC gearmotors with
    lag, deadband and stiction, and rigid robot-robot contact. It differs from the training models in
    structure, not only in parameters. Fields without "_range" are the nominal robot; each ``X_range`` is
    the interval from which ``reference.draw_hidden`` draws the hidden value of X (uniform, per seed), the
    truth that a system-identification fit is scored against.
    """

    sim_dt: float = 0.001  # s, physics step; ctrl_dt must be a whole multiple; chosen by measurement
    # (tests/test_reference.py): halving it moves a 2 s drive-and-collide trajectory by 0.18 mm; at
    # 0.002 s the collision moves it by 1.2 mm
    solver_iterations: int = 50  # Newton iterations, an upper bound: the solver stops at MuJoCo's default
    # tolerance (1e-8) first; chosen by measurement (doubling it changes nothing measurable)
    ls_iterations: int = 50  # line-search iterations, an upper bound as above
    rollers: int = 9  # passive rollers per wheel; assumed, typical 60-65 mm mecanum wheels carry 9-12
    # rollers (no published TurboPi figure); 9 is the fewest whose ellipsoid profile rolls within
    # 0.12 mm of a round wheel (mjx_isli/physics/reference.py, "Rollers")
    roller_radius: float = 0.00975  # m, a roller's largest radius (0.3 x the 32.5 mm wheel radius);
    # chosen by measurement with ``rollers`` (axle-height ripple 0.12 mm; thinner rollers ripple more,
    # fatter ones reach past the wheel's 25 mm width)
    mass: float = 0.9  # kg, whole robot (chassis, wheels, rollers); assumption as mjx.robot_mass (no
    # published mass; range 0.7-1.2 kg)
    wheel_mass: float = 0.04  # kg, one wheel with its rollers; assumption as the wheels model's (a 65 mm
    # plastic mecanum wheel)
    roller_mass: float = 0.002  # kg, one roller; assumption (a 20 mm rubber roller on a pin, 1-4 g)
    roller_damping: float = 1e-6  # N m s/rad, viscous friction of a roller's bearing; assumption
    # (plastic bushings, 1e-7-1e-5): the roller spins freely yet does not rattle
    no_load_speed: float = 0.5  # m/s, rim speed at full duty and no load at motor gain 1; assumption as
    # mjx.max_wheel_speed (TurboPi top speed unpublished)
    stall_torque: float = 0.1  # N m at the wheel, full duty at standstill; assumption as
    # mjx.wheels.stall_torque (small 1:48 DC gearmotors stall at 0.05-0.3 N m)
    motor_lag: float = 0.02  # s, first-order lag from a duty to the motor torque (driver, winding);
    # assumption as mjx.wheels.motor_lag
    armature: float = 1e-4  # kg m^2, rotor inertia through the gearbox, per wheel; assumption as
    # mjx.wheels.armature (1e-4-2.3e-4)
    floor_time_constant: float = 0.02  # s, solref time constant of the roller-floor contact (rubber
    # mats); MuJoCo's default, 20 physics steps; static sinkage 0.15 mm. Measured: at 0.005 s the
    # trajectory of a collision moves by 11 mm when the step is halved
    chassis_friction: float = 0.5  # sliding friction chassis-chassis and chassis-wall, plastic on
    # plastic and on the arena's boards; assumption as mjx.bumper_friction
    floor_friction: float = 0.8  # roller-floor sliding friction, rubber rollers on rubber mats (paper,
    # section IV); assumption as mjx.floor_friction
    floor_friction_range: tuple[float, float] = (0.5, 1.0)  # assumption, rubber on rubber
    motor_gain: float = 1.0  # actual / nominal motor drive (battery voltage: 7.4 V pack from full to low)
    motor_gain_range: tuple[float, float] = (0.85, 1.15)  # per robot; assumption (2S Li-ion 8.4-6.4 V)
    motor_gain_spread: float = 0.0  # relative spread of the four motors of one robot: a motor's gain is the
    # robot's x (1 + s u), u uniform in [-1, 1] per wheel
    motor_gain_spread_range: tuple[float, float] = (0.0, 0.1)  # assumption (cheap gearmotors of one batch
    # differ by 5-10% in no-load speed)
    deadband: float = 5.0  # duty units (of 100): |duty| below this gives no drive (the driver's minimum
    # pulse and the motor's start voltage); assumption
    deadband_range: tuple[float, float] = (0.0, 15.0)  # duty units; assumption (small DC gearmotors on PWM
    # drivers start at 5-20% duty)
    static_friction: float = 0.002  # N m, friction loss of each wheel joint (gearbox stiction), 2% of
    # the stall torque; assumption
    static_friction_range: tuple[float, float] = (0.0, 0.006)  # N m; assumption (0-6% of stall)
    contact_time_constant: float = 0.01  # s, solref time constant of chassis-chassis and chassis-wall
    # contacts (stiffness); chosen by measurement: 1.3 mm penetration in a 0.3 m/s head-on collision with
    # the motors pushing on (0.02 s: 3.3 mm), 10 physics steps
    contact_time_constant_range: tuple[float, float] = (0.008, 0.012)  # s; assumption (hard plastic)
    contact_damping_ratio: float = 1.0  # solref damping ratio of those contacts: 1 is no bounce, lower
    # values give restitution
    contact_damping_ratio_range: tuple[float, float] = (0.3, 1.0)  # assumption (ABS shells bounce a little)
    hidden_seed: int | None = None  # None: the nominal robot above; an integer: the hidden parameters of
    # every robot drawn from this seed (reference.draw_hidden), the same for the whole run, as a lab's
    # robots are: the truth that a fit is scored against


REFERENCE_HIDDEN = ("floor_friction", "motor_gain", "motor_gain_spread", "deadband", "static_friction",
                    "contact_time_constant", "contact_damping_ratio")  # ReferenceConfig fields that
# reference.draw_hidden draws, each from its "_range" field


@dataclasses.dataclass(frozen=True)
class ScenarioConfig:
    arena: ArenaConfig = ArenaConfig()
    swarm: SwarmConfig = SwarmConfig()
    flocking: FlockingConfig = FlockingConfig()
    prober: ProberConfig = ProberConfig()
    reward: RewardConfig = RewardConfig()
    episode: EpisodeConfig = EpisodeConfig()
    mjx: MjxConfig = MjxConfig()
    loop: LoopConfig = LoopConfig()
    randomise: RandomiseConfig = RandomiseConfig()
    reference: ReferenceConfig = ReferenceConfig()

    def __post_init__(self):
        validate(self)

    def with_overrides(self, overrides: Mapping[str, Any] | None = None, **kwargs: Any) -> ScenarioConfig:
        """A copy with overrides, nested ({"swarm": {"n_agents": 10}}) or dotted ({"swarm.n_agents": 10})."""
        merged = dict(overrides or {})
        merged.update(kwargs)
        return from_dict(merged, base=self)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


ACTION_MODES = ("discrete", "continuous")
ACTUATION_MODES = ("force", "velocity")
ROBOT_MODELS = ("planar", "wheels")
POOLINGS = ("flatten", "attention", "relational")  # network.pooling: the paper's flattening, attention over
# the agents, or relations among them before it (pooling.py)
SOLVERS = ("newton", "cg")  # the constraint solvers MJX implements (mujoco.mjx types.SolverType)
JACOBIANS = ("auto", "dense", "sparse")


MAX_MAGNITUDE = 1e6  # largest |value| of a float field: a product of six such values stays inside
# float32's range (3.4e38), in which the env computes; chosen here (every default is below 1e3)
MAX_INT = 2**31 - 1  # int32, the integer type of the env's arrays
MAX_EPISODE_LENGTH = 1_000_000  # control steps, 14 h at ctrl_dt 0.05 s; chosen here: far beyond any
# experiment, and the evaluation's per-chunk loop stays small


def _check(cond: bool, field: str, allowed: str, value: Any) -> None:
    if not cond:
        raise ValueError(f"config field {field}={value!r} is invalid: must be {allowed}")


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _number(x: Any) -> bool:
    """A finite real number (not a bool) of magnitude at most MAX_MAGNITUDE."""
    return _finite(x) and abs(x) <= MAX_MAGNITUDE


def _typed(value: Any, kind: str, field: str) -> Any:
    """``value`` in the form that a field annotated ``kind`` holds (an int for a float becomes a float,
    a list for a pair a tuple), or ValueError naming ``field``: a string, a bool or a list where a number
    belongs, a bool where an integer does, and numbers outside the float32-safe range are refused."""
    base = kind.removesuffix(" | None")
    if value is None and base != kind:
        return None
    if base == "float":
        _check(_number(value), field, f"a finite number of magnitude <= {MAX_MAGNITUDE:g}", value)
        return float(value)
    if base == "int":
        _check(isinstance(value, int) and not isinstance(value, bool) and abs(value) <= MAX_INT, field,
               "an integer", value)
        return value
    if base == "bool":
        _check(isinstance(value, bool), field, "true or false", value)
        return value
    if base == "str":
        _check(isinstance(value, str), field, "a string", value)
        return value
    if base == "tuple[float, float]":
        _check(isinstance(value, list | tuple) and len(value) == 2 and all(_number(x) for x in value), field,
               f"None or a range [lo, hi] of two finite numbers of magnitude <= {MAX_MAGNITUDE:g}", value)
        return tuple(float(x) for x in value)
    raise TypeError(f"config field {field} has a type ({kind}) that _typed does not check")


def check_temperature(temperature: Any, field: str = "temperature") -> None:
    """ValueError naming ``field`` unless ``temperature`` is a finite number > 0: a sampling temperature,
    of the JAX prober (``probers/network.py``, as ``--temperature``) and of the numpy one
    (``deploy/numpy_policy.py``)."""
    if not (_finite(temperature) and temperature > 0):
        raise ValueError(f"{field}={temperature!r} is invalid: must be a finite number > 0")


def check_commit(threshold: Any) -> None:
    """ValueError unless ``threshold`` is a probability in (0, 1]: the leader head's commit threshold, of
    the JAX prober (``probers/network.CommitProber``, as ``--commit``) and of the numpy one
    (``deploy/numpy_policy.CommitPolicy``)."""
    if not (_finite(threshold) and 0.0 < threshold <= 1.0):
        raise ValueError(f"--commit={threshold!r} is invalid: a probability in (0, 1]")


def validate(cfg: ScenarioConfig) -> None:
    """Raise ValueError naming the first invalid field."""
    positive = {
        "arena.width": cfg.arena.width,
        "arena.height": cfg.arena.height,
        "arena.corner_margin": cfg.arena.corner_margin,
        "swarm.spawn_spacing": cfg.swarm.spawn_spacing,
        "swarm.max_speed": cfg.swarm.max_speed,
        "swarm.max_accel": cfg.swarm.max_accel,
        "flocking.length_unit": cfg.flocking.length_unit,
        "flocking.spacing": cfg.flocking.spacing,
        "flocking.sigma_eps": cfg.flocking.sigma_eps,
        "flocking.phi_a": cfg.flocking.phi_a,
        "flocking.phi_b": cfg.flocking.phi_b,
        "flocking.leader_speed": cfg.flocking.leader_speed,
        "prober.sensing_radius": cfg.prober.sensing_radius,
        "prober.repulsion_min_distance": cfg.prober.repulsion_min_distance,
        "prober.interaction_radius": cfg.prober.interaction_radius,
        "prober.max_speed": cfg.prober.max_speed,
        "prober.max_accel": cfg.prober.max_accel,
        "reward.reward_radius": cfg.reward.reward_radius,
        "episode.ctrl_dt": cfg.episode.ctrl_dt,
    }
    for name, v in positive.items():
        _check(_finite(v) and v > 0, name, "a finite number > 0", v)
    non_negative = {
        "swarm.spawn_jitter": cfg.swarm.spawn_jitter,
        "prober.spawn_half_width": cfg.prober.spawn_half_width,
        "prober.repulsion_gain": cfg.prober.repulsion_gain,
        "flocking.w_alpha": cfg.flocking.w_alpha,
        "flocking.c_alpha": cfg.flocking.c_alpha,
        "flocking.w_leader": cfg.flocking.w_leader,
        "flocking.c1_leader": cfg.flocking.c1_leader,
        "flocking.c2_leader": cfg.flocking.c2_leader,
        "flocking.k_lp": cfg.flocking.k_lp,
        "flocking.k_li": cfg.flocking.k_li,
        "flocking.integral_limit": cfg.flocking.integral_limit,
        "flocking.k_la": cfg.flocking.k_la,
        "flocking.k_lv": cfg.flocking.k_lv,
    }
    for name, v in non_negative.items():
        _check(_finite(v) and v >= 0, name, "a finite number >= 0", v)
    for name, v in {
        "reward.w_belief": cfg.reward.w_belief,
        "reward.w_alignment": cfg.reward.w_alignment,
        "reward.w_distance": cfg.reward.w_distance,
        "reward.w_smoothness": cfg.reward.w_smoothness,
    }.items():
        _check(_finite(v), name, "a finite number", v)
    n = cfg.swarm.n_agents
    _check(isinstance(n, int) and not isinstance(n, bool) and 2 <= n <= 256, "swarm.n_agents",
           "an integer in [2, 256]", n)
    if cfg.swarm.leader is not None:
        _check(isinstance(cfg.swarm.leader, int) and 0 <= cfg.swarm.leader < n, "swarm.leader",
               f"None or an integer in [0, {n - 1}] (n_agents={n})", cfg.swarm.leader)
    _check(cfg.flocking.range_ratio > 1.0 and _finite(cfg.flocking.range_ratio), "flocking.range_ratio",
           "a finite number > 1", cfg.flocking.range_ratio)
    _check(_finite(cfg.flocking.bump_h) and 0.0 <= cfg.flocking.bump_h < 1.0, "flocking.bump_h",
           "a number in [0, 1)", cfg.flocking.bump_h)
    bins = cfg.prober.action_bins
    _check(isinstance(bins, int) and bins >= 2, "prober.action_bins", "an integer >= 2", bins)
    _check(isinstance(cfg.episode.length, int) and 2 <= cfg.episode.length <= MAX_EPISODE_LENGTH,
           "episode.length", f"an integer in [2, {MAX_EPISODE_LENGTH}] (the paper's statistics read the "
           "episode's last half)", cfg.episode.length)
    _check(cfg.episode.action_mode in ACTION_MODES, "episode.action_mode", f"one of {ACTION_MODES}",
           cfg.episode.action_mode)
    _validate_mjx(cfg)
    _validate_loop(cfg)
    _validate_randomise(cfg.randomise)
    _validate_reference(cfg.reference, cfg.episode.ctrl_dt)
    half_free = min(cfg.arena.width, cfg.arena.height) / 2
    _check(cfg.arena.corner_margin < half_free, "arena.corner_margin",
           f"< half the arena's shorter side ({half_free:.3f} m)", cfg.arena.corner_margin)
    _check(cfg.prober.spawn_half_width < half_free, "prober.spawn_half_width",
           f"< half the arena's shorter side ({half_free:.3f} m)", cfg.prober.spawn_half_width)


def _validate_mjx(cfg: ScenarioConfig) -> None:
    m = cfg.mjx
    for name, v in {"mjx.sim_dt": m.sim_dt, "mjx.robot_mass": m.robot_mass,
                    "mjx.floor_friction": m.floor_friction, "mjx.motor_force": m.motor_force,
                    "mjx.velocity_time_constant": m.velocity_time_constant,
                    "mjx.max_wheel_speed": m.max_wheel_speed}.items():
        _check(_finite(v) and v > 0, name, "a finite number > 0", v)
    _check(_finite(m.bumper_friction) and m.bumper_friction >= 0, "mjx.bumper_friction",
           "a finite number >= 0", m.bumper_friction)
    ratio = cfg.episode.ctrl_dt / m.sim_dt
    _check(abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1, "mjx.sim_dt",
           f"a divisor of episode.ctrl_dt={cfg.episode.ctrl_dt} (ctrl_dt / sim_dt a whole number)", m.sim_dt)
    _check(m.velocity_time_constant >= m.sim_dt, "mjx.velocity_time_constant",
           f">= mjx.sim_dt={m.sim_dt} (the explicit servo update is unstable below)",
           m.velocity_time_constant)
    for name, v in {"mjx.solver_iterations": m.solver_iterations, "mjx.ls_iterations": m.ls_iterations,
                    "mjx.contact_pairs_per_robot": m.contact_pairs_per_robot}.items():
        _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, name, "an integer >= 1", v)
    _check(m.actuation in ACTUATION_MODES, "mjx.actuation", f"one of {ACTUATION_MODES}", m.actuation)
    _check(m.solver in SOLVERS, "mjx.solver", f"one of {SOLVERS}", m.solver)
    _check(m.jacobian in JACOBIANS, "mjx.jacobian", f"one of {JACOBIANS}", m.jacobian)
    _check(m.robot in ROBOT_MODELS, "mjx.robot", f"one of {ROBOT_MODELS}", m.robot)
    if m.robot == "wheels":  # the planar model's actuation modes do not exist on wheels: refuse, not ignore
        _check(m.actuation == "force", "mjx.actuation",
               "left at 'force' with mjx.robot=wheels (the wheel motors are speed servos, mjx.wheels)",
               m.actuation)
    _validate_wheels(m.wheels, cfg.episode.ctrl_dt)
    if m.robot == "wheels":
        _check(wheels_drive_works(m.floor_friction, m.wheels.roller_friction), "mjx.floor_friction",
               f">= {WHEELS_MIN_GRIP_RATIO:g} x mjx.wheels.roller_friction={m.wheels.roller_friction:g} on "
               "the wheels robot (below it the rollers' drag stalls mecanum drive: docs/MECANUM.md)",
               m.floor_friction)
    stiction = cfg.randomise.static_friction
    if stiction is not None and _finite(stiction[-1]):
        _check(stiction[-1] * m.wheels.sim_dt <= MAX_STICTION_IMPULSE, "randomise.static_friction",
               f"a range up to {MAX_STICTION_IMPULSE:g} N m s / mjx.wheels.sim_dt={m.wheels.sim_dt} (the "
               "explicit friction torque's stability)", list(stiction))
    if m.robot != "wheels":
        for name in WHEEL_AXES:
            _check(getattr(cfg.randomise, name) is None, f"randomise.{name}",
                   "None unless mjx.robot=wheels (the planar robot has no such parameter)",
                   getattr(cfg.randomise, name))


MAX_STICTION_IMPULSE = 1.1e-4  # N m s, the wheels robot's gearbox friction times its physics step at most:
# the explicit, regularised torque is stable below 2 x STICTION_SLIP (0.5 rad/s) x the wheel's inertia
# (1.17e-4 kg m^2 with the rotor's, from the compiled model) = 1.17e-4 N m s (physics/wheels.py), rounded
# down: 0.011 N m at sim_dt 0.01 s, past reference.static_friction_range's 0.006
WHEELS_MIN_GRIP_RATIO = 2.0  # floor friction / roller friction below which the wheels robot's mecanum
# drive stalls; chosen by measurement (docs/MECANUM.md, "Where mecanum drive stops";
# results/validate_wheels/2026-12-25-a7acc22): at a ratio of 2 a 0.3 m/s command keeps 0.77 of its
# speed forward and 0.90 on the diagonal (the reference robot 0.89 and 0.92), at 1.5 0.66 and 0.45, at 1
# 0.47 and 0.01: the model's rollers are a sliding friction, which the grip must beat


def wheels_drive_works(floor_friction: float, roller_friction: float) -> bool:
    """Whether the wheels robot's mecanum drive works at this grip and roller friction: floor friction at
    least WHEELS_MIN_GRIP_RATIO times the rollers' (what ``isli sweep`` and ``randomise`` ranges on the
    wheels robot should keep to)."""
    return floor_friction >= WHEELS_MIN_GRIP_RATIO * roller_friction


def _validate_wheels(w: WheelsConfig, ctrl_dt: float) -> None:
    for name in ("sim_dt", "roller_friction", "stall_torque", "motor_lag", "armature", "max_turn_rate",
                 "bumper_time_constant", "wall_friction", "windup_margin", "contact_half_length"):
        v = getattr(w, name)
        _check(_finite(v) and v > 0, f"mjx.wheels.{name}", "a finite number > 0", v)
    _check(_finite(w.heading_gain) and w.heading_gain >= 0, "mjx.wheels.heading_gain", "a finite number >= 0",
           w.heading_gain)
    _check(isinstance(w.integer_duties, bool), "mjx.wheels.integer_duties", "true or false", w.integer_duties)
    _check(_finite(w.deadband) and 0 <= w.deadband < 100, "mjx.wheels.deadband",
           "a finite number in [0, 100) duty units", w.deadband)
    _check(_finite(w.static_friction) and 0 <= w.static_friction * w.sim_dt <= MAX_STICTION_IMPULSE,
           "mjx.wheels.static_friction", f"a finite number >= 0 N m, at most {MAX_STICTION_IMPULSE:g} N m s "
           f"/ mjx.wheels.sim_dt={w.sim_dt} (the explicit friction torque's stability)", w.static_friction)
    for name in ("solver_iterations", "ls_iterations"):
        v = getattr(w, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, f"mjx.wheels.{name}",
               "an integer >= 1", v)
    _check(w.contact_half_length <= 0.01, "mjx.wheels.contact_half_length",
           "<= 0.01 m (inside the 25 mm wheel's width)", w.contact_half_length)
    ratio = ctrl_dt / w.sim_dt
    _check(abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1, "mjx.wheels.sim_dt",
           f"a divisor of episode.ctrl_dt={ctrl_dt} (ctrl_dt / sim_dt a whole number)", w.sim_dt)
    _check(w.bumper_time_constant >= 2 * w.sim_dt, "mjx.wheels.bumper_time_constant",
           f">= 2 x mjx.wheels.sim_dt={w.sim_dt} (the explicit spring-dashpot is unstable below)",
           w.bumper_time_constant)


def _validate_reference(r: ReferenceConfig, ctrl_dt: float) -> None:
    _check(r.hidden_seed is None or (isinstance(r.hidden_seed, int) and not isinstance(r.hidden_seed, bool)
                                      and r.hidden_seed >= 0),
           "reference.hidden_seed", "null or an integer >= 0", r.hidden_seed)
    for name in ("sim_dt", "roller_radius", "mass", "wheel_mass", "roller_mass", "no_load_speed",
                 "stall_torque", "motor_lag", "armature", "floor_time_constant"):
        v = getattr(r, name)
        _check(_finite(v) and v > 0, f"reference.{name}", "a finite number > 0", v)
    for name in ("roller_damping", "chassis_friction"):
        v = getattr(r, name)
        _check(_finite(v) and v >= 0, f"reference.{name}", "a finite number >= 0", v)
    for name in ("solver_iterations", "ls_iterations"):
        v = getattr(r, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, f"reference.{name}",
               "an integer >= 1", v)
    _check(isinstance(r.rollers, int) and not isinstance(r.rollers, bool) and 3 <= r.rollers <= 32,
           "reference.rollers", "an integer in [3, 32]", r.rollers)
    _check(r.roller_radius < 0.5 * 0.0325, "reference.roller_radius",
           "< half the 0.0325 m wheel radius (the rollers sit on a hub)", r.roller_radius)
    _check(r.rollers * r.roller_mass < r.wheel_mass, "reference.roller_mass",
           f"< reference.wheel_mass / reference.rollers = {r.wheel_mass / r.rollers:g} kg", r.roller_mass)
    _check(4 * r.wheel_mass < r.mass, "reference.wheel_mass", f"< reference.mass / 4 = {r.mass / 4:g} kg",
           r.wheel_mass)
    ratio = ctrl_dt / r.sim_dt
    _check(abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1, "reference.sim_dt",
           f"a divisor of episode.ctrl_dt={ctrl_dt} (ctrl_dt / sim_dt a whole number)", r.sim_dt)
    for name in ("floor_time_constant", "contact_time_constant"):
        _check(getattr(r, name) >= 2 * r.sim_dt, f"reference.{name}",
               f">= 2 x reference.sim_dt={r.sim_dt} (MuJoCo's soft contacts need two steps per time "
               "constant)",
               getattr(r, name))
    limits = {  # name -> (lowest, whether included, highest, whether included, meaning of the bounds)
        "floor_friction": (0.0, False, None, False, "> 0"),
        "motor_gain": (0.0, False, None, False, "> 0"),
        "motor_gain_spread": (0.0, True, 1.0, False, "in [0, 1)"),
        "deadband": (0.0, True, 100.0, False, "in [0, 100) duty units"),
        "static_friction": (0.0, True, None, False, ">= 0 N m"),
        "contact_time_constant": (2 * r.sim_dt, True, None, False, f">= 2 x reference.sim_dt={r.sim_dt} s"),
        "contact_damping_ratio": (0.0, False, None, False, "> 0"),
    }
    for name, (lo, lo_in, hi, hi_in, words) in limits.items():
        def ok(v, lo=lo, lo_in=lo_in, hi=hi, hi_in=hi_in):
            return (_finite(v) and (v >= lo if lo_in else v > lo)
                    and (hi is None or (v <= hi if hi_in else v < hi)))
        v, rng = getattr(r, name), getattr(r, f"{name}_range")
        _check(ok(v), f"reference.{name}", f"a finite number {words}", v)
        shown = list(rng)
        _check(len(rng) == 2 and ok(rng[0]) and ok(rng[1]) and rng[0] <= rng[1], f"reference.{name}_range",
               f"a range [lo, hi], lo <= hi, of numbers {words}", shown)
        _check(rng[0] <= v <= rng[1], f"reference.{name}", f"inside reference.{name}_range={shown}", v)


# The MJX robots' per-env physical parameters, the fields of RandomiseConfig and the axes of isli sweep:
# name -> (lowest allowed value, whether the bound is included, highest allowed value or None, meaning)
PHYSICAL_AXES = {
    "floor_friction": (0.0, False, None, "wheel-floor sliding friction coefficient"),
    "mass": (0.0, False, None, "every robot's true mass, kg"),
    "motor_gain": (0.0, False, None, "every robot's actual / commanded drive (force or motor voltage)"),
    "mass_spread": (0.0, True, 1.0, "per-robot mass drawn from mass x [1 - s, 1 + s]"),
    "motor_gain_spread": (0.0, True, 1.0, "per-robot gain drawn from motor_gain x [1 - s, 1 + s]"),
    "roller_friction": (0.0, False, None, "wheels: friction along the rollers' free direction"),
    "stall_torque": (0.0, False, None, "wheels: every motor's stall torque, N m"),
    "deadband": (0.0, True, 100.0, "wheels: duty units below which a motor does not drive"),
    "static_friction": (0.0, True, None, "wheels: each wheel joint's Coulomb friction (stiction), N m"),
}
WHEEL_AXES = ("roller_friction", "stall_torque", "deadband", "static_friction")  # the wheels robot's alone


MAX_CONTROL_PERIOD = 20  # control steps (1 s at ctrl_dt 0.05 s); chosen here: slower loops do not flock
MAX_LATENCY = 10  # control steps (0.5 s at ctrl_dt 0.05 s); chosen here: the ring buffers hold this + 1
# fixes and commands per robot, and a ROS 2 loop's delay is a few steps (the paper's 10 Hz: 0.1 s a step)
# The loop's fields (LoopConfig) that randomise.NAME may range over: name -> (lowest allowed value,
# highest allowed value, whether the highest is included, whether whole numbers only)
LOOP_AXES = {
    "control_period": (1, MAX_CONTROL_PERIOD, True, True),
    "obs_latency": (0, MAX_LATENCY, True, True),
    "act_latency": (0, MAX_LATENCY, True, True),
    "position_noise": (0.0, 1.0, True, False),
    "dropout": (0.0, 1.0, False, False),
    "speed_spread": (0.0, 1.0, False, False),
    "gain_spread": (0.0, 1.0, False, False),
    "stopped_robots": (0, 256, True, True),  # robots: the largest swarm.n_agents; at most the scenario's N
}


def loop_bound(name: str) -> tuple[str, Any]:
    """(the allowed values in words, a predicate) of loop field ``name``."""
    low, high, closed, whole = LOOP_AXES[name]
    words = (f"{'an integer' if whole else 'a number'} in [{low}, {high}{']' if closed else ')'}"
             + (" (m)" if name == "position_noise" else ""))

    def ok(v: Any) -> bool:
        if not _finite(v) or (whole and float(v) != int(v)):
            return False
        return low <= v and (v <= high if closed else v < high)

    return words, ok


def _validate_loop(cfg: ScenarioConfig) -> None:
    lp, n = cfg.loop, cfg.swarm.n_agents
    for name, (_, _, _, whole) in LOOP_AXES.items():
        v = getattr(lp, name)
        words, ok = loop_bound(name)
        _check(ok(v) and (isinstance(v, int) or not whole), f"loop.{name}", words, v)
    _check(isinstance(lp.stopped_robots, int) and 0 <= lp.stopped_robots <= n, "loop.stopped_robots",
           f"an integer in [0, {n}] (swarm.n_agents)", lp.stopped_robots)
    stopping = cfg.randomise.stopped_robots  # its form is checked with the other ranges
    if isinstance(stopping, tuple) and len(stopping) == 2 and _finite(stopping[1]):
        _check(stopping[1] <= n, "randomise.stopped_robots",
               f"a range of integers in [0, {n}] (swarm.n_agents)", list(stopping))
    duration = cfg.episode.length * cfg.episode.ctrl_dt
    lo, hi = lp.stop_window
    _check(_finite(lo) and _finite(hi) and 0.0 <= lo <= hi < duration, "loop.stop_window",
           f"a window [t0, t1] of seconds with 0 <= t0 <= t1 < the episode's {duration:g} s",
           list(lp.stop_window))


def axis_bound(name: str) -> tuple[str, Any]:
    """(the allowed range in words, a predicate) of physical axis ``name``'s values."""
    low, closed, high, _ = PHYSICAL_AXES[name]
    words = f"{'>=' if closed else '>'} {low}" + ("" if high is None else f" and < {high}")
    return words, lambda v: _finite(v) and (v >= low if closed else v > low) and (high is None or v < high)


def _validate_randomise(r: RandomiseConfig) -> None:
    for name, rng in r.active.items():
        field, shown = f"randomise.{name}", list(rng) if isinstance(rng, tuple) else rng  # as --set gives it
        _check(isinstance(rng, tuple) and len(rng) == 2 and all(_finite(v) for v in rng), field,
               "None or a range [lo, hi] of two finite numbers", shown)
        _check(rng[0] <= rng[1], field, "a range [lo, hi] with lo <= hi", shown)
        words, ok = axis_bound(name) if name in PHYSICAL_AXES else loop_bound(name)
        _check(ok(rng[0]) and ok(rng[1]), field, f"a range of values {words}", shown)


def _build(cls: type, values: Mapping[str, Any], base: Any, path: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        where = f"config block '{path.rstrip('.')}'" if path else "config"
        raise ValueError(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(fields)}")
    kwargs = {}
    for name in fields:
        current = getattr(base, name)
        if name not in values:
            kwargs[name] = current
            continue
        v = values[name]
        if dataclasses.is_dataclass(current):
            if not isinstance(v, Mapping):
                raise ValueError(f"config block '{path + name}' must be a mapping, got {type(v).__name__}")
            kwargs[name] = _build(type(current), v, current, f"{path}{name}.")
        else:  # JSON (checkpoint metadata, --set) has ints for floats and lists for tuples
            kwargs[name] = _typed(v, fields[name].type, path + name)
    if cls is ScenarioConfig:
        return cls(**kwargs)
    return dataclasses.replace(base, **kwargs)


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in flat.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"config key '{key}' conflicts with a value set for '{p}'")
        if isinstance(v, Mapping):
            node.setdefault(parts[-1], {}).update(v)
        else:
            node[parts[-1]] = v
    return out


def from_dict(values: Mapping[str, Any], base: ScenarioConfig | None = None) -> ScenarioConfig:
    """Build a validated ScenarioConfig from nested and/or dotted keys over ``base`` (default config)."""
    base = base if base is not None else ScenarioConfig()
    return _build(ScenarioConfig, _nest(values), base, "")


def default_config(n_agents: int = 6, **overrides: Any) -> ScenarioConfig:
    """The paper's real-robot scenario, with ``n_agents`` swarm members."""
    return from_dict({"swarm.n_agents": n_agents, **overrides})
