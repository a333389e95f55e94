"""The interface of a hinge device: what sits at each damper station and pushes on the aileron.

A device turns the hinge motion it sees at its station (deflection beta(y_Dj) in rad and rate
in rad/s), its own internal states and a command into a hinge moment (N m, trailing edge down,
the sign of Eq. 20's f_D). All methods act on every damper at once: arrays carry a leading
``n_dampers`` axis. A device is a pytree: its parameters are differentiable leaves.

The linear analysis (flutter speed from closed-loop eigenvalues) needs :meth:`linear_gains`;
the time domain needs :meth:`moment` and :meth:`state_rate`. A device whose moment depends
directly on the command (an ideal actuator) declares ``feedthrough = True``, so that a closed
loop can refuse a controller that would need the moment to form the command (an algebraic
loop).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["AbstractHingeDevice", "HingeGains", "NoDevice"]


class HingeGains(eqx.Module):
    """A linear device, per damper: moment = -stiffness beta - damping beta_dot + command_gain
    command."""

    stiffness: Float[Array, " n_dampers"]
    """N m/rad."""
    damping: Float[Array, " n_dampers"]
    """N m s/rad."""
    command_gain: Float[Array, " n_dampers"]
    """Hinge moment per unit command."""


class AbstractHingeDevice(eqx.Module):
    """Base class of every hinge device (viscous damper, MR damper, ideal actuator)."""

    n_states: ClassVar[int]
    """Internal states per damper (0 for a viscous damper)."""
    feedthrough: ClassVar[bool]
    """Whether the moment depends directly on the command at the same instant."""

    def initial_state(self, n_dampers: int) -> Float[Array, "n_dampers n_states"]:
        """Internal states at rest (before any motion), one row per damper: zeros unless a
        device says otherwise."""
        return jnp.zeros((n_dampers, self.n_states))

    @abc.abstractmethod
    def moment(
        self,
        deflection: Float[Array, " n_dampers"],
        rate: Float[Array, " n_dampers"],
        state: Float[Array, "n_dampers n_states"],
        command: Float[Array, " n_dampers"],
    ) -> Float[Array, " n_dampers"]:
        """Hinge moment on the aileron, N m (trailing edge down)."""

    @abc.abstractmethod
    def state_rate(
        self,
        deflection: Float[Array, " n_dampers"],
        rate: Float[Array, " n_dampers"],
        state: Float[Array, "n_dampers n_states"],
        command: Float[Array, " n_dampers"],
    ) -> Float[Array, "n_dampers n_states"]:
        """Time derivative of the internal states."""

    def linear_gains(self, n_dampers: int) -> HingeGains | None:
        """The device as a linear hinge element, or None if it is nonlinear (then only the
        time domain can judge its effect)."""
        return None


class NoDevice(AbstractHingeDevice):
    """No hinge device at all: the dampers' stations carry nothing (moment zero)."""

    n_states: ClassVar[int] = 0
    feedthrough: ClassVar[bool] = False

    def moment(self, deflection, rate, state, command):
        return jnp.zeros_like(rate)

    def state_rate(self, deflection, rate, state, command):
        return state

    def linear_gains(self, n_dampers):
        zero = jnp.zeros((n_dampers,))
        return HingeGains(stiffness=zero, damping=zero, command_gain=zero)
