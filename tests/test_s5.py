"""S5 layer: HiPPO initialisation, discretisation, and the resettable scan against its recurrence."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_isli.networks import s5, s5_init

T, B, H, P = 256, 3, 16, 32  # steps, envs, width, state size (P/2 = 16 complex)


def test_hippo_legs_hand_case():
    r3, r5, r15 = np.sqrt(3), np.sqrt(5), np.sqrt(15)
    expected = -np.array([[1.0, 0, 0], [r3, 2, 0], [r5, r15, 3]])
    np.testing.assert_allclose(s5_init.hippo_legs(3), expected, rtol=1e-12)


def test_dplr_diagonalises_the_normal_part():
    n = 16
    a, p, _ = s5_init.hippo_legs_nplr(n)
    lam, v = s5_init.hippo_legs_dplr(n)
    s = a + np.outer(p, p)
    np.testing.assert_allclose(v @ np.diag(lam) @ v.conj().T, s, atol=1e-10)
    np.testing.assert_allclose(lam.real, -0.5, atol=1e-12)
    assert np.all(lam.imag[: n // 2] > 0) and np.allclose(lam[n // 2:], np.conj(lam[: n // 2])[::-1])


def test_eigenbasis_blocks_and_conjugate_half():
    lam, v, v_inv = s5_init.s5_eigenbasis(P, blocks=2)
    assert lam.shape == (P // 2,) and v.shape == (P, P // 2) and v_inv.shape == (P // 2, P)
    np.testing.assert_allclose(v_inv @ v, np.eye(P // 2), atol=1e-10)
    np.testing.assert_allclose(lam[: P // 4], lam[P // 4:])  # the two blocks share the spectrum
    with pytest.raises(ValueError, match="ssm_size"):
        s5_init.s5_eigenbasis(30, blocks=4)


def test_discretize_zoh_matches_the_integral():
    lam = jnp.array([-0.5 + 2.0j, -0.1 + 0.0j], jnp.complex64)
    b = jnp.array([[1.0 + 0.5j], [2.0 + 0.0j]], jnp.complex64)
    delta = jnp.array([0.3, 0.05], jnp.float32)
    lam_bar, b_bar = s5.discretize_zoh(lam, b, delta)
    np.testing.assert_allclose(lam_bar, np.exp(np.asarray(lam) * np.asarray(delta)), rtol=1e-6)
    # ZOH: B_bar = int_0^Delta exp(Lambda s) ds B, by the midpoint rule.
    for i in range(2):
        s = (np.arange(20000) + 0.5) / 20000 * float(delta[i])
        integral = np.exp(complex(lam[i]) * s).mean() * float(delta[i])
        np.testing.assert_allclose(complex(b_bar[i, 0]), integral * complex(b[i, 0]), rtol=1e-5)


def test_binary_operator_is_associative_affine_composition():
    k = jax.random.split(jax.random.PRNGKey(0), 6)
    q = [(jax.random.normal(k[2 * i], (4,)) + 0j, jax.random.normal(k[2 * i + 1], (4,)) + 0j)
         for i in range(3)]
    left = s5.binary_operator(s5.binary_operator(q[0], q[1]), q[2])
    right = s5.binary_operator(q[0], s5.binary_operator(q[1], q[2]))
    np.testing.assert_allclose(left[0], right[0], rtol=1e-6)
    np.testing.assert_allclose(left[1], right[1], rtol=1e-5)
    x = jnp.ones(4)  # applying the composition equals applying q0 then q1
    np.testing.assert_allclose(s5.binary_operator(q[0], q[1])[0] * x + s5.binary_operator(q[0], q[1])[1],
                               q[1][0] * (q[0][0] * x + q[0][1]) + q[1][1], rtol=1e-5)


@pytest.fixture(scope="module")
def layer():
    module = s5.S5SSM(d_model=H, ssm_size=P, blocks=2, dt_min=0.001, dt_max=0.1)
    x0 = jnp.zeros((B, P // 2), jnp.complex64)
    params = module.init(jax.random.PRNGKey(0), x0, jnp.zeros((1, B, H)), jnp.zeros((1, B), bool))
    # Slow modes (long memory) so that a missing reset would show.
    params["params"]["log_step"] = jnp.full((P // 2,), np.log(0.01))
    return module, params


def _inputs(seed):
    k = jax.random.split(jax.random.PRNGKey(seed), 3)
    u = jax.random.normal(k[0], (T, B, H))
    resets = jax.random.bernoulli(k[1], 0.03, (T, B))
    x0 = jax.lax.complex(*jax.random.normal(k[2], (2, B, P // 2)))
    return u, resets, x0


def test_scan_equals_step_recurrence_over_256_steps_with_resets(layer):
    module, params = layer
    u, resets, x0 = _inputs(1)
    x_scan, y_scan = jax.jit(module.apply)(params, x0, u, resets)

    def body(x, inp):
        return module.apply(params, x, *inp, method=s5.S5SSM.step)

    x_loop, y_loop = jax.jit(lambda x: jax.lax.scan(body, x, (u, resets)))(x0)
    assert resets.any() and not resets.all()
    np.testing.assert_allclose(y_scan, y_loop, atol=1e-5)
    np.testing.assert_allclose(x_scan, x_loop, atol=1e-5)


@pytest.mark.slow
def test_outputs_after_a_reset_ignore_earlier_inputs(layer):
    module, params = layer
    u, _, x0 = _inputs(2)
    r = 100
    resets = jnp.zeros((T, B), bool).at[r].set(True)
    u_other = u.at[:r].set(-3.0 * u[:r])
    _, y = module.apply(params, x0, u, resets)
    _, y_other = module.apply(params, 2.0 * x0, u_other, resets)
    np.testing.assert_allclose(y[r:], y_other[r:], atol=1e-6)
    assert np.abs(np.asarray(y[:r] - y_other[:r])).max() > 1e-2  # the earlier inputs did matter


def test_eigenvalue_clipping_keeps_the_system_stable(layer):
    module, params = layer
    bad = jax.tree.map(lambda x: x, params)
    bad["params"]["lambda"] = bad["params"]["lambda"].at[:, 0].set(1.0)  # Re(Lambda) > 0 would blow up
    lam_bar, _, _, _ = module.apply(bad, method=s5.S5SSM.system)
    assert np.all(np.abs(np.asarray(lam_bar)) < 1.0)
