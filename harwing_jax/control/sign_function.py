"""Matrix sign iterations behind :mod:`harwing_jax.control.riccati`: symplectic (Osborne)
balancing, the scaled Newton sign iteration of a Hamiltonian matrix, and the coupled sign
iteration for Lyapunov equations with its implicit (custom linear solve) derivative.

Kept apart from the Riccati module so that each file has one job: this one knows matrix
functions, that one the control equations built on them.
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jax import lax
from jaxtyping import Array

# Scaled sign iterations need about log2(cond) + a few steps; the caps only bound the loops
# of (nearly) failing problems.
SIGN_MAX_ITER = 100
BALANCE_MAX_ITER = 40
# Determinant scaling speeds up the initial, linearly converging phase only; near
# convergence it would disturb the quadratic phase (Higham, Functions of Matrices, ch. 5).
SCALING_OFF_BELOW = 1e-2


__all__ = [
    "balance_hamiltonian",
    "balance_matrix",
    "hamiltonian_sign",
    "lyapunov_sign",
    "lyapunov_solve",
    "lyapunov_tol",
    "symmetric",
]


def symmetric(x: Array) -> Array:
    return 0.5 * (x + jnp.swapaxes(x, -1, -2))


# ------------------------------------------------------------------ balancing


def _osborne(rc_fn, n: int, dtype) -> Array:
    """Integer exponents e such that d = 2^e balances row against column norms.

    ``rc_fn(d)`` gives the off-diagonal row and column 2-norms of the scaled operator. Every
    index is updated at once (O(n^2) per sweep, no n-long sequential loop): coarser than
    LAPACK's gebal (about 2x larger norms on the plants) but it removes their 1e2-1e7
    imbalance, and Newton-Kleinman does the rest.
    """

    def cond(s):
        _, k, changed = s
        return changed & (k < BALANCE_MAX_ITER)

    def body(s):
        e, k, _ = s
        r, c = rc_fn(jnp.exp2(e))
        good = (r > 0) & (c > 0) & jnp.isfinite(r) & jnp.isfinite(c)
        ratio = jnp.where(good, c / jnp.where(good, r, 1.0), 1.0)
        # sqrt(c/r) balances; half of that step, rounded to a power of two, because full
        # simultaneous steps 2-cycle on these plants. The rounding ends the loop once every
        # row and column pair lies within a factor of 4.
        step = jnp.round(0.25 * jnp.log2(ratio))
        return e + step, k + 1, jnp.any(step != 0)

    e, _, _ = lax.while_loop(cond, body, (jnp.zeros((n,), dtype), 0, jnp.array(True)))
    return e


def _offdiag_norms(M: Array):
    M2 = M * M
    d = jnp.diagonal(M2)
    return jnp.sum(M2, axis=1) - d, jnp.sum(M2, axis=0) - d


def balance_hamiltonian(A: Array, G: Array, Q: Array) -> Array:
    """d of the symplectic scaling diag(d, 1/d) of H = [[A, -G], [-Q, -A^T]]: row i and
    column n+i of H scale with d_i (they hold A[i, :] and G[i, :]), column i and row n+i
    with 1/d_i (A[:, i] and Q[:, i])."""

    def rc(d):
        As = d[:, None] * A / d[None, :]
        Gs = d[:, None] * G * d[None, :]
        Qs = Q / (d[:, None] * d[None, :])
        ra, ca = _offdiag_norms(As)
        return jnp.sqrt(ra + jnp.sum(Gs * Gs, axis=1)), jnp.sqrt(ca + jnp.sum(Qs * Qs, axis=0))

    return jnp.exp2(_osborne(rc, A.shape[0], A.dtype))


def balance_matrix(A: Array) -> Array:
    """d such that D A D^-1 is (roughly) balanced."""

    def rc(d):
        r, c = _offdiag_norms(d[:, None] * A / d[None, :])
        return jnp.sqrt(r), jnp.sqrt(c)

    return jnp.exp2(_osborne(rc, A.shape[0], A.dtype))


# ------------------------------------------------------------------ sign-function kernels


def _norm1(x: Array) -> Array:
    return jnp.max(jnp.sum(jnp.abs(x), axis=-2), axis=-1)


def _inv_and_scale(Z: Array, delta: Array):
    """Z^-1 and the determinant scaling |det Z|^(-1/N), from one LU."""
    N = Z.shape[-1]
    lu, piv = jsl.lu_factor(Z)
    Zinv = jsl.lu_solve((lu, piv), jnp.eye(N, dtype=Z.dtype))
    c = jnp.exp(-jnp.sum(jnp.log(jnp.abs(jnp.diagonal(lu)))) / N)
    c = jnp.where((delta < SCALING_OFF_BELOW) | ~jnp.isfinite(c), 1.0, c)
    return Zinv, c


def _continue(k, delta, delta_prev, tol):
    # Stop on convergence, on stagnation at the rounding floor (the change no longer falls
    # although the iteration is already quadratic), on non-finite values, or at the cap.
    stagnated = (delta_prev < 1e-6) & (delta > 0.5 * delta_prev)
    return (k < SIGN_MAX_ITER) & (delta > tol) & ~stagnated & jnp.isfinite(delta)


def hamiltonian_sign(H: Array, tol: float):
    """sign(H) of a Hamiltonian H by the scaled Newton iteration Z <- (cZ + (cZ)^-1)/2, the
    Hamiltonian structure (J Z symmetric) restored each step so rounding cannot drift it."""
    n = H.shape[0] // 2

    def restore(Z):
        Z11, Z12, Z21, Z22 = Z[:n, :n], Z[:n, n:], Z[n:, :n], Z[n:, n:]
        Y11 = 0.5 * (Z11 - Z22.T)
        return jnp.block([[Y11, symmetric(Z12)], [symmetric(Z21), -Y11.T]])

    def cond(s):
        _, k, delta, delta_prev = s
        return _continue(k, delta, delta_prev, tol)

    def body(s):
        Z, k, delta, _ = s
        Zinv, c = _inv_and_scale(Z, delta)
        Zn = restore(0.5 * (c * Z + Zinv / c))
        return Zn, k + 1, _norm1(Zn - Z) / _norm1(Zn), delta

    big = jnp.array(jnp.finfo(H.dtype).max, H.dtype)  # a finite "not yet"
    Z, k, _, _ = lax.while_loop(cond, body, (H, 0, big, big))
    return Z, k


def lyapunov_sign(A: Array, Q: Array, tol: float):
    """A^T X + X A + Q = 0 (A Hurwitz) by the coupled sign iteration
    A <- (cA + (cA)^-1)/2, Q <- (cQ + A^-T Q A^-1 / c)/2, so that A -> -I and Q -> 2X: the
    Newton sign iteration of [[A^T, Q], [0, -A]] written blockwise, one n x n LU a step.
    Returns (X, iterations, ||A_final + I||_1)."""
    eye = jnp.eye(A.shape[0], dtype=A.dtype)

    def cond(s):
        _, _, k, delta, delta_prev = s
        return _continue(k, delta, delta_prev, tol)

    def body(s):
        Ak, Qk, k, delta, _ = s
        Ainv, c = _inv_and_scale(Ak, delta)
        An = 0.5 * (c * Ak + Ainv / c)
        Qn = 0.5 * (c * Qk + (Ainv.T @ Qk @ Ainv) / c)
        return An, Qn, k + 1, _norm1(An - Ak) / _norm1(An), delta

    big = jnp.array(jnp.finfo(A.dtype).max, A.dtype)
    Af, Qf, k, _, _ = lax.while_loop(cond, body, (A, Q, 0, big, big))
    return 0.5 * Qf, k, _norm1(Af + eye)


def lyapunov_tol(dtype) -> float:
    return float(64 * jnp.finfo(dtype).eps)


# ------------------------------------------------------------------ Lyapunov


def _lyap_solve_scaled(A: Array, Q: Array, d: Array) -> Array:
    # A^T X + X A + Q = 0 with X = D Xs D, As = D A D^-1, Qs = D^-1 Q D^-1.
    As = d[:, None] * A / d[None, :]
    Xs, _, _ = lyapunov_sign(As, Q / (d[:, None] * d[None, :]), lyapunov_tol(A.dtype))
    return d[:, None] * Xs * d[None, :]


def lyapunov_solve(A: Array, Q: Array, d: Array) -> Array:
    """Differentiable solve of A^T X + X A + Q = 0 in the coordinates D A D^-1, with d a
    fixed (not differentiated) balancing of A. If D A D^-1 is balanced so is D^-1 A^T D,
    so the transposed solve reverse mode needs reuses 1/d."""

    def matvec(X):  # L(X) = A^T X + X A; its adjoint is Y -> A Y + Y A^T
        return A.T @ X + X @ A

    def solve(_, b):
        return _lyap_solve_scaled(A, -b, d)

    def transpose_solve(_, b):
        return _lyap_solve_scaled(A.T, -b, 1.0 / d)

    return lax.custom_linear_solve(matvec, -Q, solve, transpose_solve)
