"""Flutter analysis: published benchmarks, analytic limits and the exact gradient."""

import dataclasses
import os
import re
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from harwing_jax import params, presets, programs
from harwing_jax.analysis import critical_point
from harwing_jax.control import build_loop, scheme_named
from harwing_jax.model.aerodynamics import JONES_POLES, JONES_WEIGHTS
from harwing_jax.services.api import (
    flutter,
    flutter_speed_gradient,
)
from harwing_jax.services.calibration import calibrate
from harwing_jax.services.prepare import resolve_search
from harwing_jax.services.sweep import sweep
from harwing_jax.status import Status

from helpers import as_arrays, with_model, with_wing

C0 = 0.5 + JONES_WEIGHTS[0] / JONES_POLES[0] + JONES_WEIGHTS[1] / JONES_POLES[1]


# --- published benchmarks ----------------------------------------------------------------


@pytest.fixture(scope="module")
def goland():
    return flutter(presets.goland())


def test_goland_flutter_speed_and_frequency(goland):
    assert goland.found
    assert abs(goland.flutter_speed_m_s - 137.2) / 137.2 < 0.015
    omega = 2 * np.pi * goland.flutter_frequency_hz
    assert abs(omega - 70.7) / 70.7 < 0.03


def test_goland_converged_in_modes_and_strips(goland):
    finer = flutter(with_model(presets.goland(), n_bending=6, n_torsion=5, n_strips=50))
    assert (
        abs(finer.flutter_speed_m_s - goland.flutter_speed_m_s) / goland.flutter_speed_m_s < 5e-3
    )
    assert (
        abs(finer.flutter_frequency_hz - goland.flutter_frequency_hz) / goland.flutter_frequency_hz
        < 5e-3
    )


def test_goland_divergence_matches_strip_torsion_formula():
    # Unswept, chordwise rigid: divergence is pure torsion with sin(pi y / 2l), so
    # GJ (pi/2l)^2 = 2 pi rho U^2 b^2 (1/2 + a) C(0), up to the strip (midpoint) rule.
    cfg = presets.goland()
    w = cfg.wing
    rep = flutter(cfg, speed_min=10.0, speed_max=400.0)
    expected = np.sqrt(
        w.torsion_stiffness
        * (np.pi / (2 * w.semispan)) ** 2
        / (2 * np.pi * cfg.air.density * w.semichord**2 * (0.5 + w.elastic_axis) * C0)
    )
    assert abs(rep.divergence_speed_m_s - expected) / expected < 2e-3


def test_hodges_pierce_typical_section():
    cfg = presets.typical_section()
    rep = flutter(cfg)
    w = cfg.wing
    reduced = rep.flutter_speed_m_s / (
        w.semichord * np.sqrt(w.torsion_stiffness / w.inertia_pitch)
    )
    assert abs(reduced - 2.18) / 2.18 < 0.015


def test_typical_section_divergence_is_exact():
    # Steady: k_alpha = 2 pi rho U^2 b^2 (1/2 + a) C(0), no discretisation at all.
    cfg = presets.typical_section()
    w = cfg.wing
    rep = flutter(cfg)
    expected = np.sqrt(
        w.torsion_stiffness
        / (2 * np.pi * cfg.air.density * w.semichord**2 * (0.5 + w.elastic_axis) * C0)
    )
    assert abs(rep.divergence_speed_m_s - expected) / expected < 1e-9


# --- the paper's wing ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def literal():
    return flutter(presets.hu_zhou_2007_literal())


def test_literal_table1_flutters_near_028(literal):
    assert literal.found
    assert abs(literal.flutter_speed_m_s - 0.28) / 0.28 < 0.03
    k = 2 * np.pi * literal.flutter_frequency_hz * 0.5 / literal.flutter_speed_m_s
    assert 0.15 < k < 0.25  # the paper's reduced frequency: 2 pi 0.753 * 0.5 / 12.5 = 0.19


def test_calibrated_preset_flutters_at_125_and_scales_exactly(literal):
    rep = flutter(presets.hu_zhou_2007())
    assert abs(rep.flutter_speed_m_s - 12.5) < 1e-6
    F = presets.CALIBRATED_STIFFNESS_FACTOR
    # No other time scale in the model: speed and frequency scale with sqrt(F).
    assert rep.flutter_frequency_hz == pytest.approx(
        literal.flutter_frequency_hz * F**0.5, rel=1e-8
    )
    # Reported against the paper's 0.753 Hz (a prediction, not a fit): within 5 %.
    assert abs(rep.flutter_frequency_hz - 0.753) / 0.753 < 0.05


def test_stored_calibration_factor_is_recomputed():
    cal = calibrate(presets.hu_zhou_2007_literal(), 12.5)
    assert cal.factor == pytest.approx(presets.CALIBRATED_STIFFNESS_FACTOR, rel=1e-9)
    assert abs(cal.flutter_speed_m_s - 12.5) < 1e-9
    assert cal.newton_steps <= 3


def test_status_reports():
    cfg = presets.hu_zhou_2007()
    stable = flutter(cfg, speed_max=5.0)
    assert not stable.found and stable.flutter_speed_m_s is None
    assert "no crossing" in stable.reason
    unstable = flutter(cfg, speed_min=13.0, speed_max=20.0)
    assert not unstable.found and "already unstable" in unstable.reason


def test_bad_speed_range_is_rejected():
    with pytest.raises(ValueError, match="^flutter.speed_max = 2.0 is invalid"):
        flutter(presets.hu_zhou_2007(), speed_min=5.0, speed_max=2.0)
    with pytest.raises(ValueError, match="^flutter.speed_min = nan is invalid"):
        flutter(presets.hu_zhou_2007(), speed_min=float("nan"))


def test_passive_dampers_raise_flutter_speed():
    cfg = presets.hu_zhou_2007()
    assert flutter(cfg, "passive").flutter_speed_m_s > flutter(cfg).flutter_speed_m_s + 1.0


def test_sweep_tracks_the_flutter_branch():
    cfg = presets.hu_zhou_2007()
    speeds = np.linspace(5.0, 20.0, 151)
    sw = sweep(cfg, speeds)
    eigs = np.asarray(sw.eigenvalues)
    # Exactly one pair of branches is unstable at the end; follow it back across 12.5 m/s.
    unstable = np.flatnonzero(eigs[-1].real > 0)
    assert unstable.size == 2
    j = unstable[np.argmax(eigs[-1, unstable].imag)]
    branch = eigs[:, j]
    assert np.all(branch.imag > 0)
    below = speeds < 12.49
    assert np.all(branch[below].real < 0) and np.all(branch[speeds > 12.51].real > 0)
    # Continuity: no step is a jump to another branch.
    steps = np.abs(np.diff(eigs, axis=0))
    osc = np.abs(eigs[0].imag) > 1e-6
    assert steps[:, osc].max() < 10 * np.median(steps[:, osc]) + 1e-3


def test_sharded_sweep_matches_single_device():
    code = (
        "import jax; jax.config.update('jax_enable_x64', True);"
        "import numpy as np; from harwing_jax import presets;"
        "from harwing_jax.services.sweep import sweep;"
        "s = np.linspace(5, 20, 33); c = presets.hu_zhou_2007();"
        "a = np.asarray(sweep(c, s).eigenvalues);"
        "b = np.asarray(sweep(c, s, devices=2).eigenvalues);"
        "print(len(jax.devices()), np.max(np.abs(a - b)))"
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    n, err = out.stdout.split()
    assert n == "2" and float(err) < 1e-9


# --- gradients -------------------------------------------------------------------------


# Positions matter only with a flexible aileron; a hinge spring puts hinge_stiffness inside
# its domain (>= 0), so that central differences can straddle the base value.
FLEX = with_wing(with_model(presets.hu_zhou_2007(), n_aileron=2), hinge_stiffness=50.0)


@pytest.fixture(scope="module")
def speed_fn():
    @eqx.filter_jit
    def speed(cfg, control, lo, hi):
        system = build_loop(cfg.parameters, scheme_named(control))
        return critical_point(system, lo, hi, cfg.flutter.n_speeds).flutter_speed

    return speed


def _leaves_to_check(cfg):
    """(name, getter) for every float of wing, air and dampers."""
    out = []
    for f in dataclasses.fields(cfg.wing):
        out.append((f"wing.{f.name}", lambda c, n=f.name: getattr(c.wing, n)))
    out.append(("air.density", lambda c: c.air.density))
    for n in ("positions", "viscous_size"):
        for i in range(cfg.dampers.n_dampers):
            out.append((f"dampers.{n}[{i}]", lambda c, n=n, i=i: getattr(c.dampers, n)[i]))
    return out


def _set(cfg, name, value):
    value = jnp.asarray(value, dtype=float)  # a Python float would be static: a recompile
    if "[" in name:
        field, i = name.split(".")[1].rstrip("]").split("[")
        arr = getattr(cfg.dampers, field).at[int(i)].set(value)
        return eqx.tree_at(lambda c: getattr(c.dampers, field), cfg, arr)
    section, key = name.split(".")
    return eqx.tree_at(lambda c: getattr(getattr(c, section), key), cfg, value)


def _richardson(f, x, h):
    d1 = (f(x + h) - f(x - h)) / (2 * h)
    d2 = (f(x + h / 2) - f(x - h / 2)) / h
    return (4 * d2 - d1) / 3


@pytest.mark.parametrize("control", ["none", "passive"])
def test_gradient_matches_finite_differences(control, speed_fn):
    cfg = as_arrays(FLEX)
    lo, hi = jnp.asarray(cfg.flutter.speed_min), jnp.asarray(cfg.flutter.speed_max)
    U0, grad = flutter_speed_gradient(FLEX, control)
    assert float(U0) == pytest.approx(float(speed_fn(cfg, control, lo, hi)), rel=1e-12)
    checked = 0
    for name, get in _leaves_to_check(cfg):
        x = float(get(cfg))
        h = 1e-3 * max(abs(x), 1e-2)
        fd = _richardson(lambda v: float(speed_fn(_set(cfg, name, v), control, lo, hi)), x, h)
        ad = float(get(grad))
        # Relative 1e-5; the absolute 1e-12 only admits gradients that are zero by symmetry
        # (the tip damper, where d psi_2/dy = 0), for which the difference is roundoff.
        tol = 1e-5 * abs(fd) + 1e-12
        assert abs(ad - fd) <= tol, (name, ad, fd)
        checked += 1
    assert checked == 16 + 1 + 4


def test_position_gradient_is_exactly_zero_with_rigid_aileron():
    _, grad = flutter_speed_gradient(presets.hu_zhou_2007(), "passive")
    assert np.all(np.asarray(grad.dampers.positions) == 0.0)
    # ...but not with a flexible aileron.
    _, flex = flutter_speed_gradient(FLEX, "passive")
    assert abs(float(flex.dampers.positions[0])) > 1e-5


def test_forward_and_reverse_and_vmap_agree(speed_fn):
    cfg = as_arrays(FLEX)
    lo, hi = jnp.asarray(cfg.flutter.speed_min), jnp.asarray(cfg.flutter.speed_max)

    def of_mass_and_rho(x):
        c = eqx.tree_at(lambda c: (c.wing.mass, c.air.density), cfg, (x[0], x[1]))
        return speed_fn(c, "passive", lo, hi)

    x = jnp.array([cfg.wing.mass, cfg.air.density])
    rev = jax.grad(of_mass_and_rho)(x)
    fwd = jax.jacfwd(of_mass_and_rho)(x)
    np.testing.assert_allclose(rev, fwd, rtol=1e-10)
    batch = jnp.stack([x, x * jnp.array([1.1, 0.9])])
    vg = jax.vmap(jax.grad(of_mass_and_rho))(batch)
    np.testing.assert_allclose(vg[0], rev, rtol=1e-10)
    assert not np.allclose(vg[1], rev)


def test_frequency_gradient_matches_finite_differences():
    cfg = as_arrays(FLEX)

    search = resolve_search(FLEX)

    def freq(rho):
        c = eqx.tree_at(lambda c: c.air.density, cfg, rho)
        return programs.flutter_point(c.parameters, scheme_named("none"), search).flutter_frequency

    rho = cfg.air.density
    ad = float(jax.jit(jax.grad(freq))(rho))
    freq_jit = jax.jit(freq)
    fd = _richardson(lambda v: float(freq_jit(jnp.asarray(v))), float(rho), 1e-3)
    assert abs(ad - fd) < 1e-6 * abs(fd)


# --- the machinery on systems with known answers -------------------------------------------


class _Rotating(eqx.Module):
    """Eigenvalues (U^2 - p) / q +- i w (U + 1): flutter at U* = sqrt(p), frequency w (U* + 1);
    a real root -1 never crosses."""

    p: jax.Array
    q: jax.Array
    w: jax.Array

    def state_matrix(self, U):
        s = (U**2 - self.p) / self.q
        f = self.w * (U + 1.0)
        return jnp.array([[s, -f, 0.0], [f, s, 0.0], [0.0, 0.0, -1.0]])


class _Broken(eqx.Module):
    def state_matrix(self, U):
        return jnp.full((2, 2), jnp.nan) * U


def test_critical_point_and_gradient_on_an_analytic_system():
    sys_ = _Rotating(p=jnp.asarray(2.0), q=jnp.asarray(3.0), w=jnp.asarray(0.7))
    cp = critical_point(sys_, 0.1, 5.0, 50)
    assert int(cp.flutter_status) == Status.FOUND
    assert float(cp.flutter_speed) == pytest.approx(np.sqrt(2.0), rel=1e-14)
    assert float(cp.flutter_frequency) == pytest.approx(0.7 * (np.sqrt(2.0) + 1.0), rel=1e-13)
    assert int(cp.divergence_status) == Status.STABLE_IN_RANGE
    g = eqx.filter_grad(lambda s: critical_point(s, 0.1, 5.0, 50).flutter_speed)(sys_)
    # U* = sqrt(p): dU*/dp = 1/(2 sqrt p); q and w do not move the crossing.
    assert float(g.p) == pytest.approx(0.5 / np.sqrt(2.0), rel=1e-12)
    assert abs(float(g.q)) < 1e-14 and abs(float(g.w)) < 1e-14
    gw = eqx.filter_grad(lambda s: critical_point(s, 0.1, 5.0, 50).flutter_frequency)(sys_)
    assert float(gw.w) == pytest.approx(np.sqrt(2.0) + 1.0, rel=1e-12)
    assert float(gw.p) == pytest.approx(0.7 * 0.5 / np.sqrt(2.0), rel=1e-12)


def test_non_finite_system_is_reported_not_hidden():
    cp = critical_point(_Broken(), 0.1, 5.0, 10)
    assert int(cp.flutter_status) == Status.NON_FINITE
    assert np.isnan(float(cp.flutter_speed))
    # throw: raised, not reported, as equinox's runtime error (a RuntimeError) that says why.
    message = re.escape(Status.NON_FINITE.message)
    with pytest.raises(eqx.EquinoxRuntimeError, match=message):
        jax.block_until_ready(critical_point(_Broken(), 0.1, 5.0, 10, throw=True).flutter_speed)
    found = critical_point(_Rotating(*map(jnp.asarray, (2.0, 3.0, 0.7))), 0.1, 5.0, 50, throw=True)
    assert float(found.flutter_speed) == pytest.approx(np.sqrt(2.0), rel=1e-14)


def test_regression_pins(goland, literal):
    """Pins on this model's own values (not on the published ones), so that a change which
    stays inside the benchmark tolerances above still shows. An independent NumPy/SciPy
    re-implementation of Eq. 1-21 written during review gave the same numbers to 1e-12."""
    assert goland.flutter_speed_m_s == pytest.approx(137.3411654, rel=1e-6)
    assert 2 * np.pi * goland.flutter_frequency_hz == pytest.approx(69.34166, rel=1e-6)
    assert literal.flutter_speed_m_s == pytest.approx(0.2782730477, rel=1e-6)
    assert literal.flutter_frequency_hz == pytest.approx(0.01725704559, rel=1e-6)
    sec = presets.typical_section()
    assert flutter(sec).flutter_speed_m_s == pytest.approx(2.1703738, rel=1e-6)


def test_near_vacuum_a_marginal_mode_is_never_a_crossing():
    """At rho = 1e-9 the aerodynamically restrained aileron is (weakly) unstable at every
    speed: a 50-digit eigen-solve of the same matrix gives Re/|lambda| = +1e-6, at the edge
    of what float64 resolves. The search may call it unstable or neutral, but never a
    flutter point between grid points and never a divergence."""
    mpmath = pytest.importorskip("mpmath")
    cfg = dataclasses.replace(presets.hu_zhou_2007(), air=params.Air(density=1e-9))
    rep = flutter(cfg, speed_min=1e-3, speed_max=1.0)
    assert not rep.found
    assert rep.reason in (
        Status.UNSTABLE_AT_MIN.message,
        Status.STABLE_IN_RANGE.message,
    )
    assert rep.divergence_speed_m_s is None
    A = np.asarray(_state_matrix(as_arrays(cfg.parameters), 1e-3))
    with mpmath.workdps(50):
        exact = np.array(
            [complex(e) for e in mpmath.eig(mpmath.matrix(A.tolist()), left=False, right=False)]
        )
    upper = exact[exact.imag > 1e-9 * np.abs(exact)]
    most = upper[np.argmax(upper.real / np.abs(upper))]
    assert 0 < most.real / abs(most) < 1e-5  # unstable, but barely


@eqx.filter_jit
def _state_matrix(parameters, U):
    return build_loop(parameters, scheme_named("none"), "modal").state_matrix(U)
