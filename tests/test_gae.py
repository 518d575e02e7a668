"""GAE: the reverse scan against a Python loop and a hand case."""

import jax
import numpy as np

from mjx_isli.ppo.gae import compute_gae


def _loop_gae(rewards, values, dones, last_value, gamma, lam):
    t_max, n = rewards.shape
    adv = np.zeros((t_max, n))
    for b in range(n):
        running = 0.0
        for t in reversed(range(t_max)):
            next_v = last_value[b] if t == t_max - 1 else values[t + 1, b]
            nd = 1.0 - dones[t, b]
            delta = rewards[t, b] + gamma * next_v * nd - values[t, b]
            running = delta + gamma * lam * nd * running
            adv[t, b] = running
    return adv


def test_scan_matches_python_loop():
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    rewards = np.asarray(jax.random.normal(k[0], (37, 5)))
    values = np.asarray(jax.random.normal(k[1], (37, 5)))
    dones = np.asarray(jax.random.bernoulli(k[2], 0.1, (37, 5)), np.float32)
    last = np.asarray(jax.random.normal(k[3], (5,)))
    adv, targets = compute_gae(rewards, values, dones, last, 0.99, 0.95)
    expected = _loop_gae(rewards, values, dones, last, 0.99, 0.95)
    assert dones.any()
    np.testing.assert_allclose(adv, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, expected + values, rtol=1e-5, atol=1e-5)


def test_hand_case_two_steps_with_terminal():
    # t = 0: delta = 1 + 0.5 * 2 - 1 = 1; t = 1 (done): delta = 0 - 2 = -2.
    # A_1 = -2; A_0 = 1 + 0.5 * 0.8 * (-2) = 0.2.
    rewards = np.array([[1.0], [0.0]])
    values = np.array([[1.0], [2.0]])
    dones = np.array([[0.0], [1.0]])
    adv, _ = compute_gae(rewards, values, dones, np.array([7.0]), 0.5, 0.8)
    np.testing.assert_allclose(adv[:, 0], [0.2, -2.0], rtol=1e-6)
