"""The aeroelastic state space As(U) of Eq. 17-21 and its damper inputs.

References written inside this file: the quadratic eigenproblem of the structure plus the
apparent mass (scipy.linalg.eig on a companion pencil), damped in-vacuo modes from
scipy.linalg.eigh, and a strip-by-strip numpy assembly of As(U) typed from Eq. 17-21 (only
the mode shapes and the generalized structural matrices are taken from the library; both are
tested in tests/test_structure.py).
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from harwing_jax import params, presets
from harwing_jax.control import build_loop, scheme_named
from harwing_jax.model import aeroelastic
from harwing_jax.model.structure import mode_shapes, structural_model
from harwing_jax.services import api

from helpers import as_arrays, assemble_jit, with_dampers, with_model, with_wing

PI = np.pi

_closed_loop = eqx.filter_jit(build_loop)
_parts = eqx.filter_jit(
    lambda p: (
        structural_model(p.wing, p.model),
        aeroelastic.generalized_aero(p.wing, p.air, p.model),
    )
)


def assemble(cfg):
    """aeroelastic.assemble, jitted once per discretisation (float leaves traced)."""
    return assemble_jit(as_arrays(cfg.parameters))


def parts(cfg):
    """The structural model and the generalized aerodynamics that assemble() combines."""
    return _parts(as_arrays(cfg.parameters))


def make_system(cfg, mode):
    return _closed_loop(as_arrays(cfg.parameters), scheme_named(mode))


@eqx.filter_jit
def _state_matrix(system, U):
    return system.state_matrix(U)


def state_matrix(system, U):
    return np.asarray(_state_matrix(system, jnp.asarray(U, float)))


def match(computed, reference):
    """Pair each reference eigenvalue with a distinct computed one (min total distance)."""
    d = np.abs(reference[:, None] - computed[None, :])
    rows, cols = linear_sum_assignment(d)
    return reference[rows], computed[cols]


def quadratic_eigs(M, C, K):
    """Roots of det(lambda^2 M + lambda C + K) = 0 via the pencil [[0, I], [-K, -C]] - lambda
    [[I, 0], [0, M]] (scipy, independent of the library's first-order form)."""
    n = M.shape[0]
    Z, eye = np.zeros((n, n)), np.eye(n)
    return scipy.linalg.eig(np.block([[Z, eye], [-K, -C]]), np.block([[eye, Z], [Z, M]]))[0]


def psi(y, nb, span):
    """Aileron shapes cos((r - 1) pi y / l), r = 1..nb."""
    return np.cos(np.arange(nb) * PI * y / span)


def ref_section(b, a, c, rho):
    """Eq. 17: Ma, Ca, Ka, R, S1, S2 (numpy)."""
    s, ac = np.sqrt(1 - c**2), np.arccos(c)
    T1 = -(2 + c**2) * s / 3 + c * ac
    T3 = (
        -(1 / 8 + c**2) * ac**2 + c * s * ac * (7 + 2 * c**2) / 4 - (1 - c**2) * (5 * c**2 + 4) / 8
    )
    T4 = -ac + c * s
    T5 = -(1 - c**2) - ac**2 + 2 * c * s * ac
    T7 = -(1 / 8 + c**2) * ac + c * s * (7 + 2 * c**2) / 8
    T8 = -s * (2 * c**2 + 1) / 3 + c * ac
    T9 = (s**3 / 3 + a * T4) / 2
    T10 = s + ac
    T11 = ac * (1 - 2 * c) + s * (2 - c)
    T12 = s * (2 + c) - ac * (2 * c + 1)
    T13 = (-T7 - (c - a) * T1) / 2
    T15 = T4 + T10
    T16 = T1 - T8 - (c - a) * T4 + T11 / 2
    T17 = -2 * T9 - T1 + T4 * (a - 0.5)
    T18 = T5 - T4 * T10
    q = rho * b**2
    Ma = q * np.array(
        [
            [PI, -PI * b * a, -T1 * b],
            [-PI * b * a, PI * b**2 * (1 / 8 + a**2), 2 * T13 * b**2],
            [-T1 * b, 2 * T13 * b**2, -T3 * b**2 / PI],
        ]
    )
    Ca = q * np.array(
        [[0, PI, -T4], [0, PI * b * (0.5 - a), T16 * b], [0, T17 * b, -T4 * T11 * b / (2 * PI)]]
    )
    Ka = q * np.array([[0, 0, 0], [0, 0, T15], [0, 0, T18 / PI]])
    R = np.array([2 * PI, -2 * PI * b * (0.5 + a), T12 * b])
    S1 = np.array([1.0, b * (0.5 - a), T11 * b / (2 * PI)])
    S2 = np.array([0.0, 1.0, T10 / PI])
    return Ma, Ca, Ka, R, S1, S2


def reference_state_matrix(cfg, struct, U):
    """As(U) of Eq. 19, plain loops over the strips."""
    w, mdl = cfg.wing, cfg.model
    b, a, c, span, rho = w.semichord, w.elastic_axis, w.hinge, w.semispan, cfg.air.density
    Na = mdl.n_strips
    dy = span / Na
    Ma, Ca, Ka, R, S1, S2 = ref_section(b, a, c, rho)
    Cc = rho * b * np.outer(R, S1) / 2
    Kc = rho * b * np.outer(R, S2) / 2
    H = rho * np.outer(R, [0.0075, 0.1005])
    P = np.diag([0.0455, 0.3])
    ones = np.ones((2, 1))
    M = np.array(struct.mass)
    C = np.array(struct.damping)
    K = np.array(struct.stiffness)
    n = M.shape[0]
    G = np.zeros((n, 2 * Na))
    lag_rows = np.zeros((2 * Na, 2 * n + 2 * Na))
    for i in range(Na):
        y = (i + 0.5) * span / Na
        A = np.asarray(mode_shapes(w, mdl, jnp.asarray([y]))[0][0])  # (3, n)
        M += dy * A.T @ Ma @ A
        C += U * dy * A.T @ (Ca + Cc) @ A
        K += U**2 * dy * A.T @ (Ka + Kc) @ A
        G[:, 2 * i : 2 * i + 2] = -(U**2) * dy * A.T @ H
        rows = slice(2 * i, 2 * i + 2)
        lag_rows[rows, :n] = U * ones @ (S2 @ A)[None, :]
        lag_rows[rows, n : 2 * n] = ones @ (S1 @ A)[None, :]
        lag_rows[rows, 2 * n + 2 * i : 2 * n + 2 * i + 2] = -(U / b) * P
    Minv = np.linalg.inv(M)
    top = np.hstack([np.zeros((n, n)), np.eye(n), np.zeros((n, 2 * Na))])
    mid = np.hstack([-Minv @ K, -Minv @ C, Minv @ G])
    return np.vstack([top, mid, lag_rows])


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def paper():
    cfg = presets.hu_zhou_2007()
    return cfg, assemble(cfg)


@pytest.fixture(scope="module")
def hinged():
    """The paper's wing with a hinge spring, so that no structural frequency is zero."""
    cfg = with_wing(presets.hu_zhou_2007(), hinge_stiffness=100.0)
    return cfg, assemble(cfg)


@pytest.fixture(scope="module")
def flexible_aileron():
    cfg = with_model(presets.hu_zhou_2007(), n_aileron=3, n_strips=6)
    cfg = with_dampers(cfg, [cfg.wing.semispan / 3, 0.8 * cfg.wing.semispan], [5.0, 8.0])
    return cfg, assemble(cfg)


# ------------------------------------------------------------------ dimensions


def test_state_dimension(paper, flexible_aileron):
    cfg, plant = paper
    m = cfg.model
    assert m.n_strips == 20 and (m.n_bending, m.n_torsion, m.n_aileron) == (2, 1, 1)
    assert plant.n_states == 48 == 2 * (2 + 1 + 1) + 2 * 20
    assert state_matrix(plant, 10.0).shape == (48, 48)
    cfg, plant = flexible_aileron
    assert plant.n_states == 2 * (2 + 1 + 3) + 2 * 6
    assert state_matrix(plant, 10.0).shape == (24, 24)
    assert plant.inputs.shape == (24, 2)


# ------------------------------------------------------------------ limits


def test_zero_speed_limit(hinged):
    """U -> 0: structure plus apparent mass, and the lag poles -(U/b) {0.0455, 0.3}."""
    cfg, plant = hinged
    U = 1e-6
    b, Na = cfg.wing.semichord, cfg.model.n_strips
    ev = np.linalg.eigvals(state_matrix(plant, U))
    struct, aero = parts(cfg)
    M = np.asarray(struct.mass + aero.mass)
    ref_struct = quadratic_eigs(M, np.asarray(struct.damping), np.asarray(struct.stiffness))
    assert np.all(np.abs(ref_struct) > 1.0)  # no rigid mode with the hinge spring
    ref_lag = np.concatenate([np.full(Na, -0.0455 * U / b), np.full(Na, -0.3 * U / b)])
    assert ev.shape == (ref_struct.size + ref_lag.size,)
    # Split by size: the structural roots are O(1..200) rad/s, the lag poles O(U/b).
    struct = ev[np.abs(ev) > 1e-3]
    lag = ev[np.abs(ev) <= 1e-3]
    assert struct.size == ref_struct.size and lag.size == ref_lag.size
    r, got = match(struct, ref_struct)
    # First-order shift of the structural roots by the aero damping: |d lambda| <= U |M^-1 Ca|.
    shift = U * np.linalg.norm(np.linalg.solve(M, np.asarray(aero.damping)), 2)
    np.testing.assert_allclose(got, r, rtol=1e-10, atol=shift)
    # Lag poles: real, negative, at the Jones poles. Their coupling to the structure is
    # O(U^2) against O(1) structural gaps, so they sit there to ~U of their own size.
    assert np.all(np.abs(lag.imag) <= 1e-9 * np.abs(lag))
    r, got = match(lag, ref_lag.astype(complex))
    np.testing.assert_allclose(got.real, r.real, rtol=1e-9)


@pytest.mark.parametrize("which", ["hinged", "goland"])
def test_vacuum_limit(hinged, which):
    """rho -> 1e-9 at moderate U: the in-vacuo modes, each with its modal damping,
    lambda = -xi omega +- i omega sqrt(1 - xi^2), and the lag poles -(U/b) p."""
    if which == "hinged":
        cfg, U = hinged[0], 10.0
    else:
        cfg, U = presets.goland(), 100.0
    cfg = dataclasses.replace(cfg, air=params.Air(density=1e-9))
    plant = assemble(cfg)
    b, Na = cfg.wing.semichord, cfg.model.n_strips
    struct, _ = parts(cfg)
    Ms = np.asarray(struct.mass)
    Ks = np.asarray(struct.stiffness)
    Cs = np.asarray(struct.damping)
    np.testing.assert_array_equal(np.asarray(plant.structural_mass), Ms)
    np.testing.assert_array_equal(np.asarray(plant.structural_stiffness), Ks)
    w2, Phi = scipy.linalg.eigh(Ks, Ms)
    omega = np.sqrt(w2)
    xi = np.diag(Phi.T @ Cs @ Phi) / (2 * omega)
    ref_struct = np.concatenate(
        [
            -xi * omega + 1j * omega * np.sqrt(1 - xi**2),
            -xi * omega - 1j * omega * np.sqrt(1 - xi**2),
        ]
    )
    ref_lag = np.concatenate([np.full(Na, -0.0455 * U / b), np.full(Na, -0.3 * U / b)])
    ev = np.linalg.eigvals(state_matrix(plant, U))
    r, got = match(ev, np.concatenate([ref_struct, ref_lag]).astype(complex))
    # The air's influence is O(rho b^2 / m) ~ 1e-9 here.
    np.testing.assert_allclose(got, r, rtol=1e-7, atol=1e-7)
    if which == "goland":  # no structural damping: neutrally stable within O(rho)
        assert np.abs(got[: ref_struct.size].real).max() < 1e-6


# ------------------------------------------------------------------ independent assembly


@pytest.mark.parametrize(
    "cfg",
    [
        with_model(presets.hu_zhou_2007(), n_strips=4),
        with_wing(
            with_model(presets.hu_zhou_2007(), n_strips=3, n_bending=3, n_aileron=2),
            elastic_axis=-0.1,
            hinge=0.5,
            hinge_stiffness=40.0,
        ),
    ],
    ids=["paper-4-strips", "variant"],
)
def test_state_matrix_against_strip_loops(cfg):
    plant = assemble(cfg)
    for U in (10.0, 3.7):
        A = state_matrix(plant, U)
        A_ref = reference_state_matrix(cfg, parts(cfg)[0], U)
        n = plant.n_dof
        # Compare block row by block row, each relative to its own scale.
        for rows in (slice(0, n), slice(n, 2 * n), slice(2 * n, None)):
            scale = np.abs(A_ref[rows]).max()
            np.testing.assert_allclose(A[rows], A_ref[rows], rtol=0, atol=1e-10 * scale)
        assert np.linalg.norm(A - A_ref) <= 1e-10 * np.linalg.norm(A_ref)


# ------------------------------------------------------------------ damper inputs


def test_input_matrix_is_hinge_moment(flexible_aileron):
    cfg, plant = flexible_aileron
    n, nb, span = plant.n_dof, cfg.model.n_aileron, cfg.wing.semispan
    B = np.asarray(plant.inputs)
    struct, aero = parts(cfg)
    M = np.asarray(struct.mass + aero.mass)
    for j, yD in enumerate(cfg.dampers.positions):
        gen = np.zeros(n)
        gen[n - nb :] = psi(yD, nb, span)  # A(y_D)^T e3
        np.testing.assert_allclose(np.asarray(plant.damper_shapes)[j], gen, atol=1e-14)
        np.testing.assert_allclose(
            B[n : 2 * n, j], np.linalg.solve(M, gen), rtol=1e-12, atol=1e-15
        )
        assert np.all(B[:n, j] == 0) and np.all(B[2 * n :, j] == 0)
    # With a flexible aileron the two stations differ.
    assert np.abs(B[:, 0] - B[:, 1]).max() > 1e-3 * np.abs(B).max()


def test_rigid_aileron_dampers_are_indistinguishable(paper):
    """docs/conventions.md §2.1, fact 2: with N_beta = 1 every damper sees the same motion."""
    cfg, _ = paper
    cfg = with_dampers(cfg, [0.0, 0.37, cfg.wing.semispan / 3, cfg.wing.semispan], [1.0] * 4)
    plant = assemble(cfg)
    B = np.asarray(plant.inputs)
    for j in range(1, B.shape[1]):
        np.testing.assert_array_equal(B[:, j], B[:, 0])
    np.testing.assert_array_equal(np.asarray(plant.damper_shapes)[:, -1], 1.0)
    # A unit hinge moment accelerates the aileron coordinate trailing edge down.
    n = plant.n_dof
    assert B[2 * n - 1, 0] > 0


def test_passive_closed_loop_adds_hinge_damping(flexible_aileron):
    cfg, plant = flexible_aileron
    system = make_system(cfg, "passive")
    n, nb, span = plant.n_dof, cfg.model.n_aileron, cfg.wing.semispan
    U = 11.0
    A_cl = state_matrix(system, U)
    A_ol = state_matrix(plant, U)
    C_add = np.zeros((n, n))
    for yD, CD in zip(cfg.dampers.positions, cfg.dampers.viscous_size, strict=True):
        g = np.zeros(n)
        g[n - nb :] = psi(yD, nb, span)
        C_add += CD * np.outer(g, g)
    struct, aero = parts(cfg)
    M = np.asarray(struct.mass + aero.mass)
    C = np.asarray(struct.damping) + U * np.asarray(aero.damping)
    qdd_qd = -np.linalg.solve(M, C + C_add)
    scale = np.abs(A_ol[n : 2 * n]).max()
    np.testing.assert_allclose(A_cl[n : 2 * n, n : 2 * n], qdd_qd, rtol=0, atol=1e-12 * scale)
    # Everything else is the open loop, untouched.
    mask = np.ones_like(A_cl, dtype=bool)
    mask[n : 2 * n, n : 2 * n] = False
    np.testing.assert_allclose(A_cl[mask], A_ol[mask], rtol=0, atol=1e-12 * scale)


# ------------------------------------------------------------------ similarity


def test_flutter_scales_with_sqrt_stiffness():
    """No time scale but sqrt(K/M) and b/U: stiffness x F gives speed and frequency
    x sqrt(F) exactly (modal damping ratios are fixed, lag poles scale with U)."""
    cfg = presets.hu_zhou_2007()
    r1 = api.flutter(cfg)
    r4 = api.flutter(params.scale_stiffness(cfg, 4.0))
    assert r1.found and r4.found
    assert cfg.flutter.speed_min < 2 * r1.flutter_speed_m_s < cfg.flutter.speed_max
    np.testing.assert_allclose(r4.flutter_speed_m_s, 2 * r1.flutter_speed_m_s, rtol=1e-7)
    np.testing.assert_allclose(r4.flutter_frequency_hz, 2 * r1.flutter_frequency_hz, rtol=1e-7)
    # And the state matrices themselves: As(2U; 4K) = 2 As(U; K) on [q, qd/2, xa/2] scaling,
    # checked through the spectra.
    U = 9.0
    e1 = np.linalg.eigvals(state_matrix(assemble(cfg), U))
    e4 = np.linalg.eigvals(state_matrix(assemble(params.scale_stiffness(cfg, 4.0)), 2 * U))
    r, got = match(e4, 2 * e1)
    np.testing.assert_allclose(got, r, rtol=1e-8, atol=1e-8 * np.abs(r).max())
