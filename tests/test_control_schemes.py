"""The control schemes in the time domain (issue 7): diffrax runs against the linear model,
the clipped-optimal law, energy bookkeeping of the dampers, the Eq. 26 default, a gradient
through diffrax against finite differences, convergence in tolerances and sample rate, and
the ``simulate`` command."""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.control import build_loop, scheme_named
from harwing_jax.control.lqg import fit_viscous, lqr_gain
from harwing_jax.control.semi_active import Clipped
from harwing_jax.model import assemble
from harwing_jax.services import timedomain
from harwing_jax.simulate import Integrator, growth_rate, replace_controller, run

from helpers import assert_invalid, assert_png, harwing, harwing_ok

CFG = presets.preset("hu-zhou-2007")


def _critical(loop, speed):
    """Real critical eigenvector of a linear loop's state matrix at ``speed``, and 2 Re lambda."""
    A = np.asarray(loop.state_matrix(speed))
    lam, V = np.linalg.eig(A)
    osc = np.abs(lam.imag) > 1e-9 * np.abs(lam)
    i = int(np.argmax(np.where(osc, lam.real, -np.inf)))
    v = V[:, i] / V[:, i][np.argmax(np.abs(V[:, i]))]
    n = loop.plant.n_states
    return np.real(v[:n]) * 1e-2, 2 * lam[i].real


@eqx.filter_jit
def _run(loop, speed, x0, duration, sample_rate, rtol, atol):
    loop = replace_controller(loop, speed)
    integrator = Integrator(rtol=rtol, atol=atol)
    h = run(loop, speed, x0, duration=duration, sample_rate=sample_rate, integrator=integrator)
    return h, growth_rate(h)


def _loop(name, cfg=CFG):
    return build_loop(cfg.parameters, scheme_named(name), "modal")


@pytest.mark.parametrize(
    ("name", "speeds"), [("none", (11.0, 13.0, 14.0)), ("passive", (12.0, 15.0, 17.0))]
)
def test_growth_rate_matches_the_eigenvalue(name, speeds):
    """Started on the critical eigenvector, the energy grows at 2 Re lambda (within 2 %)."""
    loop = _loop(name)
    for u in speeds:
        x0, rate = _critical(loop, u)
        _, g = _run(loop, jnp.asarray(u), jnp.asarray(x0), 4.0, 200.0, 1e-9, 1e-12)
        assert abs(float(g) - rate) <= 0.02 * abs(rate), (name, u, float(g), rate)


@pytest.fixture(scope="module")
def clipped_run():
    loop = _loop("clipped")
    x0 = jnp.asarray(_critical(_loop("none"), 12.5)[0])
    return loop, x0, _run(loop, jnp.asarray(15.5), x0, 3.0, 1000.0, 1e-8, 1e-10)


def test_clipped_hard_law_switches_between_0_and_vmax(clipped_run):
    _, _, (h, _) = clipped_run
    v = np.asarray(h.command)
    vmax = float(CFG.mr.v_max)
    assert set(np.unique(v)) <= {0.0, vmax}
    assert (v == vmax).any() and (v == 0.0).any()


def test_mr_dampers_take_energy_out(clipped_run):
    """A semi-active device supplies no net energy: the work of its moments on the hinge,
    -int M beta_dot dt, is positive over the run (its hysteretic element stores at most
    alpha z_u^2 / A, far below what it dissipates here)."""
    loop, _, (h, _) = clipped_run
    rate = np.asarray(h.x)[:, loop.plant.qdot] @ np.asarray(loop.plant.damper_shapes).T
    power = -(np.asarray(h.moment) * rate).sum(axis=1)
    dissipated = np.trapezoid(power, np.asarray(h.t))
    assert dissipated > 0
    assert float(h.failed_segment) == 0


def test_viscous_damper_never_supplies_energy():
    loop = _loop("passive")
    x0 = jnp.asarray(_critical(_loop("none"), 12.5)[0])
    h, _ = _run(loop, jnp.asarray(14.0), x0, 2.0, 500.0, 1e-8, 1e-10)
    rate = np.asarray(h.x)[:, loop.plant.qdot] @ np.asarray(loop.plant.damper_shapes).T
    assert (np.asarray(h.moment) * rate <= 1e-15).all()


def test_convergence_in_tolerance_and_sample_rate(clipped_run):
    """Tightening the tolerances a thousandfold and halving the sample period change the
    clipped-optimal growth rate by far less than it changes between schemes (the README's
    "less than 5 %"). At rtol 1e-8 the solver takes one step per 1 ms sample, so only a
    tolerance that makes the error controller act (more accepted steps) tests convergence."""
    loop, x0, (h_ref, g_ref) = clipped_run
    h_tight, g_tight = _run(loop, jnp.asarray(15.5), x0, 3.0, 1000.0, 1e-11, 1e-13)
    g_fine = _run(loop, jnp.asarray(15.5), x0, 3.0, 2000.0, 1e-8, 1e-10)[1]
    assert int(h_tight.failed_segment) == 0
    assert int(h_tight.steps) > int(h_ref.steps), (int(h_tight.steps), int(h_ref.steps))
    assert abs(float(g_tight) - float(g_ref)) < 1e-6
    assert abs(float(g_fine) - float(g_ref)) < 0.05 * abs(float(g_ref))


def test_stored_eq26_size_is_recomputed():
    plant = assemble(CFG.parameters, "modal")
    fit = fit_viscous(plant, lqr_gain(plant, 12.5, CFG.parameters.control))
    assert not bool(np.any(fit.clipped))
    np.testing.assert_allclose(np.asarray(fit.size), presets.EQ26_VISCOUS_SIZE, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(CFG.dampers.viscous_size), presets.EQ26_VISCOUS_SIZE)


def test_smoothed_energy_gradient_through_diffrax():
    """d(mean structural energy)/d(lever arm) with the smoothed clipped law, reverse mode
    through diffrax: central differences converge to it as the step halves (the sampled law
    makes their error fall more slowly than h^2, so the test asks for convergence, and for
    the finest step to lie within 1 %)."""
    x0 = jnp.asarray(_critical(_loop("none"), 12.5)[0])
    scheme = Clipped(width=1e-2)

    def metric(lever):
        dampers = dataclasses.replace(CFG.parameters.dampers, lever_arm=lever)
        params = dataclasses.replace(CFG.parameters, dampers=dampers)
        loop = replace_controller(build_loop(params, scheme, "modal"), jnp.asarray(15.5))
        h = run(
            loop,
            jnp.asarray(15.5),
            x0,
            duration=1.0,
            sample_rate=200.0,
            integrator=Integrator(rtol=1e-12, atol=1e-14),
        )
        return jnp.mean(h.energy)

    lever = 0.2
    grad = float(jax.jit(jax.grad(metric))(jnp.asarray(lever)))
    f = jax.jit(metric)
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3):
        fd = (f(jnp.asarray(lever + h)) - f(jnp.asarray(lever - h))) / (2 * h)
        errors.append(abs(float(fd) - grad))
    assert math.isfinite(grad) and grad != 0
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.01 * abs(grad)


# --------------------------------------------------------------------------- CLI


def test_simulate_json_and_figures(tmp_path):
    out = tmp_path / "run"
    result = harwing_ok(
        "simulate",
        "--speed",
        "15.5",
        "--control",
        "clipped",
        "--duration",
        "1",
        "--json",
        "--out",
        str(out),
    )
    for key in (
        "growth_rate_per_s",
        "peak_tip_plunge_m",
        "peak_tip_pitch_deg",
        "peak_tip_aileron_deg",
        "peak_damper_force_n",
        "solver_steps",
        "solver_status",
    ):
        assert key in result, key
    assert len(result["peak_damper_force_n"]) == 2
    assert result["peak_tip_aileron_deg"] == pytest.approx(10.0, rel=1e-6)
    assert_png(out / "tip_histories.png")
    assert_png(out / "damper_forces.png")


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--speed", "0"], ["--speed", "> 0"]),
        (["--speed", "nan"], ["--speed"]),
        (["--speed", "10", "--duration", "-1"], ["--duration"]),
        (["--speed", "10", "--set", "simulation.rtol=0"], ["simulation.rtol"]),
        (["--speed", "10", "--set", "dampers.lever_arm=0"], ["dampers.lever_arm"]),
        (["--speed", "10", "--set", "dampers.v_max=-1"], ["dampers.v_max"]),
        (
            ["--speed", "10", "--control", "clipped", "--set", "dampers.positions=[]"],
            ["dampers.positions"],
        ),
    ],
)
def test_simulate_bad_input(argv, needles):
    assert_invalid(harwing("simulate", *argv, "--json"), *needles)


def test_flutter_mr_on_small_range():
    """The MR damper held at Vmax flutters inside 10-14 m/s: the search reports a bracket no
    wider than its tolerance, holding the speed, inside the first grid interval where the
    growth rate changes sign, and the runs at the bracket's ends change sign too."""
    result = harwing_ok(
        "flutter",
        "--control",
        "mr-on",
        "--speed-min",
        "10",
        "--speed-max",
        "14",
        "--set",
        "simulation.duration=1",
        "--json",
    )
    assert result["control"] == "mr-on"
    grid, rates = np.asarray(result["grid_m_s"]), np.asarray(result["growth_rates_per_s"])
    assert len(grid) == len(rates) and grid[0] == 10.0 and grid[-1] == 14.0
    assert result["found"] is True and result["reason"] == "found", result
    a, b = result["bracket_m_s"]
    assert 0 < b - a <= 0.05 + 1e-12
    assert a <= result["flutter_speed_m_s"] <= b
    k = int(np.argmax(rates >= 0))  # the first grid speed whose run does not decay
    assert k > 0 and np.all(rates[:k] < 0) and rates[k] >= 0, (grid, rates)
    assert grid[k - 1] <= a < b <= grid[k], (a, b, grid[k - 1], grid[k])
    cfg = dataclasses.replace(CFG, simulation=dataclasses.replace(CFG.simulation, duration=1.0))
    at_a, at_b = (float(timedomain.growth_rates(cfg, [u], "mr-on")[0]) for u in (a, b))
    assert at_a < 0 <= at_b, (at_a, at_b)
