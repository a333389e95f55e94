"""The MR-damper schemes of the interface: clipped-optimal, and the dampers held at 0 V and
at v_max (the passive-MR baselines any semi-active law must beat, Dyke et al. 1996).

They are nonlinear (Bouc-Wen hysteresis, a switching law), so they have no state matrix:
their flutter speed comes from the growth rate of time-domain runs (docs/conventions.md §8).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp

from ..devices.mr_damper import MRHingeDamper
from ..model import plant_states
from .loop import ClosedLoop
from .lqg import LQG
from .schemes import AbstractScheme
from .voltage_controllers import ClippedOptimal, ConstantVoltage

__all__ = ["Clipped", "MROff", "MROn"]


def _dampers(parameters, rate_width: float | None = None) -> MRHingeDamper:
    return MRHingeDamper(
        mr=parameters.mr,
        lever_arm=jnp.asarray(parameters.dampers.lever_arm, dtype=float),
        rate_width=None if rate_width is None else jnp.asarray(rate_width, dtype=float),
    )


class Clipped(AbstractScheme):
    """MR dampers switched by Dyke's clipped-optimal law around the LQG design of
    ``parameters.control``; ``width`` (N m)^2 smooths the switch for gradients, and
    ``rate_width`` (m/s) the dampers' stick-slip (:attr:`MRHingeDamper.rate_width`); None,
    the default of each, is the exact law and damper."""

    width: float | None = None
    rate_width: float | None = None

    name: ClassVar[str] = "clipped"
    acts_on_hinge: ClassVar[bool] = True
    linear: ClassVar[bool] = False

    def extra_states(self, parameters, lag="strips"):
        return plant_states(parameters.model, lag)  # the LQG estimate copies the plant

    def build(self, parameters, plant):
        law = ClippedOptimal(
            lqg=LQG.around(plant, parameters.control),
            v_max=jnp.asarray(parameters.mr.v_max, dtype=float),
            width=None if self.width is None else jnp.asarray(self.width, dtype=float),
        )
        return ClosedLoop(
            plant=plant, device=_dampers(parameters, self.rate_width), controller=law
        )


class MROff(AbstractScheme):
    """MR dampers at 0 V: the hysteretic damper with its field off."""

    name: ClassVar[str] = "mr-off"
    acts_on_hinge: ClassVar[bool] = True
    linear: ClassVar[bool] = False

    def build(self, parameters, plant):
        return ClosedLoop(
            plant=plant, device=_dampers(parameters), controller=ConstantVoltage(jnp.asarray(0.0))
        )


class MROn(AbstractScheme):
    """MR dampers held at v_max."""

    name: ClassVar[str] = "mr-on"
    acts_on_hinge: ClassVar[bool] = True
    linear: ClassVar[bool] = False

    def build(self, parameters, plant):
        v = jnp.asarray(parameters.mr.v_max, dtype=float)
        return ClosedLoop(plant=plant, device=_dampers(parameters), controller=ConstantVoltage(v))
