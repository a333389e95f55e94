"""Feedback laws that close the loop around the aeroelastic plant.

A controller is a pytree with ``closed_loop_matrix(plant, speed)``; :class:`ClosedLoop` pairs
it with a plant so that the flutter machinery, which only asks for ``state_matrix(speed)``,
treats open and closed loops alike. Static gains close as As(U) - B_D K(U); dynamic
controllers (LQG, in a later layer) return the larger augmented matrix instead.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .aeroelastic import Aeroelastic, assemble
from .params import Config

__all__ = [
    "CONTROLS",
    "ClosedLoop",
    "Uncontrolled",
    "ViscousHingeDampers",
    "check_control",
    "make_system",
]


class Uncontrolled(eqx.Module):
    """No feedback: the closed loop is the plant itself."""

    def closed_loop_matrix(self, plant: Aeroelastic, speed: Array) -> Array:
        return plant.state_matrix(speed)


class ViscousHingeDampers(eqx.Module):
    """Passive viscous hinge dampers, f_j = -C_D,j beta_dot(y_Dj) (Eq. 25, read modally)."""

    size: Float[Array, " n_dampers"]
    """C_D of each damper, N m s/rad."""

    def gain(self, plant: Aeroelastic) -> Float[Array, "n_dampers n_states"]:
        """K with u = -K X."""
        return self.size[:, None] * plant.damper_rate()

    def closed_loop_matrix(self, plant: Aeroelastic, speed: Array) -> Array:
        return plant.state_matrix(speed) - plant.inputs @ self.gain(plant)


class ClosedLoop(eqx.Module):
    """A plant and its controller, seen as one linear system of the airspeed."""

    plant: Aeroelastic
    controller: eqx.Module

    def state_matrix(self, speed: Float[Array, ""]) -> Float[Array, "n n"]:
        return self.controller.closed_loop_matrix(self.plant, speed)


CONTROLS = ("none", "passive", "clipped", "active")
"""Names of the control modes of the interface (SPEC 10)."""
LINEAR_CONTROLS = ("none", "passive")
"""Those this version closes as linear systems; clipped and active come with LQG design."""


def check_control(cfg: Config, control: str) -> None:
    """ValueError naming ``control`` when the mode is unknown or cannot act on ``cfg``."""
    if control not in CONTROLS:
        raise ValueError(f"control: unknown mode {control!r}; allowed: {', '.join(CONTROLS)}")
    if control not in LINEAR_CONTROLS:
        raise ValueError(
            f"control: {control!r} needs the LQG controller, which this version does not "
            f"provide yet; available: {', '.join(LINEAR_CONTROLS)}"
        )
    if control == "passive":
        if cfg.model.n_aileron < 1:
            raise ValueError(
                "control: 'passive' acts on the aileron hinge; needs model.n_aileron >= 1"
            )
        if cfg.dampers.n_dampers < 1:
            raise ValueError("control: 'passive' needs at least one entry in dampers.positions")


def make_system(cfg: Config, control: str = "none") -> ClosedLoop:
    """The plant of ``cfg`` closed by the named control mode (validated by check_control)."""
    plant = assemble(cfg)
    if control == "passive":
        law: eqx.Module = ViscousHingeDampers(size=jnp.asarray(cfg.dampers.viscous_size, float))
    else:
        law = Uncontrolled()
    return ClosedLoop(plant=plant, controller=law)
