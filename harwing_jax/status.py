"""One enumeration for every numerical outcome: flutter searches, time-domain runs, Riccati
designs, the damper loop and the design optimisers' stops.

Programs return a ``Status`` as an integer array (so that it vmaps and crosses ``jax.jit``);
reports turn it back into a :class:`Status` and its :attr:`~Status.message`. A program asked
to ``throw`` raises at run time with :func:`error_if` (``equinox.error_if`` under the hood,
so it works under ``jit`` and ``vmap``); otherwise the status travels in the result and the
caller decides. Whether an outcome is an answer (``stable in the range``) or a failure
(``not converged``) is :attr:`Status.is_failure`; the command line maps failures to its exit
code 3 in one place (:func:`harwing_jax.edges.cli.common.exit_code`).
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Int, PyTree

__all__ = ["RESOLVED_DIGITS", "Status", "divergence_message", "error_if"]

RESOLVED_DIGITS = 8
"""A crossing is found only if float64 places it to this many significant digits."""


class Status(enum.IntEnum):
    """What a program came to; :attr:`message` says it in words."""

    FOUND = 0
    """A flutter or divergence point was found; a run or design succeeded."""
    STABLE_IN_RANGE = 1
    UNSTABLE_AT_MIN = 2
    NON_FINITE = 3
    NO_CROSSING = 4
    UNRESOLVED = 5
    NOT_CONVERGED = 6
    SOLVER_FAILED = 7
    """An ODE solve hit its step limit or produced a non-finite state."""
    DIVERGED = 8
    """A run's energy grew past its stop ratio; it was stopped there (an answer, not a
    failure: the run is unstable)."""
    DESIGN_FAILED = 9
    """A Riccati equation (LQR or Kalman design) has no stabilising solution there."""
    CONVERGED = 10
    """A design optimiser's start reached a KKT point."""
    STEP_LIMIT = 11
    NO_DESCENT = 12
    STALLED = 13
    NO_OBJECTIVE = 14
    INVALID_INPUT = 15
    """A program was given parameters or a search range outside its domain (the ranges the
    configuration layer enforces); :func:`harwing_jax.programs.invalid_field` names it."""

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def is_failure(self) -> bool:
        """A numerical failure, as opposed to an answer such as "stable in the range"."""
        return self in _FAILURES


_FAILURES = frozenset(
    {
        Status.NON_FINITE,
        Status.NOT_CONVERGED,
        Status.SOLVER_FAILED,
        Status.DESIGN_FAILED,
        Status.INVALID_INPUT,
    }
)

_MESSAGES = {
    Status.FOUND: "found",
    Status.STABLE_IN_RANGE: "no crossing into Re > 0 in the searched speed range",
    Status.UNSTABLE_AT_MIN: "already unstable at the lowest searched speed",
    Status.NON_FINITE: "non-finite eigenvalues in the searched speed range",
    Status.NO_CROSSING: "the largest oscillatory real part jumps through zero without a "
    "crossing (an unstable real pair turning complex), so no flutter point is defined",
    Status.UNRESOLVED: "float64 eigen-analysis cannot place the crossing to "
    f"{RESOLVED_DIGITS} digits (the model's time scales span too many decades)",
    Status.NOT_CONVERGED: "the refinement of the crossing did not converge",
    Status.SOLVER_FAILED: "the ODE solver failed (its step limit or a non-finite state)",
    Status.DIVERGED: "the run diverged (its energy passed the stop ratio) and was stopped",
    Status.DESIGN_FAILED: "a Riccati equation has no stabilising solution (the LQR or "
    "Kalman design failed)",
    Status.CONVERGED: "a KKT point: the projected gradient is below gtol, every active "
    "bound's multiplier of the right sign",
    Status.STEP_LIMIT: "the step limit came before a KKT point",
    Status.NO_DESCENT: "no step along the search direction improves the objective (a kink "
    "of the flutter speed, where two branches cross at once, or the end of float64's "
    "resolution)",
    Status.STALLED: "the best objective improved by less than ftol over the last patience steps",
    Status.NO_OBJECTIVE: "the start has no objective value (no flutter point in range, an "
    "unstable loop or a failed run)",
    Status.INVALID_INPUT: "a parameter or the search range lies outside its allowed range "
    "(harwing_jax.programs.invalid_field names which)",
}

_DIVERGENCE_NO_CROSSING = (
    "a real root passes through zero from above (a static instability ending, not "
    "starting), so no divergence speed is defined"
)


def divergence_message(status: Status) -> str:
    """:attr:`Status.message` as it reads for a divergence search."""
    status = Status(status)
    return _DIVERGENCE_NO_CROSSING if status == Status.NO_CROSSING else status.message


def error_if(x: PyTree, status: Int[Array, ""]) -> PyTree:
    """``x``, raising at run time if ``status`` is a failure, with the failure's message.
    Works under ``jit`` and ``vmap`` (``equinox.branched_error_if``)."""
    failures = sorted(_FAILURES)
    hits = jnp.stack([status == s for s in failures])
    return eqx.branched_error_if(
        x, jnp.any(hits, axis=0), jnp.argmax(hits, axis=0), [s.message for s in failures]
    )
