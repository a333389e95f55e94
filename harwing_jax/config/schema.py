"""The configuration keys (``section.key``) and where each lives in a Config.

Derived from the fields of the parameter Modules and the rules they carry as metadata (see
:mod:`harwing_jax.rules`), so the key set, the units and the ranges cannot drift from
:mod:`harwing_jax.params`. A key's TOML name is ``section.field`` unless the field names
another (``mr.v_max`` is the interface's ``dampers.v_max``, docs/conventions.md §9).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import re
import typing
from typing import Any

import numpy as np

from ..params import Config
from ..rules import Real, Reals, Rule, describe, quoted, rule_of, shorten, unit_of

__all__ = [
    "GRADIENT_SECTIONS",
    "Key",
    "flat_float_keys",
    "get_value",
    "key_named",
    "keys",
    "parse_name",
    "sections",
]

GRADIENT_SECTIONS = ("wing", "air", "dampers")
"""TOML sections whose float keys the flutter-speed gradient reports (docs/conventions.md §9)."""


@dataclasses.dataclass(frozen=True)
class Key:
    name: str
    """``section.key`` as TOML and ``--set`` spell it."""
    section: str
    """Attribute of Config holding the value."""
    field: str
    """Attribute of that section's Module."""
    rule: Rule
    unit: str
    static: bool
    """A setting (never traced) rather than a differentiable leaf."""

    @property
    def toml_section(self) -> str:
        return self.name.split(".")[0]

    @property
    def toml_field(self) -> str:
        return self.name.split(".")[1]

    def get(self, tree: Any) -> Any:
        """The value in a Config, or in any tree with the same sections (Parameters, a
        gradient)."""
        return getattr(getattr(tree, self.section), self.field)


@functools.cache
def keys() -> tuple[Key, ...]:
    """Every key, grouped by TOML section in the order the sections first appear."""
    hints = typing.get_type_hints(Config)
    found: list[Key] = []
    for section in dataclasses.fields(Config):
        cls = hints[section.name]
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            continue  # `name`: provenance, not a section
        for f in dataclasses.fields(cls):
            rule = rule_of(f)
            if rule is None:
                raise TypeError(f"config: {cls.__name__}.{f.name} has no validation rule")
            name = f.metadata.get("toml") or f"{section.name}.{f.name}"
            found.append(
                Key(name, section.name, f.name, rule, unit_of(f), bool(f.metadata.get("static")))
            )
    order = list(dict.fromkeys(k.toml_section for k in found))
    return tuple(sorted(found, key=lambda k: order.index(k.toml_section)))


@functools.cache
def _by_name() -> dict[str, Key]:
    return {k.name: k for k in keys()}


def sections() -> dict[str, list[str]]:
    """TOML section -> its key names (fields), in order."""
    out: dict[str, list[str]] = {}
    for k in keys():
        out.setdefault(k.toml_section, []).append(k.toml_field)
    return out


def unknown(section: str, key: str | None) -> ValueError:
    """An 'unknown section/key' error with the closest valid name."""
    schema = sections()
    if section not in schema:
        given = section if key is None else f"{section}.{key}"
        close = difflib.get_close_matches(section[:100], list(schema), n=1)
        hint = f"did you mean {close[0]}?" if close else f"sections: {', '.join(schema)}"
        return ValueError(f"{shorten(given)}: unknown section {quoted(section)}; {hint}")
    name = f"{section}.{key}"
    close = difflib.get_close_matches(name[:100], list(_by_name()), n=1)
    if close:
        hint = f"did you mean {close[0]}?"
    else:
        hint = f"keys of [{section}]: {', '.join(schema[section])}"
    return ValueError(f"{shorten(name)}: unknown key; {hint}")


def key_named(name: str) -> Key:
    """The Key of ``section.key``; ValueError with a suggestion otherwise."""
    if not isinstance(name, str):
        raise ValueError(f"key: expected a 'section.key' string, got {describe(name)}")
    if name in _by_name():
        return _by_name()[name]
    section, _, key = name.partition(".")
    raise unknown(section, key or None)


def _is_float_key(k: Key) -> bool:
    return not k.static and isinstance(k.rule, Real | Reals)


def flat_float_keys(cfg: Any) -> list[str]:
    """Names of every float leaf of the wing, air and dampers sections, in key order.

    Arrays give one name per element (``dampers.positions[0]``); this is the key set of the
    ``gradient`` object that ``harwing flutter --gradient`` reports (docs/conventions.md §9).
    """
    out = []
    for k in keys():
        if k.toml_section not in GRADIENT_SECTIONS or not _is_float_key(k):
            continue
        if isinstance(k.rule, Reals):
            out += [f"{k.name}[{i}]" for i in range(np.shape(k.get(cfg))[0])]
        else:
            out.append(k.name)
    return out


_KEY_RE = re.compile(r"^([a-z_]+)\.([A-Za-z_0-9]+)(?:\[(\d+)\])?$")


def parse_name(name: str) -> tuple[Key, int | None]:
    """``section.key`` or ``section.key[i]``: its Key and the index (None without one)."""
    match = _KEY_RE.match(name) if isinstance(name, str) else None
    if not match:
        shown = shorten(name) if isinstance(name, str) else describe(name)
        raise ValueError(f"{shown}: expected SECTION.KEY or SECTION.KEY[INDEX]")
    section, field, index = match.groups()
    return key_named(f"{section}.{field}"), None if index is None else int(index)


def get_value(tree: Any, name: str) -> Any:
    """The leaf named ``section.key`` (or element ``section.key[i]``) of ``tree``, as stored.

    Works on a Config, a Parameters, or any tree shaped like one, such as the gradient that
    ``jax.grad`` returns.
    """
    k, index = parse_name(name)
    value = k.get(tree)
    if index is None:
        return value
    n = np.shape(value)[0] if np.ndim(value) else 0
    if not isinstance(k.rule, Reals) or int(index) >= n:
        raise ValueError(f"{name}: index out of range; {k.name} has {n} values")
    return value[int(index)]
