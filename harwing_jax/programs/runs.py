"""Time-domain runs of a closed loop as pure programs: the initial condition, one run, and
the growth rates of runs over a grid of speeds (docs/conventions.md §8).

The loop is built on the modal lag realization (the same motion as the paper's strip lag
states, from 4 n_dof instead of 2 (n_dof + n_strips) states), and the controller's design is
fixed at the run's speed before the integration, so that no Riccati equation is solved
inside the right-hand side.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..control import AbstractScheme, ClosedLoop, build_loop
from ..model import Plant, assemble
from ..params import Parameters
from ..simulate import (
    History,
    Integrator,
    at_rest,
    decaying,
    growth_rate,
    growth_window,
    held,
    replace_controller,
    run,
    run_energy,
)

__all__ = [
    "RunOptions",
    "closed_loop_run",
    "design_growth_rates",
    "growth_rates",
    "initial_state",
    "initial_states",
    "run_loop",
    "structural_energy",
    "uncontrolled_plant",
]


class RunOptions(eqx.Module):
    """How a run is integrated; every field is a setting (a new value compiles anew)."""

    duration: float = eqx.field(static=True)
    """s."""
    sample_rate: float = eqx.field(static=True)
    """Hz: the controller's sample-and-hold rate, and the saved grid."""
    integrator: Integrator = Integrator()
    """Solver, step-size controller (a PID controller at its rtol/atol), adjoint, and
    ``max_steps``: solver steps per sample period."""

    @property
    def rtol(self) -> float:
        return self.integrator.rtol

    @property
    def atol(self) -> float:
        return self.integrator.atol


def uncontrolled_plant(parameters: Parameters) -> Plant:
    """The plant the time domain integrates (modal lag states), before any device."""
    return assemble(parameters, "modal")


def initial_state(
    plant: Plant,
    reference_speed: Float[Array, ""],
    size: Float[Array, ""],
    by: str = "aileron",
) -> Float[Array, " n_states"]:
    """The critical eigenvector of ``plant`` (uncontrolled) at ``reference_speed`` (m/s),
    real part with the phase that makes the tip aileron deflection real and positive,
    scaled to ``size``: the tip aileron deflection in rad (``by="aileron"``) or the
    structural energy in J (``by="energy"``, a static choice). Plant state only; devices
    and controller start at rest.

    The critical eigenvector is the oscillatory one with the largest real part. Not finite
    where that mode does not move the tip aileron (nothing to phase it by): the caller
    checks."""
    lam, vectors = jnp.linalg.eig(plant.state_matrix(reference_speed))
    oscillatory = jnp.abs(lam.imag) > 1e-9 * jnp.abs(lam)
    v = vectors[:, jnp.argmax(jnp.where(oscillatory, lam.real, -jnp.inf))]
    unit = jnp.real(v / (plant.tip_aileron @ v[plant.q]))  # 1 rad of tip aileron
    if by == "aileron":
        return unit * size
    if by == "energy":
        energy = 0.5 * unit @ plant.structural_energy_weight() @ unit
        return unit * jnp.sqrt(size / energy)
    raise ValueError(f"by = {by!r} is invalid: must be 'aileron' or 'energy'")


def initial_states(
    plant: Plant, speeds: Float[Array, " n"], size: Float[Array, " n"], by: str = "aileron"
) -> Float[Array, "n n_states"]:
    """:func:`initial_state` at each of ``speeds`` with its ``size``, one eigen-solve after
    another (LAPACK inside: see harwing_jax.services.batch on jaxlib's CPU pool)."""
    return jax.lax.map(lambda a: initial_state(plant, a[0], a[1], by), (speeds, size))


def structural_energy(plant: Plant, x: Float[Array, "*b n_states"]) -> Float[Array, "*b"]:
    """X^T W X / 2 of plant states, J: the energy a run starts with."""
    return 0.5 * jnp.einsum("...i,ij,...j->...", x, plant.structural_energy_weight(), x)


def _settings(options: RunOptions) -> dict:
    return dict(
        duration=options.duration,
        sample_rate=options.sample_rate,
        integrator=options.integrator,
    )


def run_loop(
    loop: ClosedLoop, speed: Float[Array, ""], x0: Float[Array, " n"], options: RunOptions
) -> History:
    """One run of ``loop`` at ``speed`` (m/s) from plant state ``x0``, its controller's
    design fixed at that speed first."""
    return run(replace_controller(loop, speed), speed, x0, **_settings(options))


def closed_loop_run(
    parameters: Parameters,
    scheme: AbstractScheme,
    speed: Float[Array, ""],
    x0: Float[Array, " n"],
    options: RunOptions,
) -> tuple[History, Float[Array, ""]]:
    """One run of ``parameters`` closed by ``scheme`` and its energy growth rate (1/s; +inf
    where it diverged, NaN where the solver failed: ``History.status`` says which)."""
    history = run_loop(build_loop(parameters, scheme, "modal"), speed, x0, options)
    return history, growth_rate(history)


def growth_rates(
    parameters: Parameters,
    scheme: AbstractScheme,
    speeds: Float[Array, " n"],
    x0: Float[Array, "n m"],
    options: RunOptions,
) -> tuple[
    Float[Array, " n"],
    Bool[Array, " n"],
    Int[Array, " n"],
    Float[Array, "n 2"],
    Bool[Array, " n"],
    Bool[Array, " n"],
]:
    """Energy growth rates (1/s) of runs at each speed from their own initial states
    (row i of ``x0`` at ``speeds[i]``), side by side; their verdicts
    (:func:`harwing_jax.simulate.decaying`), statuses, growth windows (s), whether each
    has come to rest (:func:`harwing_jax.simulate.at_rest`) and whether it decayed to a
    static offset above its initial energy (:func:`harwing_jax.simulate.held`). Only the
    energies of the runs are kept (:func:`harwing_jax.simulate.run_energy`)."""
    loop = build_loop(parameters, scheme, "modal")
    # The designs one speed at a time (LAPACK inside: see harwing_jax.services.batch on
    # jaxlib's CPU pool), then the runs side by side: their right-hand sides are matrix-
    # vector products only.
    loops = jax.lax.map(lambda u: replace_controller(loop, u), speeds)

    def one(loop_u, u, x0_u):
        trace = run_energy(loop_u, u, x0_u, **_settings(options))
        window = jnp.stack(growth_window(trace))
        return (
            growth_rate(trace),
            decaying(trace),
            trace.status,
            window,
            at_rest(trace.energy),
            held(trace),
        )

    return jax.vmap(one)(loops, speeds, x0)


def design_growth_rates(
    parameters: Parameters,
    scheme: AbstractScheme,
    positions: Float[Array, "n n_dampers"],
    lever_arms: Float[Array, " n"],
    speeds: Float[Array, " n"],
    x0: Float[Array, "n m"],
    options: RunOptions,
):
    """:func:`growth_rates` with a design of its own for every member: run i has its
    dampers at ``positions[i]`` (m) on the lever arm ``lever_arms[i]`` (m), at
    ``speeds[i]`` from ``x0[i]``; the rest of ``parameters`` is shared. One compiled call
    for many layouts at many speeds (the semi-active design search)."""

    def one(p, r, u, x):
        design = eqx.tree_at(
            lambda q: (q.dampers.positions, q.dampers.lever_arm), parameters, (p, r)
        )
        out = growth_rates(design, scheme, u[None], x[None], options)
        return jax.tree.map(lambda a: a[0], out)

    return jax.vmap(one)(positions, lever_arms, speeds, x0)
