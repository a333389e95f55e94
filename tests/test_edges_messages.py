"""Messages at the edges of the input space: what a user may give that the physics never
sees (a FIFO as --config, a speed of 1e-300 m/s, N = 1e6 probes, a 500 kB preset name, a
byte-order mark, None as a parameter). Each is refused with exit code 2 and one line that
names what the user set, before any JAX computation, or accepted where that is friendlier.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import threading

import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.config import load_config, validate
from harwing_jax.config.validation import SPEED_HIGHEST, SPEED_LOWEST
from harwing_jax.edges.cli.ranges import sweep_speeds, vary_values
from harwing_jax.rules import quoted, shorten
from harwing_jax.services import api
from harwing_jax.services.resources import grid_size
from harwing_jax.services.sweep import sweep

from helpers import assert_invalid, harwing, with_wing


def first_line(*argv: str) -> tuple[int, str]:
    """Exit code and first stderr line of ``harwing ARGV --json``; an invalid input must print
    exactly one line and nothing on stdout."""
    run = harwing(*argv, "--json")
    if run.code == 2:
        assert_invalid(run)
    return run.code, (run.err_lines or [""])[0]


# ----------------------------------------------------------------- 1. --config not a file


def test_fifo_config_is_refused_before_it_is_opened(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)

    def unblock():  # should the read ever block, give it EOF so the test fails, not hangs
        try:
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass  # nobody is reading: nothing blocked

    watchdog = threading.Timer(10.0, unblock)
    watchdog.start()
    try:
        code, line = first_line("flutter", "--config", str(fifo))
    finally:
        watchdog.cancel()
    assert code == 2
    assert line == (
        f"harwing flutter: config (--config): cannot read {fifo}: it is a named pipe (FIFO), "
        "not a regular file; give the path of a TOML file"
    )


def test_directory_config_is_refused(tmp_path):
    code, line = first_line("flutter", "--config", str(tmp_path))
    assert code == 2
    assert line.startswith(
        f"harwing flutter: config (--config): cannot read {tmp_path}: it is a directory,"
    )


def test_device_config_is_refused():
    code, line = first_line("flutter", "--config", "/dev/zero")
    assert code == 2
    assert line.startswith(
        "harwing flutter: config (--config): cannot read /dev/zero: it is a character"
    )


# ----------------------------------------------------------------- 2. infinite ranges


def test_tiny_speed_min_names_the_key():
    code, line = first_line("flutter", "--set", "flutter.speed_min=1e-300")
    assert code == 2  # was 3: non-finite eigenvalues in [1e-300, 40.0] m/s
    assert line == (
        "harwing flutter: flutter.speed_min = 1e-300 is invalid: must satisfy 1e-06 <= value "
        "<= 1000000.0 (m/s)"
    )


def test_huge_speed_max_names_the_key():
    code, line = first_line("flutter", "--set", "flutter.speed_max=1e300")
    assert code == 2
    assert line.startswith("harwing flutter: flutter.speed_max = 1e+300 is invalid: must satisfy")


def test_speed_range_through_the_api_names_the_key():
    with pytest.raises(ValueError, match=r"^flutter\.speed_min = 1e-300 is invalid: must"):
        api.flutter(presets.hu_zhou_2007(), speed_min=1e-300)
    with pytest.raises(ValueError, match=r"^flutter\.speed_max = 1e\+300 is invalid: must"):
        api.flutter(presets.hu_zhou_2007(), speed_max=1e300)


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_every_preset_searches_inside_the_speed_bounds(name):
    cfg = validate(presets.preset(name))
    assert SPEED_LOWEST <= cfg.flutter.speed_min < cfg.flutter.speed_max <= SPEED_HIGHEST


def test_grid_size_is_bounded_and_never_infinite():
    assert grid_size(20, SPEED_LOWEST, SPEED_HIGHEST) == 97  # 12 decades, 8 probes each
    assert grid_size(20, 0.5, 40.0) == 20
    assert grid_size(3, 1e-300, 1e300) == 4801  # the ratio would overflow; its log does not
    for lo, hi in ((0.0, 1.0), (1.0, float("inf")), (2.0, 1.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match=r"^flutter\.speed_min, flutter\.speed_max = "):
            grid_size(20, lo, hi)


def test_infinite_memory_limit_names_the_variable(monkeypatch):
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "inf")
    code, line = first_line("flutter")
    assert code == 2  # was 3: cannot convert float infinity to integer
    assert line.startswith("harwing flutter: HARWING_MEMORY_LIMIT_GB = 'inf' is invalid: must")
    assert "finite" in line and "> 0" in line


# ----------------------------------------------------------------- 3. --speeds


def test_sweep_active_from_rest_is_refused_before_the_sweep():
    code, line = first_line("sweep", "--control", "active", "--speeds", "0", "30", "20")
    assert code == 2  # was 3: non-finite eigenvalues in the sweep
    assert line == (
        "harwing sweep: --speeds: MIN = 0 is invalid for --control active: its LQG design is "
        "scheduled on the airspeed (control.design_speed unset) and has no stabilising "
        "solution at 0 m/s, where the aerodynamic lag poles sit at 0; start above 0 or set "
        "control.design_speed"
    )


def test_sweep_active_from_rest_through_the_api():
    with pytest.raises(ValueError, match=r"^speeds: 0 m/s is invalid here: its LQG design"):
        sweep(presets.hu_zhou_2007(), np.array([0.0, 10.0]), "active")


def test_sweep_from_rest_stays_allowed_where_it_works():
    cfg = presets.hu_zhou_2007()
    for control, sets in (("none", []), ("passive", []), ("active", ["control.design_speed=12"])):
        args = argparse.Namespace(speeds=["0", "30", "20"], control=control)
        assert sweep_speeds(args, load_config(sets=sets) if sets else cfg) == (0.0, 30.0, 20)


def test_sweep_of_tiny_speeds_names_speeds_before_the_work():
    code, line = first_line("sweep", "--speeds", "1e-300", "1e-299", "5")
    # was: the whole sweep ran, then exit 2 about flutter.speed_max, a key never set
    assert code == 2
    assert line == (
        "harwing sweep: --speeds: MAX = 1e-299 is invalid: must satisfy 1e-06 < MAX <= 1e+06 "
        "m/s (the flutter search that follows the sweep runs from max(MIN, 1e-06) to MAX)"
    )


def test_sweep_of_huge_speeds_names_speeds():
    code, line = first_line("sweep", "--speeds", "0", "1e300", "5")
    assert code == 2
    assert line.startswith("harwing sweep: --speeds: MAX = 1e+300 is invalid: must satisfy")
    with pytest.raises(ValueError, match=r"^speeds: every speed must be <= 1e\+06 m/s"):
        sweep(presets.hu_zhou_2007(), np.array([0.0, 1e300]))


def test_sweep_n_not_in_digits():
    code, line = first_line("sweep", "--speeds", "5", "20", "2.5")
    assert code == 2
    assert line == (
        "harwing sweep: --speeds: N = '2.5' is invalid: must be an integer in [2, 100000], "
        "written in digits"
    )


# ----------------------------------------------------------------- 4. --vary N


def test_vary_n_in_exponent_form_says_integer_and_its_maximum():
    code, line = first_line("flutter", "--vary", "wing.mass", "40", "60", "1e6")
    assert code == 2  # was: "--vary: N must be an integer >= 1", though 1e6 >= 1
    assert line == (
        "harwing flutter: --vary: N = '1e6' is invalid: must be an integer in [1, 100000], "
        "written in digits"
    )


def test_vary_n_above_the_maximum():
    code, line = first_line("flutter", "--vary", "wing.mass", "40", "60", "1000000")
    assert code == 2
    assert line == (
        "harwing flutter: --vary: N = 1000000 is invalid: must be an integer in [1, 100000]"
    )


def test_vary_one_value_cannot_span_a_range():
    code, line = first_line("flutter", "--vary", "wing.mass", "40", "60", "1")
    assert code == 2  # was: exit 0, one value (40), STOP ignored
    assert line == (
        "harwing flutter: --vary: N = 1 cannot span START..STOP (40.0..60.0); give N >= 2, "
        "or START = STOP for a single value"
    )


def test_vary_one_value_at_one_point():
    key, values = vary_values(["wing.mass", "40", "40", "1"])
    assert key == "wing.mass"
    assert values.tolist() == [40.0]


# ----------------------------------------------------------------- 5. long values echoed


def test_truncation_helpers():
    assert shorten("abc") == "abc"
    assert shorten("x" * 1000) == "x" * 57 + "..."
    assert quoted("abc") == "'abc'"
    assert quoted("x" * 1000) == repr("x" * 57 + "...") + " (1000 characters)"


def test_huge_preset_name_is_not_echoed_in_full():
    code, line = first_line("flutter", "--preset", "x" * 500_000)
    assert code == 2
    assert len(line) < 300
    assert line.startswith(
        "harwing flutter: preset: unknown name 'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx"
        "xxxxxxxxx...' (500000 characters); allowed: goland,"
    )


def test_huge_value_and_key_are_not_echoed_in_full():
    code, line = first_line("flutter", "--set", 'wing.mass="' + "y" * 500_000 + '"')
    assert code == 2
    assert len(line) < 200
    assert line.startswith("harwing flutter: wing.mass: expected a number (kg/m), got the string")
    assert line.endswith("...' (500000 characters)")
    code, line = first_line("flutter", "--set", "wing." + "z" * 500_000 + "=1")
    assert code == 2
    assert line.startswith("harwing flutter: wing.zzzz") and "...: unknown key;" in line
    assert len(line) < 400
    code, line = first_line("flutter", "--set", "q" * 500_000)
    assert code == 2
    assert (
        line == f"harwing flutter: {'q' * 57}...: expected SECTION.KEY=VALUE, e.g. wing.mass=51.1"
    )


# ----------------------------------------------------------------- 6. encodings


def test_config_with_a_byte_order_mark_loads(tmp_path):
    file = tmp_path / "bom.toml"
    file.write_bytes(b"\xef\xbb\xbf" + b'preset = "goland"\n[wing]\nmass = 40.0\n')
    cfg = load_config(file=file)
    assert cfg.name == "goland"
    assert cfg.wing.mass == 40.0
    # on the command line it parses too: the first error is the value's, not "Invalid statement"
    file.write_bytes(b"\xef\xbb\xbf[wing]\nmass = -1.0\n")
    code, line = first_line("flutter", "--config", str(file))
    assert code == 2
    assert line == "harwing flutter: wing.mass = -1.0 is invalid: must be > 0 (kg/m)"


def test_config_not_in_utf8_names_the_file(tmp_path):
    file = tmp_path / "latin1.toml"
    file.write_bytes("# réglages\n[wing]\nmass = 40.0\n".encode("latin-1"))
    code, line = first_line("flutter", "--config", str(file))
    assert code == 2
    assert line == (
        f"harwing flutter: config (--config): {file} is not valid TOML: it is not UTF-8 text "
        "(byte 0xe9 at offset 3); save it as UTF-8"
    )


# ----------------------------------------------------------------- 7. None as a value


def test_none_parameter_is_reported_as_none():
    cfg = with_wing(presets.hu_zhou_2007(), mass=None)
    with pytest.raises(ValueError) as info:
        validate(cfg)
    assert str(info.value) == "wing.mass = None is invalid: must be a number > 0 (kg/m)"
    with pytest.raises(ValueError, match=r"^wing\.mass = None is invalid: must be a number > 0"):
        api.flutter(cfg)


def test_none_in_other_rules():
    base = presets.hu_zhou_2007()
    cases = [
        (with_wing(base, elastic_axis=None), "wing.elastic_axis = None is invalid: must be a"),
        (with_wing(base, damping_bending=None), "wing.damping_bending = None is invalid: must"),
    ]
    for cfg, start in cases:
        with pytest.raises(ValueError) as info:
            validate(cfg)
        assert str(info.value).startswith(start), str(info.value)
        assert "nan" not in str(info.value)
    d = dataclasses.replace(base.dampers, viscous_size=None)
    with pytest.raises(
        ValueError, match=r"^dampers\.viscous_size = None is invalid: must be a list"
    ):
        validate(dataclasses.replace(base, dampers=d))
