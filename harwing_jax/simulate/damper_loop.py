"""One MR damper driven through a sinusoidal stroke: its steady hysteresis loop
(``harwing damper-loop``, docs/conventions.md §9).

The stroke is x = M sin(2 pi f t) at a constant command voltage v, from z = 0 and the filter
state at u = v; after ``cycles`` driven cycles the last one is reported: its peak force, the
energy it dissipates (the loop's area, the integral of f dx) and its histories. The
physics is that of :mod:`harwing_jax.devices.mr_damper`.

Time integration (tolerances on the scaled states)
--------------------------------------------------
- Independent variable: the phase tau = f t (cycles). Velocity reversals (tau = 1/4 + k/2)
  and cycle boundaries are then constants, and d/d frequency goes through the vector field
  only.
- |xdot| leaves the right-hand side continuous with a kink at each reversal. A
  ``ClipStepSizeController(step_ts=...)`` ends a step on every reversal and cycle boundary,
  so no step straddles the kink and the method keeps its order; the right-hand side does
  not jump, so FSAL stays valid (step_ts, not jump_ts).
- States scaled by their sizes: z by min(z_u, A M), the energy by
  M (alpha(v) z + c0(v) 2 pi f M), so that one rtol/atol means the same relative accuracy
  from 10 micrometres to 2 cm of amplitude.
- Tsit5 with a PI controller (pcoeff 0.4, icoeff 0.3). Near saturation the z equation has
  the eigenvalue -2 A/z_u |xdot|, so mid-stroke an explicit method runs on its stability
  limit and takes about 2.3 M A/z_u steps per cycle whatever the frequency: that count
  sets the default step bound per cycle (:func:`steps_per_cycle`), and a stroke that
  would need more than 2^26 steps per cycle, or whose dense output would exceed the
  memory budget (:mod:`harwing_jax.budget`), is refused before anything is traced. An
  implicit solver costs more per step than it saves at the strokes of interest (a few cm
  and below); the plain I controller chatters on the stability limit, which the PI
  controller does not.
- Each cycle is its own solve over the phase [0, 1] (the drive is 1-periodic), the
  cycles before the reported one in a ``lax.scan`` without dense output, so that memory
  does not grow with ``cycles`` and no list of step times grows with it either.
- The dissipated energy is a state, E' = f xdot, and the energy per cycle a difference of
  two step ends; the peak force is refined off the output grid by Newton on df/dtau
  (analytic, from the vector field) along the dense output.
- Periodic steady state: four cycles from rest reach it to about 1e-10 for M >= 0.1 mm;
  below about 30 micrometres the offset of z left by the start decays slowly: give more
  cycles there.

Failures: the result's ``status`` is ``Status.FOUND`` or ``Status.SOLVER_FAILED`` (diffrax
did not succeed, or the peak force or the energy is not finite; both are NaN then). With
``throw`` the program raises at run time instead (:func:`harwing_jax.status.error_if`).
Bad inputs given as Python or NumPy numbers are refused before anything is traced
(:func:`check_damper_loop_inputs`); JAX arrays are the caller's.

Gradients go through diffrax (RecursiveCheckpointAdjoint, or an ``Integrator`` with
``adjoint=ForwardMode()`` for jax.jacfwd): the derivative of the discretised solution.
Every float is made an array before the one jitted core, so new values reuse the compiled
program.
"""

from __future__ import annotations

import dataclasses
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..devices.mr_damper import (
    force,
    hysteretic_stiffness,
    saturation_z,
    u_rate,
    viscous_coefficient,
    z_rate,
)
from ..params import MRDamper
from ..status import Status, error_if
from .integrator import Integrator
from .loop_inputs import check_damper_loop_inputs

__all__ = ["DamperLoop", "damper_loop"]

_TWO_PI = 2.0 * math.pi


class DamperLoop(eqx.Module):
    """The last driven cycle of :func:`damper_loop`."""

    peak_force_n: Float[Array, ""]
    """max |f| over the last cycle, N (NaN if the solve failed)."""
    energy_per_cycle_j: Float[Array, ""]
    """Integral of f dx over the last cycle, J: the energy dissipated (NaN if failed)."""
    t: Float[Array, " n_save+1"]
    """Times of the last cycle, s."""
    x: Float[Array, " n_save+1"]
    """Stroke, m."""
    xdot: Float[Array, " n_save+1"]
    """Stroke rate, m/s."""
    f: Float[Array, " n_save+1"]
    """Damper force, N."""
    z: Float[Array, " n_save+1"]
    """Evolutionary variable, m."""
    u: Float[Array, " n_save+1"]
    """Filtered voltage, V."""
    amplitude_m: Float[Array, ""]
    """Stroke amplitude M, m."""
    frequency_hz: Float[Array, ""]
    """Drive frequency f, Hz."""
    voltage_v: Float[Array, ""]
    """Command voltage v, V."""
    solver_steps: Int[Array, ""]
    """Steps the solver took over all cycles, rejected ones included."""
    accepted_steps: Int[Array, ""]
    """Accepted steps over all cycles."""
    status: Int[Array, ""]
    """``Status.FOUND`` when the solve succeeded and the peak and the energy are finite,
    ``Status.SOLVER_FAILED`` otherwise (diffrax's step limit or a non-finite state)."""
    cycles: int = eqx.field(static=True)
    """Driven cycles; the last one is reported."""

    @property
    def ok(self) -> Bool[Array, ""]:
        """The run succeeded (``status == Status.FOUND``)."""
        return self.status == Status.FOUND

    def to_dict(self) -> dict:
        """The JSON keys of ``harwing damper-loop`` (docs/conventions.md §9), plain numbers."""
        return {
            "peak_force_n": float(self.peak_force_n),
            "energy_per_cycle_j": float(self.energy_per_cycle_j),
            "amplitude_m": float(self.amplitude_m),
            "frequency_hz": float(self.frequency_hz),
            "voltage_v": float(self.voltage_v),
            "cycles": self.cycles,
            "solver_steps": int(self.solver_steps),
        }

    def histories(self) -> dict[str, np.ndarray]:
        """The last cycle's histories as NumPy arrays (t s, x m, xdot m/s, f N, z m, u V)."""
        return {k: np.asarray(getattr(self, k)) for k in ("t", "x", "xdot", "f", "z", "u")}


class _Drive(eqx.Module):
    """What the vector field needs besides the state (all traced leaves)."""

    mr: MRDamper
    amplitude: Float[Array, ""]
    frequency: Float[Array, ""]
    voltage: Float[Array, ""]
    z_scale: Float[Array, ""]
    e_scale: Float[Array, ""]


def _stroke(amplitude, tau):
    """x = M sin(2 pi tau) and dx/dtau at the phase tau (cycles)."""
    tau = jnp.asarray(tau)
    return amplitude * jnp.sin(_TWO_PI * tau), _TWO_PI * amplitude * jnp.cos(_TWO_PI * tau)


def _scales(mr: MRDamper, M, f, v):
    # |dz/dx| <= A inside the bound, so z stays within min(z_u, A M); force times stroke
    # sizes the energy. Both only set the units of the error norm.
    z_scale = jnp.minimum(saturation_z(mr), mr.A * M)
    f_scale = hysteretic_stiffness(mr, v) * z_scale + viscous_coefficient(mr, v) * _TWO_PI * f * M
    return z_scale, f_scale * M


def _vector_field(tau, y: Float[Array, " 3"], d: _Drive) -> Float[Array, " 3"]:
    # y = (z / z_scale, u, E / e_scale); d/dtau = (1/f) d/dt.
    z = y[0] * d.z_scale
    _, dx_dtau = _stroke(d.amplitude, tau)
    xdot = dx_dtau * d.frequency
    dz = z_rate(d.mr, xdot, z) / (d.frequency * d.z_scale)
    du = u_rate(d.mr, y[1], d.voltage) / d.frequency
    dE = force(d.mr, xdot, z, y[1]) * dx_dtau / d.e_scale
    return jnp.stack([dz, du, dE])


def _force_on_path(tau, y, d: _Drive):
    _, dx_dtau = _stroke(d.amplitude, tau)
    return force(d.mr, dx_dtau * d.frequency, y[0] * d.z_scale, y[1])


def _refine_peak(sol, d: _Drive, tau, fgrid, newton_iters: int = 4):
    """max |f| off the grid: Newton on g = df/dtau along the dense output from the grid's
    argmax, kept within the neighbouring grid cells. g comes from the chain rule along the
    flow (the vector field), not from the interpolant's slope."""
    k = jnp.argmax(jnp.abs(fgrid))
    sgn = jnp.sign(fgrid[k])
    lo = tau[jnp.maximum(k - 1, 0)]
    hi = tau[jnp.minimum(k + 1, tau.shape[0] - 1)]

    def signed(s, y):
        return sgn * _force_on_path(s, y, d)

    def g(s):
        y = sol.evaluate(s)
        _, dh = jax.jvp(signed, (s, y), (jnp.ones_like(s), _vector_field(s, y, d)))
        return dh

    s = tau[k]
    for _ in range(newton_iters):
        gs, dgs = jax.jvp(g, (s,), (jnp.ones_like(s),))
        # Only a maximum (g' < 0) is a Newton target; elsewhere stay put.
        step = jnp.where(dgs < 0, -gs / jnp.where(dgs < 0, dgs, -1.0), 0.0)
        s = jnp.clip(s + step, lo, hi)
    return jnp.maximum(signed(s, sol.evaluate(s)), jnp.abs(fgrid[k]))


class _Numerics(eqx.Module):
    """The static set-up of a solve (no array leaves, so filter_jit keys its cache on it):
    the integrator without its tolerances (which are arrays of the call), the counts."""

    integrator: Integrator
    """Its ``max_steps``: solver steps per cycle."""
    cycles: int
    n_save: int
    throw: bool
    """Raise at run time on failure (:func:`harwing_jax.status.error_if`)."""


# The drive is 1-periodic in the phase, so every cycle is the same solve over [0, 1] from
# its own initial state: the reversals are the two constants below whatever the cycle
# count (a list of 3 x cycles step times would be folded into the program), and only the
# reported cycle keeps the dense output that the peak refinement reads.
_REVERSALS = np.array([0.25, 0.75])


PI = (0.4, 0.3)
"""The step-size controller's (pcoeff, icoeff): mid-stroke Tsit5 sits on its stability
limit, where the plain I controller chatters between accepting and rejecting."""


def _cycle(numerics: _Numerics, d: _Drive, y0, rtol, atol, saveat):
    integrator = dataclasses.replace(numerics.integrator, rtol=rtol, atol=atol)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field),
        integrator.solver,
        t0=0.0,
        t1=1.0,
        dt0=None,
        y0=y0,
        args=d,
        saveat=saveat,
        stepsize_controller=diffrax.ClipStepSizeController(
            integrator.controller(), step_ts=_REVERSALS
        ),
        max_steps=integrator.max_steps,
        adjoint=integrator.adjoint,
        throw=False,
    )


@eqx.filter_jit
def _loop_core(mr, M, f, v, z0, u0, rtol, atol, numerics: _Numerics) -> DamperLoop:
    cycles = numerics.cycles
    z_scale, e_scale = _scales(mr, M, f, v)
    d = _Drive(mr, M, f, v, z_scale, e_scale)

    def settle(carry, _):
        y, ok, steps, accepted = carry
        sol = _cycle(numerics, d, y, rtol, atol, diffrax.SaveAt(t1=True))
        good = sol.result == diffrax.RESULTS.successful
        return (
            sol.ys[-1],
            ok & good,
            steps + sol.stats["num_steps"],
            accepted + sol.stats["num_accepted_steps"],
        ), None

    zero = jnp.asarray(0, dtype=jnp.int32)
    y0 = jnp.stack([z0 / z_scale, u0, jnp.zeros_like(u0)])
    (y, ok, steps, accepted), _ = jax.lax.scan(
        settle, (y0, jnp.asarray(True), zero, zero), None, length=cycles - 1
    )
    s = np.linspace(0.0, 1.0, numerics.n_save + 1)
    sol = _cycle(numerics, d, y, rtol, atol, diffrax.SaveAt(ts=jnp.asarray(s), dense=True))
    tau = s + (cycles - 1.0)
    x, dx_dtau = _stroke(M, s)
    xdot = dx_dtau * f
    z = sol.ys[:, 0] * z_scale
    u = sol.ys[:, 1]
    fgrid = force(mr, xdot, z, u)
    # Both ends of the last cycle are step ends, so the difference of the energy state is
    # as accurate as the solve.
    energy = (sol.ys[-1, 2] - sol.ys[0, 2]) * e_scale
    peak = _refine_peak(sol, d, jnp.asarray(s), fgrid)
    solved = ok & (sol.result == diffrax.RESULTS.successful)
    peak = jnp.where(solved, peak, jnp.nan)
    energy = jnp.where(solved, energy, jnp.nan)
    ok = solved & jnp.isfinite(peak) & jnp.isfinite(energy)
    status = jnp.where(ok, Status.FOUND, Status.SOLVER_FAILED).astype(jnp.int32)
    if numerics.throw:
        peak, energy = error_if((peak, energy), status)
    return DamperLoop(
        peak_force_n=peak,
        energy_per_cycle_j=energy,
        t=jnp.asarray(tau) / f,
        x=x,
        xdot=xdot,
        f=fgrid,
        z=z,
        u=u,
        amplitude_m=M,
        frequency_hz=f,
        voltage_v=v,
        solver_steps=steps + sol.stats["num_steps"],
        accepted_steps=accepted + sol.stats["num_accepted_steps"],
        status=status,
        cycles=cycles,
    )


def damper_loop(
    mr: MRDamper,
    amplitude: Float[ArrayLike, ""],
    frequency: Float[ArrayLike, ""],
    voltage: Float[ArrayLike, ""],
    cycles: int = 4,
    *,
    z0: Float[ArrayLike, ""] = 0.0,
    u0: Float[ArrayLike, ""] | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    n_save: int = 1024,
    max_steps: int | None = None,
    integrator: Integrator | None = None,
    throw: bool = True,
) -> DamperLoop:
    """Drive one damper with x = M sin(2 pi f t) at the constant command voltage v, from
    z = z0 (default 0) and u = u0 (default v), for ``cycles`` cycles; the last is reported
    with ``n_save + 1`` points.

    Ranges (ValueError naming the argument otherwise, before any jitted work, for values
    given as Python or NumPy numbers: :func:`check_damper_loop_inputs`): amplitude M > 0 (m)
    and frequency f > 0 (Hz), finite; voltage v in [0, mr.v_max] (V; the driver's range,
    TOML ``dampers.v_max``, since the Bouc-Wen fit holds only there); cycles an int in
    [1, 100000]; rtol and atol in (0, 1); the leaves of ``mr`` finite scalars within their
    rules (one damper per call: vmap for a batch).

    ``max_steps`` (solver steps per cycle) defaults to a bound from the stiffness estimate
    (module docstring). ``integrator`` (:class:`~.integrator.Integrator`) sets the solver,
    adjoint and controller (default Tsit5, recursive checkpointing, PI (0.4, 0.3)); its
    tolerances and step bound are replaced by ``rtol``, ``atol`` and ``max_steps``. With
    ``throw`` (the default) a failed solve raises at run time (``equinox.EquinoxRuntimeError``
    with the message of ``Status.SOLVER_FAILED``; under jit, grad and vmap too); with
    ``throw=False`` it is reported in ``status`` (``ok``) with NaN peak and energy, so that
    one bad member does not stop a batch.
    """
    cycles, n_save, max_steps = check_damper_loop_inputs(
        mr,
        amplitude,
        frequency,
        voltage,
        cycles,
        z0=z0,
        u0=u0,
        rtol=rtol,
        atol=atol,
        n_save=n_save,
        max_steps=max_steps,
    )

    def f64(a):
        return jnp.asarray(a, dtype=float)

    floats = [amplitude, frequency, voltage, z0, voltage if u0 is None else u0, rtol, atol]
    base = Integrator(pcoeff=PI[0], icoeff=PI[1]) if integrator is None else integrator
    numerics = _Numerics(
        integrator=dataclasses.replace(base, rtol=None, atol=None, max_steps=max_steps),
        cycles=cycles,
        n_save=n_save,
        throw=bool(throw),
    )
    return _loop_core(jax.tree_util.tree_map(f64, mr), *map(f64, floats), numerics)
