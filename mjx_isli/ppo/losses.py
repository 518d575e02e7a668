"""The PPO objective (Schulman et al. 2017) on whole env sequences of a recurrent policy."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_isli.networks.actor_critic import ActorCritic
from mjx_isli.ppo.config import PPOConfig
from mjx_isli.ppo.rollout import Transition


@struct.dataclass
class Batch:
    """Training data for b envs: their rollouts replayed from the rollout's initial carry."""

    init_carry: Any  # policy carry at the rollout's start, leading axis b
    transitions: Transition  # (T, b, ...)
    advantages: jax.Array  # (T, b) float32, GAE
    targets: jax.Array  # (T, b) float32, value targets


def ppo_loss(params: Any, network: ActorCritic, batch: Batch, cfg: PPOConfig) -> tuple[jax.Array, dict]:
    """Clipped surrogate + clipped value loss - entropy bonus, averaged over the (T, b) samples.

    The policy is re-run over the whole sequences from ``batch.init_carry`` (the scan form of the S5
    encoder), so gradients flow through time within the rollout. Value clipping follows purejaxrl.
    Returns (loss () float32, metrics dict of () float32).
    """
    tr = batch.transitions
    _, dist, value = network.apply(params, batch.init_carry, tr.obs, tr.first)
    log_prob = dist.log_prob(tr.action)
    ratio = jnp.exp(log_prob - tr.log_prob)
    adv = batch.advantages
    if cfg.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps) * adv)
    policy_loss = -surrogate.mean()
    value_clipped = tr.value + jnp.clip(value - tr.value, -cfg.clip_eps, cfg.clip_eps)
    value_loss = 0.5 * jnp.maximum((value - batch.targets) ** 2, (value_clipped - batch.targets) ** 2).mean()
    entropy = dist.entropy().mean()
    loss = policy_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy
    metrics = {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        # k3 estimator of KL(old || new) (Schulman's blog "Approximating KL divergence").
        "approx_kl": ((ratio - 1.0) - jnp.log(ratio)).mean(),
        "clip_fraction": (jnp.abs(ratio - 1.0) > cfg.clip_eps).mean(),
    }
    return loss, metrics

