"""Rayleigh-Ritz structure of the chordwise-rigid cantilever wing with aileron (Eq. 1-10).

Per strip the section has plunge h, pitch alpha and aileron deflection beta. Their spanwise
shapes are assumed modes: clamped-free Krylov bending functions, clamped-free torsion sines
and free-free aileron cosines (Eq. 7; docs/conventions.md §2). The generalized matrices are
integrated exactly by Gauss-Legendre quadrature rather than summed over strips, so that the
structural model does not depend on the aerodynamic discretisation.

With ``n_aileron = 1`` the only aileron shape is psi_1 = 1, whose slope is zero: the aileron
then has no structural stiffness (unless ``hinge_stiffness`` > 0) and every hinge damper sees
the same motion, whatever its span station.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..params import Model, Wing

__all__ = [
    "clamped_free_roots",
    "family_index",
    "mode_shapes",
    "section_mass",
    "StructuralModel",
    "structural_model",
]


@functools.cache
def clamped_free_roots(n: int) -> tuple[float, ...]:
    """The first ``n`` roots of 1 + cos x cosh x = 0 (1.8751, 4.6941, 7.8548, ...).

    Solved in the form cos x + 1/cosh x = 0, which does not overflow, by Newton from the
    asymptotic values (2r - 1) pi / 2; they are shape constants, hence plain floats.
    """
    roots = []
    for r in range(1, n + 1):
        x = (2 * r - 1) * np.pi / 2
        for _ in range(50):
            f = np.cos(x) + 1.0 / np.cosh(x)
            df = -np.sin(x) - np.tanh(x) / np.cosh(x)
            step = f / df
            x -= step
            if abs(step) < 1e-15 * x:
                break
        roots.append(float(x))
    return tuple(roots)


def _bending(lam_l: np.ndarray, y_over_l: Float[Array, " n"]) -> tuple[Array, Array]:
    """w = U(x) - sigma V(x) and w''/lambda^2 = S(x) - sigma T(x), x = lambda y, for all
    modes at once: shape (n, n_bending).

    With E = cosh x - sigma sinh x and G = cos x - sigma sin x, w = (E - G)/2 and
    w''/lambda^2 = (E + G)/2. E is a difference of two huge numbers for higher modes, so it is
    evaluated as (e^x (1 - sigma) + e^-x (1 + sigma))/2 with 1 - sigma in closed form.
    """
    X = np.asarray(lam_l)[None, :]  # shape constants lambda_r l
    x = X * y_over_l[:, None]
    eX = np.exp(-X)
    den = 1.0 - eX**2 + 2.0 * eX * np.sin(X)  # 2 e^-X (sinh X + sin X)
    sigma = (1.0 + eX**2 + 2.0 * eX * np.cos(X)) / den
    ex_one_minus_sigma = 2.0 * jnp.exp(x - X) * (np.sin(X) - np.cos(X) - eX) / den
    E = 0.5 * (ex_one_minus_sigma + jnp.exp(-x) * (1.0 + sigma))
    G = jnp.cos(x) - sigma * jnp.sin(x)
    return 0.5 * (E - G), 0.5 * (E + G)


def mode_shapes(
    wing: Wing, model: Model, y: Float[Array, " n_points"]
) -> tuple[Float[Array, "n_points 3 n_dof"], Float[Array, "n_points 3 n_dof"]]:
    """A(y) and B(y) of Eq. 5-6: section displacements {W, Phi, Psi} = A q and their
    strain measures {W'', Phi', Psi'} = B q at the stations ``y`` (m)."""
    y = jnp.asarray(y)
    npts = y.shape[0]
    nh, na, nb = model.n_bending, model.n_torsion, model.n_aileron
    if model.typical_section:
        # A rigid section on springs: q = (h, alpha[, beta]) is the section motion itself.
        eye = jnp.eye(3)[:, : 2 + nb]
        A = jnp.broadcast_to(eye, (npts,) + eye.shape)
        return A, A
    l = wing.semispan
    eta = y / l
    lam_l = clamped_free_roots(nh)
    w, w2 = _bending(np.asarray(lam_l), eta)
    w2 = w2 * ((jnp.asarray(lam_l) / l) ** 2)[None, :]
    kappa = ((2 * jnp.arange(1, na + 1) - 1) * jnp.pi / (2 * l))[None, :]
    phi = jnp.sin(kappa * y[:, None])
    dphi = kappa * jnp.cos(kappa * y[:, None])
    nu = (jnp.arange(nb) * jnp.pi / l)[None, :]
    psi = jnp.cos(nu * y[:, None])
    dpsi = -nu * jnp.sin(nu * y[:, None])

    def rows(f_h, f_a, f_b):
        zh, za, zb = (jnp.zeros((npts, k)) for k in (nh, na, nb))
        return jnp.stack(
            [
                jnp.concatenate([f_h, za, zb], axis=-1),
                jnp.concatenate([zh, f_a, zb], axis=-1),
                jnp.concatenate([zh, za, f_b], axis=-1),
            ],
            axis=1,
        )

    return rows(w, phi, psi), rows(w2, dphi, dpsi)


def section_mass(wing: Wing) -> Float[Array, "3 3"]:
    """Ms of Eq. 1 per unit span, on (h, alpha, beta)."""
    b, a, c = wing.semichord, wing.elastic_axis, wing.hinge
    m, Sa, Sb = wing.mass, wing.static_moment_pitch, wing.static_moment_aileron
    Ia, Ib = wing.inertia_pitch, wing.inertia_aileron
    cross = Ib + b * (c - a) * Sb
    return jnp.array([[m, Sa, Sb], [Sa, Ia, cross], [Sb, cross, Ib]])


def family_index(model: Model) -> Int[np.ndarray, " n_dof"]:
    """Which DOF family (0 bending, 1 torsion, 2 aileron) each generalized coordinate is."""
    if model.typical_section:
        return np.array([0, 1, 2][: 2 + min(model.n_aileron, 1)])
    return np.repeat(np.arange(3), (model.n_bending, model.n_torsion, model.n_aileron))


class StructuralModel(eqx.Module):
    """Generalized structural matrices on the modal coordinates q."""

    mass: Float[Array, "n_dof n_dof"]
    """kg (generalized)."""
    stiffness: Float[Array, "n_dof n_dof"]
    damping: Float[Array, "n_dof n_dof"]
    frequencies: Float[Array, " n_dof"]
    """In-vacuo natural frequencies of the coupled structure, rad/s, ascending."""
    modes: Float[Array, "n_dof n_dof"]
    """Mass-normalised in-vacuo mode shapes (columns), Phi^T M Phi = I."""
    families: Int[Array, " n_dof"]
    """DOF family holding most of each mode's kinetic energy (0 h, 1 alpha, 2 beta)."""


def _integrals(wing: Wing, model: Model) -> tuple[Array, Array]:
    Ms = section_mass(wing)
    if model.typical_section:
        A, _ = mode_shapes(wing, model, jnp.zeros((1,)))
        A = A[0]
        k = jnp.array(
            [
                wing.bending_stiffness,
                wing.torsion_stiffness,
                wing.aileron_stiffness + wing.hinge_stiffness,
            ]
        )
        l = wing.semispan
        return l * A.T @ Ms @ A, l * A.T @ jnp.diag(k) @ A
    xi, wq = np.polynomial.legendre.leggauss(model.n_gauss)
    l = wing.semispan
    y = 0.5 * l * (xi + 1.0)
    wy = 0.5 * l * wq
    A, B = mode_shapes(wing, model, y)
    Ks = jnp.diag(
        jnp.array([wing.bending_stiffness, wing.torsion_stiffness, wing.aileron_stiffness])
    )
    M = jnp.einsum("p,pik,ij,pjl->kl", wy, A, Ms, A)
    K = jnp.einsum("p,pik,ij,pjl->kl", wy, B, Ks, B)
    K = K + wing.hinge_stiffness * jnp.einsum("p,pk,pl->kl", wy, A[:, 2, :], A[:, 2, :])
    return M, K


def _modes(M: Array, K: Array) -> tuple[Array, Array]:
    """In-vacuo frequencies (rad/s, ascending) and mass-normalised modes of
    K phi = omega^2 M phi, to relative accuracy however many decades the stiffnesses span.

    A symmetric eigen-solver has absolute errors of about eps times the largest eigenvalue,
    so next to one very stiff coordinate the soft modes of M^-1/2 K M^-1/2 would lose every
    digit (and their modal damping with them). The shifted compliance form
    L^-1 M L^-T, L L^T = K + sigma M, has eigenvalues 1/(omega^2 + sigma): the soft modes
    are its largest and come out to relative accuracy, a rigid mode is finite (1/sigma), and
    a very stiff mode is a tiny eigenvalue whose vector is still accurate because its gap to
    the others is the whole spectrum. Each omega^2 is then the Rayleigh quotient of its
    mode, accurate to second order in the mode, stiff modes included.

    sigma only conditions the solve (the modes do not depend on it): the median of the
    coordinates' own K_ii / M_ii, which neither a very stiff nor a nearly rigid coordinate
    can drag away. A coordinate whose K row is exactly zero (the aileron shape psi_1 = 1
    without a hinge spring) is rigid: as many modes as there are such coordinates, the
    lowest, get exactly zero frequency, with a zero derivative rather than the infinite
    slope of sqrt at 0.
    """
    rigid = jnp.all(K == 0.0, axis=1)
    ratio = jnp.diag(K) / jnp.diag(M)
    sigma = jax.lax.stop_gradient(jnp.nanmedian(jnp.where(rigid, jnp.nan, ratio)))
    L = jnp.linalg.cholesky(K + sigma * M)
    solve = jax.scipy.linalg.solve_triangular
    C = solve(L, solve(L, M, lower=True).T, lower=True).T
    _, psi = jnp.linalg.eigh(0.5 * (C + C.T))
    Phi = solve(L.T, psi, lower=False)
    Phi = Phi / jnp.sqrt(jnp.einsum("im,ij,jm->m", Phi, M, Phi))[None, :]
    omega2 = jnp.einsum("im,ij,jm->m", Phi, K, Phi)
    order = jnp.argsort(omega2)
    omega2, Phi = omega2[order], Phi[:, order]
    is_rigid = jnp.arange(M.shape[0]) < jnp.sum(rigid)
    flexible = jnp.where(is_rigid, 1.0, jnp.maximum(omega2, 0.0))
    return jnp.where(is_rigid, 0.0, jnp.sqrt(flexible)), Phi


def structural_model(wing: Wing, model: Model) -> StructuralModel:
    """Mass, stiffness and modal damping C_s = M Phi diag(2 xi_j omega_j) Phi^T M
    (docs/conventions.md §2)."""
    M, K = _integrals(wing, model)
    omega, Phi = _modes(M, K)
    fam = jnp.asarray(family_index(model))
    # Kinetic energy of each family in each mode, from the diagonal blocks of M.
    onehot = jax.nn.one_hot(fam, 3)  # (n_dof, 3)
    energy = jnp.einsum("if,ij,jf,im,jm->mf", onehot, M, onehot, Phi, Phi)
    families = jnp.argmax(energy, axis=1)
    xis = jnp.array([wing.damping_bending, wing.damping_torsion, wing.damping_aileron])
    xi = xis[families]
    MPhi = M @ Phi
    C = MPhi @ jnp.diag(2.0 * xi * omega) @ MPhi.T
    return StructuralModel(
        mass=M, stiffness=K, damping=C, frequencies=omega, modes=Phi, families=families
    )
