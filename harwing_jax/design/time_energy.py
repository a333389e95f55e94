"""A time-domain energy metric of the semi-active loop, smooth enough to differentiate.

The metric (issue 14, item 1): MR dampers under the smoothed clipped-optimal law at an
airspeed above the uncontrolled flutter speed, integrated by diffrax from a few initial
conditions; its value is the structural energy averaged over a window, over the initial
conditions, each divided by its initial energy (dimensionless: 1 means the dampers hold the
energy where it started, and a loop that decays scores below 1). It is the nonlinear
counterpart of the Lyapunov (H2) energy metric, the integral of the energy after an impulse.

Why it is built this way (measured on the soft-aileron wing, ``model.n_aileron = 3``,
``wing.aileron_stiffness = 14``, paper layout, at 15 m/s; the issue found the sampled run
at the command line's settings not differentiable at all):

- **Voltage switch.** Dyke's Heaviside H((f_c - f) f) becomes (1 + tanh(s / w)) / 2 with
  w = ``switch_width`` (N m)^2. The width is set against the scale of s, not taken small:
  the MR hinge moment peaks near r_D alpha(v_max) z_u = 3.9 N m at r_D = 0.2 m and s
  reaches about 10 (N m)^2, so at the command line's w = 1e-2 the switch is a step, every
  near-switch instant a jump of 4 V in the design: slopes of the metric over 1 mm steps of
  the lever arm wandered between -0.6 and -2.7. The default 4 (N m)^2, (half the peak
  moment)^2, switches over a band of moment error comparable to what the damper delivers.
- **Continuous-time law.** The command line's law is sampled and held at 1 kHz (a digital
  controller, and a guard against a hard switch chattering in an adaptive solver). Here
  the smoothed law is evaluated inside the right-hand side
  (:meth:`~harwing_jax.control.loop.ClosedLoop.vector_field` without a held command): a
  smooth switch does not chatter, the held voltage would be one more piecewise-constant
  function of the design, and one adaptive solve replaces 4000 restarted segments (2800-
  3600 steps per run here, against 6000-7500 for the segmented run of one state).
- **Stick-slip.** |xdot| in the Bouc-Wen z equation has a kink at every stroke reversal:
  the solution stays continuous in the design but the adaptive solver's steps and its
  tangent straddle the kink differently from design to design, and central differences
  stall at 1.5e-4 to 3.6e-4 of the gradient, however small the step. It becomes
  xdot tanh(xdot / ``rate_width``)
  (:attr:`~harwing_jax.devices.mr_damper.MRHingeDamper.rate_width`), infinitely smooth,
  zero at standstill like |xdot| (z does not creep while the hinge is still) and exact to
  exp(-2 |xdot| / rate_width) away from it. The default 1e-3 m/s is 0.4-0.7 % of the
  initial peak stroke rates (0.14 and 0.27 m/s); central differences then converge to
  1e-5 and below. A wider 1e-2 m/s converged too but put wiggles of 10 % into the slope
  over a few mm of lever arm (3e-3: smaller ones; 1e-3: a slope monotone to 1 % over
  0.2-0.3 m). The saturation
  of z within z_u / A = 37 micrometres of stroke is the damper's own physics and is kept.
- **Price of the smoothing.** 0.6026 against 0.6337 for the hard sampled law at the same
  initial states: 0.6 % from the continuous evaluation, 4.3 % from the switch width,
  0.07 % from the stick-slip width. A semi-active optimum found here is one of this
  smoothed law; the hard law's run should confirm it.
- **Initial conditions.** The uncontrolled critical (flutter) eigenvector at the run's
  speed, its tip aileron deflection scaled to ``amplitude``, taken at ``phases`` of its
  cycle: x0 = Re(v exp(i phi)). One run's metric has features over 1-2 % of the lever
  arm (a stroke reversal that nearly happens or not) at a different design for each phase;
  averaging over eight phases of the cycle evens them out and removes the arbitrary
  instant at which the control starts. Phases in [0, pi) suffice: the loop is odd in its
  state (the damper and the LQG are odd, the switch's argument s is even), so -x0 gives the
  same energy. The initial states are held fixed (no gradient flows into them): designs
  are compared on one test, not on one that moves with them.
- **Window.** The energy over its initial value is integrated as an extra state of the
  solve (no saved grid, no quadrature error beyond the solver's) and averaged over the last
  ``window`` seconds (default: the whole run, the integral an H2 criterion takes). The
  default 4 s takes the controlled wing at 15 m/s to about a tenth of its energy; longer
  runs let nearby designs drift further apart (more features per mm of design).
- **Derivative.** Forward mode (``diffrax.ForwardMode`` under ``jax.jacfwd``) by default,
  because the design has few variables: with the two positions and the lever arm one value
  took 0.36 s, value and gradient 1.13 s forward and 2.39 s by the checkpointed adjoint
  (the checkpointed adjoint, 1024 checkpoints; 0.65 and 1.94 s for the lever arm alone), forward
  mode stores no trajectory, and both give the same gradient to the last digit printed
  (both differentiate the same discrete solve with its step sizes held). Forward mode
  costs about 0.24 s more per variable; the adjoint's cost does not grow with their
  number in principle, so the reverse-mode adjoint should pay from about eight variables on
  (many dampers; ``TimeEnergySettings(integrator=Integrator(...,
  adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=1024)))``). Timings on two
  shared CPU cores, +-30 % between runs.

Outcomes are values, not exceptions: a run whose energy passes ``ceiling`` times its
initial value (the loop does not hold the flutter) makes the metric +inf, a run that
exceeds its integrator's ``max_steps`` or turns non-finite makes it NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, Float, PyTree

from ..control import AbstractScheme, build_loop
from ..control.loop import ClosedLoop
from ..control.semi_active import Clipped
from ..params import Parameters
from ..programs.runs import uncontrolled_plant
from ..simulate import DIVERGED_ENERGY_RATIO, Integrator, replace_controller
from ..status import Status
from .objectives import AbstractObjective, Evaluation, SpeedPolicy

__all__ = [
    "TimeEnergy",
    "TimeEnergySettings",
    "clipped_loop",
    "initial_states",
    "positions_and_lever_arm",
    "time_energy",
    "time_energy_of_loop",
    "time_energy_value_and_grad",
]


class TimeEnergySettings(eqx.Module):
    """How the metric is formed; every field is a setting (a new value compiles anew)."""

    duration: float = eqx.field(static=True, default=4.0)
    """Length of each run, s."""
    window: float | None = eqx.field(static=True, default=None)
    """The energy is averaged over the last ``window`` s of the run; None: the whole run."""
    switch_width: float = eqx.field(static=True, default=4.0)
    """Width w of the smoothed clipped-optimal switch (1 + tanh(s / w)) / 2, (N m)^2, s =
    (f_c - f) f."""
    rate_width: float | None = eqx.field(static=True, default=1e-3)
    """Width of the smoothed stroke-rate modulus xdot tanh(xdot / width) in the Bouc-Wen z
    equation, m/s; None: the exact |xdot|."""
    phases: tuple[float, ...] = eqx.field(
        static=True, default=tuple(k * math.pi / 8 for k in range(8))
    )
    """Phases of the critical mode's cycle at which the runs start, rad (in [0, pi)
    suffice: the loop is odd in its state)."""
    amplitude: float = eqx.field(static=True, default=math.radians(10.0))
    """Tip aileron deflection of the critical mode the initial states are cut from, rad."""
    integrator: Integrator = Integrator(
        rtol=1e-8, atol=1e-10, max_steps=1 << 16, adjoint=diffrax.ForwardMode()
    )
    """The solve: Tsit5 with a PID controller at rtol 1e-8 and atol 1e-10 (on the states:
    m, rad, modal coordinates, V), at most 2^16 steps per run (beyond it the metric is
    NaN), and the adjoint that sets the gradient mode: ``diffrax.ForwardMode()`` (forward,
    ``jax.jvp``/``jax.jacfwd`` through the solve) or
    ``diffrax.RecursiveCheckpointAdjoint(checkpoints=1024)`` (reverse, ``jax.grad``; a run
    takes 2500-5000 steps at the defaults, and one checkpoint per step compiled half as
    fast again and ran no faster)."""
    ceiling: float = eqx.field(static=True, default=DIVERGED_ENERGY_RATIO)
    """Energy ratio E / E0 at which a run is stopped as diverged, making the metric +inf:
    a design whose loop lets the flutter grow that far is no candidate, and integrating
    the stiff damper through ever larger strokes would only exhaust the step bound."""

    @property
    def mode(self) -> str:
        """ "forward" or "reverse": the integrator's adjoint's."""
        return self.integrator.gradient_mode

    @property
    def rtol(self):
        return self.integrator.rtol

    def __check_init__(self):
        if not self.duration > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        if self.window is not None and not 0 < self.window <= self.duration:
            raise ValueError(
                f"window must be in (0, duration = {self.duration!r}] s, got {self.window!r}"
            )
        if not self.switch_width > 0:
            raise ValueError(f"switch_width must be > 0 (N m)^2, got {self.switch_width!r}")
        if self.rate_width is not None and not self.rate_width > 0:
            raise ValueError(f"rate_width must be > 0 m/s or None, got {self.rate_width!r}")
        if len(self.phases) < 1:
            raise ValueError("phases must hold at least one phase")
        if not self.ceiling > 1:
            raise ValueError(f"ceiling must be > 1, got {self.ceiling!r}")
        if not self.amplitude > 0:
            raise ValueError(f"amplitude must be > 0 rad, got {self.amplitude!r}")
        if not isinstance(self.integrator, Integrator):
            raise ValueError(f"integrator must be an Integrator, got {self.integrator!r}")


def positions_and_lever_arm(parameters: Parameters) -> tuple[Array, Array]:
    """The default design variables: (``dampers.positions`` m, ``dampers.lever_arm`` m)."""
    return parameters.dampers.positions, parameters.dampers.lever_arm


def clipped_loop(
    parameters: Parameters, speed: Float[Array, ""], settings: TimeEnergySettings
) -> ClosedLoop:
    """The loop the metric integrates: the plant with modal lag states, MR dampers with the
    smoothed stick-slip under the smoothed clipped-optimal law, its LQG designed at
    ``speed`` (m/s)."""
    scheme = Clipped(width=settings.switch_width, rate_width=settings.rate_width)
    return replace_controller(build_loop(parameters, scheme, "modal"), speed)


def initial_states(
    parameters: Parameters, speed: Float[Array, ""], settings: TimeEnergySettings
) -> Float[Array, "n_runs n_states"]:
    """Plant states the runs start from: Re(v exp(i phi)) for each of ``settings.phases``,
    v the uncontrolled critical eigenvector at ``speed`` (m/s) with its tip aileron
    deflection ``settings.amplitude`` (rad). Phase 0 is
    :func:`harwing_jax.programs.initial_state`. Held fixed: no gradient flows through them."""
    # Stopped before the eigen-solve, which has no derivative to offer: As(U) carries a
    # formal (numerically zero) dependence on the damper positions through the one
    # factorisation that also forms the damper inputs.
    plant = jax.lax.stop_gradient(uncontrolled_plant(parameters))
    lam, vectors = jnp.linalg.eig(plant.state_matrix(jax.lax.stop_gradient(speed)))
    oscillatory = jnp.abs(lam.imag) > 1e-9 * jnp.abs(lam)
    v = vectors[:, jnp.argmax(jnp.where(oscillatory, lam.real, -jnp.inf))]
    v = v / (plant.tip_aileron @ v[plant.q]) * settings.amplitude
    turn = jnp.exp(1j * jnp.asarray(settings.phases, dtype=float))
    return jnp.real(turn[:, None] * v[None, :])


def time_energy_of_loop(
    loop: ClosedLoop,
    speed: Float[Array, ""],
    x0: Float[Array, "n_runs n_states"],
    settings: TimeEnergySettings,
) -> tuple[Float[Array, " n_runs"], Array]:
    """Per run: the structural energy averaged over the window over its initial energy,
    and the number of accepted solver steps; +inf where the energy passed
    ``settings.ceiling`` times its initial value, NaN where the solve failed. ``loop`` is
    integrated as it is (its controller already fixed at ``speed``), its law evaluated
    continuously, from each plant state of ``x0`` with devices and controller at rest."""
    A = loop.plant.state_matrix(speed)
    W = loop.plant.structural_energy_weight()
    t1 = settings.duration
    t0 = t1 - (t1 if settings.window is None else settings.window)
    # Saving only where the window starts and ends: the energy integral is a state, so the
    # trajectory itself is never stored.
    saveat = diffrax.SaveAt(ts=jnp.asarray([t0, t1]))

    def one(x):
        e0 = 0.5 * x @ W @ x

        def field(t, state, args):
            y, _ = state
            return loop.vector_field(t, y, speed, state_matrix=A), 0.5 * y[0] @ W @ y[0] / e0

        def diverged(t, state, args, **kwargs):
            xt = state[0][0]
            return 0.5 * xt @ W @ xt > settings.ceiling * e0

        integrator = settings.integrator
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            integrator.solver,
            0.0,
            t1,
            None,
            (loop.initial_state(x), jnp.zeros(())),
            saveat=saveat,
            stepsize_controller=integrator.controller(),
            adjoint=integrator.adjoint,
            event=diffrax.Event(diverged),
            max_steps=integrator.max_steps,
            throw=False,
        )
        integral = sol.ys[1]
        value = (integral[1] - integral[0]) / (t1 - t0)
        ok = (sol.result == diffrax.RESULTS.successful) & jnp.isfinite(value)
        value = jnp.where(ok, value, jnp.nan)
        value = jnp.where(sol.result == diffrax.RESULTS.event_occurred, jnp.inf, value)
        return value, sol.stats["num_accepted_steps"]

    return jax.vmap(one)(x0)


def time_energy(
    parameters: Parameters, speed: Float[Array, ""], settings: TimeEnergySettings
) -> Float[Array, ""]:
    """The time-domain energy metric (dimensionless) of ``parameters`` with MR dampers
    under the smoothed clipped-optimal law at ``speed`` (m/s): the structural energy
    averaged over the window and over the initial states, each run's divided by its initial
    energy (module docstring). +inf where a run diverged (``settings.ceiling``), NaN where
    one failed. Pure and jittable; differentiable by forward mode
    (``settings.mode = "forward"``) or reverse mode (``"reverse"``), not both."""
    speed = jnp.asarray(speed, dtype=float)
    loop = clipped_loop(parameters, speed, settings)
    x0 = initial_states(parameters, speed, settings)
    values, _ = time_energy_of_loop(loop, speed, x0, settings)
    return jnp.mean(values)


def time_energy_value_and_grad(
    parameters: Parameters,
    speed: Float[Array, ""],
    settings: TimeEnergySettings,
    wrt: Callable[[Parameters], PyTree] = positions_and_lever_arm,
) -> tuple[Float[Array, ""], PyTree]:
    """(:func:`time_energy`, its gradient with respect to the sub-pytree ``wrt(parameters)``,
    in that sub-pytree's structure). ``wrt`` picks nodes of ``parameters`` as
    ``equinox.tree_at`` does, e.g. ``lambda p: (p.dampers.positions, p.dampers.lever_arm)``
    (the default). Jittable with ``wrt`` and ``settings`` closed over.

    ``settings.mode`` (the integrator's adjoint) "forward": one forward-mode pass, its
    tangents batched over every scalar of the sub-pytree; "reverse": the checkpointed
    adjoint. Where the value is
    +inf (diverged) the gradient is zero: the value, not the gradient, says so.
    """
    chosen = jtu.tree_map(lambda a: jnp.asarray(a, dtype=float), wrt(parameters))

    def metric(sub):
        return time_energy(eqx.tree_at(wrt, parameters, sub), speed, settings)

    if settings.mode == "forward":

        def with_value(sub):
            value = metric(sub)
            return value, value

        grad, value = jax.jacfwd(with_value, has_aux=True)(chosen)
        return value, grad
    return jax.value_and_grad(metric)(chosen)


class TimeEnergy(AbstractObjective):
    """:func:`time_energy` as a design objective (dimensionless, minimised), differentiated
    in forward mode. Its status: FOUND where the metric is finite, DIVERGED where a run
    passed the energy ceiling (+inf), SOLVER_FAILED where a run ran out of steps (NaN)."""

    scheme: AbstractScheme
    speed: Float[Array, ""]
    """m/s."""
    settings: TimeEnergySettings = TimeEnergySettings()

    name: ClassVar[str] = "time-energy"
    unit: ClassVar[str] = ""
    maximise: ClassVar[bool] = False
    description: ClassVar[str] = (
        "the same for the MR dampers under the smoothed clipped-optimal law, by diffrax "
        "(minimised)"
    )
    controls: ClassVar[tuple[str, ...]] = ("clipped",)
    needs_state_matrix: ClassVar[bool] = False
    variables: ClassVar[tuple[str, ...]] = ("positions", "lever_arm")
    default_variables: ClassVar[tuple[str, ...]] = ("positions", "lever_arm")
    methods: ClassVar[tuple[str, ...]] = ("adam",)
    # One evaluation costs about a second (8 runs of 4 s and their tangents) where a
    # flutter search costs milliseconds.
    default_starts: ClassVar[int] = 2
    default_steps: ClassVar[int] = 25
    speed_policy: ClassVar[SpeedPolicy] = SpeedPolicy(
        role="the speed where the response energy is measured",
        reference="uncontrolled",
        factor=1.1,
    )

    @property
    def gradient_mode(self) -> str:
        return self.settings.mode

    @classmethod
    def build(cls, scheme: AbstractScheme, search, speed) -> TimeEnergy:
        return cls(scheme, jnp.asarray(float(speed), dtype=float))

    def __call__(self, parameters: Parameters) -> Evaluation:
        value = time_energy(parameters, self.speed, self.settings)
        status = jnp.where(
            jnp.isfinite(value),
            Status.FOUND,
            jnp.where(jnp.isinf(value), Status.DIVERGED, Status.SOLVER_FAILED),
        )
        nan = jnp.full((), jnp.nan)
        return Evaluation(value=value, status=status, flutter_speed=nan, flutter_frequency=nan)
