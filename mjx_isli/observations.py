"""Observation builder (paper III-C-2): o = [p_1^P, ..., p_N^P, p_p^W].

Each swarm agent's position in the prober frame P, then the prober's world position, (N + 1, 2), in
the fixed agent order; nothing in it reveals the leader. The prober frame is the world frame translated
to the prober (its axes stay world-aligned: the actions are world-frame accelerations, paper III-C-2, and
a point mass has no heading).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_isli.config import ScenarioConfig


def observe(positions: jax.Array) -> jax.Array:
    """positions (N + 1, 2) m, world frame -> observation (N + 1, 2) float32, m."""
    prober = positions[-1:]
    return jnp.concatenate([positions[:-1] - prober, prober], axis=0).astype(jnp.float32)


def observation_bounds(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (N + 1, 2) float32: relative rows span the arena's size, the last its extent."""
    n = cfg.swarm.n_agents
    size = np.array([cfg.arena.width, cfg.arena.height], np.float32)
    low = np.concatenate([np.tile(-size, (n, 1)), -size[None] / 2], axis=0)
    return low, -low


def world_positions(obs: jax.Array) -> jax.Array:
    """Invert ``observe``: (..., N + 1, 2) observation -> (..., N + 1, 2) world positions."""
    prober = obs[..., -1:, :]
    return jnp.concatenate([obs[..., :-1, :] + prober, prober], axis=-2)
