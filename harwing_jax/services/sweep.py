"""The sweep service: tracked eigenvalues of a configuration over a grid of speeds (Fig. 3),
on one device or sharded over several."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..analysis import Sweep, eigenvalues_over
from ..model import compact_lag
from ..params import Config
from .api import system
from .prepare import check_devices, check_speeds, raise_for, resolve_scheme, state_count
from .resources import check_memory, sweep_chunk

__all__ = ["sweep"]

_tracked_sweep = eqx.filter_jit(programs.tracked_sweep)
_complete_sweep = eqx.filter_jit(programs.complete_sweep)
_eigenvalues_sharded = eqx.filter_jit(eigenvalues_over)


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
    if devices == 1:
        chunk = sweep_chunk(n_states)
        result, status = _tracked_sweep(parameters, scheme, jnp.asarray(speeds), chunk)
    else:
        eigs = _sharded_eigenvalues(system(cfg, scheme), speeds, devices)
        result, status = _complete_sweep(parameters, scheme, jnp.asarray(speeds), eigs)
    raise_for(status, "in the sweep (singular or overflowing state matrix)")
    return result


def _sharded_eigenvalues(loop, speeds: np.ndarray, devices: int) -> jax.Array:
    """Untracked eigenvalues at ``speeds``, the grid sharded over ``devices`` (padded to a
    multiple of them). The loop is assembled unsharded: only the eigen-solves are spread
    over devices (the replicated assembly inside a sharded program deadlocked on
    multi-device CPU)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    n = speeds.shape[0]
    grid = jnp.concatenate([jnp.asarray(speeds), jnp.full(((-n) % devices,), speeds[-1])])
    mesh = Mesh(jax.devices()[:devices], ("speed",))
    grid = jax.device_put(grid, NamedSharding(mesh, PartitionSpec("speed")))
    return jnp.asarray(jax.device_get(_eigenvalues_sharded(loop, grid))[:n])
