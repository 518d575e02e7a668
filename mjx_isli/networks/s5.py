"""S5 state-space layer (Smith, Warrington and Linderman, ICLR 2023) with episode resets.

One diagonal complex linear recurrence per layer, in continuous time
    x'(t) = Lambda x(t) + B_tilde u(t),   y(t) = 2 Re(C_tilde x(t)) + D u(t),
discretised with a zero-order hold. Conjugate symmetry keeps only the P/2 eigenvalues with Im >= 0 (the
other half are their conjugates, which is why the output takes twice the real part). Re(Lambda) is
clipped below zero so that the recurrence stays stable over unbounded horizons.

Resets: where ``resets[t]`` is true the state before step t is zeroed, x_t = B_bar u_t, so that nothing
from an earlier episode reaches step t. Over a rollout this is a parallel associative scan whose
transition is masked, A_t = 0 where reset, else Lambda_bar; acting uses the one-step recurrence. The two
compute the same thing (tests/test_s5.py).

The pure functions ``discretize_zoh``, ``binary_operator``, ``apply_ssm`` and ``step_ssm`` carry the
maths; the Flax modules only own the parameters.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_isli.networks import s5_init

EIG_MAX_REAL = -1e-4  # 1/s, upper clip on Re(Lambda); S5 (``clip_eigs``): keeps |Lambda_bar| < 1


def discretize_zoh(lam: jax.Array, b_tilde: jax.Array, delta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Zero-order-hold discretisation of a diagonal system.

    Args:
      lam: Lambda (P/2,) complex64, continuous-time eigenvalues, Re < 0.
      b_tilde: B_tilde (P/2, H) complex64, input matrix in the eigenbasis.
      delta: Delta (P/2,) float32, timescales (> 0).
    Returns:
      lam_bar (P/2,) complex64, exp(Lambda Delta); b_bar (P/2, H) complex64, Lambda^-1 (Lambda_bar - 1) B.
    """
    lam_bar = jnp.exp(lam * delta)
    b_bar = ((lam_bar - 1.0) / lam)[:, None] * b_tilde
    return lam_bar, b_bar


def binary_operator(q_i: tuple[jax.Array, jax.Array], q_j: tuple[jax.Array, jax.Array]):
    """Composition of two affine maps x -> a x + b, first q_i then q_j (associative).

    Args:
      q_i, q_j: (a, b), each (..., P/2) complex64, with any matching leading axes.
    Returns:
      (a_j a_i, a_j b_i + b_j), the same shapes.
    """
    a_i, b_i = q_i
    a_j, b_j = q_j
    return a_j * a_i, a_j * b_i + b_j


def _input_drive(b_bar: jax.Array, u: jax.Array) -> jax.Array:
    """B_bar u with two real matmuls: b_bar (P/2, H) complex64, u (..., H) float32 -> (..., P/2) complex64."""
    return jax.lax.complex(u @ b_bar.real.T, u @ b_bar.imag.T)


def _readout(c_tilde: jax.Array, d: jax.Array, x: jax.Array, u: jax.Array) -> jax.Array:
    """2 Re(C_tilde x) + D u: c_tilde (H, P/2) complex64, d (H,) float32, x (..., P/2) complex64,
    u (..., H) float32 -> (..., H) float32."""
    return 2.0 * (x.real @ c_tilde.real.T - x.imag @ c_tilde.imag.T) + d * u


def apply_ssm(lam_bar: jax.Array, b_bar: jax.Array, c_tilde: jax.Array, d: jax.Array, x0: jax.Array,
              u: jax.Array, resets: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Run the discrete system over a rollout with a parallel associative scan over time.

    Args:
      lam_bar: (P/2,) complex64; b_bar: (P/2, H) complex64; c_tilde: (H, P/2) complex64; d: (H,) float32.
      x0: (B, P/2) complex64, the state before the first step.
      u: (T, B, H) float32 inputs.
      resets: (T, B) bool, true where the state is zeroed before that step (first step of an episode).
    Returns:
      x_T (B, P/2) complex64, the state after the last step; y (T, B, H) float32 outputs.
    """
    a = jnp.where(resets[..., None], jnp.zeros_like(lam_bar), lam_bar)  # (T, B, P/2)
    bu = _input_drive(b_bar, u)
    # x0 enters through the first affine map only, masked by its reset like any other state.
    bu = bu.at[0].add(a[0] * x0)
    _, xs = jax.lax.associative_scan(binary_operator, (a, bu), axis=0)
    return xs[-1], _readout(c_tilde, d, xs, u)


def step_ssm(lam_bar: jax.Array, b_bar: jax.Array, c_tilde: jax.Array, d: jax.Array, x: jax.Array,
             u: jax.Array, reset: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One step of the discrete system (acting).

    Args:
      lam_bar, b_bar, c_tilde, d: as in ``apply_ssm``.
      x: (B, P/2) complex64, the previous state.
      u: (B, H) float32 input; reset: (B,) bool.
    Returns:
      the new state (B, P/2) complex64 and the output y (B, H) float32.
    """
    x = jnp.where(reset[:, None], jnp.zeros_like(x), x) * lam_bar + _input_drive(b_bar, u)
    return x, _readout(c_tilde, d, x, u)


def _as_complex(x: jax.Array) -> jax.Array:
    """(..., 2) float32 (real, imag) -> (...) complex64."""
    return jax.lax.complex(x[..., 0], x[..., 1])


class S5SSM(nn.Module):
    """The S5 linear system: parameters and their discretisation (maths in the pure functions above).

    Attributes:
      d_model: H, input and output width.
      ssm_size: P, the full state size before conjugate symmetry (S5's ``ssm_size_base``).
      blocks: J, HiPPO blocks on the diagonal of the initial state matrix.
      dt_min, dt_max: range of the initial timescales Delta.
    """

    d_model: int
    ssm_size: int
    blocks: int
    dt_min: float
    dt_max: float

    def setup(self):
        _, v, v_inv = s5_init.s5_eigenbasis(self.ssm_size, self.blocks)
        half = self.ssm_size // 2
        self.lambda_ri = self.param("lambda", s5_init.lambda_init(self.ssm_size, self.blocks), (half, 2))
        self.b_tilde_ri = self.param("b_tilde", s5_init.b_tilde_init(v_inv), (half, self.d_model, 2))
        self.c_tilde_ri = self.param("c_tilde", s5_init.c_tilde_init(v), (self.d_model, half, 2))
        self.d = self.param("d", nn.initializers.normal(1.0), (self.d_model,))
        self.log_step = self.param("log_step", s5_init.log_step_init(self.dt_min, self.dt_max), (half,))

    def system(self) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """(lam_bar (P/2,), b_bar (P/2, H), c_tilde (H, P/2)) complex64 and d (H,) float32."""
        lam = jax.lax.complex(jnp.minimum(self.lambda_ri[:, 0], EIG_MAX_REAL), self.lambda_ri[:, 1])
        lam_bar, b_bar = discretize_zoh(lam, _as_complex(self.b_tilde_ri), jnp.exp(self.log_step))
        return lam_bar, b_bar, _as_complex(self.c_tilde_ri), self.d

    def __call__(self, x0: jax.Array, u: jax.Array, resets: jax.Array) -> tuple[jax.Array, jax.Array]:
        """x0 (B, P/2) complex64, u (T, B, H), resets (T, B) -> x_T (B, P/2), y (T, B, H)."""
        return apply_ssm(*self.system(), x0, u, resets)

    def step(self, x: jax.Array, u: jax.Array, reset: jax.Array) -> tuple[jax.Array, jax.Array]:
        """x (B, P/2) complex64, u (B, H), reset (B,) -> x (B, P/2), y (B, H)."""
        return step_ssm(*self.system(), x, u, reset)


class S5Block(nn.Module):
    """S5's pre-norm sequence layer: x + GLU(GELU(SSM(LayerNorm(x)))), GLU(z) = z * sigmoid(W z + b)."""

    d_model: int
    ssm_size: int
    blocks: int
    dt_min: float
    dt_max: float

    def setup(self):
        self.norm = nn.LayerNorm()
        self.ssm = S5SSM(self.d_model, self.ssm_size, self.blocks, self.dt_min, self.dt_max)
        self.gate = nn.Dense(self.d_model)

    def _mix(self, y: jax.Array) -> jax.Array:
        y = nn.gelu(y)
        return y * nn.sigmoid(self.gate(y))

    def __call__(self, x0: jax.Array, u: jax.Array, resets: jax.Array) -> tuple[jax.Array, jax.Array]:
        """x0 (B, P/2) complex64, u (T, B, H) float32, resets (T, B) bool -> x_T, (T, B, H)."""
        x_last, y = self.ssm(x0, self.norm(u), resets)
        return x_last, u + self._mix(y)

    def step(self, x: jax.Array, u: jax.Array, reset: jax.Array) -> tuple[jax.Array, jax.Array]:
        """x (B, P/2) complex64, u (B, H) float32, reset (B,) bool -> x, (B, H)."""
        x, y = self.ssm.step(x, self.norm(u), reset)
        return x, u + self._mix(y)


class S5Encoder(nn.Module):
    """Dense input projection to H, then ``n_layers`` S5 blocks; the carry is one state per block.

    Carry: tuple of ``n_layers`` arrays (B, P/2) complex64, zeros at the start of an episode.
    """

    d_model: int
    ssm_size: int
    blocks: int
    n_layers: int
    dt_min: float
    dt_max: float

    def setup(self):
        self.proj = nn.Dense(self.d_model)
        self.layers = [S5Block(self.d_model, self.ssm_size, self.blocks, self.dt_min, self.dt_max)
                       for _ in range(self.n_layers)]

    def __call__(self, carry: tuple[jax.Array, ...], e: jax.Array, resets: jax.Array):
        """carry, e (T, B, F) float32 embeddings, resets (T, B) bool -> carry, (T, B, H) float32."""
        u = self.proj(e)
        out = []
        for layer, x0 in zip(self.layers, carry, strict=True):
            x, u = layer(x0, u, resets)
            out.append(x)
        return tuple(out), u

    def step(self, carry: tuple[jax.Array, ...], e: jax.Array, reset: jax.Array):
        """carry, e (B, F) float32, reset (B,) bool -> carry, (B, H) float32."""
        u = self.proj(e)
        out = []
        for layer, x in zip(self.layers, carry, strict=True):
            x, u = layer.step(x, u, reset)
            out.append(x)
        return tuple(out), u


def s5_initial_carry(n_layers: int, ssm_size: int, batch_size: int) -> tuple[jax.Array, ...]:
    """Zero state of an ``S5Encoder``: ``n_layers`` arrays (batch_size, P/2) complex64."""
    return tuple(jnp.zeros((batch_size, ssm_size // 2), jnp.complex64) for _ in range(n_layers))
