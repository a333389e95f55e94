"""The flutter search on the designs an optimiser visits: a soft, flexible aileron
(``n_aileron = 3``, ``wing.aileron_stiffness = 14``) where two branches veer past each other
next to the crossing. Checked against an independent eigenvalue grid refined by brentq on
the largest real part of the oscillatory eigenvalues."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import harwing_jax as hw
from harwing_jax import programs
from harwing_jax.control import registry
from harwing_jax.services import aot
from harwing_jax.status import Status

SOFT = ["model.n_aileron=3", "wing.aileron_stiffness=14.0"]


@pytest.fixture(scope="module")
def soft():
    return hw.load_config("hu-zhou-2007", sets=SOFT)


@pytest.fixture(scope="module")
def batch_point(soft):
    scheme = registry.scheme_named("passive")
    search = programs.SearchRange(np.float64(0.5), np.float64(40.0))  # the default grid

    @eqx.filter_jit
    def run(parameters, positions, sizes):
        def one(y, c):
            p = eqx.tree_at(
                lambda q: (q.dampers.positions, q.dampers.viscous_size), parameters, (y, c)
            )
            return programs.flutter_point(p, scheme, search)

        return jax.lax.map(lambda yc: one(*yc), (positions, sizes))

    return run


@pytest.fixture(scope="module")
def state_matrices(soft):
    scheme = registry.scheme_named("passive")

    @eqx.filter_jit
    def matrices(parameters, y, c, speeds):
        p = eqx.tree_at(
            lambda q: (q.dampers.positions, q.dampers.viscous_size), parameters, (y, c)
        )
        loop = programs.flutter_loop(p, scheme)
        return jax.vmap(loop.state_matrix)(speeds)

    return matrices


def _reference(state_matrices, parameters, y, c, lo=0.5, hi=40.0, n=240):
    """The lowest speed where an oscillatory eigenvalue reaches Re = 0, by NumPy eigenvalues
    on a fine grid and brentq on their largest real part (None if none in range)."""

    def g(speeds):
        A = np.asarray(state_matrices(parameters, y, c, jnp.atleast_1d(speeds)))
        e = np.linalg.eigvals(A)
        osc = (np.abs(e.imag) > 1e-9 * np.abs(e)) & (e.imag > 0)
        return np.max(np.where(osc, e.real, -np.inf), axis=1)

    speeds = np.linspace(lo, hi, n)
    values = g(speeds)
    up = np.nonzero((values[:-1] < 0) & (values[1:] > 0))[0]
    if up.size == 0:
        return None
    i = up[0]
    return scipy.optimize.brentq(lambda u: g(u)[0], speeds[i], speeds[i + 1], xtol=1e-13)


def test_the_failing_design_gives_its_crossing(soft, batch_point, state_matrices):
    # Two branches near 8.1 and 8.4 rad/s veer past each other at 18.2-18.3 m/s; a
    # refinement tracking the branch by prediction jumped between them and never converged.
    y, c = np.array([[3.569, 4.0]]), np.array([[4.149, 4.642]])
    parameters = programs.as_arrays(soft.parameters)
    point = jax.device_get(batch_point(parameters, y, c))
    assert int(point.flutter_status[0]) == Status.FOUND
    ref = _reference(state_matrices, parameters, y[0], c[0])
    assert ref == pytest.approx(18.188, abs=5e-4)
    assert float(point.flutter_speed[0]) == pytest.approx(ref, rel=1e-9)


def test_random_designs_never_fail_where_a_grid_finds_a_crossing(
    soft, batch_point, state_matrices
):
    rng = np.random.default_rng(20261217)
    k = 16
    span = soft.wing.semispan
    y = rng.uniform(0.0, span, size=(k, 2))
    c = rng.uniform(0.0, 12.0, size=(k, 2))
    parameters = programs.as_arrays(soft.parameters)
    point = jax.device_get(batch_point(parameters, y, c))
    for j in range(k):
        ref = _reference(state_matrices, parameters, y[j], c[j])
        status = Status(int(point.flutter_status[j]))
        assert status != Status.NOT_CONVERGED, (y[j], c[j], ref)
        if ref is None:
            assert status != Status.FOUND, (y[j], c[j], float(point.flutter_speed[j]))
        else:
            assert status == Status.FOUND, (y[j], c[j], ref, status)
            assert float(point.flutter_speed[j]) == pytest.approx(ref, rel=1e-8), (y[j], c[j])


def _onsets(state_matrices, parameters, y, c, speeds):
    """Speeds of the dense grid where the largest oscillatory real part changes sign."""
    e = np.linalg.eigvals(np.asarray(state_matrices(parameters, y, c, jnp.asarray(speeds))))
    osc = (np.abs(e.imag) > 1e-9 * np.abs(e)) & (e.imag > 0)
    positive = np.max(np.where(osc, e.real, -np.inf), axis=1) > 0
    return speeds[np.flatnonzero(np.diff(positive.astype(int)))]


def test_no_narrow_window_before_the_main_crossing_is_stepped_over(
    soft, batch_point, state_matrices
):
    """Designs near the veering pair of the failing design, perturbed at random, where the
    wing goes unstable, stable again and then unstable for good (an unstable window before
    the main crossing, a fraction of the default grid's interval there: probes 31 % apart,
    about 5 m/s near 17 m/s): the search must give the window's onset, as a NumPy grid at
    0.02 m/s refined by brentq does."""
    rng = np.random.default_rng(1)
    k = 60
    y = np.clip(np.array([3.569, 4.0]) + rng.normal(0.0, [0.3, 0.0], (k, 2)), 0.0, 4.0)
    c = np.array([4.149, 4.642]) * np.exp(rng.normal(0.0, 0.25, (k, 2)))
    parameters = programs.as_arrays(soft.parameters)
    dense = np.arange(8.0, 30.0, 0.02)
    windows = [
        j for j in range(k) if _onsets(state_matrices, parameters, y[j], c[j], dense).size >= 3
    ]
    widths = [
        np.diff(_onsets(state_matrices, parameters, y[j], c[j], dense)[:2])[0] for j in windows
    ]
    # The generator still makes what the test is about: windows, one at least narrower than
    # a seventh of the grid's interval there.
    assert len(windows) >= 3 and min(widths) < 0.75, widths
    point = jax.device_get(batch_point(parameters, y[windows], c[windows]))
    for i, j in enumerate(windows):
        ref = _reference(state_matrices, parameters, y[j], c[j], lo=8.0, hi=30.0, n=1100)
        assert int(point.flutter_status[i]) == Status.FOUND, (y[j], c[j])
        assert float(point.flutter_speed[i]) == pytest.approx(ref, rel=1e-8), (y[j], c[j])


def test_exported_programs_are_keyed_by_every_source_file():
    # An edit to the analyses must not reuse a program exported before it.
    names = {p.as_posix().split("harwing_jax/", 1)[1] for p in aot._sources()}
    assert {"analysis/search.py", "model/aeroelastic.py", "services/aot.py"} <= names
