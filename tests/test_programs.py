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
from harwing_jax.status import Status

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


# ---------------------------------------------------------------- the programs' domain

_CASES = [
    ("a damper at 100 m on a 4 m span", "dampers.positions", np.array([100.0, 3.5])),
    ("a damper at -1 m", "dampers.positions", np.array([-1.0, 3.5])),
    ("a damper at 1e300 m", "dampers.positions", np.array([1e300, 3.5])),
    ("negative torsion stiffness", "wing.torsion_stiffness", -1.0),
    ("zero torsion stiffness", "wing.torsion_stiffness", 0.0),
    ("negative bending stiffness", "wing.bending_stiffness", -1.0),
    ("negative air density", "air.density", -1.0),
    ("a NaN mass", "wing.mass", np.nan),
    ("a negative damper size", "dampers.viscous_size", np.array([-1.0, 6.0])),
]


def _set(parameters, key, value):
    section, name = key.split(".")
    return eqx.tree_at(
        lambda p: getattr(getattr(p, section), name), parameters, np.asarray(value, float)
    )


@pytest.fixture(scope="module")
def point_and_grad(design_case):
    _, scheme, _ = design_case
    point = jax.jit(lambda p, s: programs.flutter_point(p, scheme, s))
    grad = jax.jit(lambda p, s: programs.flutter_value_and_grad(p, scheme, s, lambda q: q.dampers))
    return point, grad


@pytest.mark.parametrize(("case", "key", "value"), _CASES, ids=[c[0] for c in _CASES])
def test_inputs_outside_the_domain_are_invalid_not_answers(
    design_case, point_and_grad, case, key, value
):
    """Under jit, where no configuration layer checks them: a status that is a failure,
    NaN speeds and gradient, and the host names the field (before: FOUND 15.21 m/s for a
    damper at 100 m, FOUND 17.89 m/s for torsion stiffness -1, STABLE_IN_RANGE for
    density -1)."""
    cfg, _, search = design_case
    point, grad = point_and_grad
    parameters = _set(programs.as_arrays(cfg.parameters), key, value)
    cp = jax.device_get(point(parameters, search))
    assert int(cp.flutter_status) == Status.INVALID_INPUT, case
    assert Status(int(cp.flutter_status)).is_failure
    assert np.isnan(float(cp.flutter_speed))
    assert programs.invalid_field(parameters, search, cp).startswith(key)
    _, g = grad(parameters, search)
    assert np.all(np.isnan(np.asarray(g.positions))), case


def test_a_reversed_search_range_is_invalid(design_case, point_and_grad):
    cfg, _, _ = design_case
    point, _ = point_and_grad
    parameters = programs.as_arrays(cfg.parameters)
    reversed_range = programs.SearchRange(np.float64(40.0), np.float64(0.5))
    cp = jax.device_get(point(parameters, reversed_range))
    assert int(cp.flutter_status) == Status.INVALID_INPUT  # before: UNSTABLE_AT_MIN
    assert programs.invalid_field(parameters, reversed_range, cp).startswith("search range")


def test_the_domain_is_checked_per_member_under_vmap(design_case):
    cfg, scheme, search = design_case
    base = programs.as_arrays(cfg.parameters)
    stacked = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], 3, axis=0), base)
    ys = np.array([[1.5, 3.5], [100.0, 3.5], [2.0, 3.0]])
    stacked = eqx.tree_at(lambda p: p.dampers.positions, stacked, ys)
    out = jax.device_get(
        jax.jit(jax.vmap(lambda p: programs.flutter_point(p, scheme, search)))(stacked)
    )
    assert [Status(int(s)) for s in out.flutter_status] == [
        Status.FOUND,
        Status.INVALID_INPUT,
        Status.FOUND,
    ]
    one = jax.device_get(jax.jit(lambda p: programs.flutter_point(p, scheme, search))(base))
    assert float(out.flutter_speed[0]) == pytest.approx(float(one.flutter_speed), rel=1e-12)
    assert int(out.invalid_field[0]) == -1 and int(out.invalid_field[1]) >= 0


def test_the_configuration_layer_keeps_its_own_message(design_case):
    from harwing_jax.config import load_config

    with pytest.raises(ValueError, match=r"^dampers.positions\[0\] = 100(\.0)? is invalid"):
        load_config("hu-zhou-2007", sets=["dampers.positions=[100.0, 4.0]"])
