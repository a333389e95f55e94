"""An ideal hinge actuator: it applies the commanded hinge moment, exactly and at once.

The upper bound of what any device at a damper station can do (docs/conventions.md §7:
active LQG with ideal actuators is reported beside the passive and semi-active schemes). It
has no dynamics, no force limit and no stroke limit; its moment is its command, so it has a
direct feedthrough.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from .base import AbstractHingeDevice, HingeGains

__all__ = ["IdealActuator"]


class IdealActuator(AbstractHingeDevice):
    """moment = command (N m, trailing edge down) at each station; no states."""

    n_states: ClassVar[int] = 0
    feedthrough: ClassVar[bool] = True

    def moment(self, deflection, rate, state, command):
        return command

    def state_rate(self, deflection, rate, state, command):
        return state

    def linear_gains(self, n_dampers):
        zero = jnp.zeros((n_dampers,))
        return HingeGains(stiffness=zero, damping=zero, command_gain=jnp.ones((n_dampers,)))
