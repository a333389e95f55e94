"""How diffrax integrates: one object for every time-domain solve of the project (the
closed-loop runs, the energy-only runs of a grid, the damper loop, the design's
time-energy metric).

An :class:`Integrator` holds the solver, the step-size controller (a PID controller at the
tolerances unless one is given), the adjoint and the step bound; the gradient mode follows
from the adjoint (``diffrax.ForwardMode``: forward, ``jax.jvp``/``jax.jacfwd``; any other:
reverse, ``jax.grad``). The defaults are the project's measured choice: Tsit5 with a PI(D)
controller resolves the Bouc-Wen variable's saturation, which is dissipative, bounded and
switches with the stroke rate, more cheaply than an implicit method that factorises a
Jacobian every step (:mod:`harwing_jax.simulate.run`).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
from jaxtyping import ArrayLike

__all__ = ["Integrator"]


class Integrator(eqx.Module):
    """Solver, step-size controller, adjoint and step bound of a diffrax solve."""

    rtol: float | ArrayLike = 1e-8
    """Relative tolerance of the default PID controller (a Python float is a setting;
    an array is traced, so that a new tolerance reuses the compiled program)."""
    atol: float | ArrayLike = 1e-10
    """Absolute tolerance, in the units of the states (m, rad, modal coordinates, V)."""
    solver: diffrax.AbstractSolver = diffrax.Tsit5()
    adjoint: diffrax.AbstractAdjoint = diffrax.RecursiveCheckpointAdjoint()
    max_steps: int = eqx.field(static=True, default=4096)
    """Solver steps per solve, or per stretch where the caller says so (a sample period of
    a run, a cycle of the damper loop)."""
    pcoeff: float = eqx.field(static=True, default=0.0)
    icoeff: float = eqx.field(static=True, default=1.0)
    """The default controller's proportional and integral coefficients (diffrax's)."""
    stepsize_controller: diffrax.AbstractStepSizeController | None = None
    """None: a PID controller at ``rtol``/``atol`` with ``pcoeff``/``icoeff``."""

    def controller(self) -> diffrax.AbstractStepSizeController:
        if self.stepsize_controller is not None:
            return self.stepsize_controller
        return diffrax.PIDController(
            rtol=self.rtol, atol=self.atol, pcoeff=self.pcoeff, icoeff=self.icoeff
        )

    @property
    def gradient_mode(self) -> str:
        """ "forward" under ``diffrax.ForwardMode``, else "reverse"."""
        return "forward" if isinstance(self.adjoint, diffrax.ForwardMode) else "reverse"
