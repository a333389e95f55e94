"""The pure programs as a user's own objective calls them: jitted, differentiated with
respect to the design pytree, and stepped under ``lax.scan`` without leaving the device."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from harwing_jax import presets, programs
from harwing_jax.control import scheme_named
from harwing_jax.services import api, prepare

from helpers import with_dampers, with_model


@pytest.fixture(scope="module")
def design_case():
    """Two aileron shapes, so that the damper positions matter, and two unequal dampers."""
    cfg = with_model(presets.hu_zhou_2007(), n_aileron=2)
    cfg = with_dampers(cfg, [1.5, 3.5], [3.0, 6.0])
    scheme = scheme_named("passive")
    return cfg, scheme, prepare.resolve_search(cfg)


def _callbacks(jaxpr) -> list[str]:
    """Primitives of ``jaxpr`` (sub-jaxprs included) that call back into Python."""
    found = []
    for eqn in jaxpr.eqns:
        if "callback" in eqn.primitive.name:
            found.append(eqn.primitive.name)
        for value in eqn.params.values():
            for sub in value if isinstance(value, list | tuple) else [value]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    found += _callbacks(inner)
    return found


def test_gradient_with_respect_to_the_dampers_matches_the_service(design_case):
    cfg, scheme, search = design_case
    p = programs.as_arrays(cfg.parameters)
    point, grad = eqx.filter_jit(programs.flutter_value_and_grad)(
        p, scheme, search, lambda q: q.dampers
    )
    speed, full = api.flutter_speed_gradient(cfg, "passive")
    assert float(point.flutter_speed) == pytest.approx(float(speed), rel=1e-12)
    assert type(grad).__name__ == "Dampers"
    # Two tangents of the same implicit derivative (the dampers alone, or every leaf): they
    # agree to roundoff on the scale of the flutter speed, 1e-13 m/s per unit.
    scale = 1e-13 * float(speed)
    for name in ("positions", "viscous_size", "lever_arm"):
        np.testing.assert_allclose(
            getattr(grad, name), getattr(full.dampers, name), rtol=1e-9, atol=scale
        )
    assert np.all(np.abs(np.asarray(grad.positions)) > 0)  # flexible aileron: positions matter


def test_a_users_jitted_objective_steps_under_scan_without_host_round_trips(design_case):
    cfg, scheme, search = design_case
    base = programs.as_arrays(cfg.parameters)

    def flutter_speed(dampers):
        p = eqx.tree_at(lambda q: q.dampers, base, dampers)
        return programs.flutter_point(p, scheme, search).flutter_speed

    value_and_grad = jax.value_and_grad(flutter_speed)

    @jax.jit
    def ascend(dampers):
        def step(d, _):
            u, g = value_and_grad(d)
            # Gradient ascent on the sizes only (the positions stay inside the span).
            d = eqx.tree_at(lambda x: x.viscous_size, d, d.viscous_size + 0.5 * g.viscous_size)
            return d, (u, g.viscous_size)

        return jax.lax.scan(step, dampers, length=3)

    d0 = jax.tree.map(jnp.asarray, base.dampers)
    assert _callbacks(jax.make_jaxpr(ascend)(d0).jaxpr) == []
    final, (speeds, grads) = ascend(d0)
    speeds, grads = np.asarray(speeds), np.asarray(grads)
    assert np.all(np.isfinite(speeds)) and np.all(np.diff(speeds) > 0)  # ascent ascends
    # Every step's speed is the service's answer at that design, recomputed independently.
    sizes = np.asarray(d0.viscous_size)
    for k in range(3):
        rep = api.flutter(with_dampers(cfg, cfg.dampers.positions, sizes), "passive")
        assert speeds[k] == pytest.approx(rep.flutter_speed_m_s, rel=1e-10)
        sizes = sizes + 0.5 * grads[k]
    np.testing.assert_allclose(np.asarray(final.viscous_size), sizes, rtol=1e-12)
    # And the first gradient is the central difference of the service's flutter speed.
    h = 1e-4
    for i in range(2):
        step = np.zeros(2)
        step[i] = h
        up, down = (
            api.flutter(
                with_dampers(cfg, cfg.dampers.positions, np.asarray(d0.viscous_size) + s),
                "passive",
            ).flutter_speed_m_s
            for s in (step, -step)
        )
        assert grads[0, i] == pytest.approx((up - down) / (2 * h), rel=1e-5)


def test_initial_state_is_the_scaled_critical_eigenvector_numpy_finds():
    """The time domain's initial condition, a jnp program of the plant and a reference
    speed, against the same recipe written with NumPy's eig at two speeds."""
    cfg = presets.hu_zhou_2007()
    p = programs.as_arrays(cfg.parameters)
    plant = eqx.filter_jit(programs.uncontrolled_plant)(p)
    aileron = np.deg2rad(10.0)
    for speed in (12.5, 20.0):
        x0 = np.asarray(eqx.filter_jit(programs.initial_state)(plant, speed, aileron))
        lam, vectors = np.linalg.eig(np.asarray(plant.state_matrix(speed)))
        oscillatory = np.abs(lam.imag) > 1e-9 * np.abs(lam)
        v = vectors[:, np.argmax(np.where(oscillatory, lam.real, -np.inf))]
        expected = np.real(v / (np.asarray(plant.tip_aileron) @ v[plant.q])) * aileron
        np.testing.assert_allclose(x0, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
        assert float(np.asarray(plant.tip_aileron) @ x0[plant.q]) == pytest.approx(aileron)
