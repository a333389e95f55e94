"""The scale rows of ``harwing benchmark``: members vmapped in one program against a loop
of calls, and a design grid split over 4 CPU devices against one.

A CPU process shows several JAX devices only when told before JAX starts, so the sharded
row runs this module as a script in a child process with ``JAX_NUM_CPU_DEVICES=4``
(``python -m harwing_jax.edges.benchmark.scale N``); it prints one JSON object. Every
pair is checked to agree before its times count.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.tree_util as jtu
import numpy as np

from ... import presets, programs
from ...services import batch
from ...services.prepare import resolve_scheme, resolve_search
from .timing import best_time, paired

__all__ = ["GRID_AXES", "members_row", "sharded_grid_row"]


def _designs(n: int, seed: int = 0):
    """(configuration, stacked parameters) of n random passive designs of the default wing
    with three aileron partitions: both positions over the span, both sizes in [0, 8]."""
    import dataclasses

    cfg = presets.hu_zhou_2007()
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_aileron=3))
    rng = np.random.default_rng(seed)
    base = programs.as_arrays(cfg.parameters)
    stacked = jtu.tree_map(lambda x: np.repeat(np.asarray(x)[None], n, axis=0), base)
    stacked = eqx.tree_at(
        lambda p: (p.dampers.positions, p.dampers.viscous_size),
        stacked,
        (rng.uniform(0.0, 4.0, (n, 2)), rng.uniform(0.0, 8.0, (n, 2))),
    )
    return cfg, stacked


def members_row(n: int = 256, repeats: int = 3) -> dict:
    """Least seconds of ``repeats`` for n random designs' flutter speed and full gradient:
    one vmapped program, one ``lax.map`` program, and a Python loop over the jitted single
    function."""
    cfg, stacked = _designs(n)
    scheme, search = resolve_scheme(cfg, "passive"), resolve_search(cfg)

    def one(p):
        return programs.analyse(p, scheme, search, True)

    vmapped = jax.jit(jax.vmap(one))
    mapped = jax.jit(lambda s: jax.lax.map(one, s))
    single = jax.jit(one)
    members = [jtu.tree_map(lambda x, i=i: x[i], stacked) for i in range(n)]

    def loop():
        out = [single(m) for m in members]
        return jax.block_until_ready(out)

    a = np.asarray(jax.device_get(vmapped(stacked))[0].flutter_speed)
    b = np.asarray([np.asarray(r[0].flutter_speed) for r in loop()])
    if not np.array_equal(np.isnan(a), np.isnan(b)) or not np.allclose(
        a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-12
    ):
        raise FloatingPointError("benchmark: vmapped members disagree with the loop")
    # The check above compiled the vmapped program and the single one.
    # The batch services map on the CPU (services/batch.py): that program is the row's.
    jax.block_until_ready(mapped(stacked))
    times = paired(loop, lambda: jax.block_until_ready(mapped(stacked)), repeats)
    return {
        "members": n,
        "vmap_s": best_time(
            lambda: jax.block_until_ready(vmapped(stacked)), repeats, warm_up=False
        ),
        "lax_map_s": min(times.ours),
        "loop_s": min(times.baseline),
        "paired": times.summary(),
    }


GRID_AXES = {"dampers.positions[0]": (0.2, 3.8), "dampers.viscous_size[1]": (0.5, 8.0)}
"""The sharded row's design grid: both axes over these ranges, sqrt(N) values each."""


def _grid_times(n: int, repeats: int) -> dict:
    side = int(round(n**0.5))
    axes = {k: np.linspace(lo, hi, side) for k, (lo, hi) in GRID_AXES.items()}
    cfg = presets.hu_zhou_2007()
    out, speeds, calls = {}, {}, {}
    for devices in (1, 4):
        rep = batch.grid(cfg, axes, "passive", devices=devices)  # compiles; checked below
        calls[devices] = lambda d=devices: batch.grid(cfg, axes, "passive", devices=d)
        speeds[devices] = np.array([np.nan if v is None else v for v in rep.flutter_speed_m_s])
    times = paired(calls[1], calls[4], repeats)
    out["devices_1_s"], out["devices_4_s"] = min(times.baseline), min(times.ours)
    out["paired"] = times.summary()
    a, b = speeds[1], speeds[4]
    same = np.array_equal(np.isnan(a), np.isnan(b)) and np.allclose(
        a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-12, atol=0.0
    )
    if not same:
        raise FloatingPointError("benchmark: the sharded grid disagrees with one device")
    out["members"] = side * side
    out["max_difference_m_s"] = float(np.nanmax(np.abs(a - b)))
    return out


def sharded_grid_row(n: int = 1024, repeats: int = 2, timeout: float = 1200) -> dict:
    """The design grid of about n members on 4 CPU devices against one, in a child
    process that shows 4 devices."""
    env = dict(os.environ, JAX_NUM_CPU_DEVICES="4")
    cmd = [sys.executable, "-m", "harwing_jax.edges.benchmark.scale", str(n), str(repeats)]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if run.returncode != 0:
        raise RuntimeError(f"benchmark: the sharded grid failed: {run.stderr[-2000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    print(json.dumps(_grid_times(int(sys.argv[1]), int(sys.argv[2]))))
