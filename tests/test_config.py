"""Configuration loading, validation and TOML round trip (docs/conventions.md §9)."""

import dataclasses
import math

import jax
import numpy as np
import pytest

from harwing_jax import params, presets
from harwing_jax.config import (
    flat_float_keys,
    get_value,
    load_config,
    require_x64,
    to_toml,
    validate,
)

jax.config.update("jax_enable_x64", True)  # importing harwing_jax must not need it


def assert_same_config(a: params.Config, b: params.Config) -> None:
    """Equal tree structure (static fields and name included) and bit-equal leaves."""
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    assert len(leaves_a) == len(leaves_b)
    for x, y in zip(leaves_a, leaves_b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape
        assert np.array_equal(x, y, equal_nan=True)


def write(tmp_path, text: str, name: str = "run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ presets and loading


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_every_preset_validates(name):
    cfg = presets.preset(name)
    assert validate(cfg) is cfg
    loaded = load_config(name)
    assert_same_config(loaded, cfg)
    assert loaded.name == name


def test_default_preset_is_hu_zhou():
    assert load_config().name == "hu-zhou-2007"


def test_unknown_preset_lists_allowed_names():
    with pytest.raises(ValueError, match=r"^preset: unknown name 'hu-zhou'.*goland"):
        load_config("hu-zhou")


def test_file_with_base_preset_and_partial_override(tmp_path):
    path = write(
        tmp_path,
        'preset = "goland"\n\n[wing]\nmass = 40\n\n[model]\nn_strips = 12\n[air]\ndensity = 0.9\n',
    )
    cfg = load_config(file=path)  # the file's preset replaces the default argument
    base = presets.goland()
    assert cfg.name == "goland"
    assert cfg.wing.mass == 40.0 and isinstance(cfg.wing.mass, float)
    assert cfg.model.n_strips == 12
    assert cfg.air.density == 0.9
    # Everything else is the base preset's.
    assert_same_config(
        dataclasses.replace(
            cfg,
            wing=dataclasses.replace(cfg.wing, mass=base.wing.mass),
            model=dataclasses.replace(cfg.model, n_strips=base.model.n_strips),
            air=base.air,
        ),
        base,
    )


def test_file_without_preset_uses_argument(tmp_path):
    path = write(tmp_path, "[simulation]\nduration = 2.5\n")
    cfg = load_config("typical-section", file=path)
    assert cfg.name == "typical-section"
    assert cfg.simulation.duration == 2.5
    assert cfg.model.typical_section is True


def test_set_strings_lists_ints_and_floats():
    cfg = load_config(
        sets=[
            "dampers.positions=[1.0, 4.0]",
            "dampers.viscous_size = [2, 3.5]",
            "model.n_strips=10",
            "control.design_speed=12.0",
            "wing.mass=50",
            "mr.A = 1e2",
        ]
    )
    assert cfg.dampers.positions.dtype == np.float64
    np.testing.assert_array_equal(cfg.dampers.positions, [1.0, 4.0])
    np.testing.assert_array_equal(cfg.dampers.viscous_size, [2.0, 3.5])
    assert cfg.dampers.viscous_size.dtype == np.float64
    assert cfg.model.n_strips == 10 and type(cfg.model.n_strips) is int
    assert cfg.control.design_speed == 12.0
    assert cfg.wing.mass == 50.0 and type(cfg.wing.mass) is float
    assert cfg.mr.A == 100.0


def test_sets_apply_in_order_after_file(tmp_path):
    path = write(tmp_path, "[wing]\nmass = 40.0\n")
    cfg = load_config(file=path, sets=["wing.mass=41.0", "wing.mass=42.0"])
    assert cfg.wing.mass == 42.0


def test_scalar_viscous_size_broadcasts():
    cfg = load_config(sets=["dampers.positions=[0.5, 1.0, 2.0]", "dampers.viscous_size=7"])
    np.testing.assert_array_equal(cfg.dampers.viscous_size, [7.0, 7.0, 7.0])
    # The order of the two overrides does not matter.
    cfg2 = load_config(sets=["dampers.viscous_size=7", "dampers.positions=[0.5, 1.0, 2.0]"])
    np.testing.assert_array_equal(cfg2.dampers.viscous_size, [7.0, 7.0, 7.0])


def test_positions_change_keeps_equal_base_viscous_size():
    # hu-zhou-2007 has viscous_size [5, 5]: all equal, so it broadcasts.
    cfg = load_config(sets=["dampers.positions=[1.0, 2.0, 3.0]"])
    np.testing.assert_array_equal(cfg.dampers.viscous_size, [presets.EQ26_VISCOUS_SIZE] * 3)
    assert cfg.dampers.n_dampers == 3


def test_positions_change_without_viscous_size_from_no_dampers_errors():
    with pytest.raises(ValueError, match=r"^dampers\.viscous_size: must be given"):
        load_config("goland", sets=["dampers.positions=[1.0]"])
    cfg = load_config("goland", sets=["dampers.positions=[1.0]", "dampers.viscous_size=2.0"])
    np.testing.assert_array_equal(cfg.dampers.viscous_size, [2.0])


def test_no_dampers_allowed():
    cfg = load_config(sets=["dampers.positions=[]", "dampers.viscous_size=[]"])
    assert cfg.dampers.n_dampers == 0


def test_typical_section_switch():
    cfg = load_config(
        "goland",
        sets=[
            "model.typical_section=true",
            "model.n_bending=1",
            "model.n_torsion=1",
            "model.n_strips=1",
        ],
    )
    assert cfg.model.typical_section is True
    with pytest.raises(ValueError, match=r"^model\.n_strips = 30 is invalid: must be 1"):
        load_config(
            "goland", sets=["model.typical_section=true", "model.n_bending=1", "model.n_torsion=1"]
        )


# ------------------------------------------------------------------ TOML round trip


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_to_toml_round_trip(tmp_path, name):
    cfg = presets.preset(name)
    text = to_toml(cfg)
    assert text.startswith(f'preset = "{name}"\n')
    assert "design_speed" not in text  # absent (scheduled) is omitted
    assert_same_config(load_config(file=write(tmp_path, text)), cfg)


def test_to_toml_round_trip_awkward_values(tmp_path):
    cfg = load_config(
        sets=[
            "wing.mass=51.100000000000001",
            "wing.hinge_stiffness=1e-300",
            "wing.bending_stiffness=1.2345678901234567e9",
            "control.design_speed=12.5",
            "dampers.positions=[0.1, 0.30000000000000004, 4.0]",
            "dampers.viscous_size=[0, 1, 2]",
            "model.n_gauss=128",
            "flutter.n_speeds=33",
        ]
    )
    text = to_toml(cfg)
    assert "design_speed = 12.5" in text
    again = load_config(file=write(tmp_path, text))
    assert_same_config(again, cfg)
    assert to_toml(again) == text


def test_to_toml_of_hand_built_config_uses_default_base(tmp_path):
    cfg = dataclasses.replace(presets.goland(), name="custom")
    text = to_toml(cfg)
    assert 'preset = "hu-zhou-2007"' in text
    again = load_config(file=write(tmp_path, text))
    assert_same_config(again, dataclasses.replace(cfg, name="hu-zhou-2007"))


# ------------------------------------------------------------------ bad inputs

BAD_SETS = [
    ("wing.mass=-1.0", "wing.mass = -1.0 is invalid: must be > 0 (kg/m)"),
    ("wing.mass=0", "wing.mass = 0.0 is invalid: must be > 0"),
    ("wing.bending_stiffness=0", "wing.bending_stiffness = 0.0 is invalid: must be > 0"),
    ("wing.torsion_stiffness=0.0", "wing.torsion_stiffness = 0.0 is invalid"),
    ("wing.aileron_stiffness=0", "wing.aileron_stiffness = 0.0 is invalid: must be > 0 when"),
    ("wing.inertia_aileron=0", "wing.inertia_aileron = 0.0 is invalid: must be > 0 when"),
    ("wing.inertia_pitch=-3", "wing.inertia_pitch = -3.0 is invalid: must be > 0"),
    ("wing.semichord=0", "wing.semichord = 0.0 is invalid: must be > 0 (m)"),
    ("wing.semispan=-4", "wing.semispan = -4.0 is invalid: must be > 0 (m)"),
    ("air.density=0", "air.density = 0.0 is invalid: must be > 0 (kg/m^3)"),
    ("wing.elastic_axis=1.0", "wing.elastic_axis = 1.0 is invalid: must satisfy -1 < value < 1"),
    ("wing.hinge=-1.5", "wing.hinge = -1.5 is invalid: must satisfy -1 < value < 1"),
    ("wing.hinge_stiffness=-1", "wing.hinge_stiffness = -1.0 is invalid: must be >= 0"),
    ("wing.damping_bending=1.0", "wing.damping_bending = 1.0 is invalid: must satisfy 0 <="),
    ("wing.damping_torsion=-0.1", "wing.damping_torsion = -0.1 is invalid"),
    ("wing.static_moment_pitch=20", "wing.static_moment_pitch"),
    ("wing.mass=nan", "wing.mass = nan is invalid: must be a finite number"),
    ("wing.semispan=inf", "wing.semispan = inf is invalid: must be a finite number"),
    ("wing.static_moment_pitch=-inf", "wing.static_moment_pitch = -inf is invalid: must be a fin"),
    ("mr.gamma=nan", "mr.gamma = nan is invalid: must be a finite number"),
    ("wing.mass='heavy'", "wing.mass: expected a number (kg/m), got the string 'heavy'"),
    ('air.density="1.2"', "air.density: expected a number"),
    ("wing.mass=true", "wing.mass: expected a number (kg/m), got the boolean true"),
    ("wing.mass=[1.0]", "wing.mass: expected a number"),
    ("wing.mass=heavy", "wing.mass: cannot read 'heavy' as a TOML value"),
    ("wing.mass=", "wing.mass: cannot read '' as a TOML value"),
    (
        "dampers.positions=[1.0, 5.0]",
        "dampers.positions[1] = 5.0 is invalid: must lie in [0, 4.0] m (the semispan)",
    ),
    ("dampers.positions=[-0.1, 4.0]", "dampers.positions[0] = -0.1 is invalid: must lie in"),
    ("dampers.positions=[1.0, nan]", "dampers.positions[1] = nan is invalid: must be a finite"),
    ("dampers.positions=2.0", "dampers.positions: expected a list of numbers"),
    ("dampers.positions=[1.0, 'a']", "dampers.positions: expected a list of numbers"),
    (
        "dampers.viscous_size=[1.0, 2.0, 3.0]",
        "dampers.viscous_size is invalid: has 3 values but dampers.positions has 2",
    ),
    (
        "dampers.viscous_size=[1.0, -2.0]",
        "dampers.viscous_size[1] = -2.0 is invalid: must be >= 0",
    ),
    ("dampers.viscous_size=-1", "dampers.viscous_size[0] = -1.0 is invalid: must be >= 0"),
    ("dampers.lever_arm=0", "dampers.lever_arm = 0.0 is invalid: must be > 0 (m)"),
    ("dampers.v_max=-4", "dampers.v_max = -4.0 is invalid: must be > 0 (V)"),
    ("model.n_bending=2.5", "model.n_bending: expected an integer, got 2.5"),
    ("model.n_bending=2.0", "model.n_bending: expected an integer"),
    ("model.n_bending=0", "model.n_bending = 0 is invalid: must be an integer in [1, 16]"),
    ("model.n_bending=17", "model.n_bending = 17 is invalid: must be an integer in [1, 16]"),
    ("model.n_torsion=-1", "model.n_torsion = -1 is invalid: must be an integer in [1, 16]"),
    ("model.n_aileron=true", "model.n_aileron: expected an integer, got the boolean true"),
    ("model.n_aileron=-1", "model.n_aileron = -1 is invalid: must be an integer in [0, 16]"),
    ("model.n_strips=0", "model.n_strips = 0 is invalid: must be an integer in [1, 400]"),
    ("model.n_strips=401", "model.n_strips = 401 is invalid"),
    ("model.n_gauss=4", "model.n_gauss = 4 is invalid: must be an integer in [8, 512]"),
    ("model.typical_section=1", "model.typical_section: expected true or false, got 1"),
    ("model.typical_section=true", "model.n_bending = 2 is invalid: must be 1 for a typical"),
    ("mr.A=0", "mr.A = 0.0 is invalid: must be > 0"),
    ("mr.eta=-80", "mr.eta = -80.0 is invalid: must be > 0 (1/s)"),
    ("mr.c0a=-1", "mr.c0a = -1.0 is invalid: must be >= 0"),
    ("mr.alpha_b=-1", "mr.alpha_b = -1.0 is invalid: must be >= 0"),
    ("mr.n=0.5", "mr.n: expected an integer, got 0.5"),
    ("mr.n=0", "mr.n = 0 is invalid: must be an integer in [1, 10]"),
    ("control.design_speed=0", "control.design_speed = 0.0 is invalid: must be > 0 (m/s)"),
    ("control.input_weight=0", "control.input_weight = 0.0 is invalid: must be > 0"),
    ("control.measurement_noise=-1e-6", "control.measurement_noise = -1e-06 is invalid"),
    ("simulation.duration=0", "simulation.duration = 0.0 is invalid: must be > 0 (s)"),
    (
        "simulation.rtol=1",
        "simulation.rtol = 1.0 is invalid: must satisfy 1e-13 <= value <= 0.001",
    ),
    ("simulation.atol=0", "simulation.atol = 0.0 is invalid: must satisfy 0 < value <= 0.001"),
    (
        "simulation.initial_aileron_deg=90",
        "simulation.initial_aileron_deg = 90.0 is invalid: must satisfy -90 < value < 90",
    ),
    ("flutter.speed_min=0", "flutter.speed_min = 0.0 is invalid: must be > 0 (m/s)"),
    (
        "flutter.speed_max=0.5",
        "flutter.speed_max = 0.5 is invalid: must be > flutter.speed_min = 0.5 (m/s)",
    ),
    ("flutter.n_speeds=2", "flutter.n_speeds = 2 is invalid: must be an integer in [3, 1000]"),
    ("flutter.n_speeds=1e3", "flutter.n_speeds: expected an integer, got 1000.0"),
    ("wing.semispn=3", "wing.semispn: unknown key; did you mean wing.semispan?"),
    ("wing.density=1.0", "wing.density: unknown key; did you mean air.density?"),
    ("dampers.position=[1.0]", "dampers.position: unknown key; did you mean dampers.positions?"),
    ("wingg.mass=3", "wingg.mass: unknown section 'wingg'; did you mean wing?"),
    ("wing.zzzzzz=3", "wing.zzzzzz: unknown key; keys of [wing]: semichord"),
    ("wing=3", "wing: expected SECTION.KEY=VALUE"),
    ("wing.mass", "wing.mass: expected SECTION.KEY=VALUE"),
    ("preset=goland", "preset: cannot be set with --set"),
    ("wing.mass=1\nwing.x = 2", "wing.mass: cannot read"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_SETS, ids=[t for t, _ in BAD_SETS])
def test_bad_set_raises_naming_the_key(text, expected):
    key = expected.split(":")[0].split(" ")[0].split("[")[0]
    with pytest.raises(ValueError) as info:
        load_config(sets=[text])
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(key)
    assert expected in message


def test_goland_without_aileron_allows_zero_aileron_properties():
    # n_aileron = 0: the aileron inertia and stiffness may be zero but not negative.
    validate(presets.goland())
    with pytest.raises(
        ValueError, match=r"^wing\.inertia_aileron = -1\.0 is invalid: must be >= 0"
    ):
        load_config("goland", sets=["wing.inertia_aileron=-1"])


def test_goland_mass_matrix_two_by_two():
    with pytest.raises(ValueError, match=r"^wing\.static_moment_pitch = .*not positive definite"):
        load_config("goland", sets=["wing.static_moment_pitch=18"])  # 18^2 > 35.71 * 8.64


def test_aileron_mass_matrix_three_by_three():
    # The plunge-pitch block stays positive definite; the aileron terms break the 3x3 matrix.
    load_config(sets=["wing.static_moment_aileron=3.0"])  # smallest eigenvalue still > 0
    with pytest.raises(ValueError, match=r"^wing\.static_moment_pitch, .*not positive definite"):
        load_config(sets=["wing.static_moment_aileron=4.0"])


BAD_FILES = [
    ("[wing]\nmass = -2\n", "wing.mass = -2.0 is invalid"),
    ("[wing]\nsemispn = 3\n", "wing.semispn: unknown key; did you mean wing.semispan?"),
    ("[wings]\nmass = 3\n", "wings: unknown section 'wings'; did you mean wing?"),
    ("wing = 3\n", "wing: expected a table [wing], got 3"),
    ("mass = 3\n", "mass: unknown section 'mass'"),
    ("preset = 3\n", "preset: expected a preset name in quotes, got 3"),
    ('preset = "nope"\n', "preset: unknown name 'nope'; allowed: goland"),
    ("[model]\nn_bending = 2.5\n", "model.n_bending: expected an integer, got 2.5"),
    (
        "[dampers]\npositions = [1.0, 2.0]\nviscous_size = [1.0]\n",
        "dampers.viscous_size is invalid: has 1 values",
    ),
]


@pytest.mark.parametrize(("text", "expected"), BAD_FILES, ids=[e for _, e in BAD_FILES])
def test_bad_file_content_raises_naming_the_key(tmp_path, text, expected):
    with pytest.raises(ValueError) as info:
        load_config(file=write(tmp_path, text))
    assert str(info.value).startswith(expected.split(":")[0].split(" ")[0])
    assert expected in str(info.value)


def test_malformed_toml_file(tmp_path):
    path = write(tmp_path, "[wing\nmass = 3\n", "broken.toml")
    with pytest.raises(ValueError, match=r"^config: .*broken\.toml is not valid TOML: ") as info:
        load_config(file=str(path))
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    path = str(tmp_path / "absent.toml")
    with pytest.raises(ValueError) as info:
        load_config(file=path)
    assert str(info.value) == f"config: cannot read {path}: No such file or directory"


def test_directory_is_not_readable(tmp_path):
    with pytest.raises(ValueError, match=r"^config: cannot read "):
        load_config(file=tmp_path)


# ------------------------------------------------------------------ validate on built configs


def test_validate_rejects_non_python_ints_and_bad_shapes():
    cfg = presets.preset("hu-zhou-2007")
    with pytest.raises(ValueError, match=r"^model\.n_strips = 2\.5 is invalid"):
        validate(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_strips=2.5)))
    with pytest.raises(ValueError, match=r"^model\.n_bending = True is invalid"):
        validate(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_bending=True)))
    bad_pos = dataclasses.replace(cfg.dampers, positions=np.ones((2, 1)))
    with pytest.raises(ValueError, match=r"^dampers\.positions is invalid: must be a 1-D list"):
        validate(dataclasses.replace(cfg, dampers=bad_pos))
    with pytest.raises(ValueError, match=r"^wing\.mass is invalid: must be a single number"):
        validate(dataclasses.replace(cfg, wing=dataclasses.replace(cfg.wing, mass=np.ones(2))))
    with pytest.raises(ValueError, match=r"^wing\.mass = True is invalid: must be a real number"):
        validate(dataclasses.replace(cfg, wing=dataclasses.replace(cfg.wing, mass=True)))


def test_validate_accepts_jax_scalars_and_refuses_tracers():
    cfg = presets.preset("hu-zhou-2007")
    as_jax = jax.tree_util.tree_map(jax.numpy.asarray, cfg)
    assert validate(as_jax) is as_jax
    bad = dataclasses.replace(
        cfg, wing=dataclasses.replace(cfg.wing, mass=jax.numpy.asarray(-1.0))
    )
    with pytest.raises(ValueError, match=r"^wing\.mass = -1\.0 is invalid"):
        validate(bad)  # concrete JAX values are checked like any other

    def f(c):
        validate(c)
        return c.wing.mass * 2.0

    # Validation is host-side: under a transformation there is no value to check.
    refused = r"^config: validate checks concrete configurations on the host"
    with pytest.raises(TypeError, match=refused):
        jax.grad(f)(cfg)
    with pytest.raises(TypeError, match=refused):
        jax.jit(f)(as_jax)
    assert float(jax.grad(lambda c: c.wing.mass * 2.0)(validate(cfg)).wing.mass) == 2.0


def test_require_x64_refuses_float32():
    require_x64()
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(RuntimeError, match="needs float64"):
            validate(presets.preset("goland"))
    finally:
        jax.config.update("jax_enable_x64", True)


# ------------------------------------------------------------------ flat keys


def test_flat_float_keys_and_get_value():
    cfg = presets.preset("hu-zhou-2007")
    keys = flat_float_keys(cfg)
    assert keys[0] == "wing.semichord"
    assert len(keys) == len(set(keys)) == 16 + 1 + 2 + 2 + 2
    assert keys[16:] == [
        "air.density",
        "dampers.positions[0]",
        "dampers.positions[1]",
        "dampers.viscous_size[0]",
        "dampers.viscous_size[1]",
        "dampers.lever_arm",
        "dampers.v_max",
    ]
    assert keys == flat_float_keys(cfg)  # deterministic
    # The keys cover exactly the float leaves of the three sections, where the interface's
    # dampers.v_max is the MR damper's v_max (a property of its drive, not of the design).
    n_leaves = sum(
        np.size(x) for s in (cfg.wing, cfg.air, cfg.dampers) for x in jax.tree_util.tree_leaves(s)
    )
    assert len(keys) == n_leaves + 1
    assert get_value(cfg, "dampers.v_max") is cfg.mr.v_max
    assert get_value(cfg, "wing.mass") == cfg.wing.mass
    assert get_value(cfg, "dampers.positions[1]") == 4.0
    assert math.isclose(get_value(cfg, "dampers.positions[0]"), 4.0 / 3.0)
    np.testing.assert_array_equal(
        get_value(cfg, "dampers.viscous_size"), [presets.EQ26_VISCOUS_SIZE] * 2
    )
    assert get_value(cfg, "model.n_strips") == 20
    assert flat_float_keys(presets.goland())[-2:] == ["dampers.lever_arm", "dampers.v_max"]


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("wing.mas", "wing.mas: unknown key; did you mean wing.mass?"),
        ("dampers.positions[2]", "dampers.positions[2]: index out of range"),
        ("wing.mass[0]", "wing.mass[0]: index out of range"),
        ("mass", "mass: expected SECTION.KEY"),
    ],
)
def test_get_value_errors(key, expected):
    with pytest.raises(ValueError) as info:
        get_value(presets.preset("hu-zhou-2007"), key)
    assert str(info.value).startswith(expected)
