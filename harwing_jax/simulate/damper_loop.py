"""One MR damper driven through a sinusoidal stroke: its steady hysteresis loop
(``harwing damper-loop``, SPEC 10).

The stroke is x = M sin(2 pi f t) at a constant command voltage v, from z = 0 and the filter
state at u = v; after ``cycles`` driven cycles the last one is reported: its peak force, the
energy it dissipates (the loop's area, the integral of f dx) and its histories. The
physics is that of :mod:`harwing_jax.devices.mr_damper`.

Time integration (measured: 2 CPU cores, float64; tolerances on the scaled states)
---------------------------------------------------------------------------------
- Independent variable: the phase tau = f t (cycles). Velocity reversals (tau = 1/4 + k/2)
  and cycle boundaries are then constants, and d/d frequency goes through the vector field
  only.
- |xdot| leaves the right-hand side continuous with a kink at each reversal. A
  ``ClipStepSizeController(step_ts=...)`` ends a step on every reversal and cycle boundary,
  so no step straddles the kink and the method keeps its order; the right-hand side does
  not jump, so FSAL stays valid (step_ts, not jump_ts). Without it, 10 micrometre loops
  lose two digits of energy at equal tolerance.
- States scaled by their sizes: z by min(z_u, A M), the energy by
  M (alpha(v) z + c0(v) 2 pi f M), so that one rtol/atol means the same relative accuracy
  from 10 micrometres to 2 cm of amplitude.
- Tsit5 with a PI controller (pcoeff 0.4, icoeff 0.3). Near saturation the z equation has
  the eigenvalue -2 A/z_u |xdot| (-5.4e4 |xdot| 1/s for the paper's damper), so mid-stroke
  Tsit5 runs on its stability limit and takes about 2.3 M A/z_u steps per cycle whatever
  the frequency (614 at 1 cm; 848 measured at rtol 1e-10). An implicit solver still loses:
  at 1 cm, 2 Hz, 4 V and rtol 1e-10, Kvaerno5 took 8894 steps and 290 ms against Tsit5's
  3645 steps and 27 ms (each ESDIRK step costs about 5 Tsit5 steps, and it needs smaller
  steps at the reversals); extrapolated, it breaks even only beyond about 7 cm of stroke.
  Dopri8 is more accurate per tolerance but 1.6 times slower. The plain I controller
  chatters on the stability limit (19 % of steps rejected against 5 % with PI).
- The dissipated energy is a state, E' = f xdot, and the energy per cycle a difference of
  two step ends; the peak force is refined off the output grid by Newton on df/dtau
  (analytic, from the vector field) along the dense output.
- Accuracy: against an independent SciPy Radau/DOP853 integration within 1.3e-10 (peak and
  energy) for M >= 1 mm, 3e-9 at 10 micrometres; halving rtol and atol changes them by
  < 2e-10.
- Periodic steady state: four cycles from rest reach it to ~1e-10 for M >= 0.1 mm; below
  about 30 micrometres the offset of z left by the start decays slowly (10 micrometres:
  peak force 0.7 % off after 4 cycles, 1e-6 after about 100): give more cycles there.

Gradients go through diffrax (RecursiveCheckpointAdjoint, or ``adjoint=ForwardMode()`` for
jax.jacfwd): the derivative of the discretised solution. Every float is made an array
before the one jitted core, so new values reuse the compiled program.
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
from ..rules import Integer, Real, is_tracer, require_x64, rule_of, unit_of

__all__ = ["DamperLoop", "damper_loop"]

_TWO_PI = 2.0 * math.pi
_CYCLES = Integer(1, 100_000)
_N_SAVE = Integer(8, 1_000_000)
_MAX_STEPS = Integer(1, 1 << 26)
_TOLERANCE = Real(gt=0, lt=1)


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
    result: diffrax.RESULTS
    """diffrax's status of the solve."""
    cycles: int = eqx.field(static=True)
    """Driven cycles; the last one is reported."""

    @property
    def ok(self) -> Bool[Array, ""]:
        """True when the solve succeeded and the peak and the energy are finite."""
        return (
            (self.result == diffrax.RESULTS.successful)
            & jnp.isfinite(self.peak_force_n)
            & jnp.isfinite(self.energy_per_cycle_j)
        )

    def raise_if_failed(self) -> None:
        """Outside a transformation: FloatingPointError naming the failure, if any."""
        if bool(self.ok):
            return
        reason = diffrax.RESULTS[self.result]
        if self.result == diffrax.RESULTS.successful:
            reason = "the peak force or the energy is not finite"
        raise FloatingPointError(
            f"damper-loop: the solve failed after {int(self.solver_steps)} steps at "
            f"amplitude {float(self.amplitude_m):g} m, {float(self.frequency_hz):g} Hz, "
            f"{float(self.voltage_v):g} V: {reason.strip()}"
        )

    def to_dict(self) -> dict:
        """The JSON keys of ``harwing damper-loop`` (SPEC 10), plain Python numbers."""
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
    """The static set-up of a solve (no array leaves, so filter_jit keys its cache on it)."""

    solver: diffrax.AbstractSolver
    adjoint: diffrax.AbstractAdjoint
    max_steps: int
    cycles: int
    n_save: int
    check: bool
    """Raise inside the program on failure (used when the inputs are traced)."""


@eqx.filter_jit
def _loop_core(mr, M, f, v, z0, u0, rtol, atol, numerics: _Numerics) -> DamperLoop:
    cycles = numerics.cycles
    z_scale, e_scale = _scales(mr, M, f, v)
    d = _Drive(mr, M, f, v, z_scale, e_scale)
    tau = np.linspace(cycles - 1.0, float(cycles), numerics.n_save + 1)
    # PI (0.4, 0.3): mid-stroke Tsit5 sits on its stability limit, where the plain I
    # controller chatters between accepting and rejecting.
    pid = diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.4, icoeff=0.3)
    kinks = np.concatenate([0.25 + 0.5 * np.arange(2 * cycles), np.arange(1.0, cycles)])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field),
        numerics.solver,
        t0=0.0,
        t1=float(cycles),
        dt0=None,
        y0=jnp.stack([z0 / z_scale, u0, jnp.zeros_like(u0)]),
        args=d,
        saveat=diffrax.SaveAt(ts=jnp.asarray(tau), dense=True),
        stepsize_controller=diffrax.ClipStepSizeController(pid, step_ts=np.sort(kinks)),
        max_steps=numerics.max_steps,
        adjoint=numerics.adjoint,
        throw=False,
    )
    x, dx_dtau = _stroke(M, tau)
    xdot = dx_dtau * f
    z = sol.ys[:, 0] * z_scale
    u = sol.ys[:, 1]
    fgrid = force(mr, xdot, z, u)
    # Both ends of the last cycle are step ends (step_ts), so the difference of the energy
    # state is as accurate as the solve.
    energy = (sol.ys[-1, 2] - sol.ys[0, 2]) * e_scale
    peak = _refine_peak(sol, d, jnp.asarray(tau), fgrid)
    solved = sol.result == diffrax.RESULTS.successful
    peak = jnp.where(solved, peak, jnp.nan)
    energy = jnp.where(solved, energy, jnp.nan)
    if numerics.check:
        failed = ~(solved & jnp.isfinite(peak) & jnp.isfinite(energy))
        msg = "damper-loop: the solve failed (step limit or non-finite state)"
        peak = eqx.error_if(peak, failed, msg)
        energy = eqx.error_if(energy, failed, msg)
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
        solver_steps=sol.stats["num_steps"],
        accepted_steps=sol.stats["num_accepted_steps"],
        result=sol.result,
        cycles=cycles,
    )


def _check_mr(mr) -> None:
    if not isinstance(mr, MRDamper):
        raise ValueError(f"mr must be an MRDamper, got {type(mr).__name__}")
    for field in dataclasses.fields(mr):
        rule = rule_of(field)
        if rule is not None:
            # one damper per loop (vmap for a batch): every leaf a finite scalar in range
            rule.check(f"mr.{field.name}", getattr(mr, field.name), unit_of(field))


def _concrete(value) -> float | None:
    return None if is_tracer(value) else float(np.asarray(value))


def _default_max_steps(mr: MRDamper, amplitude, cycles: int, rtol) -> int:
    """A step bound from the stability-limited count (2.3 M A/z_u per cycle, plus the
    steps near the reversals), with a margin of 4; a power of two and at least 2^16, so
    that strokes up to a few cm share one compiled program."""
    try:
        z_u = float(saturation_z(mr))
        ratio = float(mr.A) * float(amplitude) / z_u
    except (TypeError, jax.errors.ConcretizationTypeError):
        ratio = 1000.0  # traced: room for about 4 cm of the paper's damper
    tight = max(1.0, -math.log10(float(rtol) if _concrete(rtol) is not None else 1e-10) - 5)
    per_cycle = 3.0 * ratio + 40.0 * tight
    return min(1 << 26, 1 << max(16, math.ceil(math.log2(4.0 * cycles * per_cycle))))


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
    solver: diffrax.AbstractSolver | None = None,
    adjoint: diffrax.AbstractAdjoint | None = None,
    throw: bool = True,
) -> DamperLoop:
    """Drive one damper with x = M sin(2 pi f t) at the constant command voltage v, from
    z = z0 (default 0) and u = u0 (default v), for ``cycles`` cycles; the last is reported
    with ``n_save + 1`` points.

    Ranges (ValueError naming the argument otherwise, before any jitted work): amplitude
    M > 0 (m) and frequency f > 0 (Hz), finite; voltage v in [0, mr.v_max] (V; the driver's
    range, TOML ``dampers.v_max``, since the Bouc-Wen fit holds only there); cycles an int in
    [1, 100000]; rtol and atol in (0, 1); the leaves of ``mr`` finite scalars within their
    rules (one damper per call: vmap for a batch). Values traced under a transformation
    cannot be checked and pass.

    ``max_steps`` defaults to a bound from the stiffness estimate (module docstring). With
    ``throw`` a failed solve raises FloatingPointError("damper-loop: ...") (under jit, grad
    or vmap, where the status is not known in Python, the check runs inside the program
    via ``eqx.error_if`` and JAX raises a RuntimeError with that message); with
    ``throw=False`` it is reported in ``result``/``ok`` with NaN peak and energy, so that
    one bad member does not stop a batch.
    """
    require_x64()
    _check_mr(mr)
    Real(gt=0).check("amplitude", amplitude, "m")
    Real(gt=0).check("frequency", frequency, "Hz")
    v_max = _concrete(mr.v_max)
    if v_max is None:
        Real(ge=0).check("voltage", voltage, "V")
    elif not is_tracer(voltage):
        try:
            Real(ge=0, le=v_max).check("voltage", voltage, "V")
        except ValueError as e:
            raise ValueError(f"{e}; {v_max!r} V is dampers.v_max") from None
    Real().check("z0", z0, "m")
    if u0 is not None:
        Real(ge=0).check("u0", u0, "V")
    cycles = _CYCLES.check("cycles", cycles)
    n_save = _N_SAVE.check("n_save", n_save)
    _TOLERANCE.check("rtol", rtol)
    _TOLERANCE.check("atol", atol)
    if max_steps is None:
        max_steps = _default_max_steps(mr, amplitude, cycles, rtol)
    max_steps = _MAX_STEPS.check("max_steps", max_steps)

    def f64(a):
        return jnp.asarray(a, dtype=float)

    floats = [amplitude, frequency, voltage, z0, voltage if u0 is None else u0, rtol, atol]
    traced = any(is_tracer(a) for a in jax.tree_util.tree_leaves((mr, floats)))
    numerics = _Numerics(
        solver=diffrax.Tsit5() if solver is None else solver,
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        max_steps=max_steps,
        cycles=cycles,
        n_save=n_save,
        check=bool(throw) and traced,
    )
    res = _loop_core(jax.tree_util.tree_map(f64, mr), *map(f64, floats), numerics)
    if throw and not traced:
        res.raise_if_failed()
    return res
