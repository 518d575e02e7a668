"""The probers' tracking law, for JAX and NumPy arrays alike: the baselines steer with it in JAX
(baselines.py), and a committed prober on the robot shadows its leader estimate with it in NumPy
(deploy.CommitPolicy). Standard library only at module level, so the robot's NumPy-only path can import
it; the array module is an argument where one is needed.

``track`` is a PD law on a target point; ``shadow_point`` is where to hold a target agent: just outside
it, on the side away from the swarm's centroid, so that the prober touches that agent and not its
neighbours.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

TRACK_KP = 2.0  # 1/s^2, proportional gain of the tracking law; chosen here (critically damped with KD)
TRACK_KD = 2.8  # 1/s, derivative gain on the velocity error; chosen here (2 sqrt(KP))
SHADOW_OFFSET = 0.12  # m, the shadow point sits this far out from the target, away from the swarm's
# centroid, so that the prober touches the target and not its neighbours; chosen here (< R = 0.25 m)


def track(p: Any, v: Any, target: Any, v_target: Any) -> Any:
    """PD tracking acceleration, (..., 2) each -> (..., 2) m/s^2."""
    return TRACK_KP * (target - p) + TRACK_KD * (v_target - v)


def shadow_point(world: Any, idx: Any, xp: ModuleType) -> Any:
    """Point near agent ``idx`` on the side away from the swarm's centroid: world (N + 1, 2) m, the
    prober last -> (2,) m; ``xp`` the array module (jax.numpy or numpy)."""
    swarm = world[:-1]
    p = swarm[idx]
    out = p - xp.mean(swarm, axis=0)
    return p + SHADOW_OFFSET * out / xp.maximum(xp.linalg.norm(out), 1e-6)
