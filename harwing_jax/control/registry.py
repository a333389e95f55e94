"""The interface's control scheme names (docs/conventions.md §9) and the objects they stand for.

This is the one place where ``--control NAME`` or a TOML string becomes an
:class:`~harwing_jax.control.schemes.AbstractScheme`; it sits above both the linear schemes
(:mod:`.schemes`) and the MR schemes (:mod:`.semi_active`, which build on them), so neither
imports the other's registry. A new scheme is one class and one entry in :data:`SCHEMES`.
"""

from __future__ import annotations

from .schemes import AbstractScheme, Active, Passive, Uncontrolled
from .semi_active import Clipped, MROff, MROn

__all__ = ["SCHEME_NAMES", "NONLINEAR_NAMES", "SCHEMES", "scheme_named"]

SCHEMES: tuple[type[AbstractScheme], ...] = (
    Uncontrolled,
    Passive,
    Clipped,
    Active,
    MROff,
    MROn,
)
"""Every scheme of the interface, in the order the interface lists them."""

SCHEME_NAMES: tuple[str, ...] = tuple(s.name for s in SCHEMES)
"""Every name ``--control`` accepts (docs/conventions.md §7)."""

NONLINEAR_NAMES: tuple[str, ...] = tuple(s.name for s in SCHEMES if not s.linear)
"""Schemes without a state matrix: their flutter speed comes from runs (docs/conventions.md §8)."""

_BY_NAME = {s.name: s for s in SCHEMES}


def scheme_named(name: str | AbstractScheme) -> AbstractScheme:
    """The scheme a name stands for (a scheme passes through); ValueError otherwise."""
    if isinstance(name, AbstractScheme):
        return name
    if not isinstance(name, str) or name not in _BY_NAME:
        raise ValueError(f"control: unknown scheme {name!r}; allowed: {', '.join(SCHEME_NAMES)}")
    return _BY_NAME[name]()
