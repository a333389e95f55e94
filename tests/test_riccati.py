"""The Riccati and Lyapunov solvers of harwing_jax.control.riccati.

References: scipy.linalg.solve_continuous_are / solve_continuous_lyapunov (Schur methods,
an independent algorithm) on the aeroelastic plant of the default preset with the paper's
strip lag states, 48 states at 20 strips and 88 at 40, below and above the flutter speed
(12.5 m/s); central finite differences for the implicit derivatives. The jitted solvers are
module-level, so each matrix shape compiles once.
"""

import dataclasses
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sl

from harwing_jax import presets
from harwing_jax.control import riccati
from harwing_jax.status import Status

from helpers import as_arrays, assemble_jit, with_model

_solve_care = jax.jit(riccati.solve_care)
_kalman = jax.jit(riccati.kalman)
lyapunov_solve = jax.jit(riccati.solve_lyapunov)

pytestmark = pytest.mark.usefixtures("one_blas_thread")


def relerr(x, ref):
    return float(np.linalg.norm(np.asarray(x) - ref) / np.linalg.norm(ref))


@pytest.fixture(scope="module")
def plants():
    """The default preset's plant (strip lag states) at 20 and 40 strips, as NumPy."""
    cfg = presets.preset("hu-zhou-2007")
    out = {}
    for n_strips in (20, 40):
        plant = assemble_jit(as_arrays(with_model(cfg, n_strips=n_strips).parameters), "strips")
        out[plant.n_states] = {
            "A": lambda U, p=plant: np.asarray(p.state_matrix(U)),
            "B": np.asarray(plant.inputs),
            "W": np.asarray(plant.structural_energy_weight()),
            "C": np.asarray(plant.measurement()),
            "plant": plant,
        }
    assert set(out) == {48, 88}
    return out


@pytest.mark.parametrize("n", [48, 88])
def test_care_matches_scipy_below_and_above_flutter(plants, n):
    p = plants[n]
    B, W = p["B"], p["W"]
    assert np.max(np.linalg.eigvals(p["A"](15.0)).real) > 0.5  # really unstable there
    for U in (10.0, 15.0):
        A = p["A"](U)
        for q, r in ((1.0, 1.0), (1e3, 1e-2), (1.0, 1e2)):
            Q, R = q * W, r * np.eye(B.shape[1])
            X, info = _solve_care(A, B, Q, R)
            ref = sl.solve_continuous_are(A, B, Q, R)
            assert relerr(X, ref) < 1e-8, (n, U, q, r)
            assert bool(info.ok) and info.failure() is None
            assert int(info.status) == Status.FOUND
            assert float(info.residual) < 1e-13
            np.testing.assert_array_equal(X, np.asarray(X).T)
            K = np.linalg.solve(R, B.T @ np.asarray(X))
            assert np.max(np.linalg.eigvals(A - B @ K).real) < 0


def test_kalman_matches_scipy(plants):
    p = plants[48]
    B, C = p["B"], p["C"]
    V = 1e-6 * np.eye(C.shape[0])
    for U in (10.0, 15.0):
        A = p["A"](U)
        L, info = _kalman(A, C, B, 1.0, V)
        P = sl.solve_continuous_are(A.T, C.T, B @ B.T, V)
        assert bool(info.ok)
        assert relerr(L, P @ C.T @ np.linalg.inv(V)) < 1e-8
        assert np.max(np.linalg.eigvals(A - np.asarray(L) @ C).real) < 0


def test_lyapunov_matches_scipy(plants):
    A = plants[48]["A"](10.0)  # stable below the flutter speed
    Q = plants[48]["W"] + np.eye(48)
    X = lyapunov_solve(A, Q)
    assert relerr(X, sl.solve_continuous_lyapunov(A.T, -Q)) < 1e-8


# ------------------------------------------------------------------ derivatives


def _objective(theta, plant):
    """trace(X) / 1e3 with X the CARE solution at U = theta[0], Q = theta[1] W, R = I."""
    U, q = theta
    X, _ = riccati.solve_care(
        plant.state_matrix(U), plant.inputs, q * plant.structural_energy_weight(), jnp.eye(2)
    )
    return jnp.trace(X) / 1e3


_value_and_grad = eqx.filter_jit(eqx.filter_value_and_grad(_objective))
_jacfwd = eqx.filter_jit(lambda theta, plant: jax.jacfwd(_objective)(theta, plant))


@pytest.mark.parametrize("U", [12.5, 15.0], ids=["at-flutter", "above"])
def test_care_gradient_matches_central_differences(plants, U):
    plant = plants[48]["plant"]
    theta = np.array([U, 1.0])
    _, g_rev = _value_and_grad(jnp.asarray(theta), plant)
    g_fwd = _jacfwd(jnp.asarray(theta), plant)
    fd = np.empty(2)
    for i in range(2):
        h = 1e-5 * theta[i]
        e = np.zeros(2)
        e[i] = h
        plus = _value_and_grad(jnp.asarray(theta + e), plant)[0]
        minus = _value_and_grad(jnp.asarray(theta - e), plant)[0]
        fd[i] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(g_rev, fd, rtol=1e-6)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-10)


# ------------------------------------------------------------------ failures


def _unstabilisable():
    # The mode at +1 is out of the input's reach: no stabilising solution exists.
    return np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)


@eqx.filter_jit
def _checked_care(A, B, Q, R, what):
    X, info = riccati.solve_care(A, B, Q, R)
    return riccati.error_if_failed(X, info, what), info


def test_failure_is_a_status_and_raises_at_run_time_when_asked():
    X, info = _solve_care(*_unstabilisable())  # no exception inside the compiled program
    assert not bool(info.ok) and int(info.status) == Status.DESIGN_FAILED
    assert Status(int(info.status)).is_failure
    assert re.match(r"^no stabilising solution", info.failure()), info.failure()
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"design: no stabilising solution"):
        _checked_care(*_unstabilisable(), "design")
    # An undamped, unweighted, unactuated oscillator: Hamiltonian eigenvalues on the axis.
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    oscillator = (A, np.zeros((2, 1)), np.zeros((2, 2)), np.eye(1))
    _, info = _solve_care(*oscillator)
    assert not bool(info.ok) and int(info.status) == Status.DESIGN_FAILED
    unstable = r"no stabilising solution was found: the closed loop it gives is not stable \("
    assert re.match("^" + unstable, info.failure()), info.failure()
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"oscillator: " + unstable):
        _checked_care(*oscillator, "oscillator")
    # A good solve passes the check and reports FOUND.
    A, B, Q, R = np.diag([1.0, -1.0]), np.ones((2, 1)), np.eye(2), np.eye(1)
    X, info = _checked_care(A, B, Q, R, "good")
    assert int(info.status) == Status.FOUND and info.failure() is None
    np.testing.assert_allclose(X, sl.solve_continuous_are(A, B, Q, R), rtol=1e-12)
    # Batched: the statuses travel per member, and one failed member makes the check raise.
    batch = [np.stack([a, b]) for a, b in zip(_unstabilisable(), (A, B, Q, R))]
    _, infos = jax.vmap(_solve_care)(*batch)
    np.testing.assert_array_equal(infos.status, [Status.DESIGN_FAILED, Status.FOUND])
    with pytest.raises(eqx.EquinoxRuntimeError, match=r"batch: no stabilising solution"):
        eqx.filter_vmap(_checked_care, in_axes=(0, 0, 0, 0, None))(*batch, "batch")


def test_bad_input_raises_value_error_naming_the_argument():
    A, B, Q, R = np.eye(3), np.ones((3, 1)), np.eye(3), np.eye(1)
    with pytest.raises(ValueError, match="A must be square"):
        riccati.solve_care(A[:, :2], B, Q, R)
    with pytest.raises(ValueError, match="B must have 3 rows"):
        riccati.solve_care(A, B[:2], Q, R)
    with pytest.raises(ValueError, match="R must be positive definite"):
        riccati.lqr(A, B, Q, -R)
    with pytest.raises(ValueError, match="Q must be symmetric"):
        riccati.solve_care(A, B, np.triu(np.ones((3, 3))), R)
    with pytest.raises(ValueError, match="W must be a scalar or have shape"):
        riccati.kalman(A, np.ones((1, 3)), B, np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="A contains non-finite"):
        riccati.solve_care(np.full((3, 3), np.nan), B, Q, R)
    with pytest.raises(ValueError, match="V must be positive definite"):
        riccati.kalman(A, np.ones((1, 3)), B, 1.0, -np.eye(1))
    # The same bad values as JAX arrays are the caller's: they show as a failed solve.
    _, info = _solve_care(jnp.full((3, 3), jnp.nan), B, Q, R)
    assert int(info.status) == Status.DESIGN_FAILED
    _, info = _solve_care(A, B, Q, -jnp.eye(1))
    assert int(info.status) == Status.DESIGN_FAILED


def test_info_is_a_pytree_of_scalars():
    _, info = _solve_care(*_unstabilisable())
    fields = {f.name for f in dataclasses.fields(info)}
    assert fields == {
        "sign_iterations",
        "newton_iterations",
        "residual",
        "stability_error",
        "status",
    }
    assert all(np.shape(x) == () for x in jax.tree_util.tree_leaves(info))
    assert info.status.dtype == jnp.int32
