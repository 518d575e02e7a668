"""Batched env with auto-reset from a fresh key, and episode bookkeeping.

Brax's stock AutoResetWrapper (and MuJoCo Playground's default) restores a cached first state, so every
env slot would replay the same leader and corner forever. Here an env that finishes is reset from the
key carried in its own state, so each new episode draws a new leader, corner and spawn.

After the step that ends an episode, ``state.done`` is 1, ``state.obs`` is already the next episode's
first observation, and ``info["episode_return"]``, ``info["episode_identified"]`` and
``info["episode_distance"]`` hold the finished episode's return, identification (argmax of the belief
is the leader, ties miss) and final prober-leader distance; elsewhere they hold the last finished
episode's values.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State, Wrapper

from mjx_isli import prober
from mjx_isli.env import IsliEnv

_EPISODE_KEYS = ("episode_return", "episode_identified", "episode_distance")


def _select(mask: jax.Array, a, b):
    """Per-env choice between pytrees a and b with leading batch axis; mask (B,) bool."""
    def pick(x, y):
        m = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, x, y)

    return jax.tree.map(pick, a, b)


class TrainingWrapper(Wrapper):
    """``reset(keys (B, 2))`` and ``step(state, actions (B, 2))`` over a batch, with fresh-key auto-reset.

    The reset branch is taken under ``lax.cond`` on "any env done", so the reset's cost is paid only on
    steps where some episode ends.

    ``stagger=True`` starts each env's first episode at a random step of the episode (its step counter
    drawn uniformly in [0, length)), so that the envs' episodes end at different times: with every env
    in the same phase of its episode, each PPO batch would hold only early or only late steps.
    """

    def __init__(self, env: IsliEnv, stagger: bool = False):
        super().__init__(env)
        self.stagger = stagger
        self._reset = jax.vmap(env.reset)
        self._step = jax.vmap(env.step)

    def reset(self, rng: jax.Array) -> State:
        state = self._reset(rng)
        batch = rng.shape[0]
        if self.stagger:
            offsets = jax.random.randint(jax.random.fold_in(rng[0], 0x57A6), (batch,), 0,
                                         self.env.cfg.episode.length, dtype=jnp.int32)
            state = state.replace(pipeline_state=state.pipeline_state.replace(step=offsets))
        zero = jnp.zeros(batch, jnp.float32)
        info = dict(state.info, running_return=zero, **{k: zero for k in _EPISODE_KEYS})
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        nxt = self._step(state, action)
        es = nxt.pipeline_state
        running = state.info["running_return"] + nxt.reward
        done = nxt.done > 0
        finished = {
            "episode_return": running,
            "episode_identified": prober.identified(es.counts, es.leader).astype(jnp.float32),
            "episode_distance": nxt.metrics["prober_leader_distance"],
        }
        info = dict(nxt.info, running_return=jnp.where(done, 0.0, running))
        for k in _EPISODE_KEYS:
            info[k] = jnp.where(done, finished[k], state.info[k])
        nxt = nxt.replace(info=info)

        def with_reset(s: State) -> State:
            fresh = jax.vmap(self.env.reset_with_params)(es.rng, es.params)
            return s.replace(pipeline_state=_select(done, fresh.pipeline_state, s.pipeline_state),
                             obs=jnp.where(done[:, None, None], fresh.obs, s.obs))

        return jax.lax.cond(jnp.any(done), with_reset, lambda s: s, nxt)
