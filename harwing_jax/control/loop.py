"""A plant, the devices at its damper stations and their controller, as one system.

The flutter machinery only asks a system for ``state_matrix(speed)``; :class:`ClosedLoop`
answers for any linear device and linear controller by composing them,

    u = -G X + D c,   c = C xc + Dx X,   xc' = A xc + Bx X + Bu u,

where G holds each device's hinge stiffness and damping on the deflection and rate rows and D
its command gain. The time domain asks for :meth:`ClosedLoop.vector_field` instead, which
works for nonlinear devices and controllers too.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ..devices import AbstractHingeDevice
from ..model import Plant
from .base import AbstractController

__all__ = ["ClosedLoop"]


class ClosedLoop(eqx.Module):
    """One linear-or-not system of the airspeed: plant, hinge devices, controller."""

    plant: Plant
    device: AbstractHingeDevice
    controller: AbstractController

    def __check_init__(self):
        for name, value, kind in (
            ("plant", self.plant, Plant),
            ("device", self.device, AbstractHingeDevice),
            ("controller", self.controller, AbstractController),
        ):
            if not isinstance(value, kind):
                raise ValueError(
                    f"{name}: expected a {kind.__name__}, got a {type(value).__name__}"
                )
        if self.device.feedthrough and self.controller.reads_moment:
            raise ValueError(
                f"control: {type(self.controller).__name__} reads the hinge moment that "
                f"{type(self.device).__name__} sets from its command (an algebraic loop)"
            )

    @property
    def is_linear(self) -> bool:
        n = self.plant.n_dampers
        # Traced for its structure only: a design's Riccati solves need not run to say this.
        linear = eqx.filter_eval_shape(self.controller.linear, self.plant, jnp.zeros(()))
        return self.device.linear_gains(n) is not None and linear is not None

    def state_matrix(self, speed: Float[Array, ""]) -> Float[Array, "n n"]:
        """The closed-loop state matrix on [X, xc] at ``speed`` (m/s)."""
        plant = self.plant
        gains = self.device.linear_gains(plant.n_dampers)
        law = self.controller.linear(plant, speed)
        if gains is None or law is None:
            raise ValueError(
                f"control: {type(self.device).__name__} with {type(self.controller).__name__} "
                "is nonlinear and has no state matrix; judge it in the time domain"
            )
        G = (
            gains.stiffness[:, None] * plant.damper_deflection()
            + gains.damping[:, None] * plant.damper_rate()
        )
        D = gains.command_gain[:, None]
        ux = -G + D * law.Dx
        A = plant.state_matrix(speed) + plant.inputs @ ux
        if law.A.shape[0] == 0:
            return A
        uc = D * law.C
        return jnp.block([[A, plant.inputs @ uc], [law.Bx + law.Bu @ ux, law.A + law.Bu @ uc]])

    def initial_state(self, x: Float[Array, " n_states"]) -> PyTree:
        """(X, device states, controller states) with the devices and controller at rest."""
        return (
            x,
            self.device.initial_state(self.plant.n_dampers),
            self.controller.initial_state(self.plant),
        )

    def _hinge(self, x: Float[Array, " n_states"]) -> tuple[Array, Array]:
        shapes = self.plant.damper_shapes
        return shapes @ x[self.plant.q], shapes @ x[self.plant.qdot]

    def moments(self, speed, y, command=None) -> tuple[Array, Array]:
        """(command, applied hinge moments) in state ``y``; the law is evaluated unless a
        ``command`` is given (a sampled law's held value)."""
        x, s_dev, xc = y
        beta, rate = self._hinge(x)
        if command is None:
            measured = None
            if self.controller.reads_moment:
                measured = self.device.moment(beta, rate, s_dev, jnp.zeros_like(beta))
            command = self.controller.command(self.plant, speed, x, xc, measured)
        return command, self.device.moment(beta, rate, s_dev, command)

    def vector_field(
        self, t, y: PyTree, speed: Float[Array, ""], *, state_matrix=None, command=None
    ) -> PyTree:
        """d/dt of (X, device states, controller states): the time-domain closed loop.

        ``state_matrix``: As(speed) formed once by the caller (a solver evaluates this at
        every stage); ``command``: a held command instead of the law evaluated now."""
        x, s_dev, xc = y
        plant = self.plant
        A = plant.state_matrix(speed) if state_matrix is None else state_matrix
        command, u = self.moments(speed, y, command)
        beta, rate = self._hinge(x)
        dx = A @ x + plant.inputs @ u
        ds = self.device.state_rate(beta, rate, s_dev, command)
        dxc = self.controller.state_rate(plant, speed, x, xc, u)
        return dx, ds, dxc
