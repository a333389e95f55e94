"""The sweep service: tracked eigenvalues of a configuration over a grid of speeds (Fig. 3),
on one device or sharded over several."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..analysis import Sweep, eigenvalues_over
from ..control import AbstractScheme
from ..control.schemes import Active
from ..model import compact_lag
from ..params import Config
from .api import system
from .prepare import check_devices, check_speeds, host_only, raise_for, resolve_scheme, state_count
from .resources import check_memory, sweep_chunk

__all__ = ["mode_names", "sweep", "zero_speed_refusal"]

_tracked_sweep = eqx.filter_jit(programs.tracked_sweep)
_complete_sweep = eqx.filter_jit(programs.complete_sweep)
_eigenvalues_sharded = eqx.filter_jit(eigenvalues_over)


_plant = eqx.filter_jit(programs.uncontrolled_plant)


@host_only
def mode_names(cfg: Config) -> list[tuple[float, str]]:
    """The structural modes of ``cfg`` in vacuo, in order of frequency: (Hz, name), each
    named by the family that holds most of its kinetic energy and numbered within it
    ("bending 1", "torsion 1", "aileron 1", ...); for the legends of a sweep's figures."""
    import scipy.linalg

    from ..model.structure import family_index

    plant = jax.device_get(_plant(programs.as_arrays(cfg.parameters)))
    M = np.asarray(plant.structural_mass, float)
    K = np.asarray(plant.structural_stiffness, float)
    lam, phi = scipy.linalg.eigh(K, M)
    family = family_index(cfg.model)
    words = ("bending", "torsion", "aileron")
    counts = [0, 0, 0]
    out = []
    for k in np.argsort(lam):
        share = [float(np.sum((phi[:, k] * (M @ phi[:, k]))[family == f])) for f in range(3)]
        f = int(np.argmax(share))
        counts[f] += 1
        out.append((float(np.sqrt(max(lam[k], 0.0)) / (2 * np.pi)), f"{words[f]} {counts[f]}"))
    return out


def zero_speed_refusal(cfg: Config, scheme: AbstractScheme) -> str | None:
    """Why ``scheme`` cannot be analysed at 0 m/s for ``cfg``, or None if it can.

    An active (LQG) design scheduled on the airspeed (``control.design_speed`` unset) is
    designed at U = 0 there, where the aerodynamic lag states have their poles -U p_k/b at 0
    and no input moves them: neither Riccati equation has a stabilising solution, the
    design fails and the closed loop is NaN. A design at a fixed ``control.design_speed``
    works at rest, as do the uncontrolled and passive schemes."""
    if isinstance(scheme, Active) and np.isnan(float(cfg.control.design_speed)):
        return (
            "its LQG design is scheduled on the airspeed (control.design_speed unset) and has "
            "no stabilising solution at 0 m/s, where the aerodynamic lag poles sit at 0; "
            "start above 0 or set control.design_speed"
        )
    return None


@host_only
def sweep(cfg: Config, speeds, control="none", *, devices: int = 1) -> Sweep:
    """Tracked eigenvalues of ``cfg`` closed by ``control`` at each speed (m/s).

    The eigen-solves run in chunks, so memory grows with the number of speeds only through
    the eigenvalues kept. With ``devices`` > 1 the speed grid is sharded across that many
    JAX devices (padded to a multiple of them), each solving its share.
    """
    scheme = resolve_scheme(cfg, control)
    speeds = check_speeds(speeds, positive_because=zero_speed_refusal(cfg, scheme))
    devices = check_devices(devices)
    n = speeds.shape[0]
    n_states = state_count(cfg, scheme, compact_lag(cfg.model))
    check_memory(
        state_count(cfg, scheme),
        probes=n,
        what=f"a sweep of {n} speeds",
        eigenvalues_only=True,
        count="speeds",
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
