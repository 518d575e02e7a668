"""Initialisers of the S5 layer (Smith, Warrington and Linderman, ICLR 2023, sections 3-4).

The state matrix starts as the diagonalised normal part of HiPPO-LegS (its normal-plus-low-rank form,
Gu et al. 2022), block-diagonal over ``blocks`` copies of a smaller HiPPO; B and C are random matrices
mapped into that eigenbasis; the log timescales are uniform between ``log(dt_min)`` and ``log(dt_max)``.
Complex parameters are stored as real arrays with a trailing (real, imag) axis of size 2, so that
optimisers and checkpoints see only float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def hippo_legs(n: int) -> np.ndarray:
    """HiPPO-LegS state matrix A, (n, n) float64: A_nk = -sqrt(2n+1) sqrt(2k+1) for n > k, -(n+1) on the
    diagonal, 0 above it."""
    p = np.sqrt(1.0 + 2.0 * np.arange(n))
    a = np.tril(p[:, None] * p[None, :]) - np.diag(np.arange(n))
    return -a


def hippo_legs_nplr(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normal-plus-low-rank split of HiPPO-LegS: A = S - p p^T with S normal.

    Returns A (n, n), the low-rank factor p (n,) and the HiPPO input vector b (n,), all float64.
    """
    p = np.sqrt(np.arange(n) + 0.5)
    b = np.sqrt(2.0 * np.arange(n) + 1.0)
    return hippo_legs(n), p, b


def hippo_legs_dplr(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of the normal part S of HiPPO-LegS.

    S = A + p p^T is -1/2 I plus a skew-symmetric matrix, so its eigenvalues share the real part -1/2
    (the mean of its diagonal, taken as such for numerical exactness) and its eigenvectors are unitary.
    Returns Lambda (n,) complex128 and V (n, n) complex128 with S = V diag(Lambda) V^H, eigenvalues in
    conjugate pairs, sorted so that the first n/2 have non-negative imaginary part.
    """
    a, p, _ = hippo_legs_nplr(n)
    s = a + p[:, None] * p[None, :]
    real = np.mean(np.diagonal(s)) * np.ones(n)
    # S - real I is skew-symmetric, so -i (S - real I) is Hermitian: eigh gives real eigenvalues
    # and orthonormal eigenvectors.
    imag, v = np.linalg.eigh(-1j * (s - np.diag(real)))
    order = np.argsort(-imag, kind="stable")
    return real + 1j * imag[order], v[:, order]


def s5_eigenbasis(ssm_size: int, blocks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal HiPPO eigenbasis with conjugate symmetry kept to half the state.

    Args:
      ssm_size: full state size P (S5's ``ssm_size_base``), divisible by 2 * blocks.
      blocks: number J of HiPPO blocks on the diagonal.
    Returns:
      Lambda (P/2,) complex128, the eigenvalues with Im >= 0 of each block, blocks concatenated;
      V (P, P/2) complex128, the matching eigenvectors (block-diagonal);
      V_inv (P/2, P) complex128, V^H (the pseudo-inverse on the kept half).
    """
    if ssm_size % (2 * blocks):
        raise ValueError(f"network.ssm_size={ssm_size} must be divisible by "
                         f"2 * network.ssm_blocks={2 * blocks}")
    block = ssm_size // blocks
    lam, v = hippo_legs_dplr(block)
    lam, v = lam[: block // 2], v[:, : block // 2]
    lam_all = np.tile(lam, blocks)
    v_all = np.kron(np.eye(blocks), v)  # the same block J times on the diagonal
    return lam_all, v_all, v_all.conj().T


def lambda_init(ssm_size: int, blocks: int):
    """Initialiser of Lambda as (P/2, 2) float32 (real, imag), for ``self.param``."""
    lam = s5_eigenbasis(ssm_size, blocks)[0]

    def init(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        del key  # deterministic: the HiPPO spectrum
        return jnp.asarray(np.stack([lam.real, lam.imag], -1), jnp.float32).reshape(shape)

    return init


def b_tilde_init(v_inv: np.ndarray):
    """Initialiser of B_tilde = V^-1 B as (P/2, H, 2) float32, B (P, H) LeCun-normal."""

    def init(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        half, h, _ = shape
        b = jax.nn.initializers.lecun_normal()(key, (v_inv.shape[1], h), jnp.float32)
        b_tilde = jnp.asarray(v_inv, jnp.complex64) @ b.astype(jnp.complex64)
        return jnp.stack([b_tilde.real, b_tilde.imag], -1)

    return init


def c_tilde_init(v: np.ndarray):
    """Initialiser of C_tilde = C V as (H, P/2, 2) float32, C (H, P) complex with i.i.d. N(0, 1/P) real
    and imaginary parts (the LeCun scale over the state that S5's ``trunc_standard_normal`` gives each
    row, untruncated here)."""

    def init(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        h = shape[0]
        k_re, k_im = jax.random.split(key)
        full = v.shape[0]
        c = (jax.random.normal(k_re, (h, full)) + 1j * jax.random.normal(k_im, (h, full))) / np.sqrt(full)
        c_tilde = c.astype(jnp.complex64) @ jnp.asarray(v, jnp.complex64)
        return jnp.stack([c_tilde.real, c_tilde.imag], -1)

    return init


def log_step_init(dt_min: float, dt_max: float):
    """Initialiser of log Delta, (P/2,) float32, uniform in [log dt_min, log dt_max]."""

    def init(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        u = jax.random.uniform(key, shape)
        return u * (np.log(dt_max) - np.log(dt_min)) + np.log(dt_min)

    return init
