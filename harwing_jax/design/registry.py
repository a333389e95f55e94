"""The design objectives by the names ``--objective`` and :func:`harwing_jax.optimize`
accept: the one place a name becomes an objective class, as
:mod:`harwing_jax.control.registry` is for schemes.

A new objective is one :class:`~.objectives.AbstractObjective` subclass (its value, and
its policy as class variables: unit, sense, controls, variables, methods, default starts
and steps, speed) and one entry in :data:`OBJECTIVES`; docs/design.md shows one."""

from __future__ import annotations

from .objectives import AbstractObjective, FlutterMargin, FlutterSpeed, LyapunovEnergy
from .semi_active import SemiActiveSpeed
from .time_energy import TimeEnergy

__all__ = ["OBJECTIVES", "OBJECTIVE_NAMES", "objective_named"]

OBJECTIVES: tuple[type[AbstractObjective], ...] = (
    FlutterSpeed,
    FlutterMargin,
    LyapunovEnergy,
    TimeEnergy,
    SemiActiveSpeed,
)
"""Every objective of the interface; the first is the default."""

OBJECTIVE_NAMES: tuple[str, ...] = tuple(o.name for o in OBJECTIVES)

_BY_NAME = {o.name: o for o in OBJECTIVES}


def objective_named(name: str | type[AbstractObjective]) -> type[AbstractObjective]:
    """The objective class a name stands for (a class passes through); ValueError
    otherwise."""
    if isinstance(name, type) and issubclass(name, AbstractObjective):
        return name
    if not isinstance(name, str) or name not in _BY_NAME:
        raise ValueError(f"objective: {name!r} is unknown; allowed: {', '.join(OBJECTIVE_NAMES)}")
    return _BY_NAME[name]
