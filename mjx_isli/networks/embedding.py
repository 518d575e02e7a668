"""Observation embedding (paper III-D, after Gato): a trainable look-up table over buckets.

The continuous observation (N + 1, 2), bounded by the env's ``obs_low`` / ``obs_high``, is placed into
E = ``n_buckets`` buckets and each bucket index looks up an ``n_e``-dimensional trainable vector; the
vectors are flattened. The look-up is not differentiable with respect to the observation (the paper's
design): gradients reach the table entries, not the env.

Two readings of "E buckets" are offered:
  "grid"        one bucket per entity: its 2-D position on a sqrt(E) x sqrt(E) grid over its bounds,
                giving (N + 1) x n_e features (our reading of the paper's e_t in E^((N+1) x n_e));
  "coordinate"  one bucket per coordinate: each of the 2 (N + 1) numbers into E uniform bins,
                giving (N + 1) x 2 x n_e features.
One table is shared by all entities; the flattening keeps which row a vector came from.

Table initialisation (``init``): "positional" (default, chosen here) starts each bucket's vector at a
smooth encoding of the bucket's centre (its normalised coordinates and their sines and cosines), so that
neighbouring buckets start alike and the policy can act on where an agent is before every bucket has
been visited; the table stays fully trainable, as in the paper. "normal" is flax's default random
initialisation (independent buckets). With "normal", PPO on the point-mass task did not improve in 2 M
steps on a CPU, not even on the distance reward alone (seen here, 2026-12-12).
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

EMBEDDINGS = ("grid", "coordinate")
EMBEDDING_INITS = ("positional", "normal")


def positional_table(n_buckets: int, features: int, mode: str) -> jax.Array:
    """(n_buckets, features) float32: row b encodes bucket b's centre u in [-1, 1]^d (d = 2 for "grid",
    1 for "coordinate") as [u, sin(pi k u), cos(pi k u) for k = 1, 2, ...], cut to ``features``."""
    if mode == "grid":
        side = grid_side(n_buckets)
        ij = jnp.stack(jnp.divmod(jnp.arange(n_buckets), side), axis=-1)  # (E, 2): row = cell[0]
        u = (ij + 0.5) / side * 2.0 - 1.0
    else:
        u = ((jnp.arange(n_buckets) + 0.5) / n_buckets * 2.0 - 1.0)[:, None]
    parts = [u]
    k = 1
    while sum(p.shape[-1] for p in parts) < features:
        parts += [jnp.sin(jnp.pi * k * u), jnp.cos(jnp.pi * k * u)]
        k += 1
    return jnp.concatenate(parts, axis=-1)[:, :features].astype(jnp.float32)


def grid_side(n_buckets: int) -> int:
    """Cells per axis of the "grid" embedding; ``n_buckets`` must be a perfect square."""
    side = math.isqrt(n_buckets)
    if side * side != n_buckets:
        raise ValueError(f"network.n_buckets={n_buckets} must be a perfect square for the grid embedding")
    return side


def bucketize(obs: jax.Array, low: jax.Array, high: jax.Array, n_buckets: int, mode: str) -> jax.Array:
    """Bucket indices of an observation.

    Args:
      obs: (..., N + 1, 2) float32, the env observation (m).
      low, high: (N + 1, 2) float32 bounds of each entry; values outside are clipped to the edge bucket.
      n_buckets: E.
      mode: "grid" or "coordinate".
    Returns:
      (..., N + 1) int32 for "grid", (..., 2 (N + 1)) int32 for "coordinate", each in [0, E).
    """
    unit = (obs - low) / (high - low)  # [0, 1] inside the bounds
    if mode == "grid":
        side = grid_side(n_buckets)
        cell = jnp.clip(jnp.floor(unit * side).astype(jnp.int32), 0, side - 1)
        return cell[..., 0] * side + cell[..., 1]
    if mode == "coordinate":
        idx = jnp.clip(jnp.floor(unit * n_buckets).astype(jnp.int32), 0, n_buckets - 1)
        return idx.reshape(*idx.shape[:-2], -1)
    raise ValueError(f"network.embedding={mode!r} is invalid: must be one of {EMBEDDINGS}")


class ObservationEmbedding(nn.Module):
    """Look-up-table embedding, (..., N + 1, 2) float32 -> (..., M n_e) float32 (M = N + 1 or 2 (N + 1)).

    Attributes:
      obs_low, obs_high: (N + 1, 2) bounds as nested tuples (hashable, static).
      n_buckets: E; features: n_e; mode: "grid" or "coordinate"; init: "positional" or "normal".
    """

    obs_low: tuple[tuple[float, ...], ...]
    obs_high: tuple[tuple[float, ...], ...]
    n_buckets: int
    features: int
    mode: str
    init: str = "positional"

    def setup(self):
        if self.init == "positional":
            def table_init(key, shape, dtype=jnp.float32):
                del key  # deterministic start
                return positional_table(*shape, self.mode).astype(dtype)
        else:
            table_init = nn.initializers.variance_scaling(1.0, "fan_in", "normal", out_axis=0)
        self.table = nn.Embed(self.n_buckets, self.features, embedding_init=table_init)

    def rows(self, obs: jax.Array) -> jax.Array:
        """(..., N + 1, 2) -> (..., N + 1, F): each row's vectors, F = n_e ("grid") or 2 n_e
        ("coordinate", the x vector then the y vector)."""
        low = jnp.asarray(self.obs_low, jnp.float32)
        high = jnp.asarray(self.obs_high, jnp.float32)
        e = self.table(bucketize(obs, low, high, self.n_buckets, self.mode))
        return e.reshape(*obs.shape[:-1], -1)

    def __call__(self, obs: jax.Array) -> jax.Array:
        """(..., N + 1, 2) -> (..., M n_e), the rows flattened in order (the paper's e_t)."""
        e = self.rows(obs)
        return e.reshape(*e.shape[:-2], -1)
