"""A trained policy behind the project's Prober interface (mjx_isli/policies.py).

    prober = load_prober("runs/n6", env)            # greedy (argmax of each head)
    carry = prober.init_carry(batch_size)
    carry, action = prober.act(carry, obs, first, env_state, key)

For export, ``prober.policy_fn`` is the one-step policy as a pure function of
(params, carry, obs (B, N + 1, 2), first (B,)) -> (carry, env action (B, 2)), with ``prober.params``.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_isli.config import check_temperature
from mjx_isli.networks.actor_critic import (
    ActorCritic,
    init_params,
    initial_carry,
    make_network,
    size_independent,
    to_env_action,
)
from mjx_isli.ppo import checkpoint
from mjx_isli.ppo.config import ppo_from_dict
from mjx_isli.ppo.rollout import act_distribution, choose_action, policy_step


class NetworkProber:
    """A trained ActorCritic acting greedily (``greedy=True``) or by sampling at ``temperature`` (1: the
    policy as trained; ``isli eval --temperature``)."""

    privileged = False

    def __init__(self, network: ActorCritic, params: Any, greedy: bool, name: str, temperature: float = 1.0):
        check_temperature(temperature, "--temperature")
        self.network, self.params, self.greedy, self.name = network, params, greedy, name
        self.temperature = float(temperature)

    def init_carry(self, batch_size: int) -> Any:
        """Zero S5 states, per layer (batch_size, P/2) complex64; () for a feed-forward policy."""
        return initial_carry(self.network.cfg, batch_size, len(self.network.obs_low))

    def act(self, carry: Any, obs: jax.Array, first: jax.Array, env_state: Any,
            key: jax.Array) -> tuple[Any, jax.Array]:
        """obs (B, N + 1, 2) float32, first (B,) bool -> carry, action (B, 2) as ``env.step`` takes it."""
        del env_state  # not privileged: the policy sees only the observation
        carry, action, _, _ = policy_step(self.network, self.params, carry, obs, first, key, self.greedy,
                                          self.temperature)
        return carry, to_env_action(action, self.network.action_mode)

    @property
    def leader_estimate(self) -> bool:
        """Whether the network has a leader head (``network.leader_head``): then ``act_with_estimate``
        also gives its P(leader = i | observations so far)."""
        return bool(self.network.cfg.leader_head)

    def act_with_estimate(self, carry: Any, obs: jax.Array, first: jax.Array, env_state: Any,
                          key: jax.Array) -> tuple[Any, jax.Array, jax.Array]:
        """``act`` and the leader head's posterior over the agents (B, N) float32 after this step's
        observation (the same action as ``act`` for the same key)."""
        del env_state
        carry, dist, _, logits = self.network.apply(self.params, carry, obs, first,
                                                    method=ActorCritic.step_with_leader)
        if logits is None:
            raise ValueError(f"{self.name} has no leader head (network.leader_head=false)")
        action = choose_action(act_distribution(dist, self.temperature), key, self.greedy)
        return carry, to_env_action(action, self.network.action_mode), jax.nn.softmax(logits, axis=-1)

    def policy_fn(self, params: Any, carry: Any, obs: jax.Array, first: jax.Array) -> tuple[Any, jax.Array]:
        """Greedy one step, pure in (params, carry, obs, first): -> carry, action (B, 2)."""
        carry, dist, _ = self.network.apply(params, carry, obs, first, method=ActorCritic.step)
        return carry, to_env_action(dist.mode(), self.network.action_mode)


def load_prober(checkpoint_dir: str, env: Any, greedy: bool = True, name: str | None = None,
                transfer: bool = False, temperature: float = 1.0) -> NetworkProber:
    """The policy of the newest checkpoint in ``checkpoint_dir`` (or of that checkpoint folder) for ``env``.

    ``env`` is a project env (``make_env``, or a wrapper of one). ValueError, naming the field, if the
    checkpoint was made for another swarm size, backend, action space or observation bounds; a prober
    whose network fits every swarm size (``network.pooling="attention"``) loads for any N whose agent and
    prober rows have its bounds.
    ``transfer=True`` accepts a checkpoint of the other backend (point mass -> MJX and back: both backends
    share the observation and action spaces, which are still checked). ``temperature``: the sampling
    temperature where not ``greedy``.
    """
    path = checkpoint.resolve_checkpoint(checkpoint_dir)
    meta = checkpoint.load_meta(path)
    cfg = ppo_from_dict(meta["ppo"])
    free = size_independent(cfg.network)
    expected = checkpoint.network_spaces(checkpoint.space_metadata(env), free)
    backend = getattr(env, "backend", None)
    if isinstance(backend, str) and not transfer:
        expected["backend"] = backend
    checkpoint.check_compatible({**checkpoint.network_spaces(meta, free), "backend": meta.get("backend")},
                                expected)
    # the env's bounds: the checkpoint's (checked above), or for a size-independent network the same
    # agent and prober rows for the env's N
    network = make_network(cfg.network, np.asarray(env.obs_low, np.float32),
                           np.asarray(env.obs_high, np.float32), meta["action_mode"], meta["action_bins"])
    target = jax.eval_shape(functools.partial(init_params, network, n_rows=int(env.n_agents) + 1),
                            jax.random.PRNGKey(0))
    target = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), target)
    params = checkpoint.restore_params(path, target)
    kind = "s5" if cfg.network.memory else "ff"
    return NetworkProber(network, params, greedy, name or f"ppo-{kind}-{meta['update']}", temperature)
