"""The control schemes of the interface (docs/conventions.md §7, §9), as objects.

A scheme says which device sits at the damper stations and which controller commands it,
both built from the run's :class:`~harwing_jax.params.Parameters`. The names the command line
and the TOML use (``none``, ``passive``, ...) become these objects in one place,
:func:`harwing_jax.control.registry.scheme_named`; below that, nothing branches on a name.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp

from ..devices import IdealActuator, NoDevice, ViscousDamper
from ..model import Plant, assemble, plant_states
from ..params import Parameters
from .base import NoControl
from .loop import ClosedLoop
from .lqg import LQG

__all__ = ["AbstractScheme", "Active", "Passive", "Uncontrolled", "build_loop"]


class AbstractScheme(eqx.Module):
    """A control scheme: a recipe for the closed loop of a set of parameters."""

    name: ClassVar[str]
    """The interface's name of the scheme."""
    acts_on_hinge: ClassVar[bool]
    """Whether it needs an aileron and at least one damper station."""
    linear: ClassVar[bool] = True
    """Whether its closed loop has a state matrix (flutter from eigenvalues); a nonlinear
    scheme's flutter speed comes from the growth rate of time-domain runs
    (docs/conventions.md §8)."""

    def check(self, parameters: Parameters) -> None:
        """ValueError naming the key when the scheme cannot act on ``parameters``."""
        if not self.acts_on_hinge:
            return
        if parameters.model.n_aileron < 1:
            raise ValueError(
                f"model.n_aileron = 0 is invalid for control {self.name!r}: the dampers act "
                "on the aileron hinge, so it must be >= 1"
            )
        if parameters.dampers.n_dampers < 1:
            raise ValueError(
                f"dampers.positions is empty: control {self.name!r} needs at least one damper"
            )

    def extra_states(self, parameters: Parameters, lag: str = "strips") -> int:
        """States the scheme adds to the plant's (controller and device states), for the
        plant with the lag states of ``lag`` (an estimator copies the plant's)."""
        return 0

    @abc.abstractmethod
    def build(self, parameters: Parameters, plant: Plant) -> ClosedLoop:
        """The closed loop around ``plant`` (assembled from ``parameters``)."""


class Uncontrolled(AbstractScheme):
    """No device and no controller: the open-loop wing."""

    name: ClassVar[str] = "none"
    acts_on_hinge: ClassVar[bool] = False

    def build(self, parameters, plant):
        return ClosedLoop(plant=plant, device=NoDevice(), controller=NoControl())


class Passive(AbstractScheme):
    """Viscous hinge dampers of size ``dampers.viscous_size``, nothing commanding them."""

    name: ClassVar[str] = "passive"
    acts_on_hinge: ClassVar[bool] = True

    def build(self, parameters, plant):
        size = jnp.asarray(parameters.dampers.viscous_size, dtype=float)
        return ClosedLoop(plant=plant, device=ViscousDamper(size=size), controller=NoControl())


class Active(AbstractScheme):
    """Ideal actuators at the damper stations, commanded by the LQG controller of
    ``parameters.control`` (docs/conventions.md §7): the upper bound for any device there.

    The controller is designed on the plant the loop is built around, scheduled on the
    airspeed unless ``control.design_speed`` is set; its estimator adds one copy of the
    plant's states. Scheduled, with the exact plant as its model, the closed loop at every
    speed has the eigenvalues of A - B K and A - L C (separation principle), stable wherever
    both Riccati equations have stabilising solutions: the linear analysis then finds no
    flutter at all. A fixed design speed gives the informative bound (how far one design
    carries)."""

    name: ClassVar[str] = "active"
    acts_on_hinge: ClassVar[bool] = True

    def extra_states(self, parameters, lag="strips"):
        return plant_states(parameters.model, lag)  # the LQG estimate copies the plant

    def build(self, parameters, plant):
        return ClosedLoop(
            plant=plant, device=IdealActuator(), controller=LQG.around(plant, parameters.control)
        )


def build_loop(parameters: Parameters, scheme: AbstractScheme, lag: str = "strips") -> ClosedLoop:
    """Assemble the plant of ``parameters`` (lag states of the given realization, see
    :mod:`harwing_jax.model.aeroelastic`) and close it with ``scheme``."""
    return scheme.build(parameters, assemble(parameters, lag))
