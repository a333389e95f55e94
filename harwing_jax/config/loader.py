"""Reading a run configuration from a preset, a TOML file and ``--set`` strings, and writing
it back as TOML (docs/conventions.md §9).

Users describe a run as a named preset, optionally a TOML file that overrides some of its
keys (``preset = "..."`` at the top of the file names the base), and ``SECTION.KEY=VALUE``
strings applied last. Each value is parsed by the rule its field carries, so a wrong type is a
one-line ``ValueError`` naming the key (CLI exit code 2), never a TypeError.

Decisions the rest of the package relies on:

- ``dampers.positions`` and ``dampers.viscous_size`` are 1-D float64 vectors of equal
  length; a scalar ``viscous_size`` is broadcast to every damper.
- ``control.design_speed`` is absent (NaN: a design scheduled on the airspeed) unless given;
  TOML has no null, so :func:`to_toml` omits it then.
- The resolved Config keeps ``name`` = the base preset's name.
"""

from __future__ import annotations

import dataclasses
import os
import re
import stat
import tomllib
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..params import Config
from ..presets import DEFAULT_PRESET, PRESETS
from ..presets import preset as _preset
from ..rules import describe, quoted, shorten
from .schema import Key, key_named, keys, sections, unknown
from .validation import validate

__all__ = ["load_config", "parse_set", "to_toml"]


MAX_CONFIG_BYTES = 1024 * 1024
"""A configuration file larger than this (1 MiB) is refused unread: a real one is ~2 kB."""


def _loads(text: str, what: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{what} is not valid TOML: {err}") from None
    except RecursionError:
        raise ValueError(
            f"{what} nests tables or lists too deeply to be a configuration"
        ) from None


_KINDS = {
    stat.S_ISDIR: "a directory",
    stat.S_ISFIFO: "a named pipe (FIFO)",
    stat.S_ISCHR: "a character device",
    stat.S_ISBLK: "a block device",
    stat.S_ISSOCK: "a socket",
}


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS.items() if test(mode)), "not a regular file")


def _read_toml(file: str | os.PathLike) -> dict[str, Any]:
    """The parsed TOML of a regular file of at most MAX_CONFIG_BYTES, UTF-8 with or without
    a byte-order mark. Anything else (a FIFO, which would block the read forever, a device,
    a directory) is refused before it is opened."""
    if not isinstance(file, str | os.PathLike):
        raise ValueError(f"config: expected the path of a TOML file, got {describe(file)}")
    shown = shorten(os.fsdecode(os.fspath(file)), 200)
    try:
        mode = os.stat(file).st_mode
    except OSError as err:
        raise ValueError(f"config: cannot read {shown}: {err.strerror or err}") from None
    except ValueError:  # an embedded NUL
        raise ValueError(f"config: {quoted(shown)} is not a valid path") from None
    if not stat.S_ISREG(mode):
        raise ValueError(
            f"config: cannot read {shown}: it is {_kind(mode)}, not a regular file; give the "
            "path of a TOML file"
        )
    try:
        with open(file, "rb") as fh:
            # Read one byte past the limit: /dev/zero and friends report no size.
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as err:
        raise ValueError(f"config: cannot read {shown}: {err.strerror or err}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ValueError(
            f"config: {shown} is larger than {MAX_CONFIG_BYTES // 1024} KiB; a configuration "
            "is a few kB of TOML"
        )
    try:
        text = raw.decode("utf-8-sig")  # a leading byte-order mark (Windows editors) is dropped
    except UnicodeDecodeError as err:
        raise ValueError(
            f"config: {shown} is not valid TOML: it is not UTF-8 text (byte "
            f"0x{raw[err.start]:02x} at offset {err.start}); save it as UTF-8"
        ) from None
    return _loads(text, f"config: {shown}")


def _file_overrides(data: dict[str, Any]) -> list[tuple[Key, Any]]:
    """(key, raw value) pairs of a parsed file, in file order; `preset` excluded."""
    schema = sections()
    out = []
    for section, table in data.items():
        if section == "preset":
            continue
        if section not in schema:
            raise unknown(section, None)
        if not isinstance(table, dict):
            raise ValueError(  # noqa: TRY004 (a wrong type is an invalid input: exit code 2)
                f"{section}: expected a table [{section}], got {describe(table)}"
            )
        for field, value in table.items():
            out.append((key_named(f"{section}.{field}"), value))
    return out


def _short(text: str) -> str:
    return quoted(text)


_SET_RE = re.compile(r"^\s*([^=\s]+)\s*=(.*)$", re.DOTALL)


def parse_set(text: Any) -> tuple[Key, Any]:
    """`SECTION.KEY=VALUE`, VALUE read as a TOML value: (key, raw value)."""
    if not isinstance(text, str):
        raise ValueError(f"sets: expected a SECTION.KEY=VALUE string, got {describe(text)}")
    match = _SET_RE.match(text)
    if not match:
        raise ValueError(
            f"{shorten(text.strip())}: expected SECTION.KEY=VALUE, e.g. wing.mass=51.1"
        )
    name, raw = match.group(1), match.group(2).strip()
    if name == "preset":
        raise ValueError("preset: cannot be set with --set; use --preset or the file's preset")
    section, dot, field = name.partition(".")
    if not dot or not field:
        raise ValueError(f"{shorten(name)}: expected SECTION.KEY=VALUE, e.g. wing.mass=51.1")
    key = key_named(name)
    if len(raw) > MAX_CONFIG_BYTES:
        raise ValueError(f"{name}: a value of {len(raw)} characters is not a configuration value")
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError as err:
        raise ValueError(
            f"{name}: cannot read {_short(raw)} as a TOML value (strings need quotes): {err}"
        ) from None
    except RecursionError:
        raise ValueError(f"{name}: the value nests lists too deeply") from None
    if list(parsed) != ["v"]:
        raise ValueError(f"{name}: cannot read {_short(raw)} as a single TOML value")
    return key, parsed["v"]


def _resolve_dampers(base, given: dict[str, Any]):
    """Apply damper overrides, keeping positions and viscous_size the same length."""
    positions = given.get("positions", np.asarray(base.positions, dtype=np.float64))
    n = positions.shape[0]
    if "viscous_size" in given:
        size = given["viscous_size"]
        if isinstance(size, float):
            size = np.full((n,), size)
    else:
        size = np.asarray(base.viscous_size, dtype=np.float64).reshape(-1)
        if size.shape[0] != n:
            if size.shape[0] > 0 and np.all(size == size[0]):
                size = np.full((n,), size[0])
            else:
                raise ValueError(
                    f"dampers.viscous_size: must be given when dampers.positions changes from "
                    f"{size.shape[0]} to {n} dampers (one number for all, or a list of {n})"
                )
    changes = {k: v for k, v in given.items() if k not in ("positions", "viscous_size")}
    return dataclasses.replace(base, positions=positions, viscous_size=size, **changes)


def load_config(
    preset: str = DEFAULT_PRESET,
    file: str | os.PathLike | None = None,
    sets: Sequence[str] = (),
) -> Config:
    """The Config of a run: a preset, overridden by a TOML file, then by `--set` strings.

    The file may name its base with a top-level ``preset = "..."`` (it replaces
    ``preset``); every key it omits keeps the base's value. Each string of ``sets`` is
    ``SECTION.KEY=VALUE`` with VALUE a TOML value, applied in order after the file. The result
    is validated; every problem raises a one-line ValueError naming the key.
    """
    if isinstance(sets, str):
        sets = [sets]  # a single string would otherwise be split into characters
    if not isinstance(sets, Sequence):
        raise ValueError(
            f"sets: expected a list of SECTION.KEY=VALUE strings, got {describe(sets)}"
        )
    overrides: list[tuple[Key, Any]] = []
    if file is not None:
        data = _read_toml(file)
        if "preset" in data:
            if not isinstance(data["preset"], str):
                raise ValueError(
                    f"preset: expected a preset name in quotes, got {describe(data['preset'])}"
                )
            preset = data["preset"]
        overrides += _file_overrides(data)
    overrides += [parse_set(text) for text in sets]
    if not isinstance(preset, str) or preset not in PRESETS:
        shown = quoted(preset) if isinstance(preset, str) else describe(preset)
        raise ValueError(f"preset: unknown name {shown}; allowed: {', '.join(sorted(PRESETS))}")
    base = _preset(preset)

    given: dict[str, dict[str, Any]] = {}
    for key, value in overrides:
        given.setdefault(key.section, {})[key.field] = key.rule.parse(key.name, value, key.unit)

    changes: dict[str, Any] = {}
    for section, values in given.items():
        module = getattr(base, section)
        if section == "dampers":
            changes[section] = _resolve_dampers(module, values)
        else:
            changes[section] = dataclasses.replace(module, **values)
    cfg = dataclasses.replace(base, **changes) if changes else base
    return validate(cfg)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    arr = np.asarray(value)
    if arr.ndim == 0:
        return repr(float(arr))  # repr round-trips exactly; inf/nan are valid TOML
    return "[" + ", ".join(repr(float(x)) for x in arr.reshape(-1)) + "]"


def to_toml(cfg: Config) -> str:
    """The resolved config as TOML text, every key written, so a run can be repeated exactly.

    ``load_config(file=<this text saved>)`` gives back an equal Config. The top-level preset is
    ``cfg.name`` when that names a preset (else the default preset, with a comment); only
    absent keys (``control.design_speed`` when scheduled, ``simulation.initial_energy``)
    are omitted, since TOML has no null.
    """
    if not isinstance(cfg, Config):
        raise ValueError(f"config: expected a harwing_jax Config, got {type(cfg).__name__}")
    lines = []
    if cfg.name in PRESETS:
        lines.append(f"preset = {_toml_value(cfg.name)}")
    else:
        lines.append(f"# built from {cfg.name!r}, which is not a preset; every key is written")
        lines.append(f"preset = {_toml_value(DEFAULT_PRESET)}")
    section = None
    for k in keys():
        if k.toml_section != section:
            section = k.toml_section
            lines += ["", f"[{section}]"]
        value = k.get(cfg)
        if value is None or (k.name == "control.design_speed" and np.isnan(float(value))):
            continue
        lines.append(f"{k.toml_field} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
