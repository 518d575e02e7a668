"""The prober as a node, without its transport: robot poses in; a body-frame velocity command and the
belief over the leader out, once a control period (``isli serve`` puts DDS around it: mjx_isli/deploy/dds.py).

NumPy only (it runs on the robot): the policy is an export's ``numpy_policy.NumpyPolicy``. One ``tick``:

    poses       the newest accepted pose of every robot (swarm 0 .. N-1, the prober N), world frame,
                origin at the arena's centre (the frame the policy was trained in)
    guard       a robot never seen, or none for ``stale_after`` seconds: command zero, say why, and
                reset the velocity integral (the robot stops); the policy resumes where it was. A policy
                step that raises or gives a non-finite command is a fault: command zero, counted
                (``faults``), the carry kept from the step before; the node never exits on its input
    policy      obs = the swarm relative to the prober, then the prober (observations.observe) -> the
                world-frame acceleration of the chosen action (NumpyPolicy.accel)
    integral    v <- clip_speed(v + a T), T = 1 / rate: the zero-order hold of the acceleration over the
                period (NumpyPolicy.velocity_command), as the point mass integrates it
    arena       each axis of v bounded so the next position stays ``wall_margin`` inside the arena
    body frame  (u, v) = R(-yaw) v_world (mecanum.world_to_body), omega = mecanum.heading_hold(yaw): a
                mecanum base translates in any direction without turning, and holds heading 0 as every
                simulated robot does (gain and limit ``heading_gain``, ``max_turn_rate``: cfg.mjx.wheels);
                the yaw from the pose's quaternion
    reachable   scaled into the TurboPi's diamond (mecanum.reachable) and given as the SDK's duties
    belief      interaction counts within R of the prober (prober.interactions), Q = softmax(counts)
    estimate    an export with a leader head (network.leader_head): its P(leader = i | poses so far),
                the posterior that ``isli eval --commit`` and ``isli calibrate`` read

What starts a tick is the transport's (dds.py, as ``ServeConfig.tick`` says): a wall-clock timer, or the
poses themselves, once a period of their own clock (``PoseGate``); a period in which no fresh set of poses
came is then a ``hold``: the guard, else the last command again, the policy not stepped.

Bad input never raises inside the loop. A pose is dropped where it

    is non-finite or has no valid quaternion                                        "nan <robot>"
    lies more than ``arena_margin`` outside the arena (the export's, obs_high)      "arena <robot>"
    is stamped more than ``max_clock_ahead_s`` ahead of ``ros_time`` (the system    "future <robot>"
    clock, which ROS 2 stamps with; a graph on simulated time stamps behind it)
    is not newer than the one held (out of order or repeated)                       "order <robot>"
    names an unknown robot                                                          "robot <robot>"

and a PoseArray of the wrong length is dropped whole ("array size"); the first of each kind is logged as
one line (``log``), the rest counted (``rejected``). A robot whose last pose is older than
``stale_after_s`` is resynchronised: its next pose is taken whatever its stamp (counted, ``resynced``),
so that one pose stamped ahead of its stream, which the clock bound let through, holds it back for at most
that long. What cannot run at all (a swarm size the export does not take, a rate the policy cannot keep)
is a ValueError before the loop starts.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections import Counter
from collections.abc import Callable

import numpy as np

from mjx_isli.config import MjxConfig, ProberConfig, WheelsConfig
from mjx_isli.deploy.numpy_policy import CommitPolicy, NumpyPolicy
from mjx_isli.evaluation import calibration
from mjx_isli.physics import mecanum

RATE_HZ = 10.0  # Hz, the command rate; paper section IV: the robots' 10 Hz loop under motion capture
STALE_AFTER_S = 0.5  # s, a pose older than this stops the prober; chosen here: 5 periods at 10 Hz
WALL_MARGIN = 0.1  # m, half the TurboPi's footprint kept from the walls (physics/pointmass.py BODY_RADIUS)
ARENA_MARGIN = 0.3  # m, how far outside the arena's walls a pose may lie and still be taken; chosen here:
# three half footprints (WALL_MARGIN): a robot's centre stays WALL_MARGIN inside a wall and motion capture
# errs by millimetres, so a pose this far out is a frame or unit error or a forged message, not a robot
MAX_CLOCK_AHEAD_S = 1.0  # s, how far a stamp may be ahead of this host's clock; chosen here: hosts on NTP
# or chrony agree to milliseconds, a second leaves room for a loosely synchronised motion-capture host
RATE_BUDGET = 0.5  # share of the period the policy step may take (p90), the rest is the transport's; chosen
# here
RATE_PROBE_STEPS = 20  # policy steps timed before the loop starts (check_rate)
TICK_MODES = ("pose", "timer")  # what starts a tick (dds.py's module docstring says how each runs)
TICK = "pose"


@dataclasses.dataclass(frozen=True)
class ServeConfig:
    rate_hz: float = RATE_HZ
    stale_after_s: float = STALE_AFTER_S
    interaction_radius: float = ProberConfig.interaction_radius  # m, R of eq 5; the training scenario's
    max_wheel_speed: float = MjxConfig.max_wheel_speed  # m/s, rim speed at duty 100; the MJX wheel model's
    wall_margin: float = WALL_MARGIN
    arena_margin: float = ARENA_MARGIN
    max_clock_ahead_s: float = MAX_CLOCK_AHEAD_S
    heading_gain: float = WheelsConfig.heading_gain  # 1/s, the simulated robots' yaw hold (heading_hold)
    max_turn_rate: float = WheelsConfig.max_turn_rate  # rad/s, its clip
    tick: str = TICK  # what starts a tick, one of TICK_MODES (the transport's loop reads it)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclasses.dataclass(frozen=True)
class Tick:
    """One control period's output."""

    twist: tuple[float, float, float]  # (u, v, omega): m/s forward, m/s left, rad/s counter-clockwise
    duties: np.ndarray  # (4,) float, the SDK's motor duties (fl, fr, rl, rr), whole numbers in [-100, 100]
    velocity: np.ndarray  # (2,) float32, m/s, the commanded world-frame velocity
    belief: np.ndarray  # (N,) float32, softmax of the interaction counts
    counts: np.ndarray  # (N,) int64, interactions so far
    stamp: float  # s, the newest pose stamp the command was computed from (-1 when none)
    status: str  # "ok", or why the command is zero (the line logged when it changed)
    stepped: bool  # whether the policy ran this tick
    estimate: np.ndarray | None = None  # (N,) float32, the leader head's posterior after the policy's last
    # step (held while the command is zero); None for an export without the head, or before its first step


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """The heading (rad, counter-clockwise from the world x axis) of a quaternion; NaN if it has no
    direction (a zero or non-finite quaternion)."""
    norm = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(norm) and norm > 1e-12):
        return math.nan
    return math.atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)  # any scale


def to_world(u: float, v: float, yaw: float) -> np.ndarray:
    """Inverse of ``mecanum.world_to_body``: (forward, left) of a robot heading ``yaw`` -> world (2,)
    float32."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * u - s * v, s * u + c * v], np.float32)


def _belief(counts: np.ndarray) -> np.ndarray:
    """interaction.leader_belief in NumPy: (N,) -> (N,) float32."""
    return calibration.softmax(counts).astype(np.float32)


def check_swarm(policy: NumpyPolicy, n_agents: int) -> None:
    """ValueError where the export cannot take a swarm of ``n_agents`` (a flattened one takes its own N)."""
    if n_agents < 1:
        raise ValueError(f"--n={n_agents} is invalid: the swarm needs at least one robot")
    if not policy.any_n and n_agents != policy.n_agents:
        raise ValueError(f"--n={n_agents}: the export {policy.name} takes a swarm of N={policy.n_agents} "
                         "only (its network flattens the rows; an attention-pooled or relational export "
                         "takes any N)")


def step_times(policy: NumpyPolicy, n_agents: int, steps: int = RATE_PROBE_STEPS) -> np.ndarray:
    """(steps,) float64, s: the wall time of each of ``steps`` policy steps on a synthetic swarm of
    ``n_agents`` (uniform positions in [-1, 1] m)."""
    rng = np.random.default_rng(0)
    carry, out = policy.init_carry(), []
    for k in range(steps):
        obs = rng.uniform(-1.0, 1.0, (n_agents + 1, 2)).astype(np.float32)
        t0 = time.perf_counter()
        carry, _ = policy.act(carry, obs, k == 0)
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def check_rate(step_s: np.ndarray, rate_hz: float, time_scale: float = 1.0) -> None:
    """ValueError where the policy's measured step times ``step_s`` (s) cannot keep ``rate_hz`` (Hz, in
    the served clock; the wall clock runs ``time_scale`` times faster): their p90 above ``RATE_BUDGET`` of
    the wall period."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"--rate={rate_hz} is invalid: must be a finite number of Hz > 0")
    budget = RATE_BUDGET / (rate_hz * time_scale)
    p90 = float(np.percentile(step_s, 90))
    if p90 > budget:
        raise ValueError(f"--rate={rate_hz} Hz (x{time_scale} time scale) cannot be kept: the policy step "
                         f"takes {1e3 * p90:.2f} ms (p90 of {len(step_s)}), more than {RATE_BUDGET:.0%} of "
                         f"the {1e3 / (rate_hz * time_scale):.1f} ms period")


class PoseGate:
    """When a pose-driven loop steps the policy: on the first complete set of poses stamped in a new period
    of a grid of ``period`` s laid on the poses' own clock (their stamps), so that it steps once a period
    whatever the pose rate, on the pose that arrives, and the period it integrates over (1 / rate) is the
    time between the fixes it acts on.

    A set's stamp is its oldest pose's (``stamps.min()``): with one topic per robot the set is complete when
    the last robot of a frame arrives, and a pose stamped ahead of its stream (which the node's clock bound
    let through) moves nothing. The grid is laid at the first set, half a period before its stamp, so that a
    stream at the rate lies mid-period and its stamps may jitter by up to half a period either way; from a
    faster stream the first set after each boundary is taken (every k-th of a stream k times the rate). A set
    stamped more than a period before the one last taken (a robot resynchronised, the stream restarted)
    lays the grid anew on itself. ``skipped``: the periods of the grid that passed with no set before the
    one taken (0 at a new grid)."""

    def __init__(self, period: float):
        self.period = period  # s, of the poses' clock
        self.next: float | None = None  # s, the start of the first period not yet stepped in
        self.taken = -math.inf  # s, the stamp of the set last taken
        self.skipped = 0

    def due(self, stamps: np.ndarray) -> bool:
        """Whether the held poses' stamps ``stamps`` (N + 1,) s (-inf: never seen) are a set to step on;
        True moves the grid past it."""
        oldest = float(np.min(stamps))
        if not math.isfinite(oldest):
            return False
        if self.next is None or oldest < self.taken - self.period:
            self.next, self.skipped = oldest - self.period / 2, 0
        elif oldest < self.next or oldest <= self.taken:
            return False
        else:
            self.skipped = math.floor((oldest - self.next) / self.period)
        self.taken = oldest
        self.next += (self.skipped + 1) * self.period
        return True


def check_tick(tick: str) -> None:
    """ValueError naming --tick where ``tick`` is none of TICK_MODES."""
    if tick not in TICK_MODES:
        raise ValueError(f"--tick {tick!r} is invalid: one of {', '.join(TICK_MODES)}")


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class ProberNode:
    """The prober's control loop for a swarm of ``n_agents`` (robots 0 .. N-1, the prober N). Times
    (``now``, received) are seconds of one monotonic clock, stamps seconds of the poses' own clock, which
    ``ros_time`` (s) reads on this host: the system clock, as ROS 2 stamps messages."""

    def __init__(self, policy: NumpyPolicy | CommitPolicy, n_agents: int, cfg: ServeConfig = ServeConfig(),
                 log: Callable[[str], None] = _stderr, ros_time: Callable[[], float] = time.time):
        check_swarm(policy, n_agents)
        self.policy, self.n, self.cfg, self.log, self.ros_time = policy, n_agents, cfg, log, ros_time
        robots = n_agents + 1
        self.pose = np.full((robots, 3), np.nan)  # (N + 1, 3): x m, y m, yaw rad
        self.stamp = np.full(robots, -np.inf)  # s, the held pose's stamp
        self.received = np.full(robots, -np.inf)  # s, when it arrived
        self.carry = policy.init_carry()
        self.started = False  # whether the policy has stepped (its first step is an episode's first)
        self.velocity = np.zeros(2, np.float32)  # m/s, the integral of the held accelerations
        self.counts = np.zeros(n_agents, np.int64)
        self.estimate: np.ndarray | None = None  # the leader head's posterior after the last step
        self.committed_stamp: float | None = None  # a CommitPolicy's: the stamp (s) of the poses that it
        # committed on (None: not yet, or the policy does not commit)
        self.half = np.asarray(policy.meta["obs_high"], np.float32)[-1]  # m, the arena's half extents
        self.rejected: Counter[str] = Counter()
        self.resynced: Counter[int] = Counter()  # robot -> poses taken out of order after it went stale
        self.faults: Counter[str] = Counter()  # policy steps that raised or gave a non-finite command
        self.status = "waiting"  # "ok", or why the command is zero: "waiting [robots]", "stale [robots]",
        # "fault", "no step"
        self.held: Tick | None = None  # the last policy step's command, which ``hold`` gives again (None
        # once a command was zero)

    def _reject(self, kind: str, line: str) -> None:
        if not self.rejected[kind]:
            self.log(f"dropped {line} (further drops of this kind are counted, not logged)")
        self.rejected[kind] += 1

    def on_pose(self, robot: int, stamp: float, x: float, y: float, quaternion: tuple[float, ...],
                now: float) -> bool:
        """Take robot ``robot``'s pose (x, y m; quaternion x, y, z, w) stamped ``stamp`` s, received at
        ``now``; False (logged, counted) where it is dropped (the module docstring says when)."""
        if not 0 <= robot <= self.n:
            self._reject(f"robot {robot}", f"a pose of robot {robot}: the swarm has robots 0 .. {self.n}")
            return False
        yaw = yaw_of(*quaternion)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(stamp) and math.isfinite(yaw)):
            self._reject(f"nan {robot}", f"robot {robot}'s pose ({x}, {y}, quaternion {tuple(quaternion)}, "
                                         f"stamp {stamp}): non-finite or no valid quaternion; the last held")
            return False
        reach_x, reach_y = (float(h) + self.cfg.arena_margin for h in self.half)  # m, float64
        if abs(x) > reach_x or abs(y) > reach_y:
            self._reject(f"arena {robot}", f"robot {robot}'s pose ({x:.6g}, {y:.6g}) m: more than "
                                           f"{self.cfg.arena_margin} m outside the arena (half extents "
                                           f"{self.half[0]:.3f} x {self.half[1]:.3f} m, centred on the "
                                           "origin): another frame or unit, or a forged pose")
            return False
        ahead = stamp - self.ros_time()
        if ahead > self.cfg.max_clock_ahead_s:
            self._reject(f"future {robot}", f"robot {robot}'s pose stamped {stamp:.3f} s: {ahead:.3f} s "
                                            f"ahead of this host's clock (limit {self.cfg.max_clock_ahead_s} "
                                            "s; are the clocks synchronised?)")
            return False
        if stamp <= self.stamp[robot]:
            if now - self.received[robot] <= self.cfg.stale_after_s:
                self._reject(f"order {robot}", f"robot {robot}'s pose stamped {stamp:.3f} s: not newer "
                                               f"than the held {self.stamp[robot]:.3f} s (out of order or "
                                               "repeated)")
                return False
            if not self.resynced[robot]:
                self.log(f"robot {robot} resynchronised: its pose stamped {stamp:.3f} s taken after "
                         f"{now - self.received[robot]:.2f} s without one, although the held one is stamped "
                         f"{self.stamp[robot]:.3f} s (further resynchronisations are counted, not logged)")
            self.resynced[robot] += 1
        self.pose[robot] = (x, y, yaw)
        self.stamp[robot], self.received[robot] = stamp, now
        return True

    def on_pose_array(self, stamp: float, poses: np.ndarray, now: float) -> int:
        """Take a PoseArray's (M, 7) rows (x, y, z, qx, qy, qz, qw), robot i in row i, the prober last;
        returns how many were taken. An array of another length than N + 1 is dropped whole."""
        poses = np.asarray(poses, np.float64)
        if poses.ndim != 2 or poses.shape != (self.n + 1, 7):
            self._reject("array size", f"a PoseArray of {len(poses)} poses: expected N + 1 = {self.n + 1} "
                                       f"(the swarm, then the prober)")
            return 0
        return sum(self.on_pose(i, stamp, p[0], p[1], tuple(p[3:7]), now) for i, p in enumerate(poses))

    def _zero(self, kind: str, status: str) -> Tick:
        if kind != self.status:  # one line when the reason changes, not one a tick
            self.log(f"command zero: {status}")
        self.status = kind
        self.velocity = np.zeros(2, np.float32)
        self.held = None
        newest = float(self.stamp.max())
        return Tick(twist=(0.0, 0.0, 0.0), duties=np.zeros(4), velocity=self.velocity.copy(),
                    belief=_belief(self.counts), counts=self.counts.copy(),
                    stamp=newest if math.isfinite(newest) else -1.0, status=status, stepped=False,
                    estimate=self._estimate())

    def _estimate(self) -> np.ndarray | None:
        return None if self.estimate is None else self.estimate.copy()

    def _fault(self, why: str) -> Tick:
        """A policy step that failed: zero command, counted by its first words, one line when it starts."""
        self.faults[why.split(":")[0]] += 1
        return self._zero("fault", f"policy fault ({why}); counted, the node goes on")

    def _guard(self, now: float) -> Tick | None:
        """The zero command of a robot never seen or gone stale at ``now``; None where every pose is fresh."""
        missing = np.flatnonzero(~np.isfinite(self.received))
        if missing.size:
            return self._zero(f"waiting {missing.tolist()}", f"no pose yet from robots {missing.tolist()}")
        age = now - self.received
        stale = np.flatnonzero(age > self.cfg.stale_after_s)
        if stale.size:
            return self._zero(f"stale {stale.tolist()}",
                              f"stale poses: robots {stale.tolist()}, newest {age.min():.2f} s, oldest "
                              f"{age.max():.2f} s old (limit {self.cfg.stale_after_s} s)")
        return None

    def hold(self, now: float) -> Tick:
        """A period without a fresh set of poses (the pose-driven loop's, ``PoseGate``) at time ``now``:
        ``tick``'s guard, else the last command again, the policy not stepped and the velocity integral
        unchanged (the robot goes on as commanded, as it would on a missed message)."""
        zero = self._guard(now)
        if zero is not None:
            return zero
        if self.held is None:  # fresh poses, but the command has been zero since the last step, or before it
            return self._zero("no step", "poses fresh, no policy step since the command was zero")
        return dataclasses.replace(self.held, stepped=False)

    def tick(self, now: float) -> Tick:
        """One control period at time ``now`` (s, the clock of ``received``)."""
        zero = self._guard(now)
        if zero is not None:
            return zero
        pos = self.pose[:, :2].astype(np.float32)
        obs = np.concatenate([pos[:-1] - pos[-1], pos[-1:]], axis=0)
        period = self.cfg.period
        try:
            carry, action, estimate = self.policy.act_with_estimate(self.carry, obs, not self.started)
            v = self.policy.velocity_command(self.velocity, action, period)
        except Exception as e:  # any failure of the policy is a counted zero command, never an exit
            return self._fault(f"{type(e).__name__}: {e}")
        if not np.isfinite(v).all():
            return self._fault(f"non-finite command: velocity {v.tolist()} m/s")
        if self.status != "ok":
            self.log("poses fresh: commanding")
        self.status = "ok"
        self.carry, self.estimate, self.started = carry, estimate, True
        if isinstance(self.policy, CommitPolicy) and self.committed_stamp is None \
                and self.policy.committed(self.carry):
            self.committed_stamp = float(self.stamp.max())
        inner = self.half - np.float32(self.cfg.wall_margin)
        v = np.clip(v, (-inner - pos[-1]) / period, (inner - pos[-1]) / period).astype(np.float32)
        yaw = float(self.pose[-1, 2])
        u, w = mecanum.world_to_body(float(v[0]), float(v[1]), yaw)
        omega = mecanum.heading_hold(yaw, self.cfg.heading_gain, self.cfg.max_turn_rate)
        u, w, omega = mecanum.reachable(u, w, omega, self.cfg.max_wheel_speed)
        u, w, omega = float(u), float(w), float(omega)
        self.velocity = to_world(u, w, yaw)
        duty = mecanum.duties(mecanum.rim_speeds(u, w, omega), self.cfg.max_wheel_speed)
        dist = np.linalg.norm(pos[:-1] - pos[-1], axis=-1)
        self.counts += dist <= self.cfg.interaction_radius
        self.held = Tick(twist=(u, w, omega), duties=np.asarray(duty, np.float64),
                         velocity=self.velocity.copy(), belief=_belief(self.counts),
                         counts=self.counts.copy(), stamp=float(self.stamp.max()), status="ok", stepped=True,
                         estimate=self._estimate())
        return self.held
