"""PPO stages on the cue-memory task (mjx_isli/ppo/cue_env.py), presets, and a smoke-learning test."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mjx_isli.ppo import train as ppo_train
from mjx_isli.ppo.config import PRESETS, PPOConfig, ppo_from_dict, preset
from mjx_isli.ppo.cue_env import CueEnv
from mjx_isli.ppo.gae import compute_gae
from mjx_isli.ppo.losses import Batch, ppo_loss
from mjx_isli.ppo.rollout import collect_rollout

SMOKE = preset("smoke").with_overrides({"rollout_length": 12, "network.n_buckets": 16})


@pytest.fixture(scope="module", params=["discrete", "continuous"])
def setup(request):
    """A trainer, a runner and one rollout with its Batch, per action mode."""
    env = CueEnv(length=5, action_mode=request.param)
    trainer = ppo_train.make_train(env, SMOKE, env.spec)
    runner = trainer.init(jax.random.PRNGKey(0))
    net, params = trainer.network, runner.train.params
    end, tr = jax.jit(lambda s, k: collect_rollout(env, net, params, s, k, SMOKE.rollout_length))(
        runner.rollout, jax.random.PRNGKey(1))
    _, _, last_value = jax.jit(lambda s: net.apply(params, s.carry, s.env_state.obs, s.first,
                                                   method=type(net).step))(end)
    adv, targets = compute_gae(tr.reward, tr.value, tr.done, last_value, SMOKE.gamma, SMOKE.gae_lambda)
    return trainer, runner, tr, Batch(runner.rollout.carry, tr, adv, targets)


def test_rollout_first_flags_follow_done(setup):
    _, _, tr, _ = setup
    assert tr.obs.shape == (SMOKE.rollout_length, SMOKE.num_envs, 6)  # flat: 3 rows of (x, y)
    assert bool(tr.first[0].all())
    np.testing.assert_array_equal(tr.first[1:], tr.done[:-1] > 0)
    assert tr.done.sum() > 0  # episodes of 5 steps end inside a 12-step rollout
    # the cue is visible exactly on first observations
    np.testing.assert_array_equal(np.abs(np.asarray(tr.obs[..., 0])) > 0, np.asarray(tr.first))


def test_loss_at_the_acting_parameters(setup):
    trainer, runner, _, batch = setup
    loss, m = jax.jit(lambda p, b: ppo_loss(p, trainer.network, b, SMOKE))(runner.train.params, batch)
    # ratio = 1: no clipping, zero KL, and the surrogate is minus the mean normalised advantage (= 0).
    assert abs(float(m["approx_kl"])) < 1e-6 and float(m["clip_fraction"]) == 0.0
    assert abs(float(m["policy_loss"])) < 1e-5
    assert np.isfinite(float(loss))


@pytest.mark.slow
def test_loss_gradient_is_finite_and_reaches_every_part(setup):
    trainer, runner, _, batch = setup
    grads, _ = jax.jit(jax.grad(lambda p, b: ppo_loss(p, trainer.network, b, SMOKE), has_aux=True))(
        runner.train.params, batch)
    leaves = jax.tree_util.tree_leaves_with_path(grads)
    assert all(bool(jnp.isfinite(g).all()) for _, g in leaves)
    for part in ("embed", "encoder", "actor", "critic"):
        norm = sum(float(jnp.abs(g).sum()) for p, g in leaves if part in jax.tree_util.keystr(p))
        assert norm > 0, part


def test_minibatches_keep_each_env_sequence_whole(setup):
    _, _, _, batch = setup
    mbs = ppo_train.split_minibatches(batch, jax.random.PRNGKey(5), SMOKE.num_minibatches)
    size = SMOKE.num_envs // SMOKE.num_minibatches
    assert mbs.transitions.obs.shape == (SMOKE.num_minibatches, SMOKE.rollout_length, size, 6)
    seen = []
    for m in range(SMOKE.num_minibatches):
        for j in range(size):
            # find the env this column came from, and check its carry and all its steps moved with it
            col = np.asarray(mbs.advantages[m, :, j])
            src = int(np.argmin(np.abs(np.asarray(batch.advantages) - col[:, None]).sum(0)))
            seen.append(src)
            np.testing.assert_array_equal(mbs.transitions.obs[m, :, j], batch.transitions.obs[:, src])
            np.testing.assert_array_equal(mbs.transitions.action[m, :, j], batch.transitions.action[:, src])
            for a, b in zip(jax.tree.leaves(mbs.init_carry), jax.tree.leaves(batch.init_carry), strict=True):
                np.testing.assert_array_equal(a[m, j], b[src])
    assert sorted(seen) == list(range(SMOKE.num_envs))


@pytest.mark.slow
@pytest.mark.parametrize("setup", ["discrete"], indirect=True)
def test_update_step_changes_parameters_and_reports_episodes(setup):
    trainer, runner, _, _ = setup
    new, metrics = trainer.run(runner, 1)
    assert int(new.update) == 1 and metrics["loss"].shape == (1,)
    assert float(metrics["episodes"][0]) > 0
    diff = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), runner.train.params, new.train.params)
    assert max(jax.tree.leaves(diff)) > 0
    # the lr of the update's last gradient step: step E M - 1 of the run's linear schedule
    steps = SMOKE.update_epochs * SMOKE.num_minibatches
    frac = (steps - 1) / (SMOKE.num_updates * steps - 1)
    expected = SMOKE.lr_start + frac * (SMOKE.lr_end - SMOKE.lr_start)
    np.testing.assert_allclose(metrics["learning_rate"][0], expected, rtol=1e-5)
    # a horizon of one update (a schedule fitted to a time budget): lr_end already at its last step
    _, fitted = trainer.run(runner.replace(horizon=jnp.asarray(1, jnp.int32)), 1)
    np.testing.assert_allclose(fitted["learning_rate"][0], SMOKE.lr_end, rtol=1e-5)


def test_learning_rate_is_optax_linear_schedule_over_the_horizon():
    steps = SMOKE.update_epochs * SMOKE.num_minibatches
    schedule = optax.linear_schedule(SMOKE.lr_start, SMOKE.lr_end, SMOKE.num_updates * steps - 1)
    full = jnp.asarray(SMOKE.num_updates)
    for g in (0, 1, steps, SMOKE.num_updates * steps - 1, SMOKE.num_updates * steps + 5):
        np.testing.assert_allclose(ppo_train.learning_rate(SMOKE, jnp.asarray(g), full), schedule(g),
                                   rtol=1e-6, err_msg=str(g))
    half = ppo_train.learning_rate(SMOKE, jnp.asarray(steps - 1), jnp.asarray(2))  # 2 updates: half way
    frac = (steps - 1) / (2 * steps - 1)
    np.testing.assert_allclose(half, SMOKE.lr_start + frac * (SMOKE.lr_end - SMOKE.lr_start), rtol=1e-6)


def test_learning_rate_warmup_rises_linearly_then_follows_the_schedule():
    steps = SMOKE.update_epochs * SMOKE.num_minibatches
    warm = dataclasses.replace(SMOKE, lr_warmup_updates=1)
    full = jnp.asarray(SMOKE.num_updates)
    for g in range(steps):  # the first update: (g + 1) / steps of the schedule
        np.testing.assert_allclose(ppo_train.learning_rate(warm, jnp.asarray(g), full),
                                   (g + 1) / steps * ppo_train.learning_rate(SMOKE, jnp.asarray(g), full),
                                   rtol=1e-6, err_msg=str(g))
    for g in (steps, SMOKE.num_updates * steps - 1):  # after it, the schedule itself
        np.testing.assert_allclose(ppo_train.learning_rate(warm, jnp.asarray(g), full),
                                   ppo_train.learning_rate(SMOKE, jnp.asarray(g), full), rtol=1e-6)
    with pytest.raises(ValueError, match="ppo.lr_warmup_updates"):
        PPOConfig(lr_warmup_updates=-1)


def test_presets_and_bad_values():
    paper = preset("paper")
    assert (paper.num_envs, paper.rollout_length, paper.total_steps) == (128, 512, 500_000_000)
    assert (paper.gamma, paper.gae_lambda, paper.lr_start, paper.lr_end) == (0.99, 0.95, 5e-4, 5e-6)
    assert paper.num_envs % paper.num_minibatches == 0 and paper.network.ssm_size == 256
    assert set(PRESETS) == {"paper", "fast", "smoke"}
    with pytest.raises(ValueError, match="unknown ppo preset 'huge'"):
        preset("huge")
    with pytest.raises(ValueError, match="ppo.num_minibatches"):
        PPOConfig(num_minibatches=7)
    with pytest.raises(ValueError, match="ppo.gamma"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ValueError, match="unknown ppo key"):
        ppo_from_dict({"learning_rate": 1e-3})
    with pytest.raises(ValueError, match="network"):
        ppo_from_dict({"network.width": 3})
    # the JSON round trip (tuples become lists) gives back the same config
    assert ppo_from_dict(dataclasses.asdict(PRESETS["fast"])) == PRESETS["fast"]


def _cue_run(memory: bool):
    """Train on the cue task (8-step episodes) from seed 0; return the greedy evaluation."""
    env = CueEnv(length=8)
    cfg = preset("smoke").with_overrides({
        "num_envs": 32, "rollout_length": 32, "num_minibatches": 4, "update_epochs": 4,
        "lr_start": 1e-3, "lr_end": 1e-3, "ent_coef": 0.01, "total_steps": 32 * 32 * 64, "eval_envs": 64,
        "network.memory": memory, "network.n_buckets": 16, "network.dt_min": 0.01, "network.dt_max": 0.5})
    trainer = ppo_train.make_train(env, cfg, env.spec)
    runner, _ = trainer.run(trainer.init(jax.random.PRNGKey(0)), cfg.num_updates)
    return {k: float(v) for k, v in trainer.evaluate(runner.train.params, jax.random.PRNGKey(1)).items()}


@pytest.mark.slow
def test_s5_policy_learns_the_memory_task_that_feed_forward_cannot():
    """Return per episode: 7 if the cue is remembered, 3.5 in expectation for any memoryless policy."""
    s5 = _cue_run(memory=True)
    ff = _cue_run(memory=False)
    assert s5["eval_return"] >= 6.0, s5
    assert s5["eval_return"] - ff["eval_return"] >= 1.5, (s5, ff)
    assert s5["eval_accuracy"] >= 0.9, s5
