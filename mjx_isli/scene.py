"""MuJoCo scene of the iSLI experiment: the arena and N + 1 TurboPi-like robots, built with MjSpec.

The arena (assets/arena.xml) is sized from ``cfg.arena``; the robot (assets/turbopi.xml) is attached
N + 1 times with the prefix ``robot{i}_`` (rows 0..N-1 the swarm, row N the prober), so every name in
the template exists once per robot: ``robot{i}_chassis`` (the geom the renderer recolours),
``robot{i}_bumper`` (the colliding capsule), joints ``robot{i}_x``, ``robot{i}_y``, ``robot{i}_yaw``,
actuators ``robot{i}_fx``, ``robot{i}_fy`` (drive force, N) and ``robot{i}_vx_ref``, ``robot{i}_vy_ref``
(velocity-command integrators). Robot bodies sit at the origin, so the slide joints' qpos are world
positions. Physical parameters (mass, friction, solver) come from ``cfg.mjx``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from mjx_isli.config import ScenarioConfig

CHECKOUT_ASSETS = Path(__file__).resolve().parents[1] / "assets"


def assets_dir(checkout: Path = CHECKOUT_ASSETS) -> Path:
    """assets/ of a source checkout (editable install or PYTHONPATH), else the installed wheel's copy
    (pyproject.toml maps assets/ to the package ``mjx_isli.assets``)."""
    if (checkout / "arena.xml").is_file():
        return checkout
    spec = importlib.util.find_spec("mjx_isli.assets")  # a data folder: a namespace package
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError(f"no MJCF assets: neither {checkout} nor an installed mjx_isli/assets")
    return Path(next(iter(spec.submodule_search_locations)))


ASSETS = assets_dir()
ROBOT_XML = ASSETS / "turbopi.xml"
ARENA_XML = ASSETS / "arena.xml"

GRAVITY = 9.81  # m/s^2
HALF_WHEELBASE = 0.067  # m; Hiwonder SDK MecanumChassis(a=67)
HALF_TRACK = 0.059  # m; Hiwonder SDK MecanumChassis(b=59)
WHEEL_RADIUS = 0.0325  # m; Hiwonder SDK wheel_diameter=65 mm
YAW_FRICTION_RADIUS = float(np.hypot(HALF_WHEELBASE, HALF_TRACK))  # m, wheel contacts' distance from
# the centre: a robot spun about its centre slides every wheel at this radius (friction torque mu m g r)
TEMPLATE_MASS = 0.9  # kg, mass written in turbopi.xml; inertia there is for this mass
WALL_HEIGHT = 0.2  # m, drawn height of the wall planes (collision planes are infinite); chosen here

ROLE_MATERIALS = {"leader": "leader", "prober": "prober", "follower": "follower"}
ROLE_RGBA = {  # rgba of the role materials in assets/arena.xml
    "leader": (0.10, 0.80, 0.20, 1.0),
    "prober": (0.90, 0.12, 0.10, 1.0),
    "follower": (0.95, 0.80, 0.10, 1.0),
}
RECOLOURED_GEOMS = ("chassis", "nose")  # template geoms that carry the robot's role colour


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Addresses into the compiled model, one row per robot (N + 1 rows)."""

    qpos_xy: np.ndarray  # (N + 1, 2) int, qpos addresses of slide x, slide y
    qpos_yaw: np.ndarray  # (N + 1,) int, qpos address of the yaw hinge
    dof_xy: np.ndarray  # (N + 1, 2) int, dof addresses of slide x, slide y
    dof_yaw: np.ndarray  # (N + 1,) int
    body: np.ndarray  # (N + 1,) int, robot body ids
    drive: np.ndarray  # (N + 1, 2) int, actuator ids of the drive motors fx, fy
    vref: np.ndarray  # (N + 1, 2) int, actuator ids of the velocity-command integrators
    act_vref: np.ndarray  # (N + 1, 2) int, act addresses of those integrators
    chassis_geoms: np.ndarray  # (N + 1, len(RECOLOURED_GEOMS)) int, geoms the renderer recolours
    bumper: np.ndarray  # (N + 1,) int, colliding geom ids


def robot_name(i: int) -> str:
    return f"robot{i}_"


def build_spec(cfg: ScenarioConfig) -> mujoco.MjSpec:
    """The scene as an MjSpec: arena sized from cfg.arena, N + 1 robots, options from cfg.mjx."""
    n_robots = cfg.swarm.n_agents + 1
    m = cfg.mjx
    spec = mujoco.MjSpec.from_file(str(ARENA_XML))
    spec.modelname = f"isli_arena_n{cfg.swarm.n_agents}"
    spec.option.timestep = m.sim_dt
    spec.option.iterations = m.solver_iterations
    spec.option.ls_iterations = m.ls_iterations
    spec.option.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[m.solver]
    spec.option.jacobian = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
                            "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}[m.jacobian]

    half_w, half_h = cfg.arena.width / 2, cfg.arena.height / 2
    spec.geom("floor").size = [half_w, half_h, 0.05]
    walls = {  # name: (position, drawn size); orientation from the template's zaxis (inward normal)
        "wall_px": ((half_w, 0.0, WALL_HEIGHT / 2), (WALL_HEIGHT / 2, half_h, 0.05)),
        "wall_nx": ((-half_w, 0.0, WALL_HEIGHT / 2), (WALL_HEIGHT / 2, half_h, 0.05)),
        "wall_py": ((0.0, half_h, WALL_HEIGHT / 2), (half_w, WALL_HEIGHT / 2, 0.05)),
        "wall_ny": ((0.0, -half_h, WALL_HEIGHT / 2), (half_w, WALL_HEIGHT / 2, 0.05)),
    }
    for name, (pos, size) in walls.items():
        g = spec.geom(name)
        g.pos, g.size = list(pos), list(size)

    robot = mujoco.MjSpec.from_file(str(ROBOT_XML))
    base = robot.body("base")
    scale = m.robot_mass / TEMPLATE_MASS
    base.mass = m.robot_mass
    base.inertia = [v * scale for v in base.inertia]
    robot.joint("yaw").frictionloss = m.floor_friction * m.robot_mass * GRAVITY * YAW_FRICTION_RADIUS
    robot.geom("bumper").friction = [m.bumper_friction, 0.005, 0.0001]
    for name in ("vx_ref", "vy_ref"):
        robot.actuator(name).actrange = [-m.max_wheel_speed, m.max_wheel_speed]

    spec.copy_during_attach = True  # one template, attached N + 1 times
    for i in range(n_robots):
        spec.attach(robot, prefix=robot_name(i), frame=spec.worldbody.add_frame())
    for i in range(n_robots):
        role = "prober" if i == n_robots - 1 else "follower"
        for g in RECOLOURED_GEOMS:
            spec.geom(robot_name(i) + g).material = ROLE_MATERIALS[role]

    n_pairs = n_robots * (n_robots - 1) // 2
    max_pairs = m.contact_pairs_per_robot * n_robots
    if max_pairs < n_pairs:  # MJX broad phase: keep the closest pairs only (MuJoCo C ignores this)
        spec.add_numeric(name="max_geom_pairs", data=[float(max_pairs)])

    key = spec.add_key()
    key.name = "grid"
    key.qpos = _grid_qpos(cfg).tolist()
    return spec


def _grid_qpos(cfg: ScenarioConfig) -> np.ndarray:
    """qpos with robots on a grid around the arena centre (a keyframe for viewing the model)."""
    n_robots = cfg.swarm.n_agents + 1
    cols = int(np.ceil(np.sqrt(n_robots)))
    pitch = 0.5  # m, spacing of the viewing grid; chosen here (the flocking lattice distance)
    qpos = np.zeros((n_robots, 3))
    for i in range(n_robots):
        r, c = divmod(i, cols)
        qpos[i, :2] = ((c - (cols - 1) / 2) * pitch, (r - (cols - 1) / 2) * pitch)
    return qpos.reshape(-1)


def build_model(cfg: ScenarioConfig) -> mujoco.MjModel:
    """Compiled MuJoCo (C) model of the scene, for the renderer and for MuJoCo C comparisons."""
    return build_spec(cfg).compile()


def scene_index(model: mujoco.MjModel, n_agents: int) -> SceneIndex:
    """Addresses of every robot's joints, actuators, act and geoms in ``model``."""
    n_robots = n_agents + 1

    def ids(obj: mujoco.mjtObj, suffix: str) -> np.ndarray:
        out = [mujoco.mj_name2id(model, obj, robot_name(i) + suffix) for i in range(n_robots)]
        if min(out) < 0:
            raise ValueError(f"model lacks {suffix!r} for some robot (is n_agents={n_agents} right?)")
        return np.asarray(out)

    jx, jy, jyaw = (ids(mujoco.mjtObj.mjOBJ_JOINT, s) for s in ("x", "y", "yaw"))
    fx, fy = (ids(mujoco.mjtObj.mjOBJ_ACTUATOR, s) for s in ("fx", "fy"))
    vx, vy = (ids(mujoco.mjtObj.mjOBJ_ACTUATOR, s) for s in ("vx_ref", "vy_ref"))
    geoms = np.stack([ids(mujoco.mjtObj.mjOBJ_GEOM, g) for g in RECOLOURED_GEOMS], axis=1)
    return SceneIndex(
        qpos_xy=np.stack([model.jnt_qposadr[jx], model.jnt_qposadr[jy]], axis=1),
        qpos_yaw=model.jnt_qposadr[jyaw],
        dof_xy=np.stack([model.jnt_dofadr[jx], model.jnt_dofadr[jy]], axis=1),
        dof_yaw=model.jnt_dofadr[jyaw],
        body=ids(mujoco.mjtObj.mjOBJ_BODY, "base"),
        drive=np.stack([fx, fy], axis=1),
        vref=np.stack([vx, vy], axis=1),
        act_vref=np.stack([model.actuator_actadr[vx], model.actuator_actadr[vy]], axis=1),
        chassis_geoms=geoms,
        bumper=ids(mujoco.mjtObj.mjOBJ_GEOM, "bumper"),
    )


def set_roles(model: mujoco.MjModel, n_agents: int, leader: int | None) -> None:
    """Recolour ``model`` in place: robot ``leader`` green, the prober (row N) red, the rest yellow.

    Sets both the material and the rgba of each robot's RECOLOURED_GEOMS (MuJoCo draws a geom with a
    material in the material's colour). ``leader=None`` draws every swarm robot as a follower.
    """
    idx = scene_index(model, n_agents)
    mat = {r: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, n) for r, n in ROLE_MATERIALS.items()}
    for i in range(n_agents + 1):
        role = "prober" if i == n_agents else ("leader" if i == leader else "follower")
        for g in idx.chassis_geoms[i]:
            model.geom_matid[g] = mat[role]
            model.geom_rgba[g] = ROLE_RGBA[role]
