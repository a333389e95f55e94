"""Theodorsen strip aerodynamics with a flap and Jones lag states (Eq. 11-16).

Three kinds of reference, all computed inside this file:
- Theodorsen's T-functions re-typed independently (numpy), and limits where they are known
  in closed form (no flap c = 1; a flap spanning the whole chord c = -1 is a pitch about the
  leading edge);
- steady thin-airfoil theory: the pressure jump of a flat plate with a deflected flap
  (Glauert series summed in closed form) integrated by scipy.quad into lift, moment about
  the elastic axis and hinge moment; the lift slope 2 pi and flap effectiveness 2 T10;
- Theodorsen's exact C(k) = H1(k) / (H1(k) + i H0(k)) from scipy.special.hankel2.

Sign convention (docs/conventions.md §1, §3): loads sit on the left-hand side with h
positive down, so the first LHS component is the lift (up), the second minus the nose-up
moment about the elastic axis, the third minus the trailing-edge-down hinge moment.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate
from scipy.special import hankel2

from harwing_jax import presets
from harwing_jax.model import aerodynamics
from harwing_jax.model.aerodynamics import (
    JONES_POLES,
    JONES_WEIGHTS,
    jones_lift_deficiency,
    section_aero,
    t_functions,
)

RHO = 1.225
PI = np.pi


# ------------------------------------------------------------------ independent references


def ref_t_functions(a, c):
    """Theodorsen's T-functions, typed again independently of the library (numpy)."""
    s = np.sqrt(1.0 - c**2)
    ac = np.arccos(c)
    T = {}
    T["T1"] = -(2 + c**2) * s / 3 + c * ac
    T["T3"] = (
        -(1 / 8 + c**2) * ac**2 + c * s * ac * (7 + 2 * c**2) / 4 - (1 - c**2) * (5 * c**2 + 4) / 8
    )
    T["T4"] = -ac + c * s
    T["T5"] = -(1 - c**2) - ac**2 + 2 * c * s * ac
    T["T7"] = -(1 / 8 + c**2) * ac + c * s * (7 + 2 * c**2) / 8
    T["T8"] = -s * (2 * c**2 + 1) / 3 + c * ac
    T["T9"] = (s**3 / 3 + a * T["T4"]) / 2
    T["T10"] = s + ac
    T["T11"] = ac * (1 - 2 * c) + s * (2 - c)
    T["T12"] = s * (2 + c) - ac * (2 * c + 1)
    T["T13"] = (-T["T7"] - (c - a) * T["T1"]) / 2
    T["T15"] = T["T4"] + T["T10"]
    T["T16"] = T["T1"] - T["T8"] - (c - a) * T["T4"] + T["T11"] / 2
    T["T17"] = -2 * T["T9"] - T["T1"] + T["T4"] * (a - 0.5)
    T["T18"] = T["T5"] - T["T4"] * T["T10"]
    return T


def ref_section_matrices(b, a, c, rho):
    """Ma, Ca, Ka, R, S1, S2 of Eq. 17 (numpy)."""
    T = ref_t_functions(a, c)
    q = rho * b**2
    Ma = q * np.array(
        [
            [PI, -PI * b * a, -T["T1"] * b],
            [-PI * b * a, PI * b**2 * (1 / 8 + a**2), 2 * T["T13"] * b**2],
            [-T["T1"] * b, 2 * T["T13"] * b**2, -T["T3"] * b**2 / PI],
        ]
    )
    Ca = q * np.array(
        [
            [0, PI, -T["T4"]],
            [0, PI * b * (0.5 - a), T["T16"] * b],
            [0, T["T17"] * b, -T["T4"] * T["T11"] * b / (2 * PI)],
        ]
    )
    Ka = q * np.array([[0, 0, 0], [0, 0, T["T15"]], [0, 0, T["T18"] / PI]])
    R = np.array([2 * PI, -2 * PI * b * (0.5 + a), T["T12"] * b])
    S1 = np.array([1.0, b * (0.5 - a), T["T11"] * b / (2 * PI)])
    S2 = np.array([0.0, 1.0, T["T10"] / PI])
    return Ma, Ca, Ka, R, S1, S2


def theodorsen_exact(k):
    k = np.asarray(k, float)
    h1, h0 = hankel2(1, k), hankel2(0, k)
    return h1 / (h1 + 1j * h0)


def jones_paper(k):
    """Eq. 14 with the paper's printed constants."""
    ik = 1j * np.asarray(k, float)
    return 0.5 + 0.0075 / (ik + 0.0455) + 0.1005 / (ik + 0.3)


C0 = 0.5 + JONES_WEIGHTS[0] / JONES_POLES[0] + JONES_WEIGHTS[1] / JONES_POLES[1]


def thin_airfoil_loads(a, c, alpha, beta, b, rho, U, circulation_factor=1.0):
    """Steady flat plate with a trailing-edge flap, x in semichords from mid-chord.

    Glauert: x = -cos(theta), camber slope -beta aft of the hinge theta_h = pi - arccos c,
    A0 = alpha + beta (pi - theta_h)/pi, A_n = 2 beta sin(n theta_h)/(n pi); the series sums
    to the logarithm below. Returns the LHS generalized loads
    [int dp b dx, int dp (x - a) b^2 dx, int_c^1 dp (x - c) b^2 dx]
    (= lift up, -moment nose-up about x = a, -hinge moment TE down).

    ``circulation_factor`` scales the circulatory part, which in steady flow is the flat-plate
    load of the 3/4-chord downwash Q = U (alpha + T10 beta / pi), by C(0).
    """
    th_h = PI - np.arccos(c)
    A0 = alpha + beta * (PI - th_h) / PI
    q = rho * U**2
    T10 = np.sqrt(1 - c**2) + np.arccos(c)
    Q_over_U = alpha + T10 * beta / PI

    def dp_dx(th):
        # dp(x) dx with x = -cos(theta), dx = sin(theta) dtheta: the leading-edge inverse
        # square root becomes the smooth 1 + cos(theta); only the hinge log remains.
        flat = 1 + np.cos(th)
        log = np.log(abs(np.sin((th + th_h) / 2) / np.sin((th - th_h) / 2))) * np.sin(th)
        total = 2 * q * (A0 * flat + beta / PI * log)
        return total - (1.0 - circulation_factor) * 2 * q * Q_over_U * flat

    opts = dict(limit=200, epsabs=0.0, epsrel=1e-12)
    x = lambda th: -np.cos(th)  # noqa: E731
    L = b * sum(integrate.quad(dp_dx, lo, hi, **opts)[0] for lo, hi in ((0, th_h), (th_h, PI)))
    M = b**2 * sum(
        integrate.quad(lambda th: dp_dx(th) * (x(th) - a), lo, hi, **opts)[0]
        for lo, hi in ((0, th_h), (th_h, PI))
    )
    H = b**2 * integrate.quad(lambda th: dp_dx(th) * (x(th) - c), th_h, PI, **opts)[0]
    return np.array([L, M, H])


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def wing():
    return presets.hu_zhou_2007().wing


def geometry(wing, a, c):
    return dataclasses.replace(wing, elastic_axis=a, hinge=c)


GEOMETRIES = [(0.2, 0.6), (-0.4, 0.3), (0.0, 0.8), (0.5, -0.2)]


def steady_lhs(sa, U, q):
    """LHS steady load from the library's operators: U^2 (Ka + Kc) q plus the lag states at
    their equilibrium of xa' = -U poles xa + {1,1} (S1 . qd + U S2 . q) with qd = 0."""
    r = U * np.asarray(sa.downwash_disp) @ q
    xa = r / (U * np.asarray(sa.poles))
    return U**2 * np.asarray(sa.stiffness) @ q + U**2 * np.asarray(sa.lag_load) @ xa


# ------------------------------------------------------------------ T-functions


def test_t_functions_match_spec_formulas():
    a = np.array([-0.6, -0.2, 0.0, 0.2, 0.7])[:, None]
    c = np.linspace(-0.98, 0.98, 23)[None, :]
    a, c = np.broadcast_arrays(a, c)
    got = t_functions(jnp.asarray(a), jnp.asarray(c))
    ref = ref_t_functions(a, c)
    assert set(got._fields) == set(ref)
    for name in got._fields:
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), ref[name], rtol=1e-12, atol=1e-14, err_msg=name
        )


def test_t_functions_vanish_without_flap():
    """c = 1: no flap, every flap coefficient is zero (s = 0, arccos 1 = 0)."""
    for a in (-0.3, 0.2):
        t = t_functions(jnp.asarray(a), jnp.asarray(1.0))
        for name in t._fields:
            assert abs(float(getattr(t, name))) < 1e-15, name


def test_t_functions_known_values_paper_hinge():
    """Hinge at c = 0.6: s = 0.8, arccos 0.6 = 0.927295218...; a few values by hand."""
    t = t_functions(jnp.asarray(0.2), jnp.asarray(0.6))
    ac = 0.9272952180016122
    np.testing.assert_allclose(float(t.T10), 0.8 + ac, rtol=1e-14)
    np.testing.assert_allclose(float(t.T4), -ac + 0.48, rtol=1e-14)
    np.testing.assert_allclose(float(t.T15), 0.8 * 1.6, rtol=1e-14)  # T15 = s (1 + c)
    np.testing.assert_allclose(float(t.T12), 0.8 * 2.6 - ac * 2.2, rtol=1e-13)


@pytest.mark.parametrize("a", [-1.0, -0.4, 0.0, 0.3])
def test_full_chord_flap_is_pitch_about_leading_edge(wing, a):
    """c = -1: the flap is the whole chord, so beta is a nose-up rotation about the leading
    edge, i.e. alpha = beta with h = (1 + a) b beta. Every operator must satisfy
    X[:, beta] = X[:, alpha] + (1 + a) b X[:, h] (same motion) and the same for rows (virtual
    work: hinge moment about the LE = moment about the EA + (1 + a) b times the down load)."""
    b = wing.semichord
    sa = section_aero(geometry(wing, a, -1.0), RHO)
    d = (1 + a) * b
    for name in ("mass", "damping", "stiffness", "lag_load"):
        X = np.asarray(getattr(sa, name))
        scale = np.abs(X).max()
        np.testing.assert_allclose(X[2], X[1] + d * X[0], atol=1e-13 * scale, err_msg=name)
        if name != "lag_load":
            np.testing.assert_allclose(
                X[:, 2], X[:, 1] + d * X[:, 0], atol=1e-13 * scale, err_msg=name
            )
    for name in ("downwash_rate", "downwash_disp"):
        v = np.asarray(getattr(sa, name))
        np.testing.assert_allclose(v[2], v[1] + d * v[0], atol=1e-14, err_msg=name)
    # So the full-chord flap has the lift slope of the airfoil: 2 T10(-1) = 2 pi.
    np.testing.assert_allclose(float(t_functions(a, -1.0).T10), PI, rtol=1e-15)


def test_apparent_mass_symmetric_positive_definite(wing):
    """Ma is the fluid's kinetic energy form: symmetric and positive definite for -1 < c < 1."""
    for a in (-0.5, 0.0, 0.2, 0.6):
        for c in (-0.8, -0.2, 0.3, 0.6, 0.9):
            M = np.asarray(section_aero(geometry(wing, a, c), RHO).mass)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15 * np.abs(M).max())
            assert np.linalg.eigvalsh(M).min() > 0, (a, c)


@pytest.mark.parametrize("a,c", GEOMETRIES)
def test_section_operators_match_spec(wing, a, c):
    b = wing.semichord
    sa = section_aero(geometry(wing, a, c), RHO)
    Ma, Ca, Ka, R, S1, S2 = ref_section_matrices(b, a, c, RHO)
    Cc = 0.5 * RHO * b * np.outer(R, S1)
    Kc = 0.5 * RHO * b * np.outer(R, S2)
    H = RHO * np.outer(R, [0.0075, 0.1005])
    for got, ref in (
        (sa.mass, Ma),
        (sa.damping, Ca + Cc),
        (sa.stiffness, Ka + Kc),
        (sa.lag_load, H),
        (sa.downwash_rate, S1),
        (sa.downwash_disp, S2),
        (sa.poles, np.array([0.0455, 0.3]) / b),
    ):
        np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------ steady aerodynamics


def test_jones_steady_value():
    """C(0) of Eq. 14's rounded constants: 0.5 + 0.0075/0.0455 + 0.1005/0.3 = 0.99984."""
    np.testing.assert_allclose(C0, 0.5 + 0.0075 / 0.0455 + 0.1005 / 0.3, rtol=1e-15)
    assert abs(C0 - 0.99984) < 5e-6
    np.testing.assert_allclose(complex(jones_lift_deficiency(jnp.zeros(1))[0]), C0, rtol=1e-15)


@pytest.mark.parametrize("a,c", GEOMETRIES)
def test_steady_lift_slope_and_flap_effectiveness(wing, a, c):
    """Thin-airfoil theory: dC_L/dalpha = 2 pi and dC_L/dbeta = 2 T10 (times C(0))."""
    b, U = wing.semichord, 13.0
    sa = section_aero(geometry(wing, a, c), RHO)
    T10 = np.sqrt(1 - c**2) + np.arccos(c)
    alpha, beta = 0.01, 0.02
    F = steady_lhs(sa, U, np.array([0.0, alpha, 0.0]))
    np.testing.assert_allclose(F[0] / (RHO * U**2 * b), 2 * PI * alpha * C0, rtol=1e-12)
    # Moment about the EA, nose-up = -F[1]: the lift acts at the quarter chord.
    np.testing.assert_allclose(
        -F[1] / (RHO * U**2 * b**2), 2 * PI * (0.5 + a) * alpha * C0, rtol=1e-12
    )
    F = steady_lhs(sa, U, np.array([0.0, 0.0, beta]))
    np.testing.assert_allclose(F[0] / (RHO * U**2 * b), 2 * T10 * beta * C0, rtol=1e-12)
    # Plunge displacement carries no steady load.
    F = steady_lhs(sa, U, np.array([0.3, 0.0, 0.0]))
    np.testing.assert_allclose(F, 0.0, atol=1e-14)


@pytest.mark.parametrize("a,c", GEOMETRIES)
def test_steady_loads_against_thin_airfoil_pressure(wing, a, c):
    """All three steady loads (lift, EA moment, hinge moment) for alpha and beta against the
    quadrature of the thin-airfoil pressure jump, its circulatory part scaled by C(0)."""
    b, U = wing.semichord, 9.0
    sa = section_aero(geometry(wing, a, c), RHO)
    for alpha, beta in ((0.02, 0.0), (0.0, 0.03), (0.01, -0.02)):
        F = steady_lhs(sa, U, np.array([0.0, alpha, beta]))
        ref = thin_airfoil_loads(a, c, alpha, beta, b, RHO, U, circulation_factor=C0)
        scale = RHO * U**2 * b**2 * (abs(alpha) + abs(beta))
        np.testing.assert_allclose(F, ref, rtol=1e-10, atol=1e-12 * scale)


def test_thin_airfoil_reference_is_classical():
    """Sanity of the reference itself: with C = 1 a unit flap deflection gives
    C_L = 2 (arccos c + sqrt(1 - c^2)) and C_m,c/4 = -sin(th_h) (1 - cos(th_h)) / 2
    = -s (1 + c) / 2 (classical thin-airfoil theory of the flapped airfoil, hinge at
    x = -cos(th_h)), with C_L = L / (rho U^2 b) and C_m = M / (2 rho U^2 b^2), chord 2b."""
    a, c, b = 0.2, 0.6, 0.5
    L, M, _ = thin_airfoil_loads(a, c, 0.0, 1.0, b, 1.0, 1.0)
    s = np.sqrt(1 - c**2)
    np.testing.assert_allclose(L / b, 2 * (s + np.arccos(c)), rtol=1e-10)
    M_qc_noseup = -(M + (a + 0.5) * b * L)  # M is -(nose-up moment about x = a)
    np.testing.assert_allclose(M_qc_noseup / (2 * b**2), -s * (1 + c) / 2, rtol=1e-10)


# ------------------------------------------------------------------ unsteady: Jones C(k)


def test_jones_against_theodorsen_hankel():
    k = np.linspace(0.01, 1.0, 100)
    Cj = np.asarray(jones_lift_deficiency(jnp.asarray(k)))
    Ce = theodorsen_exact(k)
    np.testing.assert_allclose(Cj, jones_paper(k), rtol=1e-14)
    err = np.abs(Cj - Ce)
    # Jones "within 2 %" of Theodorsen (docs/conventions.md §3): as a fraction of the
    # quasi-steady value C(0) = 1 it holds everywhere on (0, 1] (max 0.0146 near k = 0.4).
    assert err.max() < 0.02
    # Relative to |C(k)| itself Jones' two-pole fit is off by up to 2.34 % near k = 0.56
    # (0.02 bound holds only for k < 0.28); that is the fit, not the rounding 0.0075075 ->
    # 0.0075 (see test below). Bound it where it holds and record the true maximum.
    rel = err / np.abs(Ce)
    assert rel[k <= 0.25].max() < 0.02
    assert rel.max() < 0.0235
    # Magnitude within 2.1 %, phase within 1.4 degrees over the whole range.
    assert np.abs(np.abs(Cj) / np.abs(Ce) - 1).max() < 0.021
    assert np.abs(np.degrees(np.angle(Cj / Ce))).max() < 1.4
    # k -> 0: both tend to 1 (the exact one logarithmically).
    assert abs(complex(jones_lift_deficiency(jnp.asarray([1e-6]))[0]) - 1) < 2e-4
    # (1 - C(k) ~ k (pi/2 + |ln k|) ~ 1.4e-5 at k = 1e-6)
    assert abs(theodorsen_exact([1e-6])[0] - 1) < 3e-5
    # k -> infinity: both tend to 1/2.
    assert abs(complex(jones_lift_deficiency(jnp.asarray([1e4]))[0]) - 0.5) < 1e-4
    assert abs(theodorsen_exact([1e4])[0] - 0.5) < 1e-4


@pytest.mark.xfail(
    strict=True,
    reason="Jones' two-pole C(k) is 2.34 % off |C(k)| near k = 0.56 (> 2 % for k > 0.28); "
    "the usual '2 %' holds only as |dC| < 0.02 (absolute, i.e. of C(0) = 1)",
)
def test_jones_within_two_percent_relative():
    """The relative reading of the '2 %' claim, kept as a strict xfail so that it is
    noticed if the approximation (or the claim) changes."""
    k = np.linspace(0.01, 1.0, 100)
    Cj = np.asarray(jones_lift_deficiency(jnp.asarray(k)))
    Ce = theodorsen_exact(k)
    assert (np.abs(Cj - Ce) / np.abs(Ce)).max() < 0.02


def test_jones_rounding_is_not_the_error():
    """The unrounded Jones weight 0.165 * 0.0455 changes C(k) by < 2e-4 only."""
    k = np.linspace(0.0, 1.0, 101)
    ik = 1j * k
    exact_weights = 0.5 + 0.165 * 0.0455 / (ik + 0.0455) + 0.335 * 0.3 / (ik + 0.3)
    assert np.abs(exact_weights - jones_paper(k)).max() < 2e-4


@pytest.mark.parametrize("a,c", [(0.2, 0.6), (-0.4, 0.3)])
def test_lag_states_reproduce_jones(wing, a, c):
    """One strip's lag realisation xa' = -U poles xa + {1,1} r, load U^2 H xa, plus the
    1/2 split into Cc: the transfer r -> C r at s = i k U / b is jones_lift_deficiency(k)."""
    b, U = wing.semichord, 11.0
    sa = section_aero(geometry(wing, a, c), RHO)
    k = np.array([0.0, 0.02, 0.1, 0.19, 0.5, 1.0, 3.0])
    s = 1j * k * U / b
    poles = np.asarray(sa.poles)
    H = np.asarray(sa.lag_load)
    D = np.asarray(sa.damping)
    R0 = 2 * PI  # R[0]: the lift row
    Ca00 = 0.0  # no non-circulatory lift per plunge rate
    half = (D[0, 0] - Ca00) / (RHO * b * R0)  # Cc[0, 0] = rho b R0 S1[0] / 2, S1[0] = 1
    lag = np.stack([U**2 * H[0] / (si + U * poles) for si in s]).sum(axis=1)
    C_ss = half + lag / (RHO * U * b * R0)
    np.testing.assert_allclose(C_ss, np.asarray(jones_lift_deficiency(jnp.asarray(k))), rtol=1e-13)


@pytest.mark.parametrize("a,c", [(0.2, 0.6), (0.0, 0.8)])
def test_section_frequency_response_against_theodorsen(wing, a, c):
    """Whole 3x3 section transfer q_s -> LHS load at s = i omega, from the library's
    operators and lag states, against the independent Theodorsen assembly with Jones' C;
    and against Theodorsen's exact C within the Jones error (|dC| < 0.0146)."""
    b, U = wing.semichord, 12.0
    sa = section_aero(geometry(wing, a, c), RHO)
    Ma, Ca, Ka, R, S1, S2 = ref_section_matrices(b, a, c, RHO)
    poles = np.asarray(sa.poles)
    for k in (0.05, 0.19, 0.6):
        s = 1j * k * U / b
        lag = np.asarray(sa.lag_load) @ np.diag(1 / (s + U * poles)) @ np.ones((2, 1))
        down = s * np.asarray(sa.downwash_rate) + U * np.asarray(sa.downwash_disp)
        F_lib = (
            s**2 * np.asarray(sa.mass)
            + s * U * np.asarray(sa.damping)
            + U**2 * np.asarray(sa.stiffness)
            + U**2 * lag @ down[None, :]
        )
        noncirc = s**2 * Ma + s * U * Ca + U**2 * Ka
        circ = RHO * U * b * np.outer(R, s * S1 + U * S2)
        F_ref = noncirc + circ * jones_paper(k)
        np.testing.assert_allclose(F_lib, F_ref, rtol=1e-12, atol=1e-12 * np.abs(F_ref).max())
        F_exact = noncirc + circ * theodorsen_exact(k)
        assert np.abs(F_lib - F_exact).max() <= 0.0146 * np.abs(circ).max()


def test_module_constants():
    assert aerodynamics.JONES_POLES == (0.0455, 0.3)
    assert aerodynamics.JONES_WEIGHTS == (0.0075, 0.1005)
