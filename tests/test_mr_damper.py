"""The Bouc-Wen MR hinge damper (Eq. 22) and ``harwing damper-loop`` (docs/conventions.md §9).

Every loop with the default set-up (4 cycles, 1025 saved points) runs one compiled program;
the module-scoped loops below compile it once and the CLI runs reuse it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import mr_reference
import numpy as np
import pytest

from harwing_jax.devices import (
    AbstractHingeDevice,
    MRHingeDamper,
    ViscousDamper,
    force,
    hinge_moment_of_force,
    hysteretic_stiffness,
    saturation_z,
    stroke_of_deflection,
    u_rate,
    viscous_coefficient,
    z_rate,
)
from harwing_jax.params import mr_from_paper_units
from harwing_jax.simulate import DamperLoop, damper_loop
from harwing_jax.simulate.loop_inputs import check_damper_loop_inputs
from harwing_jax.status import Status

from helpers import assert_invalid, assert_png, harwing, harwing_ok

VOLTAGES = (0.0, 1.0, 2.0, 3.0, 4.0)
LOOP_KEYS = {
    "peak_force_n",
    "energy_per_cycle_j",
    "amplitude_m",
    "frequency_hz",
    "voltage_v",
    "cycles",
    "solver_steps",
}


@pytest.fixture(scope="module")
def mr():
    return mr_from_paper_units()


@pytest.fixture(scope="module")
def loops_1cm(mr) -> dict[float, DamperLoop]:
    """1 cm, 2 Hz at 0..4 V: saturated, friction-like loops."""
    return {v: damper_loop(mr, 0.01, 2.0, v) for v in VOLTAGES}


@pytest.fixture(scope="module")
def loop_2cm(mr) -> DamperLoop:
    return damper_loop(mr, 0.02, 2.0, 2.0)


def _with(mr, **changes):
    for name, value in changes.items():
        mr = eqx.tree_at(lambda m, name=name: getattr(m, name), mr, value)
    return mr


# ------------------------------------------------------------------------- the physics


def test_saturation_bound_value_and_conditions(mr):
    assert float(saturation_z(mr)) == pytest.approx(math.sqrt(120.0 / 6.0e6), rel=1e-14)
    # Bounded iff A > 0, gamma >= 0 and gamma + beta > 0 (gamma >= |beta| is not needed).
    assert np.isfinite(float(saturation_z(_with(mr, beta=6.0e6))))
    assert np.isfinite(float(saturation_z(_with(mr, beta=-1.0e6))))
    assert np.isinf(float(saturation_z(_with(mr, gamma=-1.0e6))))
    assert np.isinf(float(saturation_z(_with(mr, beta=-3.0e6))))
    # n = 3: the cube root of A/(gamma + beta)
    n3 = dataclasses.replace(mr, n=3)  # a static field
    assert float(saturation_z(n3)) == pytest.approx((120.0 / 6.0e6) ** (1 / 3), rel=1e-14)


def test_vector_field_on_the_bound_points_inward(mr):
    z_u = saturation_z(mr)
    xdot = jnp.array([-0.3, -0.01, 0.01, 0.3])
    for z in (z_u, -z_u):
        d_abs_z = jnp.sign(z) * z_rate(mr, xdot, jnp.full_like(xdot, z))
        assert bool(jnp.all(d_abs_z <= 1e-12 * mr.A * jnp.abs(xdot)))


def test_z_rate_gradient_is_finite_at_z_zero(mr):
    g = jax.grad(z_rate, argnums=(1, 2))(mr, 0.1, 0.0)
    assert all(np.isfinite(float(x)) for x in g)
    assert float(g[1]) == 0.0  # d zdot/dz = -n (gamma s + beta) |z|^(n-1) xdot = 0 at z = 0
    assert np.isfinite(float(jax.grad(z_rate, argnums=2)(mr, 0.0, 1e-3)))  # at a reversal


# ---------------------------------------------------------------------------- the device


def test_device_agrees_with_the_helper_functions(mr):
    dev = MRHingeDamper(mr=mr, lever_arm=0.3)
    assert isinstance(dev, AbstractHingeDevice)
    assert (dev.n_states, dev.feedthrough, dev.linear_gains(3)) == (2, False, None)
    np.testing.assert_array_equal(dev.initial_state(3), np.zeros((3, 2)))
    beta = jnp.array([0.05, -0.1, 0.0])
    rate = jnp.array([0.4, -0.2, 0.0])
    state = jnp.array([[1e-3, 0.5], [-4e-3, 2.0], [0.0, 4.0]])
    v = jnp.array([0.0, 2.0, 4.0])
    r = 0.3
    f = force(mr, r * rate, state[:, 0], state[:, 1])
    np.testing.assert_allclose(dev.moment(beta, rate, state, v), -r * f, rtol=1e-15)
    np.testing.assert_array_equal(hinge_moment_of_force(r, f), -r * f)
    np.testing.assert_array_equal(stroke_of_deflection(r, beta), r * beta)
    # no feedthrough: the command reaches the moment only through du/dt
    np.testing.assert_array_equal(
        dev.moment(beta, rate, state, jnp.zeros(3)), dev.moment(beta, rate, state, v)
    )
    rates = dev.state_rate(beta, rate, state, v)
    assert rates.shape == (3, 2)
    np.testing.assert_allclose(rates[:, 0], z_rate(mr, r * rate, state[:, 0]), rtol=1e-15)
    np.testing.assert_allclose(rates[:, 1], u_rate(mr, state[:, 1], v), rtol=1e-15)
    # the driver delivers 0..v_max only
    np.testing.assert_array_equal(
        dev.state_rate(beta, rate, state, jnp.array([-1.0, 2.0, 9.0])), rates
    )
    # one lever arm per damper
    arms = jnp.array([0.2, 0.5, 1.0])
    per = MRHingeDamper(mr=mr, lever_arm=arms).moment(beta, rate, state, v)
    np.testing.assert_allclose(
        per, -arms * force(mr, arms * rate, state[:, 0], state[:, 1]), rtol=1e-15
    )


def test_device_without_hysteresis_is_a_viscous_damper_of_size_r2_c0(mr):
    """z = 0: moment = -r c0(u) r beta_dot, the viscous damper's -C beta_dot, C = r^2 c0."""
    r, u = 0.4, jnp.array([0.0, 1.5, 4.0])
    rate = jnp.array([0.3, -0.7, 0.1])
    state = jnp.stack([jnp.zeros(3), u], axis=-1)
    viscous = ViscousDamper(size=r**2 * viscous_coefficient(mr, u))
    np.testing.assert_allclose(
        MRHingeDamper(mr=mr, lever_arm=r).moment(jnp.zeros(3), rate, state, u),
        viscous.moment(jnp.zeros(3), rate, jnp.zeros((3, 0)), u),
        rtol=1e-14,
    )


def test_device_on_a_loop_moment_is_minus_lever_arm_times_force(mr, loops_1cm):
    """The loop's histories with stroke x = r_D beta: the device gives -r_D f, the same z
    rate, and over a cycle the hinge work of its moment is minus the energy dissipated."""
    loop, r = loops_1cm[4.0], 0.25
    dev = MRHingeDamper(mr=mr, lever_arm=r)
    beta, rate = loop.x / r, loop.xdot / r
    state = jnp.stack([loop.z, loop.u], axis=-1)
    moment = dev.moment(beta, rate, state, jnp.full_like(beta, 4.0))
    np.testing.assert_allclose(moment, -r * loop.f, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        dev.state_rate(beta, rate, state, jnp.full_like(beta, 4.0))[:, 0],
        z_rate(mr, loop.xdot, loop.z),
        rtol=1e-12,
        atol=1e-12,
    )
    work = np.trapezoid(np.asarray(moment), np.asarray(beta))
    assert work == pytest.approx(-float(loop.energy_per_cycle_j), rel=1e-4)


# ------------------------------------------------------------------------------- loops


def test_z_stays_within_its_bound_and_reaches_it(mr, loops_1cm, loop_2cm):
    z_u = float(saturation_z(mr))
    for loop in (*loops_1cm.values(), loop_2cm):
        z_max = float(jnp.max(jnp.abs(loop.z)))
        # the bound is invariant; the excess allowed is the solver's tolerance
        assert z_u * (1 - 1e-9) <= z_max <= z_u * (1 + 1e-9)


def test_energy_positive_at_0v_and_growing_with_voltage(mr, loops_1cm):
    E = np.array([float(loops_1cm[v].energy_per_cycle_j) for v in VOLTAGES])
    assert E[0] > 0.0
    assert np.all(np.diff(E) > 0.0), E
    # u = v is constant and z does not depend on it, so E is affine in v
    np.testing.assert_allclose(np.diff(E, 2), 0.0, atol=1e-9 * E[-1])
    # friction-like at 1 cm (M >> z_u/A = 37 um): a near-rectangle of height alpha(v) z_u,
    # plus the viscous ellipse pi c0 omega M^2, less the rounded corners
    z_u, M, omega = float(saturation_z(mr)), 0.01, 2 * math.pi * 2.0
    for v, e in zip(VOLTAGES, E):
        alpha, c0 = float(hysteretic_stiffness(mr, v)), float(viscous_coefficient(mr, v))
        assert e == pytest.approx(4 * alpha * z_u * M + math.pi * c0 * omega * M**2, rel=0.01)


def test_peak_force_is_saturated_hysteresis_plus_viscous(mr, loops_1cm):
    """At peak stroke rate z sits at z_u: f = alpha(v) z_u + c0(v) omega M."""
    z_u = float(saturation_z(mr))
    for v in VOLTAGES:
        expected = float(hysteretic_stiffness(mr, v)) * z_u + float(viscous_coefficient(mr, v)) * (
            2 * math.pi * 2.0 * 0.01
        )
        assert float(loops_1cm[v].peak_force_n) == pytest.approx(expected, rel=1e-5)
        np.testing.assert_allclose(loops_1cm[v].u, v, rtol=0, atol=1e-12)  # u starts at v


def test_filtered_voltage_is_a_first_order_lag_with_rate_eta(mr):
    """From u = 0 with 4 V commanded, u = 4 (1 - exp(-eta t)). At 200 Hz the last of the
    four cycles (15 to 20 ms) still shows the transient, and the program is the shared one."""
    for eta in (80.0, 40.0):
        loop = damper_loop(_with(mr, eta=eta), 1e-4, 200.0, 4.0, u0=0.0)
        t, u = np.asarray(loop.t), np.asarray(loop.u)
        np.testing.assert_allclose(u, 4.0 * (1 - np.exp(-eta * t)), rtol=0, atol=1e-8)
        assert -np.polyfit(t, np.log1p(-u / 4.0), 1)[0] == pytest.approx(eta, rel=1e-6)


def test_force_velocity_slope_at_large_velocity_is_c0(mr, loop_2cm):
    x, xdot, f = (np.asarray(a) for a in (loop_2cm.x, loop_2cm.xdot, loop_2cm.f))
    c0 = float(viscous_coefficient(mr, 2.0))
    for branch in (xdot > 0, xdot < 0):  # mid-stroke: far past the reversal's corner
        sel = branch & (np.abs(x) < 0.01)
        assert np.polyfit(xdot[sel], f[sel], 1)[0] == pytest.approx(c0, rel=1e-6)


@pytest.mark.parametrize(("M", "f", "v"), [(0.01, 2.0, 4.0), (1e-3, 1.0, 2.0)])
def test_loop_against_independent_scipy_integration(mr, loops_1cm, M, f, v):
    loop = loops_1cm[v] if (M, f) == (0.01, 2.0) else damper_loop(mr, M, f, v)
    ref = mr_reference.scipy_loop(mr_reference.params_dict(mr), M, f, v, rtol=1e-10)
    # measured agreement about 1e-10; 1e-8 leaves room for other platforms
    assert float(loop.peak_force_n) == pytest.approx(ref["peak_force"], rel=1e-8)
    assert float(loop.energy_per_cycle_j) == pytest.approx(ref["energy_per_cycle"], rel=1e-8)


def test_energy_gradient_through_diffrax_matches_finite_differences(mr, loops_1cm):
    M, f = 0.01, 2.0

    def energy(alpha_a, v, amplitude):
        return damper_loop(_with(mr, alpha_a=alpha_a), amplitude, f, v).energy_per_cycle_j

    grad = jax.grad(energy, argnums=(0, 1, 2))(866.0, 2.0, M)
    point = (866.0, 2.0, M)
    for i, h in enumerate((0.5, 1e-3, 1e-6)):
        up, down = list(point), list(point)
        up[i] += h
        down[i] -= h
        fd = (float(energy(*up)) - float(energy(*down))) / (2 * h)
        assert float(grad[i]) == pytest.approx(fd, rel=1e-5), i
    # E is affine in v: its slope is the step between the loops at 1 V and 0 V
    step = float(loops_1cm[1.0].energy_per_cycle_j) - float(loops_1cm[0.0].energy_per_cycle_j)
    assert float(grad[1]) == pytest.approx(step, rel=1e-8)
    assert float(grad[0]) == pytest.approx(4 * float(saturation_z(mr)) * M, rel=0.05)


# ----------------------------------------------------------------- bad input and failure


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        (dict(amplitude=0.0), "amplitude"),
        (dict(amplitude=-0.01), "amplitude"),
        (dict(amplitude=float("nan")), "amplitude"),
        (dict(amplitude=np.array([0.01, 0.02])), "amplitude"),
        (dict(frequency=0.0), "frequency"),
        (dict(frequency=float("inf")), "frequency"),
        (dict(voltage=-1.0), "voltage"),
        (dict(voltage=4.5), "voltage"),
        (dict(voltage=float("nan")), "voltage"),
        (dict(cycles=0), "cycles"),
        (dict(cycles=2.5), "cycles"),
        (dict(cycles=True), "cycles"),
        (dict(u0=-1.0), "u0"),
        (dict(rtol=0.0), "rtol"),
    ],
)
def test_bad_input_raises_value_error_naming_it(mr, changes, name):
    args = dict(amplitude=0.01, frequency=2.0, voltage=1.0, cycles=4) | changes
    with pytest.raises(ValueError, match=rf"^{name}"):
        damper_loop(mr, **args)


def test_bad_parameters_raise(mr):
    with pytest.raises(ValueError, match=r"^mr\.alpha_a"):
        damper_loop(_with(mr, alpha_a=float("nan")), 0.01, 2.0, 1.0)
    with pytest.raises(ValueError, match="MRDamper"):
        damper_loop({"alpha_a": 866.0}, 0.01, 2.0, 1.0)


def test_failed_solve_raises_or_is_reported(mr, loops_1cm):
    unbounded = _with(mr, gamma=-1.0e7)  # gamma + beta < 0: z blows up within the stroke
    failed = "\nequinox.EquinoxRuntimeError: " + re.escape(Status.SOLVER_FAILED.message)
    with pytest.raises(eqx.EquinoxRuntimeError, match=failed):
        damper_loop(unbounded, 0.01, 2.0, 1.0)
    quiet = damper_loop(unbounded, 0.01, 2.0, 1.0, throw=False)
    assert not bool(quiet.ok) and int(quiet.status) == Status.SOLVER_FAILED
    assert np.isnan(float(quiet.energy_per_cycle_j)) and np.isnan(float(quiet.peak_force_n))
    assert all(int(loop.status) == Status.FOUND for loop in loops_1cm.values())
    # Under a transformation too: the run raises at run time, or reports per member.
    with pytest.raises(eqx.EquinoxRuntimeError, match=failed):
        eqx.filter_jit(lambda v: damper_loop(unbounded, 0.01, 2.0, v).peak_force_n)(1.0)
    gammas = jnp.asarray([float(mr.gamma), -1.0e7])
    statuses = jax.vmap(
        lambda g: damper_loop(_with(mr, gamma=g), 0.01, 2.0, 1.0, throw=False).status
    )(gammas)
    np.testing.assert_array_equal(statuses, [Status.FOUND, Status.SOLVER_FAILED])


def test_host_check_reads_python_and_numpy_numbers_only(mr):
    """check_damper_loop_inputs refuses bad host values before anything is traced, returns
    the static settings (the step bound defaulted) and leaves JAX arrays to the program."""
    cycles, n_save, max_steps = check_damper_loop_inputs(mr, 0.01, 2.0, np.float64(1.0))
    assert (cycles, n_save) == (4, 1024) and max_steps == 1 << 14  # per cycle
    with pytest.raises(ValueError, match=r"^voltage = 4\.5 is invalid.*dampers\.v_max"):
        check_damper_loop_inputs(mr, 0.01, 2.0, np.float64(4.5))
    with pytest.raises(ValueError, match=r"^amplitude"):
        check_damper_loop_inputs(mr, np.array(-0.01), 2.0, 1.0)
    assert check_damper_loop_inputs(mr, jnp.asarray(-0.01), 2.0, 1.0)[0] == 4


# ------------------------------------------------------------------------------ the CLI


def _loop_args(**changes) -> list[str]:
    opts = {"--amplitude": "0.01", "--frequency": "2", "--voltage": "2"} | changes
    return ["damper-loop", *(a for kv in opts.items() for a in kv)]


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("damper_loop")
    argv = _loop_args(**{"--voltage": "1"})
    return out, harwing_ok(*argv, "--set", "mr.alpha_a=900.0", "--out", str(out), "--json")


def test_cli_json_keys_and_values(loops_1cm):
    result = harwing_ok(*_loop_args(), "--json")
    assert LOOP_KEYS <= set(result)
    assert (result["amplitude_m"], result["frequency_hz"], result["voltage_v"]) == (0.01, 2, 2)
    assert result["cycles"] == 4 and result["solver_steps"] > 0
    lib = loops_1cm[2.0]
    assert result["peak_force_n"] == pytest.approx(float(lib.peak_force_n), rel=1e-12)
    assert result["energy_per_cycle_j"] == pytest.approx(float(lib.energy_per_cycle_j), rel=1e-12)


def test_cli_out_files_and_set(mr, cli_out):
    out, result = cli_out
    assert json.loads((out / "result.json").read_text()) == result
    assert "alpha_a = 900.0" in (out / "config.toml").read_text()
    lib = damper_loop(_with(mr, alpha_a=900.0), 0.01, 2.0, 1.0)
    assert result["energy_per_cycle_j"] == pytest.approx(float(lib.energy_per_cycle_j), rel=1e-12)
    with np.load(out / "arrays.npz") as arrays:
        assert set(arrays.files) == {"t", "x", "xdot", "f", "z", "u"}
        for k in arrays.files:
            np.testing.assert_allclose(arrays[k], getattr(lib, k), rtol=1e-12, atol=1e-15)
    assert_png(out / "damper_loop.png")
    assert result["figures"] == ["damper_loop.png"]


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"--amplitude": "0"}, "--amplitude"),
        ({"--voltage": "-1"}, "--voltage"),
        ({"--voltage": "5"}, "dampers.v_max"),
        ({"--frequency": "nan"}, "--frequency"),
        ({"--cycles": "0"}, "--cycles"),
        ({"--cycles": "2.5"}, "--cycles"),
        ({"--set": "mr.eta=-1"}, "mr.eta"),
    ],
)
def test_cli_bad_input_exits_2(changes, needle):
    assert_invalid(harwing(*_loop_args(**changes), "--json"), needle)


def test_cli_missing_option_exits_2():
    assert_invalid(harwing("damper-loop", "--amplitude", "0.01", "--voltage", "1"), "--frequency")


def test_cli_numerical_failure_exits_3():
    run = harwing(*_loop_args(), "--set", "mr.gamma=-1e7", "--json")
    assert run.code == 3, run
    assert run.out == "" and len(run.err_lines) == 1, run
    assert "numerical failure" in run.err and "damper-loop" in run.err, run


def test_cli_help():
    run = harwing("damper-loop", "--help")
    assert run.code == 0, run
    for option in ("--amplitude", "--frequency", "--voltage", "--cycles", "--set", "--out"):
        assert option in run.out, option
