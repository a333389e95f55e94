"""Voltage laws for MR dampers: Dyke's clipped-optimal law and a constant voltage.

Clipped-optimal (Dyke et al. 1996; Eq. 24, docs/conventions.md §7): each damper's voltage is
switched to ``v_max`` when its measured hinge moment f_j and the LQG's desired moment f_cj
satisfy (f_cj - f_j) f_j > 0, i.e. when the damper should push harder in the direction it
already pushes, and to zero otherwise. The hard Heaviside is the reported law; a smoothed one,
H_w(s) = (1 + tanh(s / w)) / 2 with an explicit width w in (N m)^2, gives gradients.

A digital controller evaluates the law at sample instants and holds the voltage in between;
the time domain (:mod:`harwing_jax.simulate`) does exactly that for a controller with
``sampled = True``, because a Heaviside evaluated inside an adaptive solver's right-hand side
chatters about its switching surface and stalls the step-size control.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..model import Plant
from .base import AbstractController

__all__ = ["ClippedOptimal", "ConstantVoltage"]


class ClippedOptimal(AbstractController):
    """v_j = v_max H((f_cj - f_j) f_j), f_c the desired moments of an LQG controller."""

    lqg: AbstractController
    """The LQG design (its states are this law's states: the estimate xhat)."""
    v_max: Float[Array, ""]
    """Voltage when switched on, V."""
    width: Float[Array, ""] | None = None
    """Smoothing width of H in (N m)^2; None is the hard switch."""

    reads_moment: ClassVar[bool] = True
    sampled: ClassVar[bool] = True

    def n_states(self, plant):
        return self.lqg.n_states(plant)

    def at_speed(self, plant, speed):
        return dataclasses.replace(self, lqg=self.lqg.at_speed(plant, speed))

    def switch(self, desired, measured):
        """H((f_c - f) f), hard or smoothed."""
        s = (desired - measured) * measured
        if self.width is None:
            return jnp.where(s > 0, 1.0, 0.0)
        return 0.5 * (1.0 + jnp.tanh(s / self.width))

    def desired_moment(self, plant, speed, x, state):
        return self.lqg.desired_moment(plant, speed, x, state)

    def command(self, plant, speed, x, state, moment):
        desired = self.desired_moment(plant, speed, x, state)
        return self.v_max * self.switch(desired, moment)

    def state_rate(self, plant, speed, x, state, moment):
        # The estimator is fed the moments the dampers actually apply, not the desired ones.
        return self.lqg.state_rate(plant, speed, x, state, moment)


class ConstantVoltage(AbstractController):
    """Every damper held at one voltage: 0 V (``mr-off``) or v_max (``mr-on``)."""

    voltage: Float[Array, ""]
    """V."""

    reads_moment: ClassVar[bool] = False

    def n_states(self, plant: Plant) -> int:
        return 0

    def command(self, plant, speed, x, state, moment):
        return jnp.full((plant.n_dampers,), self.voltage)

    def state_rate(self, plant, speed, x, state, moment):
        return state
