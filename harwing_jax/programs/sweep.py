"""Tracked eigenvalue sweeps of a closed loop over airspeed as pure programs (Fig. 3).

The eigen-solves run the modal lag realization (see :mod:`harwing_jax.model.aeroelastic`);
the lag poles it leaves out are known exactly and appended, so a sweep shows every
eigenvalue of the paper's As(U).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float, Int

from ..analysis import Sweep, eigenvalues_over, track_modes
from ..control import AbstractScheme, ClosedLoop
from ..model import compact_lag, plant_states
from ..model.aerodynamics import JONES_POLES
from ..params import Parameters
from ..status import Status
from .flutter import flutter_loop

__all__ = [
    "complete_sweep",
    "eigenvalues_chunked",
    "silent_pole_count",
    "silent_poles",
    "tracked_sweep",
]


def eigenvalues_chunked(
    loop: ClosedLoop, speeds: Float[Array, " n"], chunk: int
) -> Complex[Array, "n m"]:
    """Untracked eigenvalues at each speed, ``chunk`` eigen-solves at a time, so that memory
    grows with the number of speeds only through the eigenvalues kept."""
    return jax.lax.map(lambda U: eigenvalues_over(loop, U[None])[0], speeds, batch_size=chunk)


def silent_pole_count(parameters: Parameters, scheme: AbstractScheme) -> int:
    """How many copies of each Jones pole the modal realization leaves out: Na - n_dof per
    plant, once more for each copy of the plant a controller carries (an LQG estimator)."""
    model = parameters.model
    if compact_lag(model) != "modal":
        return 0
    strips = plant_states(model, "strips") + scheme.extra_states(parameters, "strips")
    modal = plant_states(model, "modal") + scheme.extra_states(parameters, "modal")
    return (strips - modal) // len(JONES_POLES)


def silent_poles(
    parameters: Parameters, scheme: AbstractScheme, speeds: Float[Array, " n"]
) -> Complex[Array, "n k"]:
    """The eigenvalues -U p_k / b that no load or motion excites, exactly, at each speed."""
    extra = silent_pole_count(parameters, scheme)
    poles = jnp.repeat(jnp.asarray(JONES_POLES) / parameters.wing.semichord, extra)
    return (-speeds[:, None] * poles[None, :]).astype(complex)


def complete_sweep(
    parameters: Parameters,
    scheme: AbstractScheme,
    speeds: Float[Array, " n"],
    eigenvalues: Complex[Array, "n m"],
) -> tuple[Sweep, Int[Array, ""]]:
    """The untracked ``eigenvalues`` of the flutter loop at ``speeds`` as a sweep: tracked,
    the silent lag poles appended, and a status (NON_FINITE if any eigenvalue is not
    finite, else FOUND)."""
    finite = jnp.all(jnp.isfinite(eigenvalues))
    status = jnp.where(finite, Status.FOUND, Status.NON_FINITE)
    tracked = track_modes(eigenvalues)
    every = jnp.concatenate([tracked, silent_poles(parameters, scheme, speeds)], axis=1)
    return Sweep(speeds=speeds, eigenvalues=every), status


def tracked_sweep(
    parameters: Parameters, scheme: AbstractScheme, speeds: Float[Array, " n"], chunk: int
) -> tuple[Sweep, Int[Array, ""]]:
    """Every eigenvalue of ``parameters`` closed by ``scheme`` at each speed (m/s), column j
    one branch, and a status (:func:`complete_sweep`)."""
    eigs = eigenvalues_chunked(flutter_loop(parameters, scheme), speeds, chunk)
    return complete_sweep(parameters, scheme, speeds, eigs)
