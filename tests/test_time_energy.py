"""The time-domain energy metric of the semi-active loop (issue 14, item 1): its gradient
with respect to damper positions and lever arm against central differences under jit, the
differences converging to it as the step shrinks, and the physical limit of a vanishing
lever arm (the uncontrolled wing, integrated here independently by matrix exponentials).

Everything is computed by two compiled programs, once per module: the forward-mode value
and gradient, and one ``lax.map`` of the value over every perturbed design."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import simpson

from harwing_jax import load_config
from harwing_jax.control.semi_active import Clipped
from harwing_jax.design.time_energy import (
    TimeEnergySettings,
    initial_states,
    time_energy,
    time_energy_value_and_grad,
)
from harwing_jax.devices.mr_damper import MRHingeDamper, smooth_abs, z_rate
from harwing_jax.model import assemble
from harwing_jax.params import mr_from_paper_units

SPEED = 15.0  # m/s: above the uncontrolled flutter speed (12.5), below the clipped one
# A soft flexible aileron, where damper positions matter; neither damper at the tip, where
# the position gradient vanishes by symmetry of the aileron shapes.
CFG = load_config(
    "hu-zhou-2007",
    sets=["model.n_aileron=3", "wing.aileron_stiffness=14.0", "dampers.positions=[1.6, 3.2]"],
)
# Shorter and with fewer phases than the defaults, to keep the module cheap; the smoothing
# widths are the defaults. The ceiling is raised so that the bare wing's limit (its energy
# grows 1100 times in 2 s) is integrated instead of stopped as diverged.
SETTINGS = TimeEnergySettings(duration=2.0, phases=(0.0, math.pi / 2), ceiling=1e4)
POSITION_STEP = 5e-4  # m
LEVER_STEPS = (2e-3, 6e-4, 2e-4)  # m, on a lever arm of 0.2 m
TINY_LEVERS = (1e-4, 1e-5)  # m


def _design(positions, lever_arm):
    dampers = dataclasses.replace(CFG.parameters.dampers, positions=positions, lever_arm=lever_arm)
    return dataclasses.replace(CFG.parameters, dampers=dampers)


@jax.jit
def _exact_program(p):
    """The forward-mode value and gradient, and (for the bare wing's reference, compiled in
    the same program to save a compilation) As(U), the energy weight and the initial
    states."""
    plant = assemble(p, "modal")
    x0 = initial_states(p, SPEED, SETTINGS)
    matrices = plant.state_matrix(jnp.asarray(SPEED)), plant.structural_energy_weight(), x0
    return time_energy_value_and_grad(p, SPEED, SETTINGS), matrices


@pytest.fixture(scope="module")
def compiled():
    return _exact_program(CFG.parameters)


@pytest.fixture(scope="module")
def exact(compiled):
    """(value, d/d positions, d/d lever_arm) from the jitted forward-mode program."""
    value, (d_pos, d_lever) = compiled[0]
    return float(value), np.asarray(d_pos), float(d_lever)


@pytest.fixture(scope="module")
def perturbed():
    """The metric at the base design and at every design the tests below perturb, by one
    jitted program (designs one after another: the LQG design inside calls LAPACK)."""
    pos0 = np.asarray(CFG.parameters.dampers.positions, dtype=float)
    lever0 = float(CFG.parameters.dampers.lever_arm)
    designs = {"base": (pos0, lever0)}
    for i in range(pos0.shape[0]):
        for sign in (1, -1):
            designs[("pos", i, sign)] = (pos0 + sign * POSITION_STEP * np.eye(2)[i], lever0)
    for h in LEVER_STEPS:
        for sign in (1, -1):
            designs[("lever", h, sign)] = (pos0, lever0 + sign * h)
    for r in TINY_LEVERS:
        designs[("tiny", r)] = (pos0, r)
    positions = jnp.asarray(np.stack([d[0] for d in designs.values()]))
    levers = jnp.asarray([d[1] for d in designs.values()])
    program = jax.jit(
        lambda ps, ls: jax.lax.map(lambda d: time_energy(_design(*d), SPEED, SETTINGS), (ps, ls))
    )
    values = np.asarray(program(positions, levers))
    return dict(zip(designs, values.tolist(), strict=True))


@pytest.fixture(scope="module")
def uncontrolled(compiled):
    """The same metric of the wing without dampers, from exact transition matrices and
    Simpson's rule (1 ms grid) instead of diffrax: the limit of a vanishing lever arm."""
    A, W, X0 = (np.asarray(a) for a in compiled[1])
    dt = 1e-3
    n = int(round(SETTINGS.duration / dt))
    step = scipy.linalg.expm(A * dt)
    ratios = []
    for x in X0:
        energy = np.empty(n + 1)
        for k in range(n + 1):
            energy[k] = 0.5 * x @ W @ x
            x = step @ x
        ratios.append(simpson(energy, dx=dt) / energy[0] / SETTINGS.duration)
    return float(np.mean(ratios))


def _central(perturbed, key_plus, key_minus, h):
    return (perturbed[key_plus] - perturbed[key_minus]) / (2 * h)


def test_value_is_finite_positive_and_the_dampers_take_energy_out(exact, perturbed, uncontrolled):
    value = exact[0]
    assert math.isfinite(value) and value > 0
    # The value program and the forward-mode program agree to the solver's tolerance: they
    # are compiled differently, and the adaptive steps turn round-off into rtol-sized gaps.
    assert perturbed["base"] == pytest.approx(value, rel=10 * SETTINGS.rtol)
    # Above flutter the bare wing gains energy; the semi-active dampers take it out.
    assert uncontrolled > 10.0
    assert value < 1.0


def test_gradient_matches_central_differences_under_jit(exact, perturbed):
    _, d_pos, d_lever = exact
    for i in range(d_pos.shape[0]):
        fd = _central(perturbed, ("pos", i, 1), ("pos", i, -1), POSITION_STEP)
        assert abs(d_pos[i]) > 1e-3, "a position gradient that vanishes tests nothing"
        assert fd == pytest.approx(d_pos[i], rel=1e-3), f"d/d positions[{i}]"
    h = LEVER_STEPS[-1]
    fd = _central(perturbed, ("lever", h, 1), ("lever", h, -1), h)
    assert fd == pytest.approx(d_lever, rel=1e-3)


def test_central_differences_converge_as_the_step_shrinks(exact, perturbed):
    """Measured: 7.6e-4, 6.7e-5, 7.9e-6 relative (second order). With the exact |xdot|
    they stall near 3e-4 instead (the kink at each stroke reversal)."""
    d_lever = exact[2]
    errors = [
        abs(_central(perturbed, ("lever", h, 1), ("lever", h, -1), h) - d_lever) / abs(d_lever)
        for h in LEVER_STEPS
    ]
    assert errors[0] > 3 * errors[1] > 9 * errors[2], errors
    assert errors[-1] < 1e-4, errors


def test_vanishing_lever_arm_gives_the_uncontrolled_wing(perturbed, uncontrolled):
    """The damper moment is -r_D f with a stroke r_D beta, so it vanishes like r_D^2 in the
    pre-sliding range: the metric tends to the bare wing's (measured 5e-4 and 7e-6
    relative at 1e-4 and 1e-5 m)."""
    gaps = [abs(perturbed[("tiny", r)] - uncontrolled) / uncontrolled for r in TINY_LEVERS]
    assert gaps[1] < 1e-4, gaps
    assert gaps[1] < gaps[0] / 10, gaps


# ------------------------------------------------------------------ the optional smoothing


def test_stick_slip_smoothing_is_off_by_default_and_tends_to_the_exact_model():
    mr = mr_from_paper_units()
    assert Clipped().rate_width is None and MRHingeDamper(mr=mr, lever_arm=0.2).rate_width is None

    @jax.jit
    def check(xdot):
        z = jnp.full_like(xdot, 2e-3)
        slope = jax.vmap(jax.grad(lambda v: smooth_abs(v, 1e-2)))(jnp.asarray([-1e-6, 0.0, 1e-6]))
        return (
            smooth_abs(xdot) - jnp.abs(xdot),
            z_rate(mr, xdot, z, None) - z_rate(mr, xdot, z),
            smooth_abs(jnp.zeros(()), 1e-2),
            jnp.max(jnp.abs(smooth_abs(xdot, 1e-3) - jnp.abs(xdot))),
            slope,
        )

    exact_abs, exact_rate, at_rest, gap, slope = check(jnp.linspace(-0.5, 0.5, 101))
    assert not jnp.any(exact_abs) and not jnp.any(exact_rate)  # None: bit for bit
    assert at_rest == 0.0  # no creep of z at standstill
    assert 0 < gap < 1e-3
    assert jnp.max(jnp.abs(slope)) < 1e-3  # the derivative is continuous through xdot = 0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("duration", 0.0),
        ("window", 5.0),
        ("switch_width", 0.0),
        ("rate_width", -1.0),
        ("phases", ()),
        ("amplitude", 0.0),
        ("integrator", "sideways"),
    ],
)
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        TimeEnergySettings(**{field: value})
