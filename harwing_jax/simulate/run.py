"""The closed loop in the time domain: wing, lag states, hinge devices and controller states.

The state is (X, device states, controller states): the aeroelastic and lag states of the
plant, (z, filtered voltage) per MR damper, and the LQG estimate. diffrax integrates it in
one solve whose steps end at every controller sample instant (1/sample_rate), where a
*sampled* law (the clipped-optimal switch) evaluates its command and holds it until the
next, as a digital controller with a zero-order hold does; a continuous law (viscous, LQG
with ideal actuators, constant voltage) is evaluated inside the right-hand side. The
sample instants are also the saved time grid.

Solver. The Bouc-Wen variable z saturates within z_u / A (about 37 micrometres of stroke for
the paper's damper), so the loop has a fast, state-dependent time scale, roughly
1 / ((gamma + beta) n |z| |xdot|), next to the wing's 1 s. It is integrated by Tsit5 with
a PID step-size controller: the fast dynamics are dissipative, bounded and switch on and off
with the stroke rate, so an explicit method whose steps the error controller shortens where
z turns is cheaper than an implicit one that factorises a Jacobian every step, and the
tests show convergence by halving the tolerances and the sample period. Nothing inside is
thrown: a failed segment sets the status, and
:func:`harwing_jax.services.timedomain.simulate` reports it.
"""

from __future__ import annotations

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..control.loop import ClosedLoop
from ..status import Status
from .integrator import Integrator

__all__ = [
    "DIVERGED_ENERGY_RATIO",
    "REST_RESOLUTION",
    "EnergyTrace",
    "History",
    "at_rest",
    "decaying",
    "end_index",
    "energy_growth_rate",
    "growth_rate",
    "growth_window",
    "held",
    "replace_controller",
    "run",
    "run_energy",
]

DIVERGED_ENERGY_RATIO = 1e2
"""A run whose kinetic energy at a sample instant passes this many times its initial
structural energy is diverged and stopped: a growing oscillation carries half its energy
as kinetic energy, a static offset (a friction-held aileron, tests/test_held.py) none."""

REST_RESOLUTION = 1e-12
"""A run whose structural energy varies over its last half by less than this fraction of
that energy has come to rest (a wing held by the dampers' hysteretic force, or one whose
motion has decayed below round-off): its growth rate is then round-off (+-1e-33 was seen),
and the run is decaying whatever its sign. Round-off in the energy is about 1e-16 of it;
any motion a tolerance of 1e-8 resolves varies it by far more than 1e-12."""


def _status(failed_segment, diverged_segment) -> Int[Array, ""]:
    return jnp.where(
        failed_segment > 0,
        Status.SOLVER_FAILED,
        jnp.where(diverged_segment > 0, Status.DIVERGED, Status.FOUND),
    )


class EnergyTrace(eqx.Module):
    """What a run's verdict needs and no more: the structural energy on the saved grid and
    how the run ended (the fields of the same name of :class:`History`). A grid of runs
    keeps these instead of the states, n_states times less memory."""

    t: Float[Array, " n_save"]
    energy: Float[Array, " n_save"]
    steps: Int[Array, ""]
    failed_segment: Int[Array, ""]
    diverged_segment: Int[Array, ""]

    @property
    def status(self) -> Int[Array, ""]:
        """As :attr:`History.status`."""
        return _status(self.failed_segment, self.diverged_segment)


class History(eqx.Module):
    """A time-domain run, on the saved grid of ``n_save`` instants."""

    t: Float[Array, " n_save"]
    """s."""
    x: Float[Array, "n_save n_states"]
    """Plant states X (aeroelastic and lag)."""
    device_state: Float[Array, "n_save n_dampers n_dev"]
    """Device states per damper (z in m and the filtered voltage in V for an MR damper)."""
    controller_state: Float[Array, "n_save n_c"]
    """Controller states (the LQG estimate)."""
    command: Float[Array, "n_save n_dampers"]
    """Each device's command: V for an MR damper, N m for an ideal actuator."""
    moment: Float[Array, "n_save n_dampers"]
    """Hinge moment each device applies, N m."""
    desired_moment: Float[Array, "n_save n_dampers"]
    """The LQG's desired hinge moments, N m (zero without an LQG)."""
    energy: Float[Array, " n_save"]
    """Structural energy X^T blkdiag(K_s, M_s, 0) X / 2, J."""
    tip: Float[Array, "n_save 3"]
    """Tip plunge (m), tip pitch (rad) and tip aileron deflection (rad)."""
    steps: Int[Array, ""]
    """Accepted solver steps, all segments together."""
    failed_segment: Int[Array, ""]
    """0 when every segment succeeded, else the 1-based index of the first that failed
    (the solver's step limit or a non-finite state); the states after it are held."""
    diverged_segment: Int[Array, ""]
    """0, or the 1-based index of the segment after which the run diverged
    (DIVERGED_ENERGY_RATIO); it stops there (states held), an unambiguous instability."""

    @property
    def status(self) -> Int[Array, ""]:
        """:class:`~harwing_jax.status.Status` of the run: SOLVER_FAILED, DIVERGED (stopped,
        an answer: the run is unstable) or FOUND (ran to the end)."""
        return _status(self.failed_segment, self.diverged_segment)


def _vector_field(t, y, args):
    loop, speed, A, held = args
    command = held if loop.controller.sampled else None
    return loop.vector_field(t, y, speed, state_matrix=A, command=command)


def run(
    loop: ClosedLoop,
    speed: Float[Array, ""],
    x0: Float[Array, " n_states"],
    *,
    duration: float,
    sample_rate: float,
    integrator: Integrator,
) -> History:
    """Integrate ``loop`` at airspeed ``speed`` (m/s) from plant state ``x0`` with the
    devices and the controller at rest, for ``duration`` s.

    ``loop``'s controller should be fixed at this speed (``controller.at_speed``) so that no
    Riccati equation is solved inside the right-hand side; :func:`replace_controller` does
    that. Pure and traceable: it vmaps over speeds and differentiates. Settings (duration,
    rates) are static; ``integrator`` (:class:`~.integrator.Integrator`) holds the solver,
    step-size controller, adjoint and the step bound, here solver steps per sample period.
    """
    t, ys, energy, steps, fail_at, diverged_at = _march(
        loop, speed, x0, keep_states=True, duration=duration, sample_rate=sample_rate,
        integrator=integrator,
    )  # fmt: skip
    return _history(loop, speed, t, ys, energy, steps, fail_at, diverged_at)


def run_energy(loop: ClosedLoop, speed, x0, **settings) -> EnergyTrace:
    """:func:`run` (the same keyword settings and the same arithmetic) keeping only the
    energy and the outcome: for grids of runs, whose states nobody reads."""
    t, _, energy, steps, fail_at, diverged_at = _march(
        loop, speed, x0, keep_states=False, **settings
    )
    return EnergyTrace(t, energy, steps, fail_at, diverged_at)


def _sample_index(t, period):
    """k where ``t`` is the sample instant k * period exactly, else -1."""
    k = jnp.round(t / period)
    return jnp.where(t == k * period, k, -1)


def _next_sample(t, period):
    """The first sample instant k * period strictly after ``t``."""
    k = jnp.floor(t / period)
    c0, c1, c2 = k * period, (k + 1) * period, (k + 2) * period
    return jnp.where(c0 > t, c0, jnp.where(c1 > t, c1, c2))


def _law(args, y):
    loop, speed, _, _ = args
    return loop.moments(speed, y)[0]


class _SampleAndHold(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """``solver`` with a sampled law's command held between sample instants: a step that
    starts at a sample instant evaluates the law on its initial state (the state at that
    instant) and restarts the solver there (the right-hand side jumps); the command rides
    in the solver state. A continuous law passes through (its command is evaluated inside
    the right-hand side). :class:`_ToSamples` makes every sample instant a step's end."""

    solver: diffrax.AbstractSolver
    period: float = eqx.field(static=True)
    sampled: bool = eqx.field(static=True)
    term_structure = property(lambda self: self.solver.term_structure)
    interpolation_cls = property(lambda self: self.solver.interpolation_cls)

    def order(self, terms):
        return self.solver.order(terms)

    def error_order(self, terms):
        return self.solver.error_order(terms)

    def init(self, terms, t0, t1, y0, args):
        command = _law(args, y0) if self.sampled else None
        return self.solver.init(terms, t0, t1, y0, (*args[:3], command)), command

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        inner, command = solver_state
        if self.sampled:
            sample = _sample_index(t0, self.period) >= 0
            command = jnp.where(sample, _law(args, y0), command)
            made_jump = made_jump | sample
        y1, error, dense, inner, result = self.solver.step(
            terms, t0, t1, y0, (*args[:3], command), inner, made_jump
        )
        return y1, error, dense, (inner, command), result

    def func(self, terms, t0, y0, args):
        command = _law(args, y0) if self.sampled else None
        return self.solver.func(terms, t0, y0, (*args[:3], command))


class _ToSamples(diffrax.AbstractAdaptiveStepSizeController):
    """``controller``'s steps, each cut at the next sample instant (exactly: the instants
    are k * period, the values the saved grid holds); more than ``max_steps`` tries (steps
    rejected included) within one sample period fail the run."""

    controller: diffrax.AbstractAdaptiveStepSizeController
    period: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    rtol = property(lambda self: self.controller.rtol)
    atol = property(lambda self: self.controller.atol)
    norm = property(lambda self: self.controller.norm)

    def wrap(self, direction):
        return eqx.tree_at(lambda c: c.controller, self, self.controller.wrap(direction))

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        t1, inner = self.controller.init(terms, t0, t1, y0, dt0, args, func, error_order)
        tries = jnp.asarray(0, dtype=jnp.int32)
        return jnp.minimum(t1, _next_sample(t0, self.period)), (inner, tries)

    def adapt_step_size(self, t0, t1, y0, y1_candidate, args, y_error, error_order, state):
        inner, tries = state
        keep, next_t0, next_t1, made_jump, inner, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, inner
        )
        # A step that would end within round-off of the next sample instant ends on it:
        # else its sliver (an accepted step of unchanged size, recomputed from the
        # difference of two instants, falls an ulp short) would be a step of its own, and
        # the controller grows steps at most tenfold from there.
        sample = _next_sample(next_t0, self.period)
        sliver = sample - next_t1 <= 1e-6 * (next_t1 - next_t0)
        next_t1 = jnp.where(sliver, sample, jnp.minimum(next_t1, sample))
        done = keep & (_sample_index(next_t0, self.period) >= 0)
        tries = jnp.where(done, 0, tries + 1).astype(jnp.int32)
        result = diffrax.RESULTS.where(
            tries >= self.max_steps, diffrax.RESULTS.max_steps_reached, result
        )
        return keep, next_t0, next_t1, made_jump, (inner, tries), result


def _march(
    loop, speed, x0, *, keep_states: bool, duration: float, sample_rate: float,
    integrator: Integrator,
):  # fmt: skip
    # One diffeqsolve over the whole run whose steps end at every sample instant, rather
    # than one per sample period: a solve per period pays its setup (the initial step's
    # two extra evaluations of the right-hand side) every period, and under vmap (a grid of
    # speeds) every member waits, period after period, for the member that takes the most
    # steps in that period; in one solve the members run to the largest total instead.
    n_seg = int(round(duration * sample_rate))
    dt = duration / n_seg
    A = loop.plant.state_matrix(speed)
    y0 = loop.initial_state(x0)
    max_steps = integrator.max_steps

    W = loop.plant.structural_energy_weight()

    def energy_of(y):
        return 0.5 * y[0] @ W @ y[0]

    M, qdot = loop.plant.structural_mass, loop.plant.qdot

    def kinetic_of(y):
        return 0.5 * y[0][qdot] @ M @ y[0][qdot]

    ceiling = DIVERGED_ENERGY_RATIO * energy_of(y0)
    grid = jnp.arange(n_seg + 1) * dt

    def diverged(t, y, args, **kwargs):
        # Once the oscillation at a sample instant has grown past any physical meaning the
        # run stops (its state held), so that a growing flutter cannot drive the step size
        # of the stiff Bouc-Wen dynamics to zero and exhaust the step budget.
        return (_sample_index(t, dt) >= 0) & (kinetic_of(y) > ceiling)

    def save(t, y, args):
        # The energy is saved from inside the solve, so that a run that keeps no states
        # (run_energy) keeps n_states times less.
        return (y if keep_states else None), energy_of(y)

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field),
        _SampleAndHold(integrator.solver, dt, loop.controller.sampled),
        grid[0],
        grid[-1],
        None,
        y0,
        args=(loop, speed, A, None),
        stepsize_controller=_ToSamples(integrator.controller(), dt, max_steps),
        adjoint=integrator.adjoint,
        event=diffrax.Event(diverged),
        max_steps=n_seg * max_steps,
        throw=False,
        saveat=diffrax.SaveAt(ts=grid, fn=save),
    )
    ys, energy = sol.ys
    # The samples the run reached with a finite state (the solve leaves the others at inf):
    # a failure (the step budget of a period, a non-finite state) or a divergence stops the
    # run after the last of them, whose state is then held.
    first = jnp.arange(n_seg + 1) == 0
    energy = jnp.where(first, energy_of(y0), energy)
    good = (first | jnp.isfinite(sol.ts)) & jnp.isfinite(energy)
    n_good = jnp.sum(jnp.cumprod(good)).astype(jnp.int32)
    last = jnp.maximum(n_good - 1, 0)
    stopped = sol.event_mask & (n_good > 0)
    fail_at = jnp.where((n_good <= n_seg) & ~stopped, jnp.maximum(n_good, 1), 0)
    diverged_at = jnp.where(stopped, last, 0)
    held = jnp.arange(n_seg + 1) > last
    energy = jnp.where(held, energy[last], energy)
    if keep_states:

        def hold(a, start):
            a = a.at[0].set(start)
            return jnp.where(held.reshape((-1,) + (1,) * (a.ndim - 1)), a[last], a)

        ys = jax.tree_util.tree_map(hold, ys, y0)
    steps = sol.stats["num_accepted_steps"].astype(jnp.int32)
    return grid, ys, energy, steps, fail_at.astype(jnp.int32), diverged_at.astype(jnp.int32)


def _history(loop: ClosedLoop, speed, t, ys, energy, steps, fail_at, diverged_at) -> History:
    """The saved states ``ys`` with what a report reads from them."""
    commands, moments = jax.vmap(lambda y: loop.moments(speed, y))(ys)
    desired = jax.vmap(lambda y: loop.controller.desired_moment(loop.plant, speed, y[0], y[2]))(ys)
    x = ys[0]
    plant = loop.plant
    shapes = jnp.concatenate([plant.tip_shapes, plant.tip_aileron[None]], axis=0)
    tip = x[:, plant.q] @ shapes.T
    return History(
        t=t,
        x=x,
        device_state=ys[1],
        controller_state=ys[2],
        command=commands,
        moment=moments,
        desired_moment=desired,
        energy=energy,
        tip=tip,
        steps=steps,
        failed_segment=fail_at,
        diverged_segment=diverged_at,
    )


def end_index(history: History | EnergyTrace) -> Int[Array, ""]:
    """Index of the last sample that belongs to the run: the last one, or the sample at
    which a diverged run stopped (the states after it are held, not computed)."""
    last = history.energy.shape[0] - 1
    return jnp.where(history.diverged_segment > 0, history.diverged_segment, last)


def growth_window(history: History | EnergyTrace) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """(start, end) in s of the window the growth rate is measured over: the last half of
    the run, up to the stop for a diverged run."""
    end = end_index(history)
    return history.t[(end + 1) // 2], history.t[end]


def growth_rate(history: History | EnergyTrace) -> Float[Array, ""]:
    """:func:`energy_growth_rate` of a run, over :func:`growth_window` (a diverged run is
    measured up to its stop); NaN if the solver failed, +inf if a diverged run stopped too
    early to hold two samples in its window."""
    end = end_index(history)
    diverged = history.diverged_segment > 0
    rate = energy_growth_rate(history.t, history.energy, end, jnp.where(diverged, 2, 3))
    rate = jnp.where(diverged & ((end + 1) // 2 >= end), jnp.inf, rate)
    return jnp.where(history.failed_segment > 0, jnp.nan, rate)


def at_rest(energy: Float[Array, " n"]) -> Bool[Array, ""]:
    """Whether the energy over the last half varies by at most REST_RESOLUTION of itself
    (an energy that is exactly zero included)."""
    tail = energy[energy.shape[0] // 2 :]
    return jnp.max(tail) - jnp.min(tail) <= REST_RESOLUTION * jnp.max(jnp.abs(tail))


def held(history: History | EnergyTrace) -> Bool[Array, ""]:
    """A decaying run (:func:`decaying`) that ends with more structural energy than it
    started with: a static offset grew (a friction-held aileron), not an oscillation."""
    end = end_index(history)
    return decaying(history) & (history.energy[end] > history.energy[0])


def decaying(history: History | EnergyTrace) -> Bool[Array, ""]:
    """The verdict on a run (docs/conventions.md §8): it ran to the end, and its energy
    envelope falls (growth rate < 0) or it has come to rest (:func:`at_rest`). A diverged
    or failed run is not decaying; neither is one whose envelope neither falls nor rests
    (a limit cycle)."""
    ran = (history.failed_segment == 0) & (history.diverged_segment == 0)
    return ran & ((growth_rate(history) < 0) | at_rest(history.energy))


def energy_growth_rate(
    t: Float[Array, " n"],
    energy: Float[Array, " n"],
    end: Int[Array, ""] | int | None = None,
    min_peaks: Int[Array, ""] | int = 3,
) -> Float[Array, ""]:
    """Growth rate (1/s) of the structural-energy envelope over the last half of a run
    (samples (end + 1) // 2 to ``end``, default the last): d ln E / dt, twice the
    amplitude's growth rate.

    The envelope is the energy's local maxima there when it has at least ``min_peaks``
    (the energy of a flutter mode ripples at twice its frequency); otherwise, a monotone
    energy, the energy itself. Either way a least-squares line through ln E against t.
    The window is a mask rather than a slice so that ``end`` may be traced (the stop of a
    diverged run differs from member to member of a batch).
    """
    n = t.shape[0]
    end = n - 1 if end is None else end
    start = (end + 1) // 2
    i = jnp.arange(n)
    window = (i >= start) & (i <= end)
    logE = jnp.log(jnp.maximum(energy, jnp.finfo(energy.dtype).tiny))
    before = jnp.concatenate([energy[:1], energy[:-1]])
    after = jnp.concatenate([energy[1:], energy[-1:]])
    peaks = (i > start) & (i < end) & (energy > before) & (energy >= after)
    use = jnp.where(jnp.sum(peaks) >= min_peaks, peaks, window)
    w = use.astype(t.dtype)
    tm = jnp.sum(w * t) / jnp.sum(w)
    lm = jnp.sum(w * logE) / jnp.sum(w)
    return jnp.sum(w * (t - tm) * (logE - lm)) / jnp.sum(w * (t - tm) ** 2)


def replace_controller(loop: ClosedLoop, speed) -> ClosedLoop:
    """``loop`` with its controller's design fixed at ``speed``."""
    return dataclasses.replace(loop, controller=loop.controller.at_speed(loop.plant, speed))
