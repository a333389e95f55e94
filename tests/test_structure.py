"""Rayleigh-Ritz structure (Eq. 1-10) against closed-form beam theory and independent numerics.

References used here and written independently of the library:
- clamped-free roots of 1 + cos x cosh x = 0 (scipy brentq), with the tabulated values
  1.8751, 4.6941, 7.8548 (Blevins, Formulas for Natural Frequency and Mode Shape, Table 8-1);
- the Krylov mode w = U - sigma V with sigma = S(L)/T(L) evaluated naively in numpy;
- beam/shaft frequencies (lambda l)^2 sqrt(EI/(m l^4)) and (2r-1) pi/(2l) sqrt(GJ/I_alpha);
- generalized matrices by an independent 200-point Gauss-Legendre rule;
- in-vacuo modes by scipy.linalg.eigh(K, M).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from harwing_jax import params, presets
from harwing_jax.model import structure

from helpers import as_arrays, with_model, with_wing

# ------------------------------------------------------------------ helpers

_structural_model = eqx.filter_jit(structure.structural_model)


def structural_model(cfg):
    """structure.structural_model, jitted once per discretisation (float leaves traced)."""
    return _structural_model(as_arrays(cfg.wing), cfg.model)


def krylov_mode(lam_l, y, span):
    """Naive numpy w = U(x) - sigma V(x), sigma = S(X)/T(X), x = lam y/l, X = lam."""
    x = lam_l * np.asarray(y) / span
    X = lam_l
    sigma = (np.cosh(X) + np.cos(X)) / (np.sinh(X) + np.sin(X))
    U = 0.5 * (np.cosh(x) - np.cos(x))
    V = 0.5 * (np.sinh(x) - np.sin(x))
    return U - sigma * V


def krylov_mode_dd(lam_l, y, span):
    """w'' = (lam/l)^2 (S(x) - sigma T(x))."""
    x = lam_l * np.asarray(y) / span
    X = lam_l
    sigma = (np.cosh(X) + np.cos(X)) / (np.sinh(X) + np.sin(X))
    S = 0.5 * (np.cosh(x) + np.cos(x))
    T = 0.5 * (np.sinh(x) + np.sin(x))
    return (lam_l / span) ** 2 * (S - sigma * T)


def reference_roots(n):
    """Roots of cos x + sech x = 0 bracketed around (2r - 1) pi / 2 (brentq)."""
    f = lambda x: np.cos(x) + 1.0 / np.cosh(x)  # noqa: E731
    out = []
    for r in range(1, n + 1):
        x0 = (2 * r - 1) * np.pi / 2
        out.append(scipy.optimize.brentq(f, x0 - 0.6, x0 + 0.6, xtol=1e-15, rtol=1e-15))
    return np.array(out)


def reference_matrices(cfg, n_quad=200):
    """M and K of Eq. 10 from independent mode shapes and a 200-point Gauss rule."""
    w, mdl = cfg.wing, cfg.model
    span, b, a, c = w.semispan, w.semichord, w.elastic_axis, w.hinge
    nh, na, nb = mdl.n_bending, mdl.n_torsion, mdl.n_aileron
    xi, wq = np.polynomial.legendre.leggauss(n_quad)
    y = 0.5 * span * (xi + 1.0)
    wy = 0.5 * span * wq
    lams = reference_roots(nh)
    W = np.stack([krylov_mode(X, y, span) for X in lams])  # (nh, p)
    W2 = np.stack([krylov_mode_dd(X, y, span) for X in lams])
    kap = (2 * np.arange(1, na + 1) - 1) * np.pi / (2 * span)
    P = np.sin(np.outer(kap, y))
    P1 = kap[:, None] * np.cos(np.outer(kap, y))
    nu = np.arange(nb) * np.pi / span
    Q = np.cos(np.outer(nu, y))
    Q1 = -nu[:, None] * np.sin(np.outer(nu, y))
    fam_shapes = [W, P, Q]
    fam_strain = [W2, P1, Q1]
    cross = w.inertia_aileron + b * (c - a) * w.static_moment_aileron
    Ms = np.array(
        [
            [w.mass, w.static_moment_pitch, w.static_moment_aileron],
            [w.static_moment_pitch, w.inertia_pitch, cross],
            [w.static_moment_aileron, cross, w.inertia_aileron],
        ]
    )
    ks = [w.bending_stiffness, w.torsion_stiffness, w.aileron_stiffness]
    sizes = [nh, na, nb]
    offs = np.concatenate([[0], np.cumsum(sizes)])
    n = offs[-1]
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    for f in range(3):
        for g in range(3):
            blk = (fam_shapes[f] * wy) @ fam_shapes[g].T
            M[offs[f] : offs[f + 1], offs[g] : offs[g + 1]] = Ms[f, g] * blk
        K[offs[f] : offs[f + 1], offs[f] : offs[f + 1]] = ks[f] * (
            (fam_strain[f] * wy) @ fam_strain[f].T
        )
    K[offs[2] :, offs[2] :] += w.hinge_stiffness * (Q * wy) @ Q.T
    return M, K


def uniform_no_aileron(cfg):
    """The wing with its centre of mass on the elastic axis and no aileron DOF."""
    return with_model(with_wing(cfg, static_moment_pitch=0.0), n_aileron=0)


def analytic_frequencies(wing, nh, na):
    span = wing.semispan
    bend = np.array(
        [
            X**2 * np.sqrt(wing.bending_stiffness / (wing.mass * span**4))
            for X in reference_roots(nh)
        ]
    )
    tors = (
        (2 * np.arange(1, na + 1) - 1)
        * np.pi
        / (2 * span)
        * np.sqrt(wing.torsion_stiffness / wing.inertia_pitch)
    )
    return bend, tors


# ------------------------------------------------------------------ clamped-free roots


def test_clamped_free_roots_solve_characteristic_equation():
    roots = np.array(structure.clamped_free_roots(6))
    # Residual of cos x + sech x = 0 divided by the slope |sin x + tanh x sech x| is the
    # distance to the exact root; demand it below 1e-10 of the root itself.
    f = np.cos(roots) + 1.0 / np.cosh(roots)
    df = -np.sin(roots) - np.tanh(roots) / np.cosh(roots)
    assert np.all(np.abs(f / df) < 1e-10 * roots)
    # And the original form 1 + cos x cosh x = 0, relative to cosh x (its natural scale).
    assert np.all(np.abs(1.0 + np.cos(roots) * np.cosh(roots)) < 1e-10 * np.cosh(roots))
    np.testing.assert_allclose(roots, reference_roots(6), rtol=1e-13)
    # Tabulated values (Blevins Table 8-1), to the 4 decimals they are printed with.
    np.testing.assert_allclose(roots[:3], [1.8751, 4.6941, 7.8548], atol=0.5e-4)
    # Asymptotics (2r - 1) pi / 2 for the higher roots: 14.1372 and 17.2788 to 1e-6.
    np.testing.assert_allclose(roots[4:], [(2 * 5 - 1) * np.pi / 2, 11 * np.pi / 2], atol=1e-6)


# ------------------------------------------------------------------ mode shapes


@pytest.fixture(scope="module")
def shape_setup():
    cfg = with_model(presets.hu_zhou_2007(), n_bending=6, n_torsion=3, n_aileron=3)
    wing, model = cfg.wing, cfg.model

    def rows(y):  # (3, n_dof) A and B at one station
        A, B = structure.mode_shapes(wing, model, jnp.reshape(y, (1,)))
        return A[0], B[0]

    def A_of(y):
        return rows(y)[0]

    def B_of(y):
        return rows(y)[1]

    dA = jax.jit(jax.jacfwd(A_of))
    d2A = jax.jit(jax.jacfwd(jax.jacfwd(A_of)))
    dB = jax.jit(jax.jacfwd(B_of))
    return cfg, jax.jit(rows), dA, d2A, dB


def test_bending_shapes_boundary_conditions(shape_setup):
    cfg, rows, dA, _, dB = shape_setup
    nh = cfg.model.n_bending
    span = cfg.wing.semispan
    A0, _ = rows(0.0)
    _, Bl = rows(span)
    lam = np.array(structure.clamped_free_roots(nh)) / span
    # Clamped root: w = w' = 0 (scale of w' is lam, of w'' lam^2, of w''' lam^3).
    np.testing.assert_allclose(np.asarray(A0[0, :nh]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(dA(0.0)[0, :nh]) / lam, 0.0, atol=1e-12)
    # Free tip: w'' = w''' = 0 (shear and moment free). Higher modes lose some digits to the
    # e^{lambda l} ~ 3e7 growth of the hyperbolic parts, hence 1e-8 of the natural scale.
    np.testing.assert_allclose(np.asarray(Bl[0, :nh]) / lam**2, 0.0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(dB(span)[0, :nh]) / lam**3, 0.0, atol=1e-8)
    # Tip deflection of U - sigma V is (-1)^(r+1) (half the classical 2(-1)^(r+1), Blevins).
    Al, _ = rows(span)
    np.testing.assert_allclose(
        np.asarray(Al[0, :nh]), [(-1.0) ** (r + 1) for r in range(1, nh + 1)], atol=1e-9
    )


def test_bending_strain_is_second_derivative(shape_setup):
    cfg, rows, _, d2A, _ = shape_setup
    nh = cfg.model.n_bending
    span = cfg.wing.semispan
    lam = np.array(structure.clamped_free_roots(nh)) / span
    for y in np.linspace(0.0, span, 9):
        _, B = rows(y)
        np.testing.assert_allclose(
            np.asarray(d2A(y)[0, :nh]) / lam**2, np.asarray(B[0, :nh]) / lam**2, atol=1e-9
        )


def test_bending_shapes_match_naive_krylov_form(shape_setup):
    """The library's stable evaluation against the textbook formula (float64 is still good
    to ~1e-8 at r = 6, where cosh(lambda l) ~ 1.6e7)."""
    cfg, rows, _, _, _ = shape_setup
    nh, span = cfg.model.n_bending, cfg.wing.semispan
    lams = reference_roots(nh)
    y = np.linspace(0.0, span, 13)
    A = np.stack([np.asarray(rows(yy)[0][0, :nh]) for yy in y])
    B = np.stack([np.asarray(rows(yy)[1][0, :nh]) for yy in y])
    A_ref = np.stack([krylov_mode(X, y, span) for X in lams], axis=1)
    B_ref = np.stack([krylov_mode_dd(X, y, span) for X in lams], axis=1)
    np.testing.assert_allclose(A, A_ref, atol=1e-7)
    np.testing.assert_allclose(B / (lams / span) ** 2, B_ref / (lams / span) ** 2, atol=1e-7)


def test_bending_shapes_orthogonal(shape_setup):
    """Clamped-free beam modes are orthogonal with int_0^l w_r w_s dy = l/4 delta_rs and
    int w_r'' w_s'' dy = (lambda_r)^4 l/4 delta_rs."""
    cfg, _, _, _, _ = shape_setup
    wing, model = cfg.wing, cfg.model
    span, nh = wing.semispan, model.n_bending
    xi, wq = np.polynomial.legendre.leggauss(160)
    y = 0.5 * span * (xi + 1)
    wy = 0.5 * span * wq
    A, B = structure.mode_shapes(wing, model, jnp.asarray(y))
    W = np.asarray(A[:, 0, :nh])
    W2 = np.asarray(B[:, 0, :nh])
    lam = np.array(structure.clamped_free_roots(nh)) / span
    np.testing.assert_allclose((W.T * wy) @ W, span / 4 * np.eye(nh), atol=1e-9)
    G2 = (W2.T * wy) @ W2 / np.outer(lam**2, lam**2)
    np.testing.assert_allclose(G2, span / 4 * np.eye(nh), atol=1e-9)


def test_torsion_and_aileron_shapes(shape_setup):
    cfg, rows, dA, _, _ = shape_setup
    nh, na, nb = cfg.model.n_bending, cfg.model.n_torsion, cfg.model.n_aileron
    span = cfg.wing.semispan
    kap = (2 * np.arange(1, na + 1) - 1) * np.pi / (2 * span)
    ia = slice(nh, nh + na)
    ib = slice(nh + na, nh + na + nb)
    A0, _ = rows(0.0)
    np.testing.assert_allclose(np.asarray(A0[1, ia]), 0.0, atol=1e-14)  # phi(0) = 0
    np.testing.assert_allclose(np.asarray(dA(span)[1, ia]) / kap, 0.0, atol=1e-14)  # phi'(l) = 0
    for y in np.linspace(0.0, span, 7):
        A, B = rows(y)
        np.testing.assert_allclose(np.asarray(A[1, ia]), np.sin(kap * y), atol=1e-14)
        np.testing.assert_allclose(np.asarray(B[1, ia]), np.asarray(dA(y)[1, ia]), atol=1e-13)
        np.testing.assert_allclose(np.asarray(B[2, ib]), np.asarray(dA(y)[2, ib]), atol=1e-13)
        np.testing.assert_allclose(
            np.asarray(A[2, ib]), np.cos(np.arange(nb) * np.pi * y / span), atol=1e-14
        )
        assert float(A[2, nh + na]) == 1.0  # psi_1 = 1
        assert float(B[2, nh + na]) == 0.0  # psi_1' = 0
        # Block structure: each row only holds its own family.
        Af = np.asarray(A)
        assert (
            np.all(Af[0, nh:] == 0) and np.all(Af[1, :nh] == 0) and np.all(Af[1, nh + na :] == 0)
        )
        assert np.all(Af[2, : nh + na] == 0)


# ------------------------------------------------------------------ mass and stiffness


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_mass_symmetric_positive_definite_presets(name):
    sm = structural_model(presets.preset(name))
    M = np.asarray(sm.mass)
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0


@pytest.mark.parametrize("nb", [0, 1, 2, 3])
def test_mass_positive_definite_any_aileron_count(nb):
    cfg = with_model(presets.hu_zhou_2007(), n_aileron=nb)
    sm = structural_model(cfg)
    M = np.asarray(sm.mass)
    K = np.asarray(sm.stiffness)
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-14 * np.abs(K).max())
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0
    assert M.shape == (2 + 1 + nb,) * 2


@pytest.mark.parametrize(
    "cfg",
    [
        with_model(presets.hu_zhou_2007(), n_bending=3, n_torsion=2, n_aileron=3),
        with_wing(
            with_model(presets.hu_zhou_2007(), n_bending=2, n_torsion=2, n_aileron=2),
            hinge_stiffness=37.0,
        ),
        presets.goland(),
    ],
    ids=["hu-zhou-3-2-3", "hu-zhou-hinge-spring", "goland"],
)
def test_generalized_matrices_against_independent_quadrature(cfg):
    sm = structural_model(cfg)
    M_ref, K_ref = reference_matrices(cfg)
    M, K = np.asarray(sm.mass), np.asarray(sm.stiffness)
    # The naive Krylov form is good to ~1e-8 relative (see above); quadrature is exact.
    np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-9 * np.abs(M_ref).max())
    np.testing.assert_allclose(K, K_ref, rtol=0, atol=1e-9 * np.abs(K_ref).max())


# ------------------------------------------------------------------ in-vacuo frequencies


@pytest.mark.parametrize("base", ["hu-zhou-2007", "goland"])
def test_uniform_wing_frequencies_are_beam_and_shaft_values(base):
    cfg = uniform_no_aileron(presets.preset(base))
    if base == "hu-zhou-2007":
        cfg = with_model(cfg, n_bending=3, n_torsion=2)
    nh, na = cfg.model.n_bending, cfg.model.n_torsion
    omega = np.sort(np.asarray(structural_model(cfg).frequencies))
    bend, tors = analytic_frequencies(cfg.wing, nh, na)
    # Decoupled: the computed set is exactly the union of the analytic sets.
    np.testing.assert_allclose(omega, np.sort(np.concatenate([bend, tors])), rtol=1e-8)
    # And the identification by value: first two bending, first torsion.
    for target in (bend[0], bend[1], tors[0]):
        assert np.min(np.abs(omega - target) / target) < 1e-8


def test_goland_mass_coupling_spreads_frequencies():
    """Rayleigh's principle: the decoupled modes of the uniform wing are unit coordinate
    vectors, whose Rayleigh quotients the static moment S_alpha (off-diagonal in M) leaves
    unchanged; so the coupled lowest frequency lies below the decoupled lowest and the
    coupled highest above the decoupled highest (strictly, since S_alpha != 0)."""
    cfg = presets.goland()
    omega = np.sort(np.asarray(structural_model(cfg).frequencies))
    dec = np.sort(
        np.asarray(structural_model(with_wing(cfg, static_moment_pitch=0.0)).frequencies)
    )
    assert omega[0] < dec[0] * (1 - 1e-6)
    assert omega[-1] > dec[-1] * (1 + 1e-6)


def test_stiffness_scaling_scales_frequencies():
    F = 7.3
    for cfg in (presets.hu_zhou_2007(), presets.goland()):
        w0 = np.asarray(structural_model(cfg).frequencies)
        w1 = np.asarray(structural_model(params.scale_stiffness(cfg, F)).frequencies)
        np.testing.assert_allclose(w1, np.sqrt(F) * w0, rtol=1e-10, atol=0)


# ------------------------------------------------------------------ the rigid aileron


def test_paper_aileron_is_rigid_body_mode():
    """docs/conventions.md §2.1, fact 1: with N_beta = 1 the aileron has no structural
    stiffness, whatever k_beta is; a hinge spring restores it, and its frequency rises with
    the spring."""
    cfg = presets.hu_zhou_2007()
    assert cfg.model.n_aileron == 1 and cfg.wing.hinge_stiffness == 0.0
    for kb in (cfg.wing.aileron_stiffness, 1e3 * cfg.wing.aileron_stiffness):
        sm = structural_model(with_wing(cfg, aileron_stiffness=kb))
        omega = np.sort(np.asarray(sm.frequencies))
        assert omega[0] == 0.0
        assert np.all(omega[1:] > 1.0)
        assert np.all(np.asarray(sm.stiffness)[-1, :] == 0.0)

    Ib = cfg.wing.inertia_aileron
    # Eigenvalues are accurate to roundoff of the largest one (eps * omega_max^2).
    roundoff = 100 * np.finfo(float).eps * 205.0**2
    prev = 0.0
    for k in (1e-6, 1e-2, 1.0, 1e2, 1e4):
        omega = np.sort(
            np.asarray(structural_model(with_wing(cfg, hinge_stiffness=k)).frequencies)
        )
        assert omega[0] > prev
        # Rayleigh quotient of the unit aileron coordinate: omega_1^2 <= k l / (I_beta l).
        assert omega[0] ** 2 <= k / Ib + roundoff
        prev = omega[0]
    # And the bound is the exact small-spring limit (first-order perturbation of the rigid
    # mode, whose shape is e_beta): omega_1^2 = k / I_beta (1 + O(k / K_wing)).
    k = 1e-4
    omega = np.sort(np.asarray(structural_model(with_wing(cfg, hinge_stiffness=k)).frequencies))
    np.testing.assert_allclose(omega[0] ** 2, k / Ib, rtol=1e-6)


# ------------------------------------------------------------------ modal damping


def reference_modal(M, K, xis, fam):
    """Independent in-vacuo modes and the family rule of docs/conventions.md §2 (the family
    with most kinetic energy)."""
    ev, Phi = scipy.linalg.eigh(K, M)  # Phi^T M Phi = I
    ev = np.where(ev > 1e-12 * np.abs(ev).max(), ev, 0.0)
    omega = np.sqrt(ev)
    energy = np.stack(
        [
            np.einsum("im,ij,jm->m", Phi * (fam == f)[:, None], M, Phi * (fam == f)[:, None])
            for f in range(3)
        ],
        axis=1,
    )
    xi = np.asarray(xis)[np.argmax(energy, axis=1)]
    return omega, Phi, xi


@pytest.mark.parametrize(
    "cfg",
    [
        presets.hu_zhou_2007(),
        with_model(presets.hu_zhou_2007(), n_bending=3, n_torsion=2, n_aileron=3),
        with_wing(presets.hu_zhou_2007(), hinge_stiffness=500.0),
    ],
    ids=["paper", "flexible-aileron", "hinge-spring"],
)
def test_modal_damping(cfg):
    sm = structural_model(cfg)
    M, K, C = (np.asarray(x) for x in (sm.mass, sm.stiffness, sm.damping))
    nh, na, nb = cfg.model.n_bending, cfg.model.n_torsion, cfg.model.n_aileron
    fam = np.repeat(np.arange(3), (nh, na, nb))
    w = cfg.wing
    xis = (w.damping_bending, w.damping_torsion, w.damping_aileron)
    omega, Phi, xi = reference_modal(M, K, xis, fam)
    np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-13 * np.abs(C).max())
    np.testing.assert_allclose(np.sort(np.asarray(sm.frequencies)), omega, rtol=1e-10, atol=1e-9)
    D = Phi.T @ C @ Phi
    scale = np.abs(D).max()
    np.testing.assert_allclose(D, np.diag(2 * xi * omega), rtol=0, atol=1e-10 * scale)
    # The modal damping ratios come from the three families (not all the same one).
    pos = omega > 0
    np.testing.assert_allclose(np.diag(D)[pos] / (2 * omega[pos]), xi[pos], atol=1e-10)
    assert len(set(xi[pos])) >= 2, "the check needs modes of different families"
    if nb >= 1 and w.hinge_stiffness == 0.0:
        # psi_1 = 1 has no slope, so without a hinge spring it is a rigid-body mode ...
        assert omega[0] == 0.0 and omega[1] > 1.0
        assert float(np.sort(np.asarray(sm.frequencies))[0]) == 0.0
        # ... and undamped: C annihilates its shape, the unit coordinate of psi_1.
        e = np.zeros(len(fam))
        e[nh + na] = 1.0
        np.testing.assert_allclose(K @ e, 0.0, atol=1e-12 * np.abs(K).max())
        np.testing.assert_allclose(C @ e, 0.0, atol=1e-12 * np.abs(C).max())


def test_modal_damping_families_of_paper_wing():
    """The paper's wing: rigid aileron (xi_beta), then bending, bending, torsion-dominated."""
    cfg = presets.hu_zhou_2007()
    sm = structural_model(cfg)
    fam = np.asarray(sm.families)[np.argsort(np.asarray(sm.frequencies))]
    np.testing.assert_array_equal(fam, [2, 0, 0, 1])


# ------------------------------------------------------------------ quadrature convergence


def test_gauss_quadrature_converged():
    cfg = with_model(presets.hu_zhou_2007(), n_bending=4, n_torsion=3, n_aileron=3, n_gauss=64)
    cfg2 = with_model(cfg, n_gauss=128)
    s1, s2 = structural_model(cfg), structural_model(cfg2)
    for x, y in ((s1.mass, s2.mass), (s1.stiffness, s2.stiffness)):
        x, y = np.asarray(x), np.asarray(y)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-10 * np.abs(y).max())
