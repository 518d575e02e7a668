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
    """Clipped surrogate + clipped value loss - entropy bonus, averaged over the (T, b) samples; with the
    leader head (``network.leader_head``), plus ``cfg.leader_coef`` times its cross-entropy on the true
    leader (``leader_loss``).

    The policy is re-run over the whole sequences from ``batch.init_carry`` (the scan form of the S5
    encoder), so gradients flow through time within the rollout. Value clipping follows purejaxrl.
    Returns (loss () float32, metrics dict of () float32).
    """
    tr = batch.transitions
    _, dist, value, leader_logits = network.apply(params, batch.init_carry, tr.obs, tr.first,
                                                  method=ActorCritic.with_leader)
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
    extra = {}
    if leader_logits is not None:
        extra = leader_terms(leader_logits, tr.leader)
        loss = loss + cfg.leader_coef * extra["leader_loss"]
    metrics = {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        # k3 estimator of KL(old || new) (Schulman's blog "Approximating KL divergence").
        "approx_kl": ((ratio - 1.0) - jnp.log(ratio)).mean(),
        "clip_fraction": (jnp.abs(ratio - 1.0) > cfg.clip_eps).mean(),
        **extra,
    }
    return loss, metrics


def leader_terms(logits: jax.Array, leader: jax.Array) -> dict[str, jax.Array]:
    """The leader head's cross-entropy and accuracy: logits (..., N) float32, leader (...) int32 (-1: no
    label, left out) -> () float32 ``leader_loss`` (mean -log P(true leader), nats) and
    ``leader_accuracy`` (fraction whose argmax is the leader), over the labelled samples."""
    labelled = (leader >= 0).astype(jnp.float32)
    logp = jax.nn.log_softmax(logits, axis=-1)
    nll = -jnp.take_along_axis(logp, jnp.maximum(leader, 0)[..., None], axis=-1)[..., 0]
    n = jnp.maximum(labelled.sum(), 1.0)
    hit = (jnp.argmax(logits, axis=-1) == leader).astype(jnp.float32)
    return {"leader_loss": (labelled * nll).sum() / n, "leader_accuracy": (labelled * hit).sum() / n}

