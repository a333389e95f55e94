"""The interface of a controller: what commands the hinge devices.

A controller reads the plant state X (a full-state law uses it as it is; an output-feedback
law such as LQG reads ``plant.measurement() @ X``, the sensors of docs/conventions.md §7), its
own states and, if it declares ``reads_moment``, the hinge moments the devices apply (the
measured damper forces of Dyke's clipped-optimal law). It returns one command per damper, in
the unit its device expects (V for an MR damper, N m for an ideal actuator).

The linear analysis needs :meth:`linear`, the controller as a linear system from (X, u) to
the command; the time domain needs :meth:`command` and :meth:`state_rate`.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..model import Plant

__all__ = ["AbstractController", "LinearController", "NoControl", "StaticGain"]


class LinearController(eqx.Module):
    """xc' = A xc + Bx X + Bu u,  command = C xc + Dx X  (u: the applied hinge moments)."""

    A: Float[Array, "n_c n_c"]
    Bx: Float[Array, "n_c n_states"]
    Bu: Float[Array, "n_c n_dampers"]
    C: Float[Array, "n_dampers n_c"]
    Dx: Float[Array, "n_dampers n_states"]


class AbstractController(eqx.Module):
    """Base class of every controller: :class:`NoControl` and :class:`StaticGain` here,
    the LQG in :mod:`.lqg`, the MR voltage laws in :mod:`.voltage_controllers`."""

    reads_moment: ClassVar[bool]
    """Whether :meth:`command` needs the hinge moments the devices apply."""
    sampled: ClassVar[bool] = False
    """Whether the time domain evaluates :meth:`command` at sample instants and holds it
    (a digital, switching law) instead of inside the solver's right-hand side."""

    @abc.abstractmethod
    def n_states(self, plant: Plant) -> int:
        """Number of controller states (0 for a static law)."""

    def initial_state(self, plant: Plant) -> Float[Array, " n_c"]:
        return jnp.zeros((self.n_states(plant),))

    @abc.abstractmethod
    def command(
        self,
        plant: Plant,
        speed: Float[Array, ""],
        x: Float[Array, " n_states"],
        state: Float[Array, " n_c"],
        moment: Float[Array, " n_dampers"] | None,
    ) -> Float[Array, " n_dampers"]:
        """The command to each device."""

    @abc.abstractmethod
    def state_rate(
        self,
        plant: Plant,
        speed: Float[Array, ""],
        x: Float[Array, " n_states"],
        state: Float[Array, " n_c"],
        moment: Float[Array, " n_dampers"],
    ) -> Float[Array, " n_c"]:
        """Time derivative of the controller states, given the applied hinge moments."""

    def linear(self, plant: Plant, speed: Float[Array, ""]) -> LinearController | None:
        """The controller as a linear system at ``speed``, or None if it is nonlinear."""
        return None

    def desired_moment(
        self,
        plant: Plant,
        speed: Float[Array, ""],
        x: Float[Array, " n_states"],
        state: Float[Array, " n_c"],
    ) -> Float[Array, " n_dampers"]:
        """The hinge moments (N m) the law would apply with ideal actuators (what a
        semi-active law tracks); zero for a law without such a target."""
        return jnp.zeros((plant.n_dampers,))

    def at_speed(self, plant: Plant, speed: Float[Array, ""]) -> AbstractController:
        """The controller with its design fixed at ``speed`` (m/s).

        A controller whose design depends on the airspeed (an LQG scheduled on it) returns a
        fixed one here, so that a time-domain run, which holds the speed constant, solves its
        design equations (Riccati) once instead of in every evaluation of its right-hand
        side. A controller with nothing to design returns itself."""
        return self


class NoControl(AbstractController):
    """Commands nothing: every device gets zero."""

    reads_moment: ClassVar[bool] = False

    def n_states(self, plant):
        return 0

    def command(self, plant, speed, x, state, moment):
        return jnp.zeros((plant.n_dampers,))

    def state_rate(self, plant, speed, x, state, moment):
        return state

    def linear(self, plant, speed):
        n, nd = plant.n_states, plant.n_dampers
        return _static(jnp.zeros((nd, n)), nd)


class StaticGain(AbstractController):
    """Full-state feedback, command = -K X (an LQR gain, say)."""

    gain: Float[Array, "n_dampers n_states"]
    """K."""

    reads_moment: ClassVar[bool] = False

    def n_states(self, plant):
        return 0

    def command(self, plant, speed, x, state, moment):
        return -self.gain @ x

    def state_rate(self, plant, speed, x, state, moment):
        return state

    def linear(self, plant, speed):
        return _static(-self.gain, plant.n_dampers)


def _static(dx: Float[Array, "n_dampers n_states"], nd: int) -> LinearController:
    n = dx.shape[1]
    return LinearController(
        A=jnp.zeros((0, 0)),
        Bx=jnp.zeros((0, n)),
        Bu=jnp.zeros((0, nd)),
        C=jnp.zeros((nd, 0)),
        Dx=dx,
    )
