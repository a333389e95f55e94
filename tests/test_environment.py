"""The environment the ``harwing`` command reads is checked before JAX starts: a bad value is
refused with exit code 2 and one stderr line that names the variable, its value and what
is allowed, never a traceback (JAX reads JAX_NUM_CPU_DEVICES at its import) or a crash
(100000 CPU devices took gigabytes before the command began).

Each case is a ``harwing flutter --json`` child process, with the variables of this module
removed from its environment but the one under test."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

from harwing_jax.edges.cli.common import MAX_CPU_DEVICES
from harwing_jax.services import sharding

TIMEOUT_S = 60

VARIABLES = (
    "JAX_NUM_CPU_DEVICES",
    "XLA_FLAGS",
    "HARWING_NO_CACHE",
    "HARWING_MEMORY_LIMIT_GB",
    *sharding.ENVIRONMENT,
)


def _harwing_command() -> list[str]:
    """The console script users run, else the module (an uninstalled checkout)."""
    script = pathlib.Path(sys.executable).with_name("harwing")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "harwing_jax.edges.cli"]


def _run(*argv: str, **variables: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    env.update(variables)
    return subprocess.run(
        [*_harwing_command(), *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        stdin=subprocess.DEVNULL,
    )


DEVICES = f"[1, {MAX_CPU_DEVICES}]"
COUNT_FLAG = "--xla_force_host_platform_device_count"

REFUSED = [
    ("JAX_NUM_CPU_DEVICES", "abc", DEVICES),
    ("JAX_NUM_CPU_DEVICES", "0", DEVICES),
    ("JAX_NUM_CPU_DEVICES", "-1", DEVICES),
    ("JAX_NUM_CPU_DEVICES", "100000", DEVICES),
    ("JAX_NUM_CPU_DEVICES", "", DEVICES),
    ("JAX_NUM_CPU_DEVICES", "2.0", DEVICES),
    ("XLA_FLAGS", f"{COUNT_FLAG}=0", DEVICES),
    ("XLA_FLAGS", f"--xla_cpu_enable_fast_math=false {COUNT_FLAG}=abc", DEVICES),
    ("HARWING_PROCESS_ID", "-1", "[0, P - 1]"),
    ("HARWING_PROCESS_ID", "abc", "[0, P - 1]"),
    ("HARWING_NUM_PROCESSES", "0", "[1, "),
    ("HARWING_COORDINATOR", "nohost", "host:port"),
    ("HARWING_MEMORY_LIMIT_GB", "abc", "> 0"),
    ("HARWING_MEMORY_LIMIT_GB", "-2", "> 0"),
    ("HARWING_NO_CACHE", "yes", "1 (no compilation cache) or 0"),
]


@pytest.mark.parametrize(("variable", "value", "allowed"), REFUSED)
def test_bad_environment_is_refused_in_one_line(variable, value, allowed):
    proc = _run("flutter", "--json", **{variable: value})
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr[-3000:]
    shown = value.split("=")[-1] if variable == "XLA_FLAGS" else value
    for needle in (variable, repr(shown), allowed):
        assert needle in lines[0], lines[0]


def test_process_id_beyond_the_process_count_names_both_variables():
    variables = {
        "HARWING_COORDINATOR": "localhost:12355",
        "HARWING_NUM_PROCESSES": "2",
        "HARWING_PROCESS_ID": "2",
    }
    proc = _run("flutter", "--json", **variables)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert proc.stderr.strip().splitlines() == [
        "harwing flutter: HARWING_PROCESS_ID = '2' is invalid: must be an integer in [0, 1] "
        "(HARWING_NUM_PROCESSES = 2)"
    ]


def test_largest_device_count_and_cache_switch_are_accepted():
    proc = _run(
        "flutter",
        "--preset",
        "typical-section",
        "--json",
        JAX_NUM_CPU_DEVICES=str(MAX_CPU_DEVICES),
        HARWING_NO_CACHE="1",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert '"found": true' in proc.stdout


def test_library_names_the_variable_that_set_a_value(monkeypatch):
    """:func:`sharding.initialize` says which of its arguments or variables is wrong."""
    for name in sharding.ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HARWING_PROCESS_ID", "-1")
    with pytest.raises(ValueError, match=r"^HARWING_PROCESS_ID = '-1' is invalid"):
        sharding.initialize()
    with pytest.raises(ValueError, match=r"^process_id = -1 is invalid: .* \[0, 1\]"):
        sharding.initialize("localhost:12355", 2, -1)
