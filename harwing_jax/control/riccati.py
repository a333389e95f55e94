"""Continuous algebraic Riccati and Lyapunov equations, solved in JAX and differentiable.

Conventions:

- CARE (control): ``A^T X + X A - X B R^-1 B^T X + Q = 0`` with ``A - B R^-1 B^T X`` Hurwitz
  (the stabilising solution); LQR gain ``K = R^-1 B^T X`` for ``u = -K x``.
- Lyapunov: ``A^T X + X A + Q = 0`` (the CARE's orientation; SciPy's
  ``solve_continuous_lyapunov(A.T, -Q)``).
- Kalman-Bucy: ``A P + P A^T - P C^T V^-1 C P + G W G^T = 0``, ``L = P C^T V^-1`` for
  ``xhat' = A xhat + B u + L (y - C xhat)``; solved as the CARE of the dual ``(A^T, C^T)``.

Q and R (G W G^T and V) are symmetrised on entry, so derivatives are taken with respect to
their symmetric parts.

**Why this method.** JAX has no ordered real Schur or QZ decomposition (SciPy's Hamiltonian
Schur method needs one), ``jax.scipy.linalg.schur`` runs on the CPU only, and a stable
subspace built from ``jnp.linalg.eig`` goes through complex eigenvector bases of a
non-normal matrix (condition about 4e2 for As(12.5 m/s), worse where modes coalesce) and
loses digits. The forward solve therefore takes

1. the **matrix sign function** of the Hamiltonian ``[[A, -G], [-Q, -A^T]]``
   (G = B R^-1 B^T) by the Newton iteration with determinant scaling, whose stable
   invariant subspace gives X by a least-squares solve. It needs only LU factorisations,
   triangular solves and matrix products (fixed shapes; jit-, vmap- and GPU-friendly),
   converges in 11-16 iterations on the aeroelastic plants whatever their size, and needs
   no stabilising initial guess (there is none to hand above the flutter speed);
2. **Newton-Kleinman defect correction** (solve ``Ac^T D + D Ac = -Res(X)``, ``X += D``):
   the residual is formed explicitly, so one step takes X from the sign iterate's
   inverse-limited accuracy (about 1e-11) to the residual's (the error after a step of
   relative size s is about s^2, so a step below sqrt(eps) needs no confirming step);
3. its Lyapunov equations by the **coupled sign iteration** (Roberts; Benner and
   Quintana-Orti), again LU and products only. Its A-iterate tends to -I exactly when the
   closed loop is Hurwitz, which certifies stability without an eigen-solver.

The plants are badly scaled (||As|| about 4e4 against |lambda| below 400), so the
Hamiltonian is first balanced by a symplectic diagonal similarity diag(D, D^-1), D a power
of two (:mod:`harwing_jax.control.sign_function` holds the iterations).

Against ``scipy.linalg.solve_continuous_are`` on the paper's 48-state plant below, at and
above the flutter speed the solutions agree to 7e-12 or better (weights over five decades),
and where they differ this solver's residual is the smaller one, by 10-100x.

**Derivatives.** :func:`solve_care` is a ``jax.custom_jvp``: differentiating the CARE gives
the Lyapunov equation, with Ac = A - B K,

    Ac^T dX + dX Ac + dA^T X + X dA - (X dB K + K^T dB^T X - K^T dR K) + dQ = 0,

solved through ``lax.custom_linear_solve`` with an explicit transposed solve, so forward and
reverse mode, vmap and higher derivatives all work and the iterations are never
differentiated.

**Failures.** Shapes and ranks raise ValueError in Python before anything is traced, and so
do non-finite data, a non-symmetric Q or R and a non-positive-definite R when they are given
as host values (NumPy arrays or Python numbers; JAX arrays are the caller's, and a bad one
shows as a failed solve). A numerical failure (no stabilising solution, Hamiltonian
eigenvalues on or near the imaginary axis, no convergence) never raises inside the solvers:
each returns a :class:`CareInfo` whose ``status`` is ``Status.FOUND`` or
``Status.DESIGN_FAILED``, and :func:`error_if_failed` makes a program raise at run time
(``equinox.error_if``) with a message naming the design and the reason.

**Limits.** :func:`solve_lyapunov` needs a Hurwitz A. The cost is about a dozen inversions
of a 2n x 2n matrix: fine for n up to a few hundred, not a large-scale (low-rank) method.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PyTree

from ..rules import is_host_value
from ..status import Status
from .sign_function import (
    balance_hamiltonian,
    balance_matrix,
    hamiltonian_sign,
    lyapunov_sign,
    lyapunov_solve,
    lyapunov_tol,
    symmetric,
)

__all__ = [
    "CareInfo",
    "error_if_failed",
    "kalman",
    "lqr",
    "solve_care",
    "solve_lyapunov",
]

_NEWTON_MAX_ITER = 6
_STABILITY_TOL = 1e-6


# Why a solve failed, by :func:`_reason`'s index.
_REASONS = (
    "no stabilising solution was found: the solve gave non-finite values (an unstable mode "
    "the inputs cannot reach, or singular or overflowing data)",
    "no stabilising solution was found: the closed loop it gives is not stable (an unstable "
    "mode the inputs cannot reach, or one the weights do not see)",
    "the iteration did not converge: the Hamiltonian has eigenvalues on or near the "
    "imaginary axis",
)


class CareInfo(eqx.Module):
    """Diagnostics of one Riccati solve (JAX scalars; batched under vmap)."""

    sign_iterations: Int[Array, ""]
    """Newton sign-function iterations on the Hamiltonian."""
    newton_iterations: Int[Array, ""]
    """Newton-Kleinman defect-correction steps."""
    residual: Float[Array, ""]
    """||Res(X)|| / (||Q|| + 2 ||A|| ||X|| + ||G|| ||X||^2) in the balanced coordinates: a
    normwise backward error, about 1e-16 when good (not by itself an accuracy certificate)."""
    stability_error: Float[Array, ""]
    """||sign(Ac) + I||_1 from the last Lyapunov solve: about 0 exactly when the closed loop
    Ac = A - G X is Hurwitz."""
    status: Int[Array, ""]
    """``Status.FOUND`` when X is finite, the residual is at most sqrt(eps) and the closed
    loop is Hurwitz; ``Status.DESIGN_FAILED`` otherwise."""

    @property
    def ok(self) -> Bool[Array, ""]:
        """The solve succeeded (``status == Status.FOUND``)."""
        return self.status == Status.FOUND

    def failure(self) -> str | None:
        """Why a solve failed, in words, read on the host; None when it succeeded."""
        if bool(np.all(np.asarray(self.ok))):
            return None
        reason = _REASONS[int(np.max(np.asarray(_reason(self))))]
        if reason == _REASONS[2]:
            residual = float(np.max(np.asarray(self.residual)))
            reason = reason.replace("converge:", f"converge (residual {residual:.1e}):")
        return reason


def _reason(info: CareInfo) -> Int[Array, ""]:
    """Index into ``_REASONS`` of why ``info``'s solve failed (meaningful only if it did)."""
    finite = jnp.isfinite(info.residual) & jnp.isfinite(info.stability_error)
    return jnp.where(~finite, 0, jnp.where(info.stability_error > _STABILITY_TOL, 1, 2))


def error_if_failed(x: PyTree, info: CareInfo, what: str) -> PyTree:
    """``x``, raising at run time (``equinox.EquinoxRuntimeError`` under ``eqx.filter_jit``)
    if ``info``'s solve failed, with the message ``"{what}: {reason}"``. ``what`` is static
    (e.g. ``"control: the LQR design failed"``). Works under jit and vmap."""
    # Under vmap equinox raises the largest index of the batch: 0 for the good members.
    index = jnp.where(info.ok, 0, _reason(info))
    return eqx.branched_error_if(x, ~info.ok, index, [f"{what}: {r}" for r in _REASONS])


# ------------------------------------------------------------------ validation (Python)


def _as_float_matrix(x, name: str, fn: str) -> Array | np.ndarray:
    """x as a 2-D real array: NumPy if it was given on the host (its values are then
    checked), else a JAX array (not read back: a bad value shows as a failed solve)."""
    x = np.asarray(x) if is_host_value(x) else jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.complexfloating):
        raise ValueError(f"{fn}: {name} must be real, got dtype {x.dtype}")
    if x.ndim != 2:
        raise ValueError(f"{fn}: {name} must be a 2-D array, got shape {x.shape}")
    return x


def _check_finite(x, name: str, fn: str) -> None:
    if isinstance(x, np.ndarray) and not np.all(np.isfinite(x)):
        raise ValueError(f"{fn}: {name} contains non-finite values")


def _check_sym(x, name: str, fn: str, pd: bool) -> None:
    if not isinstance(x, np.ndarray):
        return
    xv = x.astype(np.float64)
    if not np.all(np.isfinite(xv)):
        raise ValueError(f"{fn}: {name} contains non-finite values")
    scale = max(float(np.max(np.abs(xv), initial=0.0)), np.finfo(np.float64).tiny)
    # Matrices assembled in floating point are symmetric only to rounding; they are
    # symmetrised anyway, so only a real asymmetry is an error.
    if np.max(np.abs(xv - xv.T), initial=0.0) > 1e-8 * scale:
        raise ValueError(f"{fn}: {name} must be symmetric")
    if pd:
        ev = np.linalg.eigvalsh(0.5 * (xv + xv.T))
        if ev[0] <= 0.0:
            raise ValueError(
                f"{fn}: {name} must be positive definite (smallest eigenvalue {ev[0]:.3e})"
            )


def _common_dtype(*xs):
    dt = jnp.result_type(*[x.dtype for x in xs], jnp.float32)
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


def _validate_care(A, B, Q, R, fn: str, names=("A", "B", "Q", "R")):
    nA, nB, nQ, nR = names
    A = _as_float_matrix(A, nA, fn)
    B = _as_float_matrix(B, nB, fn)
    Q = _as_float_matrix(Q, nQ, fn)
    R = _as_float_matrix(R, nR, fn)
    n, n2 = A.shape
    if n != n2:
        raise ValueError(f"{fn}: {nA} must be square, got shape {A.shape}")
    if B.shape[0] != n:
        raise ValueError(f"{fn}: {nB} must have {n} rows to match {nA}, got shape {B.shape}")
    m = B.shape[1]
    if m == 0:
        raise ValueError(f"{fn}: {nB} must have at least one column, got shape {B.shape}")
    if Q.shape != (n, n):
        raise ValueError(f"{fn}: {nQ} must have shape {(n, n)}, got {Q.shape}")
    if R.shape != (m, m):
        raise ValueError(f"{fn}: {nR} must have shape {(m, m)} (columns of {nB}), got {R.shape}")
    _check_finite(A, nA, fn)
    _check_finite(B, nB, fn)
    _check_sym(Q, nQ, fn, pd=False)
    _check_sym(R, nR, fn, pd=True)
    dt = _common_dtype(A, B, Q, R)
    return tuple(jnp.asarray(x, dtype=dt) for x in (A, B, Q, R))


def solve_lyapunov(
    A: Float[ArrayLike, "n n"], Q: Float[ArrayLike, "n n"], *, balance: bool = True
) -> Float[Array, "n n"]:
    """X with A^T X + X A + Q = 0, for a Hurwitz A (``solve_continuous_lyapunov(A.T, -Q)``).

    Differentiable in A and Q by the implicit function theorem. If A is not Hurwitz the
    result is meaningless (the sign iteration tends to sign(A) != -I) and no flag says so:
    check stability first (the CARE's :attr:`CareInfo.stability_error` does).
    """
    fn = "solve_lyapunov"
    A = _as_float_matrix(A, "A", fn)
    Q = _as_float_matrix(Q, "Q", fn)
    n, n2 = A.shape
    if n != n2:
        raise ValueError(f"{fn}: A must be square, got shape {A.shape}")
    if Q.shape != (n, n):
        raise ValueError(f"{fn}: Q must have shape {(n, n)}, got {Q.shape}")
    _check_finite(A, "A", fn)
    _check_finite(Q, "Q", fn)
    dt = _common_dtype(A, Q)
    A, Q = jnp.asarray(A, dtype=dt), jnp.asarray(Q, dtype=dt)
    d = balance_matrix(lax.stop_gradient(A)) if balance else jnp.ones((n,), dt)
    return lyapunov_solve(A, Q, d)


# ------------------------------------------------------------------ CARE


def _gram(B: Array, R: Array) -> Array:
    """G = B R^-1 B^T, symmetric positive semi-definite by construction (Cholesky of R)."""
    Bw = jsl.solve_triangular(jnp.linalg.cholesky(R), B.T, lower=True)
    return Bw.T @ Bw


def _residual(A, G, Q, X):
    return A.T @ X + X @ A - X @ G @ X + Q


def _care_impl(A, B, Q, R, balance: bool):
    n = A.shape[0]
    dt = A.dtype
    eps = jnp.finfo(dt).eps
    G = _gram(B, R)
    d = balance_hamiltonian(A, G, Q) if balance else jnp.ones((n,), dt)
    As = d[:, None] * A / d[None, :]
    Gs = d[:, None] * G * d[None, :]
    Qs = Q / (d[:, None] * d[None, :])

    # A loose tolerance suffices: Newton-Kleinman below supplies the last digits.
    Z, n_sign = hamiltonian_sign(jnp.block([[As, -Gs], [-Qs, -As.T]]), tol=float(1e4 * eps))
    # The stable invariant subspace [I; X] is the kernel of sign(H) + I:
    # [Z12; Z22 + I] X = -[Z11 + I; Z21], a 2n x n least-squares problem (QR).
    eye = jnp.eye(n, dtype=dt)
    M = jnp.concatenate([Z[:n, n:], Z[n:, n:] + eye], axis=0)
    rhs = -jnp.concatenate([Z[:n, :n] + eye, Z[n:, :n]], axis=0)
    Qm, Rm = jnp.linalg.qr(M)
    Xs = symmetric(jsl.solve_triangular(Rm, Qm.T @ rhs, lower=False))

    lyap_tol = lyapunov_tol(dt)

    def cond(s):
        _, k, step, step_prev, _ = s
        # Quadratic convergence: a step <= sqrt(eps) leaves an error of about eps. A step
        # that no longer shrinks 4x once small is rounding noise (the cond * eps floor).
        stagnated = (step_prev < 1e-6) & (step > 0.25 * step_prev)
        return (k < _NEWTON_MAX_ITER) & (step > jnp.sqrt(eps)) & ~stagnated & jnp.isfinite(step)

    def body(s):
        X, k, step_prev, _, _ = s
        D, _, serr = lyapunov_sign(As - Gs @ X, symmetric(_residual(As, Gs, Qs, X)), lyap_tol)
        Xn = X + symmetric(D)
        return Xn, k + 1, jnp.linalg.norm(D) / jnp.linalg.norm(Xn), step_prev, serr

    big = jnp.array(jnp.finfo(dt).max, dt)
    Xs, n_newton, _, _, serr = lax.while_loop(cond, body, (Xs, 0, big, big, big))

    # Backward error in the balanced coordinates, where a few huge entries of the
    # unbalanced A cannot flatter it.
    nX = jnp.linalg.norm(Xs)
    denom = jnp.linalg.norm(Qs) + 2 * jnp.linalg.norm(As) * nX + jnp.linalg.norm(Gs) * nX**2
    res = jnp.linalg.norm(_residual(As, Gs, Qs, Xs)) / jnp.where(denom > 0, denom, 1.0)
    X = symmetric(d[:, None] * Xs * d[None, :])
    ok = jnp.all(jnp.isfinite(X)) & (res <= jnp.sqrt(eps)) & (serr <= _STABILITY_TOL)
    status = jnp.where(ok, Status.FOUND, Status.DESIGN_FAILED)
    # The diagnostics travel as one float vector with a zero tangent; d comes back so the
    # tangent's Lyapunov solves reuse the balancing.
    info = jnp.stack([n_sign.astype(dt), n_newton.astype(dt), res, serr, status.astype(dt)])
    return X, info, d


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _care(A, B, Q, R, balance):
    return _care_impl(A, B, Q, R, balance)


@_care.defjvp
def _care_jvp(balance, primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    # _care (not _care_impl) for the primal keeps higher derivatives implicit too.
    X, info, d = _care(A, B, Q, R, balance)
    K = jnp.linalg.solve(R, B.T @ X)
    Ac = A - B @ K
    # The residual's derivative, X dG X written with K so that G is never formed.
    E = dA.T @ X + X @ dA - (X @ dB @ K + K.T @ dB.T @ X - K.T @ dR @ K) + dQ
    dX = symmetric(lyapunov_solve(Ac, symmetric(E), lax.stop_gradient(d)))
    return (X, info, d), (dX, jnp.zeros_like(info), jnp.zeros_like(d))


def _unpack(info: Array) -> CareInfo:
    return CareInfo(
        sign_iterations=info[..., 0].astype(jnp.int32),
        newton_iterations=info[..., 1].astype(jnp.int32),
        residual=info[..., 2],
        stability_error=info[..., 3],
        status=jnp.round(info[..., 4]).astype(jnp.int32),
    )


def solve_care(
    A: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    Q: Float[ArrayLike, "n n"],
    R: Float[ArrayLike, "m m"],
    *,
    balance: bool = True,
) -> tuple[Float[Array, "n n"], CareInfo]:
    """The stabilising X of A^T X + X A - X B R^-1 B^T X + Q = 0, and its diagnostics.

    Needs (A, B) stabilisable, no mode of A on the imaginary axis that Q does not see, R
    symmetric positive definite and Q symmetric; A may be unstable (above the flutter
    speed). Never raises at run time: X is returned whatever happened and ``info.status``
    (``info.ok``) says whether to trust it. Differentiable in every argument (implicit
    function theorem).
    """
    A, B, Q, R = _validate_care(A, B, Q, R, "solve_care")
    X, info, _ = _care(A, B, symmetric(Q), symmetric(R), balance)
    return X, _unpack(info)


def lqr(
    A: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    Q: Float[ArrayLike, "n n"],
    R: Float[ArrayLike, "m m"],
    *,
    balance: bool = True,
) -> tuple[Float[Array, "m n"], CareInfo]:
    """The LQR gain K = R^-1 B^T X for u = -K x (X from :func:`solve_care`), with the
    solve's diagnostics."""
    A, B, Q, R = _validate_care(A, B, Q, R, "lqr")
    X, info, _ = _care(A, B, symmetric(Q), symmetric(R), balance)  # validated once, above
    return jnp.linalg.solve(symmetric(R), B.T @ X), _unpack(info)


def kalman(
    A: Float[ArrayLike, "n n"],
    C: Float[ArrayLike, "p n"],
    G: Float[ArrayLike, "n q"],
    W: Float[ArrayLike, "q q"] | float,
    V: Float[ArrayLike, "p p"],
    *,
    balance: bool = True,
) -> tuple[Float[Array, "n p"], CareInfo]:
    """The steady Kalman-Bucy gain L = P C^T V^-1, with the solve's diagnostics.

    P solves A P + P A^T - P C^T V^-1 C P + G W G^T = 0 for process noise G w (intensity W,
    a matrix or a scalar times I) and measurement noise of intensity V; then A - L C is
    Hurwitz and the estimator is xhat' = A xhat + B u + L (y - C xhat).
    """
    fn = "kalman"
    A = _as_float_matrix(A, "A", fn)
    C = _as_float_matrix(C, "C", fn)
    G = _as_float_matrix(G, "G", fn)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"{fn}: A must be square, got shape {A.shape}")
    if C.shape[1] != n:
        raise ValueError(f"{fn}: C must have {n} columns to match A, got shape {C.shape}")
    if G.shape[0] != n:
        raise ValueError(f"{fn}: G must have {n} rows to match A, got shape {G.shape}")
    q = G.shape[1]
    W = np.asarray(W) if is_host_value(W) else jnp.asarray(W)
    if W.ndim == 0:
        W = W * np.eye(q, dtype=_common_dtype(W, G))
    W = _as_float_matrix(W, "W", fn)
    if W.shape != (q, q):
        raise ValueError(f"{fn}: W must be a scalar or have shape {(q, q)}, got {W.shape}")
    _check_sym(W, "W", fn, pd=False)
    p = C.shape[0]
    V = _as_float_matrix(V, "V", fn)
    if V.shape != (p, p):
        raise ValueError(f"{fn}: V must have shape {(p, p)} (rows of C), got {V.shape}")
    At, Ct, Qd, V = _validate_care(
        A.T, C.T, G @ symmetric(W) @ G.T, V, fn, names=("A^T", "C^T", "G W G^T", "V")
    )
    P, info, _ = _care(At, Ct, symmetric(Qd), symmetric(V), balance)  # validated once, above
    return P @ jnp.linalg.solve(symmetric(V), Ct.T).T, _unpack(info)
