import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mjx_isli.config import default_config
from mjx_isli.env import make_env
from mjx_isli.wrappers import TrainingWrapper


def _chi2_uniform(values, k):
    counts = np.bincount(values, minlength=k)
    return stats.chisquare(counts).pvalue


def test_leader_uniform_over_10000_resets():
    env = make_env(default_config())
    leaders = np.asarray(jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 10_000))
                         .pipeline_state.leader)
    assert _chi2_uniform(leaders, 6) > 1e-3


def test_fixed_leader_option():
    env = make_env(default_config(**{"swarm.leader": 3}))
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 64))
    assert np.all(np.asarray(s.pipeline_state.leader) == 3)


@pytest.fixture(scope="module")
def short_env():
    return TrainingWrapper(make_env(default_config(**{"episode.length": 4})))


def test_auto_reset_draws_fresh_leaders_and_corners(short_env):
    b = 2500
    state = jax.jit(short_env.reset)(jax.random.split(jax.random.PRNGKey(2), b))
    step = jax.jit(short_env.step)
    act = jnp.full((b, 2), 5, jnp.int32)
    first = np.asarray(state.pipeline_state.leader)
    leaders, corners = [], []
    for t in range(12):
        state = step(state, act)
        if (t + 1) % 4 == 0:
            assert np.all(np.asarray(state.done) == 1.0)
            assert np.all(np.asarray(state.pipeline_state.step) == 0)
            leaders.append(np.asarray(state.pipeline_state.leader))
            corners.append(np.asarray(state.pipeline_state.corner))
    after = np.concatenate(leaders)
    assert _chi2_uniform(after, 6) > 1e-3 and _chi2_uniform(np.concatenate(corners), 4) > 1e-3
    # a cached-first-state reset would repeat the first leader in every slot
    assert np.mean(leaders[0] == first) < 0.3 and np.mean(leaders[1] == leaders[0]) < 0.3


def test_episode_return_is_the_sum_of_rewards(short_env):
    state = short_env.reset(jax.random.split(jax.random.PRNGKey(3), 8))
    step = jax.jit(short_env.step)
    total = jnp.zeros(8)
    for _ in range(4):
        state = step(state, jnp.full((8, 2), 7, jnp.int32))
        total = total + state.reward
    np.testing.assert_allclose(state.info["episode_return"], total, rtol=1e-5)
    np.testing.assert_allclose(state.info["running_return"], 0.0)


def test_stagger_desynchronises_episode_ends():
    env = TrainingWrapper(make_env(default_config(**{"episode.length": 16})), stagger=True)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(4), 64))
    steps = np.asarray(state.pipeline_state.step)
    assert steps.min() >= 0 and steps.max() < 16 and len(set(steps.tolist())) > 8
    step = jax.jit(env.step)
    ends = []
    for _ in range(16):
        state = step(state, jnp.full((64, 2), 5, jnp.int32))
        ends.append(int(np.sum(np.asarray(state.done))))
    assert sum(ends) == 64 and max(ends) < 64  # every env ends once, not all on the same step
