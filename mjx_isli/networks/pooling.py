"""Attention pooling over the swarm: a feature vector whose size does not depend on N.

The paper's policy flattens the (N + 1) embedded rows into one vector (``network.pooling="flatten"``), so
the first Dense layer has an input per agent row: every row's weights are learnt from that row alone, and
a prober trained at one swarm size cannot start another. ``network.pooling="attention"`` (chosen here,
after the pooling by multi-head attention of the Set Transformer, Lee et al., ICML 2019) replaces the
flattening:

  1. token per agent i: [embed(p_i^P), embed(p_p^W)] (its bucket's vector and the prober's, so that each
     token knows where the prober is in the arena), then a shared two-layer GELU MLP of width D;
  2. K learnt queries attend over the N tokens with n_h heads (scaled dot products, softmax over agents):
     (K, D) features, whatever N is;
  3. output: the K x D pooled features, flattened, and the prober's own vector: K D + F features for the
     encoder.

The parameters are the same for every N, and so is the output for any order of the agent rows (the
pooling is permutation invariant): the prober tells agents apart by where they are and, through its S5
memory, where they were, not by their row. Either way the observation itself is the paper's.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def attention_pool(queries: jax.Array, keys: jax.Array, values: jax.Array) -> jax.Array:
    """Multi-head attention of learnt queries over agents.

    Args:
      queries: (K, n_h, d) float32, the same for every batch entry.
      keys, values: (..., N, n_h, d) float32, one per agent.
    Returns:
      (..., K, n_h, d) float32: for each query and head, the softmax(q . k / sqrt(d))-weighted mean of
      the values over the N agents.
    """
    logits = jnp.einsum("khd,...nhd->...hkn", queries, keys) / np.float32(math.sqrt(queries.shape[-1]))
    weights = jax.nn.softmax(logits, axis=-1)
    return jnp.einsum("...hkn,...nhd->...khd", weights, values)


class AttentionPooling(nn.Module):
    """Embedded rows (..., N + 1, F) float32 (agents, then the prober) -> (..., K D + F) float32.

    Attributes:
      token_dim: D, the width of the agent tokens and of each pooled feature.
      n_queries: K, learnt queries.
      n_heads: n_h, attention heads; D must be a multiple of it.
    """

    token_dim: int
    n_queries: int
    n_heads: int

    @nn.compact
    def __call__(self, rows: jax.Array) -> jax.Array:
        agents, prober = rows[..., :-1, :], rows[..., -1, :]
        tokens = jnp.concatenate([agents, jnp.broadcast_to(prober[..., None, :], agents.shape)], axis=-1)
        h = nn.gelu(nn.Dense(self.token_dim, name="token_in")(tokens))
        h = nn.gelu(nn.Dense(self.token_dim, name="token_hidden")(h))
        head_dim = self.token_dim // self.n_heads
        heads = (self.n_heads, head_dim)
        keys = nn.DenseGeneral(heads, name="key")(h)
        values = nn.DenseGeneral(heads, name="value")(h)
        queries = self.param("queries", nn.initializers.normal(1.0), (self.n_queries, *heads))
        pooled = attention_pool(queries, keys, values)
        pooled = nn.DenseGeneral(self.token_dim, axis=(-2, -1), name="out")(pooled)  # (..., K, D)
        return jnp.concatenate([pooled.reshape(*pooled.shape[:-2], -1), prober], axis=-1)
