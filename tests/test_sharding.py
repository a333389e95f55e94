"""Batches split over devices and processes (:mod:`harwing_jax.services.sharding`).

The sharded runs need several JAX devices, which a CPU process shows only when told before
JAX starts, so they run in child processes with
``XLA_FLAGS=--xla_force_host_platform_device_count=4`` (on the two cores
of the CI machine), each under a timeout: a deadlock of the CPU thread pool fails the test
instead of hanging the suite. The two-process test starts two ``harwing`` processes joined
by ``jax.distributed`` on localhost.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.services import batch, sharding

TIMEOUT_S = 420

SHARDED = textwrap.dedent(
    """
    import dataclasses, json, time
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from harwing_jax import presets
    from harwing_jax.services import batch
    from harwing_jax.services.design import optimize

    assert len(jax.devices()) == 4, jax.devices()
    cfg = presets.hu_zhou_2007()
    out = {}
    # A design grid of 15 members (not a multiple of the 4 devices: padding is cut off).
    axes = {"dampers.positions[0]": np.linspace(0.4, 3.6, 5),
            "dampers.viscous_size[1]": [0.5, 2.0, 6.0]}
    for devices in (1, 4):
        t = time.perf_counter()
        rep = batch.grid(cfg, axes, "passive", devices=devices)
        out[f"grid_{devices}"] = {"speed": rep.flutter_speed_m_s,
                                  "reason": rep.reason,
                                  "wall_s": time.perf_counter() - t}
    # Multi-start optimisation (exact gradients of the flutter speed inside): 3 starts
    # split over 2 devices against one device.
    three = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_aileron=3))
    for devices in (1, 2):
        rep = optimize(three, variables="viscous_size", starts=3, steps=2, method="adam",
                       edges=False, devices=devices)
        out[f"optimize_{devices}"] = {k: np.asarray(v, float).tolist()
                                      for k, v in rep.history.arrays().items()}
        out[f"optimize_{devices}"]["best"] = rep.optimized.flutter_speed_m_s
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def sharded():
    # The recipe; JAX_NUM_CPU_DEVICES=4 does the same (the benchmark uses that).
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env.pop("JAX_NUM_CPU_DEVICES", None)
    run = subprocess.run(
        [sys.executable, "-c", SHARDED],
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def _close(a, b, rtol=1e-12):
    a = np.array([np.nan if x is None else x for x in a], float)
    b = np.array([np.nan if x is None else x for x in b], float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    assert np.all(np.abs(a[ok] - b[ok]) <= rtol * np.abs(b[ok])), np.max(np.abs(a - b))


def test_sharded_design_grid_equals_one_device(sharded):
    one, four = sharded["grid_1"], sharded["grid_4"]
    assert len(one["speed"]) == 15
    assert one["reason"] == four["reason"]
    # One device maps over all the members, four over their shares: the same numbers.
    _close(four["speed"], one["speed"])


def test_sharded_grid_is_the_members_one_by_one(sharded):
    """The grid's order is C order of its axes, the first varying slowest: member
    1 * 3 + 1 = 4 is (positions[0] = 1.2 m, viscous_size[1] = 2.0)."""
    cfg = presets.hu_zhou_2007()
    member = batch.with_value(
        batch.with_value(cfg, "dampers.positions[0]", 1.2), "dampers.viscous_size[1]", 2.0
    )
    from harwing_jax.services.api import flutter

    alone = flutter(member, "passive").flutter_speed_m_s
    assert abs(sharded["grid_4"]["speed"][4] - alone) <= 1e-10 * alone


def test_sharded_multi_start_optimisation_equals_one_device(sharded):
    one, two = sharded["optimize_1"], sharded["optimize_2"]
    assert one.keys() == two.keys()
    for key in one:
        a, b = np.asarray(one[key], float), np.asarray(two[key], float)
        same_nan = np.array_equal(np.isnan(a), np.isnan(b))
        assert same_nan, key
        ok = ~np.isnan(a)
        assert np.allclose(a[ok], b[ok], rtol=1e-12, atol=1e-14), key


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_give_the_single_process_answer(tmp_path):
    port = _free_port()
    cmd = [
        sys.executable,
        "-m",
        "harwing_jax.edges.cli",
        "flutter",
        "--vary",
        "air.density",
        "1.0",
        "1.4",
        "5",
        "--json",
        "--coordinator",
        f"localhost:{port}",
        "--num-processes",
        "2",
    ]
    env = dict(os.environ)
    env.pop("JAX_NUM_CPU_DEVICES", None)
    procs = [
        subprocess.Popen(
            [*cmd, "--process-id", str(i)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in (0, 1)
    ]
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=TIMEOUT_S))
    finally:
        for p in procs:
            p.kill()
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    lead, other = outs
    assert other[0] == ""  # only process 0 prints
    result = json.loads(lead[0])  # exactly one JSON object: nothing else on stdout
    assert "process 0 of 2" in lead[1]
    alone = batch.vary(presets.hu_zhou_2007(), "air.density", np.linspace(1.0, 1.4, 5))
    _close(result["flutter_speed_m_s"], alone.flutter_speed_m_s)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"coordinator": "localhost:1234"}, "together"),
        ({"coordinator": "nohost", "num_processes": 2, "process_id": 0}, "coordinator"),
        ({"coordinator": "h:99999", "num_processes": 2, "process_id": 0}, "coordinator"),
        ({"coordinator": "h:1234", "num_processes": 0, "process_id": 0}, "num_processes"),
        ({"coordinator": "h:1234", "num_processes": 2, "process_id": 2}, "process_id"),
        ({"coordinator": "h:1234", "num_processes": "two", "process_id": 0}, "num_processes"),
    ],
)
def test_distributed_setup_refusals(kwargs, needle, monkeypatch):
    for name in sharding.ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match=needle):
        sharding.initialize(**kwargs)


def test_no_distributed_setup_is_a_single_process(monkeypatch):
    for name in sharding.ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    assert sharding.initialize() is None


def test_grid_refusals():
    cfg = presets.hu_zhou_2007()
    with pytest.raises(ValueError, match="semispan"):
        batch.grid(cfg, {"dampers.positions[0]": [1.0, 9.0]})
    with pytest.raises(ValueError, match="air.density"):
        batch.grid(cfg, {"air.density": [1.0, -1.0]})
    with pytest.raises(ValueError, match="axes"):
        batch.grid(cfg, {})
    with pytest.raises(ValueError, match="devices"):
        batch.grid(cfg, {"air.density": [1.0]}, devices=64)


def test_cli_devices_refusals():
    from helpers import assert_invalid, harwing

    assert_invalid(harwing("flutter", "--devices", "2", "--json"), "--devices", "one device")
    run = harwing("flutter", "--vary", "air.density", "1", "1.4", "3", "--devices", "64")
    assert_invalid(run, "--devices", "JAX_NUM_CPU_DEVICES")
    run = harwing("flutter", "--vary", "air.density", "1", "1.4", "3", "--coordinator", "x:1")
    assert_invalid(run, "together")
    run = harwing(
        "flutter",
        "--vary",
        "air.density",
        "1",
        "1.4",
        "3",
        "--vary",
        "air.density",
        "1",
        "2",
        "2",
    )
    assert_invalid(run, "given twice")


def test_grid_cli_json_arrays_and_figure(tmp_path):
    from helpers import assert_png, harwing_ok

    out = tmp_path / "grid"
    r = harwing_ok(
        "flutter",
        "--vary",
        "air.density",
        "1.0",
        "1.4",
        "3",
        "--vary",
        "dampers.viscous_size[1]",
        "1",
        "2",
        "2",
        "--control",
        "passive",
        "--out",
        str(out),
        "--json",
    )
    assert r["keys"] == ["air.density", "dampers.viscous_size[1]"]
    assert r["shape"] == [3, 2] and len(r["flutter_speed_m_s"]) == 6
    assert r["figures"] == ["grid.png"]
    assert_png(out / "grid.png")
    arrays = np.load(out / "arrays.npz")
    assert arrays["flutter_speed_m_s"].shape == (3, 2)
    np.testing.assert_allclose(arrays["flutter_speed_m_s"].reshape(-1), r["flutter_speed_m_s"])
    np.testing.assert_allclose(arrays["values_0"], [1.0, 1.2, 1.4])
