"""What a damper design is judged by: pure, jittable objectives of the parameters, each with
an exact gradient and a status that says whether its value means anything.

- :class:`FlutterSpeed`: the passive flutter speed, m/s (maximised). Differentiable by the
  implicit function theorem at the crossing (:mod:`harwing_jax.analysis.flutter`); its
  gradient has kinks where the critical branch switches, as the flutter speed itself does.
- :class:`FlutterMargin`: a Kreisselmeier-Steinhauser lower bound of the least damping
  ratio of every oscillatory branch at every speed of a grid up to a target (maximised;
  >= 0 means no flutter on the grid). Smooth where the flutter speed has kinks: the usual
  way gradient-based aircraft design constrains flutter.
- :class:`LyapunovEnergy`: the structural energy of the free response, integrated over
  time and averaged over impulsive initial conditions of equal modal energy, over the
  initial energy
  (seconds, minimised): trace(P X0) / trace(W X0) with A^T P + P A + W = 0, the standard
  optimal-damping criterion, at one speed.

Each is called as ``objective(parameters) -> Evaluation``; a design optimiser differentiates
``Evaluation.value`` with respect to the variables it moves.
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..analysis import critical_point
from ..analysis.criteria import RESOLUTION_FACTOR, is_oscillatory
from ..analysis.flutter import implicit_crossing, no_grad
from ..analysis.spectrum import probe
from ..control import AbstractScheme
from ..control.sign_function import lyapunov_solve
from ..params import Parameters
from ..programs import SearchRange, flutter_loop, flutter_point
from ..status import Status

__all__ = [
    "AbstractObjective",
    "Evaluation",
    "FlutterMargin",
    "FlutterSpeed",
    "LyapunovEnergy",
    "SpeedPolicy",
    "ks_max",
    "margin_speeds",
]


class Evaluation(eqx.Module):
    """One objective at one design."""

    value: Float[Array, ""]
    """In the objective's own unit (:attr:`AbstractObjective.unit`)."""
    status: Int[Array, ""]
    """A :class:`~harwing_jax.status.Status`: FOUND where ``value`` is meaningful."""
    flutter_speed: Float[Array, ""]
    """m/s where the objective finds it on the way (NaN otherwise); not differentiated."""
    flutter_frequency: Float[Array, ""]
    """rad/s at that flutter point (NaN otherwise); not differentiated."""

    @property
    def ok(self) -> Bool[Array, ""]:
        return (self.status == Status.FOUND) & jnp.isfinite(self.value)


class SpeedPolicy(eqx.Module):
    """What an objective's ``speed`` is and where its default comes from."""

    role: str = eqx.field(static=True)
    """What the speed is to the objective, in words, for messages and help."""
    reference: str = eqx.field(static=True)
    """The flutter speed the default is a multiple of: "uncontrolled" (the wing without
    dampers) or "configured" (the configured design closed by the objective's control)."""
    factor: float = eqx.field(static=True)
    """The default speed is this times the reference flutter speed."""
    above_search_min: bool = eqx.field(static=True, default=False)
    """Whether the speed must exceed ``flutter.speed_min`` (a grid from there up to it)."""


class AbstractObjective(eqx.Module):
    """An objective of the parameters, closed by ``scheme``, and its policy: the defaults
    and limits of an optimisation request that asks for it (what ``harwing optimize`` and
    :func:`harwing_jax.optimize` fill in where the user says nothing).

    A new objective is one subclass with these class variables, ``build`` and
    ``__call__`` (and ``evaluate`` where it can be warm-started), and one line in
    :data:`harwing_jax.design.registry.OBJECTIVES`."""

    scheme: eqx.AbstractVar[AbstractScheme]

    name: ClassVar[str]
    unit: ClassVar[str]
    maximise: ClassVar[bool]
    description: ClassVar[str] = ""
    """One line for ``--help``."""
    floor: ClassVar[float] = 0.0
    """The optimiser's relative tests compare changes with max(|value|, floor)."""
    controls: ClassVar[tuple[str, ...]] = ("passive",)
    """Schemes the objective closes the loop with; the first is the default."""
    variables: ClassVar[tuple[str, ...]] = ("positions", "viscous_size")
    """Variables it may move (:data:`~harwing_jax.design.VARIABLES`)."""
    default_variables: ClassVar[tuple[str, ...]] = ("positions", "viscous_size")
    methods: ClassVar[tuple[str, ...]] = ("sqp", "adam")
    """Optimisers that suit it (:data:`~harwing_jax.design.METHODS`); the first is the
    default."""
    default_starts: ClassVar[int] = 8
    """Spread starts (the configured design and a Latin hypercube), before the edges."""
    default_steps: ClassVar[int] = 100
    speed_policy: ClassVar[SpeedPolicy | None] = None
    """None: the objective takes no speed."""
    needs_state_matrix: ClassVar[bool] = True
    """Whether its schemes are linear (a flutter search); else they run in time."""
    reports_flutter_point: ClassVar[bool] = False
    """Whether an evaluation's status and ``flutter_speed`` are the flutter point's (the
    objective is the flutter search itself), so verifying it verifies the flutter speed."""
    serves_target_speed: ClassVar[bool] = False
    """Whether it serves problem (b), the least size with no flutter below a target."""

    @property
    def gradient_mode(self) -> str:
        """How the optimiser differentiates the value: "reverse" or "forward" (jax.jacfwd)."""
        return "reverse"

    @classmethod
    def build(cls, scheme: AbstractScheme, search: SearchRange, speed) -> AbstractObjective:
        """The objective of a request: its scheme, the flutter search range, its speed
        (m/s, or None where ``speed`` is None)."""
        raise NotImplementedError

    def __call__(self, parameters: Parameters) -> Evaluation:
        raise NotImplementedError

    def evaluate(self, parameters: Parameters, hint: Evaluation) -> Evaluation:
        """The objective near a design evaluated before (``hint``, its evaluation there):
        what an optimiser calls at every step. By default, the objective afresh."""
        del hint
        return self(parameters)


def ks_max(g: Float[Array, " n"], mask: Bool[Array, " n"], rho: Float[Array, ""]):
    """Kreisselmeier-Steinhauser aggregate of the masked entries of g: a smooth upper bound
    of their maximum, within log(count)/rho of it."""
    top = jax.lax.stop_gradient(jnp.max(jnp.where(mask, g, -jnp.inf)))
    terms = jnp.where(mask, jnp.exp(rho * (g - top)), 0.0)
    return top + jnp.log(jnp.sum(terms)) / rho


class FlutterSpeed(AbstractObjective):
    """The flutter speed of the closed loop in ``search``, m/s.

    :meth:`evaluate` warm-starts from the previous flutter point: a few Newton steps on the
    largest real part of the oscillatory eigenvalues from the previous speed, accepted only
    if they converge onto an upward crossing of a branch at the previous frequency (within
    ``WARM_FREQUENCY``) with every oscillatory branch stable a little below it; otherwise
    the full search runs. The optimiser's reported designs are checked by a full search."""

    scheme: AbstractScheme
    search: SearchRange

    WARM_STEPS: ClassVar[int] = 4
    WARM_FREQUENCY: ClassVar[float] = 0.05
    """Largest relative change of the critical frequency the warm start accepts."""
    WARM_BELOW: ClassVar[tuple[float, ...]] = (0.97, 0.9)
    """Speeds, as fractions of the crossing, where every branch must be stable: a hump
    mode rising through zero below the tracked crossing is caught there or by the full
    search that verifies every reported design."""

    name: ClassVar[str] = "flutter-speed"
    unit: ClassVar[str] = "m/s"
    maximise: ClassVar[bool] = True
    description: ClassVar[str] = "the passive flutter speed (m/s, maximised)"
    reports_flutter_point: ClassVar[bool] = True
    serves_target_speed: ClassVar[bool] = True

    @classmethod
    def build(cls, scheme, search, speed) -> FlutterSpeed:
        return cls(scheme, search)

    def __call__(self, parameters: Parameters) -> Evaluation:
        cp = flutter_point(parameters, self.scheme, self.search)
        return Evaluation(
            value=cp.flutter_speed,
            status=cp.flutter_status,
            flutter_speed=jax.lax.stop_gradient(cp.flutter_speed),
            flutter_frequency=jax.lax.stop_gradient(cp.flutter_frequency),
        )

    def warm_start(self, loop, hint: Evaluation):
        """(speed, eigenvalue, accepted) of Newton from the hint's flutter point."""

        def largest(U):
            p = probe(loop, U)
            k = jnp.argmax(jnp.where(p.upper, p.eigenvalues.real, -jnp.inf))
            return p.eigenvalues[k], p.rates[k], p.resolution[k], jnp.any(p.upper)

        def newton(_, carry):
            U, _, _ = carry
            lam, rate, _, _ = largest(U)
            step = -lam.real / rate.real
            # Kept inside the search and within a fifth of the speed: a far step means the
            # branch is not the one the hint found.
            step = jnp.clip(step, -0.2 * U, 0.2 * U)
            U_new = jnp.clip(U + step, self.search.speed_min, self.search.speed_max)
            return U_new, lam, jnp.abs(step)

        U0 = jnp.where(hint.ok, hint.flutter_speed, self.search.speed_min)
        zero = jnp.zeros((), complex)
        U, _, step = jax.lax.fori_loop(0, self.WARM_STEPS, newton, (U0, zero, jnp.inf))
        lam, rate, res, any_upper = largest(U)
        stable_below = jnp.asarray(True)
        for fraction in self.WARM_BELOW:
            below, _, res_below, _ = largest(fraction * U)
            stable_below &= below.real < -RESOLUTION_FACTOR * res_below
        omega0 = hint.flutter_frequency
        accepted = (
            hint.ok
            & any_upper
            & (step <= 1e-10 * U)
            & (jnp.abs(lam.real) <= RESOLUTION_FACTOR * res)
            & (rate.real > 0)
            & (jnp.abs(lam.imag - omega0) <= self.WARM_FREQUENCY * jnp.abs(omega0))
            & stable_below
            & (U > self.search.speed_min)
            & (U < self.search.speed_max)
        )
        return U, lam, accepted

    def evaluate(self, parameters: Parameters, hint: Evaluation) -> Evaluation:
        loop = flutter_loop(parameters, self.scheme)
        frozen = no_grad(loop)
        U_warm, lam_warm, accepted = self.warm_start(frozen, hint)

        def full(_):
            cp = critical_point(
                frozen, self.search.speed_min, self.search.speed_max, self.search.n_speeds
            )
            lam = jnp.where(cp.found, 1j * cp.flutter_frequency, jnp.nan)
            return cp.flutter_speed, lam, cp.flutter_status

        def warm(_):
            return U_warm, lam_warm, jnp.asarray(Status.FOUND)

        # Nothing here is differentiated: the search's result enters the implicit
        # derivative below as a constant, whichever branch found it.
        U, lam, status = jax.lax.cond(accepted, warm, full, None)
        # Where nothing is found the implicit derivative is taken at a harmless stand-in
        # and its value replaced by NaN: a NaN inside would reach the gradient of a
        # jnp.where that discards it (0 x NaN), and the status says what happened.
        found = status == Status.FOUND
        speed, omega = implicit_crossing(
            loop, jnp.where(found, U, self.search.speed_min), jnp.where(found, lam, 1j)
        )
        speed = jnp.where(found, speed, jnp.nan)
        omega = jnp.where(found, omega, jnp.nan)
        return Evaluation(
            value=speed,
            status=status,
            flutter_speed=jax.lax.stop_gradient(speed),
            flutter_frequency=jax.lax.stop_gradient(omega),
        )


MARGIN_PROBES_PER_DECADE = 16
"""Speeds per decade of the margin's grid (a ratio of 1.155 between neighbours): a flutter
crossing below the upper speed falls within 16 % of a grid speed, wherever it lies."""
MARGIN_MIN_SPEEDS = 16


def margin_speeds(speed_min: float, speed_max: float) -> int:
    """How many speeds the margin's geometric grid from ``speed_min`` to ``speed_max`` takes:
    at least MARGIN_MIN_SPEEDS and MARGIN_PROBES_PER_DECADE per decade, so that a wide
    range is looked at as closely as a narrow one (16 equally spaced speeds up to 1e6 m/s
    stepped over a crossing at 13 m/s)."""
    decades = math.log10(speed_max) - math.log10(speed_min)
    return max(MARGIN_MIN_SPEEDS, math.ceil(MARGIN_PROBES_PER_DECADE * decades) + 1)


class FlutterMargin(AbstractObjective):
    """KS lower bound of the least damping ratio -Re(lambda)/|lambda| of the oscillatory
    eigenvalues at ``n_speeds`` geometrically spaced speeds from ``speed_min`` to
    ``target_speed`` (dimensionless; >= 0: no flutter on the grid; :func:`margin_speeds`
    sets the count)."""

    scheme: AbstractScheme
    speed_min: Float[Array, ""]
    """m/s, > 0."""
    target_speed: Float[Array, ""]
    """m/s, > speed_min: the speed below which the design must not flutter."""
    rho: Float[Array, ""]
    """KS sharpness, > 0: the bound lies within log(count)/rho of the least damping ratio."""
    n_speeds: int = eqx.field(static=True, default=MARGIN_MIN_SPEEDS)

    name: ClassVar[str] = "margin"
    unit: ClassVar[str] = ""
    maximise: ClassVar[bool] = True
    description: ClassVar[str] = (
        "a KS lower bound of the least damping ratio of every oscillatory branch up to "
        "--speed (maximised; >= 0: no flutter below it)"
    )
    floor: ClassVar[float] = 1e-2  # a damping ratio of 1 %: the margin may pass through 0
    speed_policy: ClassVar[SpeedPolicy] = SpeedPolicy(
        role="the margin's upper speed",
        reference="configured",
        factor=1.1,
        above_search_min=True,
    )
    RHO: ClassVar[float] = 200.0
    """KS sharpness: within log(count)/200 (about 0.03) of the least damping ratio."""

    @classmethod
    def build(cls, scheme, search, speed) -> FlutterMargin:
        lo = float(search.speed_min)
        return cls(
            scheme,
            jnp.asarray(lo),
            jnp.asarray(float(speed)),
            jnp.asarray(cls.RHO),
            margin_speeds(lo, float(speed)),
        )

    def __call__(self, parameters: Parameters) -> Evaluation:
        loop = flutter_loop(parameters, self.scheme)
        speeds = jnp.geomspace(self.speed_min, self.target_speed, self.n_speeds)
        # One eigen-solve per speed, in sequence: the memory of one, as in the searches.
        eigs = jax.lax.map(lambda U: jnp.linalg.eigvals(loop.state_matrix(U)), speeds)
        eigs = eigs.reshape(-1)
        # Which eigenvalues are oscillatory is a decision, not a differentiable quantity.
        mask = jax.lax.stop_gradient(is_oscillatory(eigs) & (eigs.imag > 0))
        safe = jnp.where(mask, eigs, 1.0 + 1.0j)
        negative_damping = safe.real / jnp.abs(safe)
        value = -ks_max(negative_damping, mask, self.rho)
        finite = jnp.all(jnp.isfinite(eigs))
        status = jnp.where(finite, Status.FOUND, Status.NON_FINITE)
        nan = jnp.full((), jnp.nan)
        return Evaluation(value=value, status=status, flutter_speed=nan, flutter_frequency=nan)


def equal_energy_covariance(plant, n_controller: int) -> Float[Array, "n n"]:
    """Covariance of initial states that set every mode moving with the same mean kinetic
    energy from rest (an impulse on each, as a gust gives), the lag and controller states
    at rest: blkdiag(0, M^-1, 0) / N, so that E[x0^T W x0] = 1 (W = blkdiag(K, M, 0), twice
    the energy). Velocities, not displacements: a rigid aileron shape has no stiffness,
    so K^-1 need not exist."""
    M = plant.structural_mass
    nq = M.shape[0]
    n = plant.n_states + n_controller
    return jnp.zeros((n, n)).at[plant.qdot, plant.qdot].set(jnp.linalg.inv(M) / nq)


class LyapunovEnergy(AbstractObjective):
    """The time integral of the structural energy of the free response at ``speed``, over
    its initial value, averaged over equal-energy impulsive initial states (s). Infinite,
    with status UNSTABLE_AT_MIN, where the closed loop is not stable at ``speed``."""

    scheme: AbstractScheme
    speed: Float[Array, ""]
    """m/s, > 0."""

    name: ClassVar[str] = "energy"
    unit: ClassVar[str] = "s"
    maximise: ClassVar[bool] = False
    description: ClassVar[str] = (
        "the time integral of the free response's energy over its initial value at "
        "--speed (s, minimised)"
    )
    speed_policy: ClassVar[SpeedPolicy] = SpeedPolicy(
        role="the speed where the response energy is measured",
        reference="uncontrolled",
        factor=1.1,
    )

    @classmethod
    def build(cls, scheme, search, speed) -> LyapunovEnergy:
        return cls(scheme, jnp.asarray(float(speed)))

    def __call__(self, parameters: Parameters) -> Evaluation:
        loop = flutter_loop(parameters, self.scheme)
        A = loop.state_matrix(self.speed)
        plant = loop.plant
        n = A.shape[0]
        W = (
            jnp.zeros((n, n))
            .at[: plant.n_states, : plant.n_states]
            .set(plant.structural_energy_weight())
        )
        X0 = equal_energy_covariance(plant, n - plant.n_states)
        stable = jnp.max(jnp.linalg.eigvals(jax.lax.stop_gradient(A)).real) < 0
        # The sign-function solver needs a Hurwitz matrix: an unstable design is given a
        # stable stand-in, so that no NaN reaches the gradient of the branch not taken.
        A_safe = jnp.where(stable, A, -jnp.eye(n))
        P = lyapunov_solve(A_safe, W, jnp.ones((n,)))
        value = jnp.where(stable, jnp.trace(P @ X0) / jnp.trace(W @ X0), jnp.inf)
        status = jnp.where(stable, Status.FOUND, Status.UNSTABLE_AT_MIN)
        nan = jnp.full((), jnp.nan)
        return Evaluation(value=value, status=status, flutter_speed=nan, flutter_frequency=nan)
