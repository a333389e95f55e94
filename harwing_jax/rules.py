"""What a parameter field may hold: its unit and allowed range, carried as field metadata.

Every field of the parameter Modules in :mod:`harwing_jax.params` is declared with
:func:`leaf` (a float or float array that may be differentiated) or :func:`setting` (a number
that fixes a shape, a search range or a tolerance: static, never traced, no gradient). Both
attach a :class:`Rule`; the TOML reader, the ``--set`` parser and :func:`harwing_jax.config.
validate` all read that one rule, so a range is written once, next to the field it guards.

A rule checks one value and returns it in the form the Module stores (a Python float, an int,
a bool, a float64 vector), or raises a one-line ``ValueError`` that starts with the key name.
Rules read concrete values on the host: the entry points check their inputs before anything
is traced, and the programs under a transformation are validation-free.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

import equinox as eqx
import numpy as np

__all__ = [
    "Rule",
    "Real",
    "Integer",
    "Flag",
    "Choice",
    "Reals",
    "leaf",
    "setting",
    "rule_of",
    "unit_of",
    "describe",
    "quoted",
    "shorten",
    "float_vector",
    "is_host_value",
    "require_x64",
]


def is_host_value(value: Any) -> bool:
    """A value given on the host: a Python number, a NumPy array or scalar, or a list or tuple
    of them. Checks of a user's inputs read these; a JAX array comes from (or goes to) a
    program, which is validation-free, and is left to it."""
    return isinstance(value, numbers.Number | np.ndarray | np.generic | list | tuple)


def require_x64() -> None:
    """Refuse to run in float32: flutter eigenvalues, Riccati solves and the MR damper's
    tolerances need float64 (docs/conventions.md §1).

    Entry points (CLI, tests, studies) switch x64 on; importing the library never does.
    """
    import jax

    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "harwing_jax needs float64: call jax.config.update('jax_enable_x64', True) "
            "before using it"
        )


SHOWN_CHARACTERS = 60
"""At most this many characters of a user's text are echoed in a message (a 500 kB preset
name or value would otherwise be printed back in full)."""


def shorten(text: Any, limit: int = SHOWN_CHARACTERS) -> str:
    """``text`` (made a string) cut to ``limit`` characters, ``...`` marking the cut."""
    text = text if isinstance(text, str) else str(text)
    return text if len(text) <= limit else text[: max(limit - 3, 0)] + "..."


def quoted(text: Any, limit: int = SHOWN_CHARACTERS) -> str:
    """``text`` quoted for a message (its repr), cut to about ``limit`` characters; a cut one
    says how long the whole was: ``'aaaa...' (500000 characters)``."""
    text = text if isinstance(text, str) else str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{shorten(text, limit)!r} ({len(text)} characters)"


def describe(value: Any) -> str:
    """A value in words, for type errors (TOML vocabulary: table, list, string, boolean)."""
    if value is None:
        return "None"
    if isinstance(value, bool | np.bool_):
        return f"the boolean {str(bool(value)).lower()}"
    if isinstance(value, str):
        return f"the string {quoted(value)}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        text = repr(list(value))
        return f"the list {text if len(text) <= 60 else text[:57] + '...'}"
    if isinstance(value, numbers.Real):
        return _fmt(value)
    return f"a {type(value).__name__}"


def _fmt(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return repr(bool(value))
    if isinstance(value, numbers.Integral):
        text = str(int(value))
        return text if len(text) <= 30 else f"an integer of {len(text)} digits"
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str):
        return quoted(value)
    return shorten(repr(value))


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _units(unit: str) -> str:
    return f" ({unit})" if unit else ""


@dataclasses.dataclass(frozen=True)
class Rule:
    """Base class: ``parse`` turns a TOML value into the stored form, ``check`` validates a
    stored value; both raise ValueError naming ``key``."""

    def parse(self, key: str, value: Any, unit: str = "") -> Any:
        raise NotImplementedError

    def check(self, key: str, value: Any, unit: str = "") -> Any:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class Real(Rule):
    """A finite real number within optional bounds; ``optional`` admits None (absent)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    optional: bool = False

    def allowed(self) -> str:
        """What the value must be: ``must be > 0``, ``must satisfy 0 < value < 1``."""
        lo = (f"{_fmt(self.gt)} < ", self.gt) if self.gt is not None else None
        lo = lo or ((f"{_fmt(self.ge)} <= ", self.ge) if self.ge is not None else None)
        hi = (f" < {_fmt(self.lt)}", self.lt) if self.lt is not None else None
        hi = hi or ((f" <= {_fmt(self.le)}", self.le) if self.le is not None else None)
        if lo and hi:
            return f"must satisfy {lo[0]}value{hi[0]}"
        if lo:
            return f"must be {'>' if self.gt is not None else '>='} {_fmt(lo[1])}"
        if hi:
            return f"must be {'<' if self.lt is not None else '<='} {_fmt(hi[1])}"
        return "must be a finite number"

    def allowed_number(self) -> str:
        """:meth:`allowed` for a value that is not a number at all: ``must be a number > 0``,
        ``must be a number with 0 < value < 1``."""
        text = self.allowed()
        if text.startswith("must satisfy "):
            return "must be a number with " + text.removeprefix("must satisfy ")
        if text == "must be a finite number":
            return text
        return "must be a number " + text.removeprefix("must be ")

    def parse(self, key, value, unit=""):
        if self.optional and value is None:
            return None
        if not _is_number(value):
            raise ValueError(f"{key}: expected a number{_units(unit)}, got {describe(value)}")
        try:
            x = float(value)
        except OverflowError:  # a huge TOML integer
            raise ValueError(
                f"{key} = {_fmt(value)} is invalid: must be a finite number{_units(unit)}"
            ) from None
        return self.check(key, x, unit)

    def check(self, key, value, unit=""):
        if value is None:
            if self.optional:
                return None
            # np.asarray(None, float) is NaN: say what was given, not "nan"
            raise ValueError(f"{key} = None is invalid: {self.allowed_number()}{_units(unit)}")
        x = _real_scalar(key, value)
        if not math.isfinite(x):
            raise ValueError(f"{key} = {_fmt(x)} is invalid: must be a finite number")
        ok = (
            (self.gt is None or x > self.gt)
            and (self.ge is None or x >= self.ge)
            and (self.lt is None or x < self.lt)
            and (self.le is None or x <= self.le)
        )
        if not ok:
            raise ValueError(f"{key} = {_fmt(x)} is invalid: {self.allowed()}{_units(unit)}")
        return value


def _real_scalar(key: str, value: Any) -> float:
    if isinstance(value, bool | np.bool_ | str):
        raise ValueError(f"{key} = {_fmt(value)} is invalid: must be a real number")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise ValueError(f"{key} = {describe(value)} is invalid: must be a real number") from None
    if arr.shape != ():
        raise ValueError(f"{key} is invalid: must be a single number, got shape {arr.shape}")
    return float(arr)


@dataclasses.dataclass(frozen=True)
class Integer(Rule):
    """An integer in [lo, hi] (NumPy integers accepted); fixes a shape or a count."""

    lo: int
    hi: int

    def parse(self, key, value, unit=""):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
            raise ValueError(f"{key}: expected an integer, got {describe(value)}")
        return self.check(key, value, unit)

    def check(self, key, value, unit=""):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
            raise ValueError(
                f"{key} = {_fmt(value)} is invalid: must be an integer in [{self.lo}, {self.hi}]"
            )
        if not self.lo <= value <= self.hi:
            raise ValueError(
                f"{key} = {_fmt(value)} is invalid: must be an integer in [{self.lo}, {self.hi}]"
            )
        return int(value)


@dataclasses.dataclass(frozen=True)
class Flag(Rule):
    def parse(self, key, value, unit=""):
        if not isinstance(value, bool | np.bool_):
            raise ValueError(f"{key}: expected true or false, got {describe(value)}")
        return bool(value)

    def check(self, key, value, unit=""):
        if not isinstance(value, bool | np.bool_):
            raise ValueError(f"{key} = {_fmt(value)} is invalid: must be true or false")
        return bool(value)


@dataclasses.dataclass(frozen=True)
class Choice(Rule):
    """One of a few names."""

    options: tuple[str, ...]

    def parse(self, key, value, unit=""):
        return self.check(key, value, unit)

    def check(self, key, value, unit=""):
        if not isinstance(value, str) or value not in self.options:
            allowed = ", ".join(f'"{o}"' for o in self.options)
            raise ValueError(f"{key} = {describe(value)} is invalid: must be one of {allowed}")
        return value


@dataclasses.dataclass(frozen=True)
class Reals(Rule):
    """A 1-D list of finite numbers, each >= ``ge`` if given; ``broadcast``: one number may
    stand for every entry (its length is then fixed by another key)."""

    ge: float | None = None
    broadcast: bool = False
    max_len: int = 64

    def parse(self, key, value, unit=""):
        if self.broadcast and _is_number(value):
            return float(value)
        if not (isinstance(value, list) and all(_is_number(v) for v in value)):
            also = " or one number for every damper" if self.broadcast else ""
            raise ValueError(
                f"{key}: expected a list of numbers{also}{_units(unit)}, got {describe(value)}"
            )
        if len(value) > self.max_len:
            raise ValueError(f"{key}: at most {self.max_len} values, got {len(value)}")
        return np.asarray([float(v) for v in value], dtype=np.float64)

    def check(self, key, value, unit=""):
        if value is None:  # np.asarray(None, float) is a NaN scalar
            raise ValueError(f"{key} = None is invalid: must be a list of numbers{_units(unit)}")
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError, RecursionError):
            raise ValueError(f"{key} is invalid: must be a list of numbers") from None
        if arr.ndim != 1:
            raise ValueError(f"{key} is invalid: must be a 1-D list, got shape {arr.shape}")
        if arr.shape[0] > self.max_len:
            raise ValueError(f"{key} is invalid: at most {self.max_len} values")
        for i, x in enumerate(arr):
            if not math.isfinite(x):
                raise ValueError(f"{key}[{i}] = {_fmt(x)} is invalid: must be a finite number")
            if self.ge is not None and not x >= self.ge:
                raise ValueError(
                    f"{key}[{i}] = {_fmt(x)} is invalid: must be >= {_fmt(self.ge)}{_units(unit)}"
                )
        return value


def float_vector(name: str, values: Any, unit: str = "") -> np.ndarray:
    """``values`` (a number or a sequence of them) as a 1-D float64 array; a ValueError that
    names the argument for anything else (strings, ragged or nested lists, huge integers)."""
    if isinstance(values, str | bytes):
        raise ValueError(f"{name}: expected numbers{_units(unit)}, got {describe(values)}")
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, RecursionError):
        array = None
    if array is None or array.ndim > 1:
        raise ValueError(f"{name}: expected numbers{_units(unit)}, got {describe(values)}")
    return np.atleast_1d(array)


def _as_int(value: Any) -> Any:
    """NumPy integers become Python ints (static fields are hashed and compared); anything
    else is kept for the rule to reject with a message."""
    if isinstance(value, np.integer):
        return int(value)
    return value


def _as_vector(value: Any) -> Any:
    """Lists and NumPy values become read-only float64 vectors (a validated vector cannot then
    change behind the validator's back); JAX arrays and tracers pass through."""
    if isinstance(value, list | tuple | np.ndarray | numbers.Real) and not isinstance(value, bool):
        try:
            arr = np.array(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            return value
        arr.setflags(write=False)
        return arr
    return value


def leaf(unit: str, rule: Rule, *, toml: str | None = None, vector: bool = False):
    """A differentiable field (a pytree leaf): ``unit`` for messages, ``rule`` its range,
    ``toml`` the key name where it differs from ``section.field``."""
    meta = {"unit": unit, "rule": rule, "toml": toml}
    if vector:
        return eqx.field(converter=_as_vector, metadata=meta)
    return eqx.field(metadata=meta)


def setting(unit: str, rule: Rule, *, default: Any = dataclasses.MISSING):
    """A static field: part of the tree structure, never traced, never differentiated."""
    meta = {"unit": unit, "rule": rule, "toml": None}
    convert = _as_int if isinstance(rule, Integer) else (lambda x: x)
    if default is dataclasses.MISSING:
        return eqx.field(static=True, converter=convert, metadata=meta)
    return eqx.field(static=True, converter=convert, metadata=meta, default=default)


def rule_of(field: dataclasses.Field) -> Rule | None:
    return field.metadata.get("rule")


def unit_of(field: dataclasses.Field) -> str:
    return field.metadata.get("unit", "")
