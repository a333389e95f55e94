"""The names of the interface's control schemes (SPEC 10) and the objects they stand for.

This is the one place where ``--control NAME`` or a TOML string becomes an
:class:`~harwing_jax.control.laws.AbstractControl`; it sits above both the linear schemes
(:mod:`.laws`) and the MR schemes (:mod:`.semi_active`, which build on them), so neither
imports the other's registry. A new scheme is one class and one entry in :data:`SCHEMES`.
"""

from __future__ import annotations

from .laws import AbstractControl, Active, Passive, Uncontrolled
from .semi_active import Clipped, MROff, MROn

__all__ = ["CONTROL_NAMES", "NONLINEAR_NAMES", "SCHEMES", "control_named"]

SCHEMES: tuple[type[AbstractControl], ...] = (
    Uncontrolled,
    Passive,
    Clipped,
    Active,
    MROff,
    MROn,
)
"""Every scheme of the interface, in the order the interface lists them."""

CONTROL_NAMES: tuple[str, ...] = tuple(s.name for s in SCHEMES)
"""Every name of SPEC 10."""

NONLINEAR_NAMES: tuple[str, ...] = tuple(s.name for s in SCHEMES if not s.linear)
"""Schemes without a state matrix: their flutter speed comes from runs (SPEC 8)."""

_BY_NAME = {s.name: s for s in SCHEMES}


def control_named(name: str | AbstractControl) -> AbstractControl:
    """The scheme a name stands for (a scheme passes through); ValueError otherwise."""
    if isinstance(name, AbstractControl):
        return name
    if not isinstance(name, str) or name not in _BY_NAME:
        raise ValueError(f"control: unknown scheme {name!r}; allowed: {', '.join(CONTROL_NAMES)}")
    return _BY_NAME[name]()
