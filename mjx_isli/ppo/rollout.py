"""Acting: the one-step policy and the rollout scan over a batch of auto-resetting envs.

The S5 state is carried across rollouts and reset where an episode begins: ``first`` (B,) marks that
``env_state.obs`` is the first observation of an episode, and the policy zeroes its state before that
step (``jnp.where(first, 0, h)`` inside the S5 layer). The rollout keeps its initial carry so that
training can replay the whole rollout from the same state (purejaxrl ``ppo_rnn``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_isli.networks.actor_critic import ActorCritic, to_env_action


@struct.dataclass
class RolloutState:
    """What acting carries from one env step to the next, for B envs."""

    env_state: Any  # batched brax State; env_state.obs (B, 2 (N + 1)) float32
    carry: Any  # policy carry, leading axis B (S5: per-layer (B, P/2) complex64; feed-forward: ())
    first: jax.Array  # (B,) bool, env_state.obs is the first observation of an episode


@struct.dataclass
class Transition:
    """One rollout, time-major: every field (T, B, ...)."""

    obs: jax.Array  # (T, B, N + 1, 2) float32, o_t
    first: jax.Array  # (T, B) bool, o_t begins an episode
    action: jax.Array  # (T, B, 2) int32 bins (discrete) or float32 unclipped Gaussian sample (continuous)
    log_prob: jax.Array  # (T, B) float32, log pi_old(a_t | history)
    value: jax.Array  # (T, B) float32, V_old(history up to o_t)
    reward: jax.Array  # (T, B) float32, r_t
    done: jax.Array  # (T, B) float32, 1 where the episode ended after this step
    episode_return: jax.Array  # (T, B) float32, the finished episode's return, valid where done
    episode_identified: jax.Array  # (T, B) float32, 1 if the finished episode's belief was right
    episode_whole: jax.Array  # (T, B) float32, 1 if the finished episode ran from step 0 (not staggered)
    leader: jax.Array  # (T, B) int32, the leader of o_t's episode (the leader head's label; -1 for an env
    # without one, such as the cue task)


def act_distribution(dist: Any, temperature: float) -> Any:
    """The distribution that a policy step samples from: ``dist`` itself at ``temperature`` 1 (what PPO
    trains), else ``dist.tempered(temperature)``. ``temperature`` is a Python float, so 1 adds no op."""
    return dist if temperature == 1.0 else dist.tempered(temperature)


def choose_action(dist: Any, key: jax.Array, greedy: bool) -> jax.Array:
    """The action of a policy step's distribution (``act_distribution``'s): its mode (argmax per head /
    the Gaussian's mean) where ``greedy``, else a sample drawn with ``key``."""
    return dist.mode() if greedy else dist.sample(key)


def policy_step(network: ActorCritic, params: Any, carry: Any, obs: jax.Array, first: jax.Array,
                key: jax.Array, greedy: bool, temperature: float = 1.0
                ) -> tuple[Any, jax.Array, jax.Array, jax.Array]:
    """One policy step for B envs, a pure function of (params, carry, obs, first, key).

    Args:
      obs: (B, N + 1, 2) float32; first: (B,) bool; greedy: argmax / Gaussian mean instead of a sample;
      temperature: the sampling temperature where not greedy (1: the trained policy; ``isli eval
      --temperature``).
    Returns:
      carry, action (B, 2) (the sampled value: int32 bins or unclipped float32), log_prob (B,) under the
      distribution sampled from, value (B,) float32. ``to_env_action`` turns the action into what
      ``env.step`` takes.
    """
    carry, dist, value = network.apply(params, carry, obs, first, method=ActorCritic.step)
    dist = act_distribution(dist, temperature)
    action = choose_action(dist, key, greedy)
    return carry, action, dist.log_prob(action), value


def episode_leader(env_state: Any) -> jax.Array:
    """(B,) int32: the leader of each env's current episode, from the ISLI envs' state (``EnvState.leader``),
    or -1 where the env has none (the cue task of the tests), which the leader loss ignores."""
    leader = getattr(env_state.pipeline_state, "leader", None)
    if leader is None:
        return jnp.full(env_state.reward.shape, -1, jnp.int32)
    return leader.astype(jnp.int32)


def collect_rollout(env: Any, network: ActorCritic, params: Any, state: RolloutState, key: jax.Array,
                    length: int) -> tuple[RolloutState, Transition]:
    """``length`` steps of the sampling policy in the batched env ``env`` (TrainingWrapper API).

    Returns the state after the rollout and the time-major ``Transition`` (length, B, ...).
    """

    def one_step(s: RolloutState, k: jax.Array):
        obs = s.env_state.obs
        carry, action, log_prob, value = policy_step(network, params, s.carry, obs, s.first, k, greedy=False)
        env_state = env.step(s.env_state, to_env_action(action, network.action_mode))
        done = env_state.done.astype(jnp.float32)
        info = env_state.info
        tr = Transition(obs=obs, first=s.first, action=action, log_prob=log_prob, value=value,
                        reward=env_state.reward.astype(jnp.float32), done=done,
                        episode_return=info["episode_return"].astype(jnp.float32),
                        episode_identified=info["episode_identified"].astype(jnp.float32),
                        episode_whole=info["episode_whole"].astype(jnp.float32),
                        leader=episode_leader(s.env_state))
        return RolloutState(env_state, carry, done > 0), tr

    return jax.lax.scan(one_step, state, jax.random.split(key, length))


def episode_stats(done: jax.Array, episode_whole: jax.Array, episode_return: jax.Array,
                  episode_identified: jax.Array) -> dict:
    """Means over the whole episodes that finished in a rollout; (T, B) float32 each -> scalars.

    An env's staggered first episode (``episode_whole`` 0) is cut short, which biases its return and
    identification low: it is left out. ``episodes`` is the count; the means are 0 where none finished
    (check ``episodes``).
    """
    counted = done * episode_whole
    n = counted.sum()
    denom = jnp.maximum(n, 1.0)
    return {"episodes": n, "episode_return": (counted * episode_return).sum() / denom,
            "accuracy": (counted * episode_identified).sum() / denom}
