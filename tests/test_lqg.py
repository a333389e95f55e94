"""LQR, Kalman filter and LQG on the aeroelastic plant; the ideal actuator; the Eq. 26 fit;
the ``active`` scheme through the flutter machinery.

Most checks use the plant with modal lag states (16 states for the default preset): the
controller designed on it is the same map from sensors to hinge moments as the one designed
on the paper's 48 strip lag states (module docstring of harwing_jax.control.lqg, and
``test_modal_and_strip_designs_are_the_same_controller`` below), and its Riccati equations
compile and solve several times faster, which keeps this file short. References: SciPy's
CARE, the separation principle, a matrix-exponential run of the closed loop.
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sl
from scipy.optimize import brentq, linear_sum_assignment

from harwing_jax import presets
from harwing_jax.control import (
    LQG,
    Active,
    ClosedLoop,
    FixedLQG,
    NoControl,
    StaticGain,
    design_lqg,
    fit_viscous,
    kalman_design,
    kalman_gain,
    lqr_design,
    lqr_gain,
    scheme_named,
)
from harwing_jax.devices import IdealActuator
from harwing_jax.services import api, prepare
from harwing_jax.status import Status

from helpers import as_arrays, assemble_jit

_state_matrix = eqx.filter_jit(lambda loop, U: loop.state_matrix(U))

pytestmark = pytest.mark.usefixtures("one_blas_thread")


@pytest.fixture(scope="module")
def cfg():
    return presets.preset("hu-zhou-2007")


@pytest.fixture(scope="module")
def plant(cfg):
    return assemble_jit(as_arrays(cfg.parameters), "modal")


def control_with(cfg, **changes):
    return dataclasses.replace(cfg.parameters.control, **changes)


def max_real(A):
    return float(np.max(np.linalg.eigvals(np.asarray(A)).real))


def test_gains_match_scipy_with_the_spec_weights(cfg, plant):
    control = control_with(cfg, state_weight=3.0, input_weight=0.5, process_noise=2.0)
    for U in (10.0, 15.0):
        A, B = np.asarray(plant.state_matrix(U)), np.asarray(plant.inputs)
        Q = 3.0 * np.asarray(plant.structural_energy_weight())
        X = sl.solve_continuous_are(A, B, Q, 0.5 * np.eye(2))
        K = lqr_gain(plant, U, control)
        np.testing.assert_allclose(K, B.T @ X / 0.5, rtol=1e-8, atol=1e-8 * np.abs(K).max())
        C, V = np.asarray(plant.measurement()), 1e-6 * np.eye(4)
        P = sl.solve_continuous_are(A.T, C.T, 2.0 * B @ B.T, V)
        fixed = design_lqg(plant, U, control)
        L = fixed.estimator_gain
        np.testing.assert_allclose(L, P @ C.T / 1e-6, rtol=1e-8, atol=1e-8 * np.abs(L).max())
        np.testing.assert_array_equal(fixed.gain, K)


def test_fixed_design_speed_and_only_ratios_matter(cfg, plant):
    fixed = control_with(cfg, design_speed=12.5)
    np.testing.assert_array_equal(
        lqr_gain(plant, 15.0, fixed), lqr_gain(plant, 12.5, cfg.parameters.control)
    )
    base = cfg.parameters.control
    scaled = control_with(
        cfg, state_weight=10.0 * base.state_weight, input_weight=10.0 * base.input_weight
    )
    np.testing.assert_allclose(
        lqr_gain(plant, 12.5, scaled), lqr_gain(plant, 12.5, cfg.parameters.control), rtol=1e-9
    )


def test_lqr_behind_ideal_actuators_is_stable_above_flutter(cfg, plant):
    control = cfg.parameters.control
    for U in (15.0, 20.0):
        assert max_real(plant.state_matrix(U)) > 0.5  # the open loop flutters
        K = lqr_gain(plant, U, control)
        loop = ClosedLoop(plant, IdealActuator(), StaticGain(gain=K))
        A = _state_matrix(loop, jnp.asarray(U))
        np.testing.assert_allclose(A, plant.state_matrix(U) - plant.inputs @ K, atol=1e-9)
        assert max_real(A) < -0.5


def matched_distance(a, b):
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


@pytest.fixture(scope="module")
def loops(cfg, plant):
    """At 15 m/s (above the open-loop flutter speed): the LQG designed there, and the closed
    loops of it and of the scheduled LQG, as NumPy state matrices."""
    U = jnp.asarray(15.0)
    fixed = design_lqg(plant, U, cfg.parameters.control)
    loop = ClosedLoop(plant, IdealActuator(), fixed)
    scheduled = ClosedLoop(plant, IdealActuator(), LQG(cfg.parameters.control))
    return fixed, loop, np.asarray(_state_matrix(loop, U)), np.asarray(_state_matrix(scheduled, U))


def test_separation_principle(plant, loops):
    fixed, _, A_fixed, A_scheduled = loops
    assert isinstance(fixed, FixedLQG) and fixed.n_states(plant) == plant.n_states
    closed = np.linalg.eigvals(A_fixed)
    A, B, C = (
        np.asarray(x) for x in (plant.state_matrix(15.0), plant.inputs, plant.measurement())
    )
    K, L = np.asarray(fixed.gain), np.asarray(fixed.estimator_gain)
    union = np.concatenate([np.linalg.eigvals(A - B @ K), np.linalg.eigvals(A - L @ C)])
    assert matched_distance(closed, union) < 1e-8 * np.abs(union).max()
    assert closed.real.max() < 0
    # The scheduled controller is this design, made at the speed it is asked about.
    np.testing.assert_allclose(A_scheduled, A_fixed, rtol=1e-9, atol=1e-9 * np.abs(A_fixed).max())


def test_estimate_converges_on_a_noise_free_run(plant, loops):
    """Plant and estimator integrated exactly (matrix exponential) from a disturbed wing
    and a zero estimate; the loop's time-domain right-hand side is its state matrix."""
    fixed, loop, A, _ = loops
    n = plant.n_states
    x0 = np.zeros(n)
    x0[plant.q] = np.linspace(1.0, 0.1, plant.n_dof) * 0.01  # modal amplitudes
    y0 = np.concatenate([x0, np.zeros(n)])
    y = (jnp.asarray(x0), jnp.zeros((plant.n_dampers, 0)), jnp.zeros(n))
    dx, _, dxc = loop.vector_field(0.0, y, jnp.asarray(15.0))
    np.testing.assert_allclose(np.concatenate([dx, dxc]), A @ y0, rtol=1e-10, atol=1e-12)
    errors = []
    for t in (0.0, 2.0, 5.0, 10.0, 20.0):
        y = sl.expm(A * t) @ y0
        errors.append(np.linalg.norm(y[:n] - y[n:]))
    assert errors[-1] < 1e-4 * errors[0]
    assert all(b < a for a, b in zip(errors[1:], errors[2:]))
    assert np.linalg.norm((sl.expm(A * 20.0) @ y0)[:n]) < 1e-3 * np.linalg.norm(x0)


def test_controller_interface(plant, loops):
    fixed = loops[0]
    U = jnp.asarray(15.0)
    assert fixed.at_speed(plant, U) is fixed
    static = StaticGain(gain=fixed.gain)
    assert static.at_speed(plant, U) is static and NoControl().at_speed(plant, U) == NoControl()
    xhat = jnp.linspace(-1.0, 1.0, plant.n_states)
    x = jnp.zeros(plant.n_states)
    np.testing.assert_allclose(fixed.desired_moment(plant, U, x, xhat), -fixed.gain @ xhat)
    np.testing.assert_allclose(fixed.command(plant, U, x, xhat, None), -fixed.gain @ xhat)
    assert not LQG.reads_moment and not FixedLQG.reads_moment and IdealActuator.feedthrough
    gains = IdealActuator().linear_gains(2)
    np.testing.assert_array_equal(gains.command_gain, [1.0, 1.0])
    np.testing.assert_array_equal(gains.damping, [0.0, 0.0])
    u = jnp.asarray([0.3, -0.2])
    np.testing.assert_array_equal(IdealActuator().moment(x[:2], x[:2], jnp.zeros((2, 0)), u), u)


def test_modal_and_strip_designs_are_the_same_controller(cfg, plant):
    """The LQG transfer function from the sensors to the hinge moments, designed on either
    lag realization, at a few frequencies (rad/s)."""
    strips = assemble_jit(as_arrays(cfg.parameters), "strips")

    def response(p, omega):
        f = design_lqg(p, 15.0, cfg.parameters.control)
        A, B = np.asarray(f.model_state), np.asarray(f.model_input)
        K, L, C = np.asarray(f.gain), np.asarray(f.estimator_gain), np.asarray(f.model_output)
        M = 1j * omega * np.eye(A.shape[0]) - (A - B @ K - L @ C)
        return -K @ np.linalg.solve(M, L)

    for omega in (0.3, 5.0, 40.0):
        ref = response(strips, omega)
        np.testing.assert_allclose(
            response(plant, omega), ref, rtol=1e-7, atol=1e-9 * abs(ref).max()
        )


def test_fit_viscous(cfg, plant):
    sizes = np.array([2.5, 7.0])
    K = sizes[:, None] * np.asarray(plant.damper_rate())
    fit = fit_viscous(plant, K)
    np.testing.assert_allclose(fit.size, sizes, rtol=1e-14)
    assert not np.any(fit.clipped)
    # Anything off the hinge-rate columns does not change the fit.
    noise = np.random.default_rng(0).standard_normal(K.shape)
    noise[:, plant.qdot] = 0.0
    np.testing.assert_allclose(fit_viscous(plant, K + noise).size, sizes, rtol=1e-14)
    # A gain that pumps energy in at one station: no passive damper does that.
    fit = fit_viscous(plant, np.array([-1.0, 1.0])[:, None] * K)
    np.testing.assert_allclose(fit.least_squares, [-2.5, 7.0], rtol=1e-14)
    np.testing.assert_array_equal(fit.size, [0.0, 7.0])
    np.testing.assert_array_equal(fit.clipped, [True, False])
    # The LQR gain of the default weights gives positive sizes.
    assert np.all(fit_viscous(plant, lqr_gain(plant, 12.5, cfg.parameters.control)).size > 0)
    with pytest.raises(ValueError, match=r"^gain: must have shape \(2, 16\)"):
        fit_viscous(plant, K[:, :3])


def test_bad_input_and_failed_designs_are_reported(cfg, plant):
    control = cfg.parameters.control
    with pytest.raises(
        ValueError, match=r"^control\.input_weight = -1\.0 is invalid: must be > 0"
    ):
        lqr_gain(plant, 12.5, control_with(cfg, input_weight=-1.0))
    with pytest.raises(ValueError, match=r"^control\.design_speed = 0\.0 is invalid"):
        kalman_gain(plant, 12.5, control_with(cfg, design_speed=0.0))
    with pytest.raises(ValueError, match=r"^speed = 0\.0 is invalid: must be > 0"):
        design_lqg(plant, 0.0, control)
    # No hinge moment reaches the wing: above the flutter speed nothing can stabilise it.
    dead = dataclasses.replace(plant, inputs=jnp.zeros_like(plant.inputs))
    failed = r"\nequinox\.EquinoxRuntimeError: control: the LQR design failed: no stabilising"
    with pytest.raises(eqx.EquinoxRuntimeError, match=failed):
        lqr_gain(dead, 15.0, control)
    with pytest.raises(eqx.EquinoxRuntimeError, match=failed):
        design_lqg(dead, 15.0, control_with(cfg, design_speed=12.5))
    # The estimator alone can fail too: no sensor sees the wing.
    blind = dataclasses.replace(
        plant,
        tip_shapes=jnp.zeros_like(plant.tip_shapes),
        damper_shapes=jnp.zeros_like(plant.damper_shapes),
    )
    kalman_failed = r"control: the Kalman filter design failed: no stabilising"
    with pytest.raises(eqx.EquinoxRuntimeError, match=kalman_failed):
        kalman_gain(blind, 15.0, control)
    with pytest.raises(eqx.EquinoxRuntimeError, match=kalman_failed):
        design_lqg(blind, 15.0, control)
    # throw=False: NaN gains, and the status with them from the traceable designs.
    assert np.all(np.isnan(lqr_gain(dead, 15.0, control, throw=False)))
    fixed = design_lqg(blind, 15.0, control, throw=False)
    assert np.all(np.isnan(fixed.gain)) and np.all(np.isnan(fixed.estimator_gain))
    K, info = eqx.filter_jit(lqr_design)(dead, jnp.asarray(15.0), control)
    assert int(info.status) == Status.DESIGN_FAILED and np.all(np.isnan(K))
    L, info = eqx.filter_jit(kalman_design)(plant, jnp.asarray(15.0), control)
    assert int(info.status) == Status.FOUND and np.all(np.isfinite(L))
    # Inside a compiled program nothing raises: the scheduled controller's gains turn NaN,
    # and so does the closed loop a flutter search would judge (NON_FINITE, not a result).
    scheduled = ClosedLoop(dead, IdealActuator(), LQG(control))
    assert np.all(np.isnan(_state_matrix(scheduled, jnp.asarray(15.0))[plant.n_states :]))


def _flutter_speed(max_real_part, coarse):
    """The first speed of ``coarse`` (m/s) past which ``max_real_part`` turns positive,
    refined by Brent's method to float64 resolution."""
    values = np.array([max_real_part(u) for u in coarse])
    k = int(np.argmax(values > 0))
    assert k > 0 and values[k] > 0 and values[k - 1] < 0, values
    eps = np.finfo(float).eps
    return brentq(max_real_part, coarse[k - 1], coarse[k], xtol=1e-13, rtol=4 * eps)


def test_passive_and_active_flutter_speeds_against_scipy(cfg, plant):
    """Independent references in NumPy/SciPy on the modal-lag plant the flutter search uses:
    the Eq. 26 viscous dampers, A(U) - B_D diag(C_D) R_D; and the LQG fixed at 12.5 m/s with
    ideal actuators, u = -K xhat applied as it is, whose closed loop on (X, xhat) is
    [[A(U), -B K], [L C, A(U_d) - B K - L C]] with K and L from SciPy's CARE."""
    control = cfg.parameters.control
    A, B, C = plant.state_matrix, np.asarray(plant.inputs), np.asarray(plant.measurement())
    coarse = np.arange(13.0, 25.5, 1.0)

    sizes = np.asarray(cfg.parameters.dampers.viscous_size)
    damped = B @ (sizes[:, None] * np.asarray(plant.damper_rate()))
    ref_passive = _flutter_speed(lambda U: max_real(np.asarray(A(U)) - damped), coarse)

    Ud = 12.5
    Ad = np.asarray(A(Ud))
    R = float(control.input_weight) * np.eye(B.shape[1])
    Q = float(control.state_weight) * np.asarray(plant.structural_energy_weight())
    K = np.linalg.solve(R, B.T @ sl.solve_continuous_are(Ad, B, Q, R))
    V = float(control.measurement_noise) * np.eye(C.shape[0])
    W = float(control.process_noise) * B @ B.T
    L = sl.solve_continuous_are(Ad.T, C.T, W, V) @ C.T @ np.linalg.inv(V)
    estimator = Ad - B @ K - L @ C

    def closed(U):
        return np.block([[np.asarray(A(U)), -B @ K], [L @ C, estimator]])

    ref_active = _flutter_speed(lambda U: max_real(closed(U)), coarse)

    assert scheme_named("active") == Active()
    assert Active().extra_states(cfg.parameters, "modal") == 16
    assert prepare.state_count(cfg, Active()) == 96
    none, passive = api.flutter(cfg), api.flutter(cfg, "passive")
    fixed = dataclasses.replace(cfg, control=control_with(cfg, design_speed=Ud))
    active = api.flutter(fixed, "active")
    # 12.5 m/s uncontrolled, 15.21 m/s with the Eq. 26 dampers, 17.73 m/s for the LQG with
    # the Bryson's-rule defaults (15.22 m/s with weights 1/1 when written).
    assert none.found and passive.found and active.found
    assert passive.flutter_speed_m_s == pytest.approx(ref_passive, rel=1e-9)
    assert active.flutter_speed_m_s == pytest.approx(ref_active, rel=1e-9)
    assert none.flutter_speed_m_s < passive.flutter_speed_m_s < active.flutter_speed_m_s
    # Scheduled on the airspeed, with the exact plant: stable wherever the design exists
    # (separation principle), so no flutter in the preset's range.
    rep = api.flutter(cfg, "active")
    assert not rep.found and rep.reason == "no crossing into Re > 0 in the searched speed range"
