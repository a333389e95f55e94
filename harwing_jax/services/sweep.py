"""The sweep service: tracked eigenvalues of a configuration over a grid of speeds (Fig. 3),
on one device or sharded over several."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..analysis import Sweep, eigenvalues_over, track_modes
from ..model import compact_lag
from ..params import Config
from ..status import Status
from .prepare import (
    check_devices,
    check_speeds,
    raise_for,
    resolve_scheme,
    state_count,
)
from .resources import check_memory, sweep_chunk

__all__ = ["sweep"]

_tracked_sweep = eqx.filter_jit(programs.tracked_sweep)
_flutter_loop = eqx.filter_jit(programs.flutter_loop)
_eigenvalues_sharded = eqx.filter_jit(eigenvalues_over)
_track = jax.jit(track_modes)
_silent_poles = eqx.filter_jit(programs.silent_poles)


def sweep(cfg: Config, speeds, control="none", *, devices: int = 1) -> Sweep:
    """Tracked eigenvalues of ``cfg`` closed by ``control`` at each speed (m/s).

    The eigen-solves run in chunks, so memory grows with the number of speeds only through
    the eigenvalues kept. With ``devices`` > 1 the speed grid is sharded across that many
    JAX devices (padded to a multiple of them), each solving its share.
    """
    scheme = resolve_scheme(cfg, control)
    speeds = check_speeds(speeds)
    devices = check_devices(devices)
    n = speeds.shape[0]
    n_states = state_count(cfg, scheme, compact_lag(cfg.model))
    check_memory(
        state_count(cfg, scheme), probes=n, what=f"a sweep of {n} speeds", eigenvalues_only=True
    )
    parameters = programs.as_arrays(cfg.parameters)
    grid = jnp.asarray(speeds)
    if devices == 1:
        result, status = _tracked_sweep(parameters, scheme, grid, sweep_chunk(n_states))
    else:
        result, status = _sharded(parameters, scheme, speeds, devices)
    raise_for(status, "in the sweep (singular or overflowing state matrix)")
    return result


def _sharded(parameters, scheme, speeds: np.ndarray, devices: int):
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    n = speeds.shape[0]
    # The system is assembled unsharded: only the eigen-solves are spread over devices (the
    # replicated assembly inside a sharded program deadlocked on multi-device CPU).
    loop = _flutter_loop(parameters, scheme)
    grid = jnp.concatenate([jnp.asarray(speeds), jnp.full(((-n) % devices,), speeds[-1])])
    mesh = Mesh(jax.devices()[:devices], ("speed",))
    grid = jax.device_put(grid, NamedSharding(mesh, PartitionSpec("speed")))
    eigs = jax.device_get(_eigenvalues_sharded(loop, grid))[:n]
    status = Status.FOUND if np.all(np.isfinite(eigs)) else Status.NON_FINITE
    tracked = _track(jnp.asarray(eigs))
    silent = _silent_poles(parameters, scheme, jnp.asarray(speeds))
    every = jnp.concatenate([tracked, silent], axis=1)
    return Sweep(speeds=jnp.asarray(speeds), eigenvalues=every), status
