"""Passive viscous hinge dampers: f_j = -C_D,j beta_dot(y_Dj) (Eq. 25, read modally)."""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .base import AbstractHingeDevice, HingeGains

__all__ = ["ViscousDamper"]


class ViscousDamper(AbstractHingeDevice):
    """A linear dashpot on the hinge at each station; it has no states and takes no command."""

    size: Float[Array, " n_dampers"]
    """C_D of each damper, N m s/rad."""

    n_states: ClassVar[int] = 0
    feedthrough: ClassVar[bool] = False

    def moment(self, deflection, rate, state, command):
        return -self.size * rate

    def state_rate(self, deflection, rate, state, command):
        return state

    def linear_gains(self, n_dampers):
        zero = jnp.zeros_like(self.size)
        return HingeGains(stiffness=zero, damping=self.size, command_gain=zero)
