"""Generalised advantage estimation (Schulman et al. 2016), a reverse scan over a rollout.

Time limits: our episodes end only at the time limit, and the training wrapper replaces the final
observation by the next episode's first, so there is no observation to bootstrap from. We treat the time
limit as terminal (``done`` cuts the bootstrap), as purejaxrl does. At gamma = 0.99 the cut biases the
value of the last ~100 steps of a 1024-step episode; the recurrent critic can tell the time from its
memory, so the target it learns is consistent.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def compute_gae(rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array,
                gamma: float, gae_lambda: float) -> tuple[jax.Array, jax.Array]:
    """Advantages and value targets.

    Args:
      rewards: (T, B) float32, r_t received after the action at step t.
      values: (T, B) float32, V(o_t) from the acting policy.
      dones: (T, B) float32 or bool, 1 where the episode ended at step t (no bootstrap from t + 1).
      last_value: (B,) float32, V(o_T) of the observation after the rollout.
      gamma: discount per step; gae_lambda: GAE lambda.
    Returns:
      advantages (T, B) float32 and targets = advantages + values (T, B) float32.
    """
    not_done = 1.0 - dones.astype(jnp.float32)
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    deltas = rewards + gamma * next_values * not_done - values

    def backward(adv_next, x):
        delta, nd = x
        adv = delta + gamma * gae_lambda * nd * adv_next
        return adv, adv

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(last_value), (deltas, not_done), reverse=True)
    return advantages, advantages + values
