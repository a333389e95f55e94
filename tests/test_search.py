"""The flutter search on systems with known answers, and its invariances on the paper's wing:
scale (a very stiff mode, near vacuum), grid (range and grid size), humps between grid
points, and what divergence is and is not."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harwing_jax import params, presets
from harwing_jax.analysis import critical_point
from harwing_jax.services.api import flutter, flutter_point
from harwing_jax.status import Status

from helpers import with_model, with_wing

S = Status


def _pair(sigma, omega):
    return jnp.array([[sigma, -omega], [omega, sigma]])


def _blocks(*blocks):
    return jax.scipy.linalg.block_diag(*blocks)


class Hump(eqx.Module):
    """A mode whose damping rises through zero and falls back between two grid points:
    Re = height exp(-((U - centre)/width)^2) - 0.1, Im = 2 + U, beside a stable mode."""

    height: jax.Array
    centre: jax.Array
    width: jax.Array

    def state_matrix(self, U):
        sigma = self.height * jnp.exp(-(((U - self.centre) / self.width) ** 2)) - 0.1
        return _blocks(_pair(sigma, 2.0 + U), _pair(-0.5 + 0 * U, 7.0))

    def first_root(self):
        h, c, w = (float(x) for x in (self.height, self.centre, self.width))
        return c - w * np.sqrt(np.log(h / 0.1))


@pytest.fixture(scope="module")
def search():
    return eqx.filter_jit(critical_point)


def test_a_hump_between_grid_points_is_caught(search):
    # Grid 1..10 with 10 geometric points: 3.59, 4.64 are neighbours; the hump is
    # positive only on (3.76, 4.24) and its ends sit below zero.
    system = Hump(jnp.asarray(0.2), jnp.asarray(4.0), jnp.asarray(0.4))
    grid = np.geomspace(1.0, 10.0, 10)
    sigma = 0.2 * np.exp(-(((grid - 4.0) / 0.4) ** 2)) - 0.1
    assert np.all(sigma < 0)  # no grid point sees the instability
    cp = search(system, 1.0, 10.0, n_speeds=10)
    assert int(cp.flutter_status) == S.FOUND
    assert float(cp.flutter_speed) == pytest.approx(system.first_root(), rel=1e-12)


def test_a_hump_that_stays_below_zero_is_not_flutter(search):
    system = Hump(jnp.asarray(0.09), jnp.asarray(4.0), jnp.asarray(0.4))
    cp = search(system, 1.0, 10.0, n_speeds=10)
    assert int(cp.flutter_status) == S.STABLE_IN_RANGE


class Splitting(eqx.Module):
    """sigma(U) +- sqrt(c (U - split)): a pair that is complex below ``split`` and real
    above it; ``sigma`` > 0 makes it an already unstable pair turning into two positive
    real roots. A separate real root r(U) = U - cross passes through zero at ``cross``."""

    sigma: jax.Array
    split: jax.Array
    cross: jax.Array

    def state_matrix(self, U):
        d = U - self.split  # < 0: complex pair, > 0: two real roots
        pair = jnp.array([[self.sigma, 1.0], [d, self.sigma]])
        return _blocks(pair, jnp.reshape(U - self.cross, (1, 1)), _pair(-1.0 + 0 * U, 3.0))


def test_an_unstable_pair_splitting_into_positive_roots_is_not_divergence(search):
    # 2 +- sqrt(U - 5): unstable and complex below 5, two positive real roots up to 9.
    system = Splitting(jnp.asarray(2.0), jnp.asarray(5.0), jnp.asarray(50.0))
    cp = search(system, 1.0, 8.5, n_speeds=20)
    assert int(cp.flutter_status) == S.UNSTABLE_AT_MIN
    assert int(cp.divergence_status) == S.STABLE_IN_RANGE
    assert np.isnan(float(cp.divergence_speed))
    # ...and where the lower root then passes zero downwards (U = 9), nothing starts.
    cp = search(system, 1.0, 12.0, n_speeds=20)
    assert int(cp.divergence_status) in (S.STABLE_IN_RANGE, S.NO_CROSSING)
    assert np.isnan(float(cp.divergence_speed))
    cp = search(system, 6.0, 8.5, n_speeds=20)  # real and positive throughout
    assert int(cp.divergence_status) == S.UNSTABLE_AT_MIN


def test_a_real_root_through_zero_is_divergence(search):
    system = Splitting(jnp.asarray(-0.3), jnp.asarray(100.0), jnp.asarray(7.25))
    cp = search(system, 1.0, 20.0, n_speeds=20)
    assert int(cp.divergence_status) == S.FOUND
    assert float(cp.divergence_speed) == pytest.approx(7.25, rel=1e-12)
    assert int(cp.flutter_status) == S.STABLE_IN_RANGE


def test_a_stable_pair_becoming_unstable_real_roots_is_divergence_not_flutter(search):
    # Stable complex pair (sigma < 0) splits at 5 into real roots sigma +- sqrt(U - 5):
    # the upper one passes zero at U = 5 + sigma^2.
    system = Splitting(jnp.asarray(-0.5), jnp.asarray(5.0), jnp.asarray(90.0))
    cp = search(system, 1.0, 20.0, n_speeds=20)
    assert int(cp.divergence_status) == S.FOUND
    assert float(cp.divergence_speed) == pytest.approx(5.25, rel=1e-10)
    assert int(cp.flutter_status) == S.STABLE_IN_RANGE


class Ramp(eqx.Module):
    """Re = U - onset, Im = 1: flutter exactly at ``onset``."""

    onset: jax.Array

    def state_matrix(self, U):
        return _blocks(_pair(U - self.onset, 1.0 + 0 * U), _pair(-2.0 + 0 * U, 5.0))


def test_flutter_at_the_lowest_speed_is_reported_as_unstable_there(search):
    assert int(search(Ramp(jnp.asarray(2.0)), 2.0, 9.0, n_speeds=12).flutter_status) == (
        S.UNSTABLE_AT_MIN
    )
    assert int(search(Ramp(jnp.asarray(1.0)), 2.0, 9.0, n_speeds=12).flutter_status) == (
        S.UNSTABLE_AT_MIN
    )
    cp = search(Ramp(jnp.asarray(2.0 + 1e-6)), 2.0, 9.0, n_speeds=12)
    assert int(cp.flutter_status) == S.FOUND
    assert float(cp.flutter_speed) == pytest.approx(2.0 + 1e-6, rel=1e-13)


# ------------------------------------------------------------------ the paper's wing


def test_the_answer_does_not_depend_on_the_grid():
    base = presets.hu_zhou_2007()
    reference = flutter(base).flutter_speed_m_s
    for n in (8, 20, 60):
        for speed_max in (40.0, 1e3, 1e5):
            cfg = dataclasses.replace(base, flutter=dataclasses.replace(base.flutter, n_speeds=n))
            rep = flutter(cfg, speed_max=speed_max)
            assert rep.found, (n, speed_max, rep.reason)
            assert rep.flutter_speed_m_s == pytest.approx(reference, rel=1e-11), (n, speed_max)


FLEX = with_model(presets.hu_zhou_2007(), n_aileron=2)


@pytest.fixture(scope="module")
def stiff_limit():
    return float(flutter_point(with_wing(FLEX, aileron_stiffness=4.2e14)).flutter_speed)


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.floats(min_value=2.0, max_value=10.0))
def test_a_stiff_mode_outside_flutter_leaves_the_stiff_limit(stiff_limit, log_factor):
    """The second aileron shape does not take part in flutter: stiffening it 1e2..1e10 times
    approaches the stiff limit like 1/stiffness, whatever the spread of the spectrum."""
    factor = 10.0**log_factor
    cfg = with_wing(FLEX, aileron_stiffness=FLEX.wing.aileron_stiffness * factor)
    cp = flutter_point(cfg)
    assert int(cp.flutter_status) == S.FOUND
    U = float(cp.flutter_speed)
    assert abs(U - stiff_limit) <= 3e-4 / factor * stiff_limit + 1e-9 * stiff_limit
    assert float(cp.flutter_uncertainty) < 1e-8 * U


@pytest.mark.parametrize("factor", [1e14, 1e18, 1e22])
def test_beyond_float64_resolution_the_status_says_so(factor):
    cfg = with_wing(FLEX, aileron_stiffness=FLEX.wing.aileron_stiffness * factor)
    cp = flutter_point(cfg)
    assert int(cp.flutter_status) == S.UNRESOLVED
    assert np.isnan(float(cp.flutter_speed))


def _with_density(rho):
    return dataclasses.replace(presets.hu_zhou_2007(), air=params.Air(density=rho))


def test_thin_air_the_aerodynamically_restrained_aileron_is_already_unstable():
    # The rigid aileron (psi_1 = 1) has no stiffness of its own: its mode's frequency and
    # damping both scale with sqrt(rho) U, and its damping is negative, so in thin air it is
    # (weakly) unstable at every speed; at rho = 1e-6, Re/|lambda| = 3e-5 is well resolved.
    rep = flutter(_with_density(1e-6))
    assert not rep.found and rep.reason == S.UNSTABLE_AT_MIN.message


@pytest.mark.parametrize("rho", [1e-12, 1e-15, 1e-20])
def test_near_vacuum_the_wing_is_neutral_not_divergent(rho):
    cp = flutter_point(_with_density(rho))
    assert int(cp.divergence_status) == S.STABLE_IN_RANGE
    assert int(cp.flutter_status) == S.STABLE_IN_RANGE


def test_eigen_solves_are_a_fifth_of_the_fixed_grid_and_bisection():
    for cfg in (presets.hu_zhou_2007(), presets.goland(), presets.hu_zhou_2007_literal()):
        assert int(flutter_point(cfg).eigen_solves) <= 261 // 5


class _RealRoot(eqx.Module):
    """One real eigenvalue U - root and a stable pair: det changes sign only at ``root``."""

    root: jax.Array

    def state_matrix(self, U):
        return _blocks(jnp.reshape(U - self.root, (1, 1)), _pair(-1.0 + 0 * U, 3.0))


def test_divergence_is_not_hidden_by_an_unconfirmed_first_candidate():
    """A parity flip that the determinant does not confirm (a roundoff pair, say) comes
    first; the genuine sign change of det As(U) in a later interval must still be found."""
    from harwing_jax.analysis.brackets import CROSSING, NONE, Candidates
    from harwing_jax.analysis.determinant import refine_determinant

    m = 4
    a = jnp.asarray([1.0, 2.0, 3.0, 4.0])
    zero = jnp.zeros(m, dtype=complex)
    kind = jnp.asarray([CROSSING, NONE, CROSSING, NONE])  # [1, 2]: same sign; [3, 4]: root
    cands = Candidates(
        kind=kind, t=jnp.full(m, 0.5), a=a, b=a + 1.0, la=zero, dla=zero, lb=zero, dlb=zero
    )
    out = refine_determinant(_RealRoot(jnp.asarray(3.3)), cands, start=jnp.asarray(True))
    assert bool(out.converged) and not bool(out.exhausted)
    assert float(out.speed) == pytest.approx(3.3, rel=1e-12)
    none = dataclasses.replace(cands, kind=jnp.asarray([CROSSING, NONE, NONE, NONE]))
    out = refine_determinant(_RealRoot(jnp.asarray(3.3)), none, start=jnp.asarray(True))
    assert bool(out.exhausted) and not bool(out.converged)
