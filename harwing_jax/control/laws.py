"""The control schemes of the interface (SPEC 10), as objects.

A scheme says which device sits at the damper stations and which controller commands it,
both built from the run's :class:`~harwing_jax.params.Parameters`. The names the command line
and the TOML use (``none``, ``passive``, ...) become these objects in one place,
:func:`control_named`; below that, nothing branches on a name.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp

from ..devices import NoDevice, ViscousDamper
from ..model import Plant, assemble
from ..params import Parameters
from .base import NoControl
from .closed_loop import ClosedLoop

__all__ = [
    "AbstractControl",
    "CONTROL_NAMES",
    "Passive",
    "Uncontrolled",
    "closed_loop",
    "control_named",
]


class AbstractControl(eqx.Module):
    """A control scheme: a recipe for the closed loop of a set of parameters."""

    name: ClassVar[str]
    """The interface's name of the scheme."""
    acts_on_hinge: ClassVar[bool]
    """Whether it needs an aileron and at least one damper station."""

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

    def extra_states(self, parameters: Parameters) -> int:
        """States the scheme adds to the plant's (controller and device states)."""
        return 0

    @abc.abstractmethod
    def build(self, parameters: Parameters, plant: Plant) -> ClosedLoop:
        """The closed loop around ``plant`` (assembled from ``parameters``)."""


class Uncontrolled(AbstractControl):
    """No device and no controller: the open-loop wing."""

    name: ClassVar[str] = "none"
    acts_on_hinge: ClassVar[bool] = False

    def build(self, parameters, plant):
        return ClosedLoop(plant=plant, device=NoDevice(), controller=NoControl())


class Passive(AbstractControl):
    """Viscous hinge dampers of size ``dampers.viscous_size``, nothing commanding them."""

    name: ClassVar[str] = "passive"
    acts_on_hinge: ClassVar[bool] = True

    def build(self, parameters, plant):
        size = jnp.asarray(parameters.dampers.viscous_size, dtype=float)
        return ClosedLoop(plant=plant, device=ViscousDamper(size=size), controller=NoControl())


_AVAILABLE: dict[str, type[AbstractControl]] = {"none": Uncontrolled, "passive": Passive}
_PLANNED = ("clipped", "active", "mr-off", "mr-on")
CONTROL_NAMES = (*_AVAILABLE, *_PLANNED)
"""Every name of SPEC 10, in the order the interface lists them."""


def control_named(name: str | AbstractControl) -> AbstractControl:
    """The scheme a name stands for (a scheme passes through); ValueError otherwise."""
    if isinstance(name, AbstractControl):
        return name
    if name in _AVAILABLE:
        return _AVAILABLE[name]()
    if name in _PLANNED:
        raise ValueError(
            f"control: {name!r} needs the LQG controller, which this version does not "
            f"provide yet; available: {', '.join(_AVAILABLE)}"
        )
    raise ValueError(f"control: unknown scheme {name!r}; allowed: {', '.join(CONTROL_NAMES)}")


def closed_loop(
    parameters: Parameters, control: AbstractControl, lag: str = "strips"
) -> ClosedLoop:
    """Assemble the plant of ``parameters`` (lag states of the given realization, see
    :mod:`harwing_jax.model.aeroelastic`) and close it with ``control``."""
    return control.build(parameters, assemble(parameters, lag))
