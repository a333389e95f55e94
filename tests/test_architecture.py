"""The shape of the code: devices and controllers behind their interfaces, the plant's named
layout, what is a leaf and what a setting, validation in one place, and the import layers."""

import ast
import dataclasses
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import harwing_jax
from harwing_jax import config, presets
from harwing_jax.config import validation as validate_module
from harwing_jax.control import (
    AbstractController,
    ClosedLoop,
    NoControl,
    StaticGain,
    build_loop,
    scheme_named,
)
from harwing_jax.devices import AbstractHingeDevice, NoDevice, ViscousDamper
from harwing_jax.edges import cli
from harwing_jax.model import assemble, mode_shapes
from harwing_jax.services import api, batch, calibration, sweep, timedomain

from helpers import as_arrays, with_dampers, with_model, with_wing

PACKAGE = pathlib.Path(harwing_jax.__file__).parent


@pytest.fixture(scope="module")
def flexible():
    """Three aileron shapes, so that every damper station sees a different motion."""
    cfg = with_model(presets.hu_zhou_2007(), n_aileron=3, n_strips=6)
    cfg = with_dampers(cfg, [cfg.wing.semispan / 3, 0.8 * cfg.wing.semispan], [5.0, 8.0])
    return cfg, eqx.filter_jit(assemble)(as_arrays(cfg.parameters))


# ------------------------------------------------------------------ the plant's layout


def test_plant_slices_and_selectors(flexible):
    cfg, plant = flexible
    n = plant.n_dof
    assert (plant.q, plant.qdot, plant.lag) == (
        slice(0, n),
        slice(n, 2 * n),
        slice(2 * n, plant.n_states),
    )
    assert plant.lag.stop - plant.lag.start == 2 * cfg.model.n_strips
    x = jax.random.normal(jax.random.key(0), (plant.n_states,))
    A = mode_shapes(cfg.wing, cfg.model, jnp.asarray(cfg.dampers.positions))[0]
    tip = mode_shapes(cfg.wing, cfg.model, jnp.asarray([cfg.wing.semispan]))[0][0]
    q, qd = x[plant.q], x[plant.qdot]
    np.testing.assert_allclose(plant.damper_deflection() @ x, A[:, 2] @ q, rtol=1e-14)
    np.testing.assert_allclose(plant.damper_rate() @ x, A[:, 2] @ qd, rtol=1e-14)
    # The sensors (docs/conventions.md §7): tip plunge, tip pitch, the aileron at each damper.
    y = plant.measurement() @ x
    assert y.shape == (2 + plant.n_dampers,)
    np.testing.assert_allclose(y[:2], tip[:2] @ q, rtol=1e-14)
    np.testing.assert_allclose(y[2:], A[:, 2] @ q, rtol=1e-14)
    # Structural energy: (q^T K q + qd^T M qd) / 2, nothing from the lag states.
    W = plant.structural_energy_weight()
    e = q @ plant.structural_stiffness @ q + qd @ plant.structural_mass @ qd
    np.testing.assert_allclose(x @ W @ x, e, rtol=1e-12)
    assert np.all(np.asarray(W[plant.lag]) == 0)


# ------------------------------------------------------------------ devices and controllers


def test_interfaces_are_abstract():
    with pytest.raises(TypeError):
        AbstractHingeDevice()
    with pytest.raises(TypeError):
        AbstractController()


def test_closed_loop_composes_device_and_controller(flexible):
    cfg, plant = flexible
    U = jnp.asarray(11.0)
    As, B = plant.state_matrix(U), plant.inputs
    size = jnp.asarray([5.0, 8.0])
    viscous = ClosedLoop(plant, ViscousDamper(size=size), NoControl())
    expected = As - B @ (size[:, None] * plant.damper_rate())
    np.testing.assert_allclose(viscous.state_matrix(U), expected, rtol=1e-13, atol=1e-13)
    # A full-state gain behind an ideal actuator is u = -K X.
    K = jax.random.normal(jax.random.key(1), (plant.n_dampers, plant.n_states))

    class Actuator(NoDevice):
        feedthrough = True

        def moment(self, deflection, rate, state, command):
            return command

        def linear_gains(self, n_dampers):
            gains = super().linear_gains(n_dampers)
            return dataclasses.replace(gains, command_gain=jnp.ones((n_dampers,)))

    active = ClosedLoop(plant, Actuator(), StaticGain(gain=K))
    np.testing.assert_allclose(active.state_matrix(U), As - B @ K, rtol=1e-12, atol=1e-12)
    # The time domain of a linear loop is its state matrix.
    for loop in (viscous, active):
        y = loop.initial_state(jax.random.normal(jax.random.key(2), (plant.n_states,)))
        dx, ds, dxc = loop.vector_field(0.0, y, U)
        np.testing.assert_allclose(dx, loop.state_matrix(U) @ y[0], rtol=1e-11, atol=1e-11)
        assert ds.shape == (plant.n_dampers, 0) and dxc.shape == (0,)


def test_algebraic_loop_and_nonlinear_devices_are_refused(flexible):
    _, plant = flexible

    class ReadsMoment(NoControl):
        reads_moment = True

    class Feedthrough(NoDevice):
        feedthrough = True

    with pytest.raises(ValueError, match="algebraic loop"):
        ClosedLoop(plant, Feedthrough(), ReadsMoment())
    with pytest.raises(ValueError, match="^device: expected a AbstractHingeDevice"):
        ClosedLoop(plant, object(), NoControl())
    with pytest.raises(ValueError, match="^controller: expected a AbstractController"):
        ClosedLoop(plant, NoDevice(), "lqg")

    class Nonlinear(NoDevice):
        def linear_gains(self, n_dampers):
            return None

    loop = ClosedLoop(plant, Nonlinear(), NoControl())
    assert not loop.is_linear
    with pytest.raises(ValueError, match="nonlinear"):
        loop.state_matrix(jnp.asarray(10.0))


def test_schemes_are_objects_made_from_names_at_the_edge():
    assert scheme_named("passive") == scheme_named(scheme_named("passive"))
    assert set(cli.build_parser()._subparsers._group_actions[0].choices)  # parser builds
    from harwing_jax.control import SCHEME_NAMES

    for name in SCHEME_NAMES:  # every interface name is a scheme object with that name
        assert scheme_named(name).name == name
    with pytest.raises(ValueError, match="unknown scheme"):
        scheme_named(3)
    goland = presets.goland()
    with pytest.raises(ValueError, match=r"^model\.n_aileron = 0 is invalid"):
        api.flutter(goland, "passive")
    no_dampers = with_dampers(presets.hu_zhou_2007(), [], [])
    with pytest.raises(ValueError, match=r"^dampers\.positions is empty"):
        api.flutter(no_dampers, "passive")
    loop = build_loop(as_arrays(presets.hu_zhou_2007().parameters), scheme_named("passive"))
    assert isinstance(loop.device, ViscousDamper) and isinstance(loop.controller, NoControl)


# ------------------------------------------------------------------ leaves and settings


def test_settings_are_not_leaves_and_get_no_gradient():
    cfg = presets.hu_zhou_2007()
    leaves = jax.tree_util.tree_leaves(cfg)
    params_leaves = jax.tree_util.tree_leaves(cfg.parameters)
    assert len(leaves) == len(params_leaves)  # flutter and simulation add none
    assert all(isinstance(x, int) for x in (cfg.mr.n, cfg.model.n_strips, cfg.flutter.n_speeds))
    _, grad = api.flutter_speed_gradient(cfg)
    assert type(grad).__name__ == "Parameters"  # no flutter-search or simulation fields


def test_scheduled_and_fixed_design_speed_share_a_tree_structure():
    scheduled = config.load_config()
    fixed = config.load_config(sets=["control.design_speed=12.5"])
    assert scheduled.control.scheduled and not fixed.control.scheduled
    assert jax.tree_util.tree_structure(scheduled) == jax.tree_util.tree_structure(fixed)


def test_design_variables_are_a_pytree_of_their_own():
    d = presets.hu_zhou_2007().dampers
    names = [f.name for f in dataclasses.fields(d)]
    assert names == ["positions", "viscous_size", "lever_arm"]
    assert len(jax.tree_util.tree_leaves(d)) == 3


# ------------------------------------------------------------------ validation


def test_each_entry_point_validates_once(monkeypatch):
    calls = []
    original = validate_module._check_wing
    monkeypatch.setattr(validate_module, "_check_wing", lambda c: calls.append(c) or original(c))
    monkeypatch.setattr(validate_module, "_passed_values", {})
    assert cli.main(["flutter", "--json", "--set", "wing.mass=51.2"]) == 0
    assert len(calls) == 1
    cfg = presets.goland()
    api.flutter(cfg)
    api.flutter(cfg)
    api.flutter_speed_gradient(cfg)
    assert len(calls) == 2
    # Once per configuration, not per object: an equal one built anew is not checked again,
    # a different one is.
    api.flutter(presets.goland())
    assert len(calls) == 2
    api.flutter(with_wing(presets.goland(), mass=1.01 * float(cfg.wing.mass)))
    assert len(calls) == 3


@pytest.mark.parametrize(
    ("call", "key"),
    [
        (lambda: config.load_config(sets=[123]), "sets"),
        (lambda: config.load_config(sets=None), "sets"),
        (lambda: config.load_config(preset=3), "preset"),
        (lambda: config.load_config(file=3), "config"),
        (lambda: api.flutter(presets.hu_zhou_2007(), speed_min="1"), "flutter.speed_min"),
        (lambda: api.flutter(presets.hu_zhou_2007(), speed_max=[40.0]), "flutter.speed_max"),
        (lambda: api.flutter(presets.hu_zhou_2007(), control=None), "control"),
        (lambda: api.flutter("hu-zhou-2007"), "config"),
        (lambda: sweep.sweep(presets.hu_zhou_2007(), "fast"), "speeds"),
        (lambda: sweep.sweep(presets.hu_zhou_2007(), [1.0, 2.0], devices=1.5), "devices"),
        (lambda: calibration.calibrate(presets.hu_zhou_2007_literal(), "12.5"), "target_speed"),
        (lambda: calibration.calibrate(presets.hu_zhou_2007_literal(), 10**400), "target_speed"),
        (lambda: api.flutter(presets.hu_zhou_2007(), control=["passive"]), "control"),
        (lambda: api.flutter(presets.hu_zhou_2007(), control="clipped"), "control"),
        (lambda: sweep.sweep(presets.hu_zhou_2007(), [10**400, 1.0]), "speeds"),
        (lambda: sweep.sweep(presets.hu_zhou_2007(), [[1.0], [2.0, 3.0]]), "speeds"),
        (lambda: sweep.sweep(presets.hu_zhou_2007(), [[1.0, 2.0], [3.0, 4.0]]), "speeds"),
        (lambda: batch.vary(presets.hu_zhou_2007(), 3, [1.0, 1.1]), "name"),
        (lambda: batch.vary(presets.hu_zhou_2007(), "air.density", "a"), "values"),
        (lambda: timedomain.growth_rates(presets.hu_zhou_2007(), "a"), "speeds"),
        (lambda: config.to_toml(None), "config"),
        (
            lambda: validate_module.validate(with_model(presets.goland(), n_strips=10**400)),
            "model",
        ),
        (
            lambda: validate_module.validate(
                dataclasses.replace(
                    presets.goland(), wing=dataclasses.replace(presets.goland().wing, mass=10**400)
                )
            ),
            "wing.mass",
        ),
        (
            lambda: validate_module.validate(
                dataclasses.replace(
                    presets.goland(),
                    wing=dataclasses.replace(presets.goland().wing, mass={"a": 1}),
                )
            ),
            "wing.mass",
        ),
    ],
)
def test_python_api_raises_value_error_naming_the_key(call, key):
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value).startswith(key), str(info.value)
    assert "\n" not in str(info.value)


def test_numpy_integers_are_accepted_where_integers_are_expected():
    cfg = with_model(presets.hu_zhou_2007(), n_bending=np.int64(2), n_strips=np.int32(20))
    assert type(cfg.model.n_bending) is int and type(cfg.model.n_strips) is int
    assert validate_module.validate(cfg) is cfg


def test_validated_vectors_cannot_change_behind_the_validator():
    cfg = presets.hu_zhou_2007()
    with pytest.raises(ValueError, match="read-only"):
        cfg.dampers.positions[0] = 99.0


# ------------------------------------------------------------------ layers


def _imports(path: pathlib.Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            out.add(base)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_the_package_imports_have_no_cycle():
    """Imports inside functions count too: a deferred import is still a dependency."""
    import graphlib

    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = package.split(".")[: len(package.split(".")) - node.level + 1]
            target = ".".join(base + ([node.module] if node.module else []))
            if node.module:  # `from . import x` needs module x, not all of the package
                deps.add(target)
            deps.update(f"{target}.{a.name}" for a in node.names)
        graph[name] = {d for d in deps if d in modules and d != name}
    graphlib.TopologicalSorter(graph).prepare()  # CycleError names the cycle


ROOMS = {
    # foundations: what a parameter may hold, the parameter pytrees, presets, statuses
    "rules": 0,
    "budget": 0,
    "status": 0,
    "lazy": 0,
    "params": 0.1,
    "presets": 0.2,
    # the configuration as a user writes it (TOML, --set, validation)
    "config": 1,
    # numerics, in the order they build on each other
    "model": 1,
    "devices": 2,
    "control": 3,
    "analysis": 4,
    "simulate": 4,
    "programs": 5,
    "design": 6,
    # services, then the edges
    "services": 7,
    "edges": 8,
}
"""The rooms of the package and their rank: a module imports only rooms of lower rank, or
its own room."""


def _room(module: str) -> str:
    return module.split(".")[1]


def _package_imports():
    """(module, imported module, imported names) for every import inside the package,
    relative or absolute, deferred imports inside functions included."""
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                yield path, module, target, [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("harwing_"):
                yield path, module, node.module, [a.name for a in node.names]


def test_every_module_lives_in_a_room():
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).parts
        if parts == ("__init__.py",):
            continue
        assert path.relative_to(PACKAGE).with_suffix("").parts[0] in ROOMS, path


def test_no_room_imports_upward():
    """Foundations import nothing above them, numerics no configuration, service or edge,
    services no edge; the package's own ``__init__`` (the public names) is exempt."""
    for path, module, target, names in _package_imports():
        if module == "harwing_jax":
            continue
        # the package's own metadata (__version__) belongs to no room
        targets = (
            [target]
            if target != "harwing_jax"
            else [f"harwing_jax.{n}" for n in names if not n.startswith("__")]
        )
        for t in targets:
            if t.count(".") < 1:
                continue
            here, there = _room(module), _room(t)
            assert there == here or ROOMS[there] < ROOMS[here], (path, t)


def test_no_private_name_is_imported_across_modules():
    """``from .x import _y`` or ``x._y`` on an imported module: a private helper used
    elsewhere should be public where it is defined."""
    modules = {}
    for path, module, target, names in _package_imports():
        for name in names:
            # dunder names (__version__, __future__'s) are the language's, not helpers
            assert not name.startswith("_") or name.startswith("__"), (path, target, name)
        modules.setdefault(path, set()).update(names if target != "__future__" else [])
    for path, imported in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in imported
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                raise AssertionError((path, f"{node.value.id}.{node.attr}"))


@pytest.mark.parametrize("layer", ["model", "devices", "control", "analysis", "simulate"])
def test_numerics_do_not_import_the_configuration_layer(layer):
    for path in (PACKAGE / layer).glob("*.py"):
        for name in _imports(path):
            assert "config" not in name and "services" not in name, (path, name)
            assert "edges" not in name and "programs" not in name, (path, name)


@pytest.mark.parametrize(
    "path", sorted((PACKAGE / "edges" / "figures").glob("*.py")), ids=lambda p: p.name
)
def test_figures_import_no_jax(path):
    names = _imports(path)
    assert not any(n == "jax" or n.startswith("jax.") for n in names), path
    assert "matplotlib.pyplot" not in names, path


def test_no_module_is_longer_than_450_lines():
    for path in PACKAGE.rglob("*.py"):
        assert len(path.read_text().splitlines()) <= 450, path


def test_every_re_export_is_public_where_it_is_defined():
    """``from .mod import X as X`` in a package's ``__init__`` re-exports X: X must be in
    ``mod.__all__`` too, and every name of an ``__all__`` must exist."""
    import importlib

    root = PACKAGE
    for init in root.rglob("__init__.py"):
        package = ".".join(("harwing_jax", *init.parent.relative_to(root).parts))
        for node in ast.parse(init.read_text()).body:
            if not (isinstance(node, ast.ImportFrom) and node.level == 1 and node.module):
                continue
            module = importlib.import_module(f"{package}.{node.module}")
            if hasattr(module, "__path__"):  # a subpackage: its own re-exports are checked
                continue
            public = getattr(module, "__all__", None)
            assert public is not None, f"{module.__name__} has no __all__"
            for alias in node.names:
                assert alias.name in public, f"{package} re-exports {module.__name__}.{alias.name}"
    for path in root.rglob("*.py"):
        if path.name == "__main__.py":  # running it is the command itself
            continue
        name = ".".join(("harwing_jax", *path.relative_to(root).with_suffix("").parts))
        module = importlib.import_module(name.removesuffix(".__init__"))
        for item in getattr(module, "__all__", ()):
            assert hasattr(module, item), f"{module.__name__}.__all__ names missing {item}"


def test_the_figures_friction_schemes_are_the_nonlinear_schemes():
    from harwing_jax.control import NONLINEAR_NAMES
    from harwing_jax.edges.figures.time_histories import MR_SCHEMES

    assert MR_SCHEMES == NONLINEAR_NAMES
