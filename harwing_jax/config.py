"""Reading, checking and writing run configurations (SPEC 10).

A run is defined by a :class:`~harwing_jax.params.Config`. Users describe it as a named preset,
optionally a TOML file that overrides some of its keys (``preset = "..."`` at the top of the
file names the base), and ``--set SECTION.KEY=VALUE`` strings applied last. This module turns
those into a Config, checks every value once in plain Python (so that the jitted physics never
sees a meaningless input and the CLI can answer with a one-line message instead of a NaN or a
traceback), and writes a resolved Config back as TOML so that any run can be repeated exactly.

The section and key names are taken from the dataclass fields of the parameter Modules, so
they cannot drift from :mod:`harwing_jax.params`. Every error message is one line that starts
with the ``section.key`` it concerns. A value of the wrong type raises ValueError too, not
TypeError: to a user it is one more invalid input (CLI exit code 2, SPEC 10).

Decisions the rest of the package relies on:

- ``dampers.positions`` and ``dampers.viscous_size`` are always stored as 1-D numpy float64
  arrays of equal length; a scalar ``viscous_size`` is broadcast to every damper.
- ``control.design_speed`` is None (a design scheduled on the simulated speed) unless given;
  TOML has no null, so :func:`to_toml` omits it when None and relies on the base preset's None.
- The resolved Config keeps ``name`` = the base preset's name.
- Nothing here enables float64 on import; :func:`require_x64` (called by :func:`validate`) only
  checks that an entry point did.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import os
import re
import tomllib
import typing
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from . import params
from .params import Config

__all__ = [
    "DEFAULT_PRESET",
    "flat_float_keys",
    "get_value",
    "load_config",
    "require_x64",
    "to_toml",
    "validate",
]

DEFAULT_PRESET = "hu-zhou-2007"

# Kinds of keys, from the field annotations of the parameter Modules.
_FLOAT, _OPT_FLOAT, _INT, _BOOL, _ARRAY = "float", "optional float", "int", "bool", "array"

# Units shown in messages (missing: dimensionless or self-explanatory).
_UNITS = {
    "wing.semichord": "m",
    "wing.semispan": "m",
    "wing.mass": "kg/m",
    "wing.static_moment_pitch": "kg m/m",
    "wing.static_moment_aileron": "kg m/m",
    "wing.inertia_pitch": "kg m^2/m",
    "wing.inertia_aileron": "kg m^2/m",
    "wing.bending_stiffness": "N m^2",
    "wing.torsion_stiffness": "N m^2",
    "wing.aileron_stiffness": "N m^2",
    "wing.hinge_stiffness": "N m/rad per m",
    "wing.damping_bending": "damping ratio",
    "wing.damping_torsion": "damping ratio",
    "wing.damping_aileron": "damping ratio",
    "air.density": "kg/m^3",
    "dampers.positions": "m",
    "dampers.viscous_size": "N m s/rad",
    "dampers.lever_arm": "m",
    "dampers.v_max": "V",
    "mr.c0a": "N s/m",
    "mr.c0b": "N s/(m V)",
    "mr.alpha_a": "N/m",
    "mr.alpha_b": "N/(m V)",
    "mr.gamma": "1/m^2",
    "mr.beta": "1/m^2",
    "mr.eta": "1/s",
    "control.design_speed": "m/s",
    "simulation.duration": "s",
    "simulation.initial_aileron_deg": "deg",
    "flutter.speed_min": "m/s",
    "flutter.speed_max": "m/s",
}

# Range rules for scalar floats; every float is also checked to be finite.
_POSITIVE = {
    "wing.semichord",
    "wing.semispan",
    "wing.mass",
    "wing.inertia_pitch",
    "wing.bending_stiffness",
    "wing.torsion_stiffness",
    "air.density",
    "dampers.lever_arm",
    "dampers.v_max",
    "mr.A",
    "mr.eta",
    "simulation.duration",
    "simulation.rtol",
    "simulation.atol",
    "flutter.speed_min",
    "control.state_weight",
    "control.input_weight",
    "control.process_noise",
    "control.measurement_noise",
    "control.design_speed",
}
_NON_NEGATIVE = {"wing.hinge_stiffness", "mr.c0a", "mr.c0b", "mr.alpha_a", "mr.alpha_b"}
_RATIO = {"wing.damping_bending", "wing.damping_torsion", "wing.damping_aileron"}
_BELOW_ONE = {"simulation.rtol", "simulation.atol"}
_INT_RANGES = {
    "model.n_bending": (1, 16),
    "model.n_torsion": (1, 16),
    "model.n_aileron": (0, 16),
    "model.n_strips": (1, 400),
    "model.n_gauss": (8, 512),
    "flutter.n_speeds": (3, 10000),
}


# --------------------------------------------------------------------------- schema


@functools.cache
def _schema() -> dict[str, dict[str, str]]:
    """section -> key -> kind, derived from the Module fields (built on first use)."""
    kinds = {float: _FLOAT, float | None: _OPT_FLOAT, int: _INT, bool: _BOOL, np.ndarray: _ARRAY}
    config_hints = typing.get_type_hints(Config)
    schema: dict[str, dict[str, str]] = {}
    for section_field in dataclasses.fields(Config):
        cls = config_hints[section_field.name]
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            continue  # `name`: provenance, not a section
        hints = typing.get_type_hints(cls)
        schema[section_field.name] = {}
        for f in dataclasses.fields(cls):
            if hints[f.name] not in kinds:
                raise TypeError(f"config: no TOML kind for {cls.__name__}.{f.name}")
            schema[section_field.name][f.name] = kinds[hints[f.name]]
    return schema


def _unknown(section: str, key: str | None) -> ValueError:
    """An 'unknown section/key' error with the closest valid name."""
    schema = _schema()
    if section not in schema:
        given = section if key is None else f"{section}.{key}"
        close = difflib.get_close_matches(section, list(schema), n=1)
        hint = f"did you mean {close[0]}?" if close else f"sections: {', '.join(schema)}"
        return ValueError(f"{given}: unknown section {section!r}; {hint}")
    full = [f"{s}.{k}" for s, keys in schema.items() for k in keys]
    name = f"{section}.{key}"
    close = difflib.get_close_matches(name, full, n=1)
    if close:
        hint = f"did you mean {close[0]}?"
    else:
        hint = f"keys of [{section}]: {', '.join(schema[section])}"
    return ValueError(f"{name}: unknown key; {hint}")


def _describe(value: Any) -> str:
    """A TOML value in words, for type errors."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"the list {value!r}"
    if isinstance(value, int | float):
        return repr(value)
    return f"{type(value).__name__} {value!r}"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _convert(name: str, kind: str, value: Any) -> Any:
    """One TOML value checked against the key's kind and turned into what the Module stores."""
    unit = _UNITS.get(name)
    unit_text = f" ({unit})" if unit else ""
    if kind in (_FLOAT, _OPT_FLOAT):
        if not _is_number(value):
            raise ValueError(f"{name}: expected a number{unit_text}, got {_describe(value)}")
        return float(value)
    if kind == _INT:
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise ValueError(f"{name}: expected an integer, got {_describe(value)}")
        return value
    if kind == _BOOL:
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true or false, got {_describe(value)}")
        return value
    # _ARRAY: a list of numbers; viscous_size may also be one number for every damper.
    if name == "dampers.viscous_size" and _is_number(value):
        return float(value)
    if not (isinstance(value, list) and all(_is_number(v) for v in value)):
        also = " or one number for every damper" if name == "dampers.viscous_size" else ""
        raise ValueError(
            f"{name}: expected a list of numbers{also}{unit_text}, got {_describe(value)}"
        )
    return np.asarray(value, dtype=np.float64).reshape(-1)


# --------------------------------------------------------------------------- loading


def _read_toml(file: str | os.PathLike) -> dict[str, Any]:
    shown = os.fspath(file)
    try:
        with open(file, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"config: {shown} is not valid TOML: {err}") from None
    except OSError as err:
        raise ValueError(f"config: cannot read {shown}: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"config: {shown} is not valid TOML: {err}") from None


def _file_overrides(data: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(section, key, raw value) triples of a parsed file, in file order; `preset` excluded."""
    schema = _schema()
    out = []
    for section, table in data.items():
        if section == "preset":
            continue
        if section not in schema:
            raise _unknown(section, None)
        if not isinstance(table, dict):
            raise ValueError(  # noqa: TRY004 (a wrong type is an invalid input: exit code 2)
                f"{section}: expected a table [{section}], got {_describe(table)}"
            )
        for key, value in table.items():
            if key not in schema[section]:
                raise _unknown(section, key)
            out.append((section, key, value))
    return out


_SET_RE = re.compile(r"^\s*([^=\s]+)\s*=(.*)$", re.DOTALL)


def _parse_set(text: str) -> tuple[str, str, Any]:
    """`SECTION.KEY=VALUE`, VALUE read as a TOML value."""
    match = _SET_RE.match(text)
    if not match:
        raise ValueError(f"{text.strip()}: expected SECTION.KEY=VALUE, e.g. wing.mass=51.1")
    name, raw = match.group(1), match.group(2).strip()
    if name == "preset":
        raise ValueError("preset: cannot be set with --set; use --preset or the file's preset")
    section, dot, key = name.partition(".")
    if not dot or not key:
        raise ValueError(f"{name}: expected SECTION.KEY=VALUE, e.g. wing.mass=51.1")
    schema = _schema()
    if section not in schema or key not in schema[section]:
        raise _unknown(section, key)
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError as err:
        raise ValueError(
            f"{name}: cannot read {raw!r} as a TOML value (strings need quotes): {err}"
        ) from None
    if list(parsed) != ["v"]:
        raise ValueError(f"{name}: cannot read {raw!r} as a single TOML value")
    return section, key, parsed["v"]


def _resolve_dampers(base: params.Dampers, given: dict[str, Any]) -> params.Dampers:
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

    The file may name its base with a top-level ``preset = "..."`` (it replaces ``preset``);
    every key it omits keeps the base's value. Each string of ``sets`` is
    ``SECTION.KEY=VALUE`` with VALUE a TOML value, applied in order after the file. The result
    is checked by :func:`validate`; every problem raises a one-line ValueError naming the key.
    """
    if isinstance(sets, str):
        sets = [sets]  # a single string would otherwise be split into characters
    schema = _schema()
    overrides: list[tuple[str, str, Any]] = []
    if file is not None:
        data = _read_toml(file)
        if "preset" in data:
            if not isinstance(data["preset"], str):
                raise ValueError(
                    f"preset: expected a preset name in quotes, got {_describe(data['preset'])}"
                )
            preset = data["preset"]
        overrides += _file_overrides(data)
    overrides += [_parse_set(text) for text in sets]
    base = params.preset(preset)

    given: dict[str, dict[str, Any]] = {}
    for section, key, value in overrides:
        name = f"{section}.{key}"
        given.setdefault(section, {})[key] = _convert(name, schema[section][key], value)

    changes: dict[str, Any] = {}
    for section, values in given.items():
        module = getattr(base, section)
        if section == "dampers":
            changes[section] = _resolve_dampers(module, values)
        else:
            changes[section] = dataclasses.replace(module, **values)
    cfg = dataclasses.replace(base, **changes) if changes else base
    return validate(cfg)


# --------------------------------------------------------------------------- validation


def require_x64() -> None:
    """Refuse to run in float32: flutter eigenvalues and Riccati solves need float64 (SPEC 1).

    Entry points (CLI, tests, studies) switch x64 on; importing the library never does.
    """
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "harwing_jax needs float64: call jax.config.update('jax_enable_x64', True) "
            "before using it"
        )


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return repr(value)


def _invalid(name: str, value: Any, rule: str, unit: bool = True) -> ValueError:
    text = _UNITS.get(name) if unit else None
    return ValueError(
        f"{name} = {_fmt(value)} is invalid: {rule}" + (f" ({text})" if text else "")
    )


def _scalar(name: str, value: Any) -> float | None:
    """A float leaf as a Python float, or None for a tracer (nothing to check under a trace)."""
    if isinstance(value, jax.core.Tracer):
        return None
    if isinstance(value, bool | np.bool_ | str):
        raise ValueError(f"{name} = {value!r} is invalid: must be a real number")  # noqa: TRY004
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is invalid: must be a real number") from None
    if arr.shape != ():
        raise ValueError(f"{name} is invalid: must be a single number, got shape {arr.shape}")
    x = float(arr)
    if not math.isfinite(x):
        raise _invalid(name, x, "must be a finite number")
    return x


def _check_model(model: params.Model) -> None:
    for key, (lo, hi) in _INT_RANGES.items():
        section, field = key.split(".")
        if section != "model":
            continue
        _check_int(key, getattr(model, field), lo, hi)
    if not isinstance(model.typical_section, bool):
        raise ValueError(  # noqa: TRY004
            f"model.typical_section = {model.typical_section!r} is invalid: must be true or false"
        )
    if model.typical_section:
        needs = {"n_bending": (1,), "n_torsion": (1,), "n_aileron": (0, 1), "n_strips": (1,)}
        for field, allowed in needs.items():
            value = getattr(model, field)
            if value not in allowed:
                choice = " or ".join(map(str, allowed))
                raise ValueError(
                    f"model.{field} = {value} is invalid: must be {choice} for a typical "
                    "section (model.typical_section = true)"
                )


def _check_int(name: str, value: Any, lo: int, hi: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ValueError(  # noqa: TRY004
            f"{name} = {value!r} is invalid: must be an integer in [{lo}, {hi}]"
        )
    if not lo <= value <= hi:
        raise ValueError(f"{name} = {value} is invalid: must be an integer in [{lo}, {hi}]")


def _check_scalars(cfg: Config) -> dict[str, float | None]:
    """Finiteness and the simple range rules of every scalar float; returns the values."""
    values: dict[str, float | None] = {}
    for section, keys in _schema().items():
        module = getattr(cfg, section)
        for key, kind in keys.items():
            name = f"{section}.{key}"
            raw = getattr(module, key)
            if kind == _OPT_FLOAT and raw is None:
                values[name] = None
            elif kind in (_FLOAT, _OPT_FLOAT):
                values[name] = _scalar(name, raw)
    for name, x in values.items():
        if x is None:
            continue
        if name in _POSITIVE and not x > 0:
            raise _invalid(name, x, "must be > 0")
        if name in _BELOW_ONE and not x < 1:
            raise _invalid(name, x, "must satisfy 0 < value < 1")
        if name in _NON_NEGATIVE and not x >= 0:
            raise _invalid(name, x, "must be >= 0")
        if name in _RATIO and not 0 <= x < 1:
            raise _invalid(name, x, "must satisfy 0 <= value < 1", unit=False)
    return values


def _check_wing(values: dict[str, float | None], n_aileron: int) -> None:
    for name in ("wing.elastic_axis", "wing.hinge"):
        x = values[name]
        if x is not None and not -1 < x < 1:
            raise _invalid(name, x, "must satisfy -1 < value < 1 (semichords aft of mid-chord)")
    for name in ("wing.inertia_aileron", "wing.aileron_stiffness"):
        x = values[name]
        if x is None:
            continue
        if n_aileron > 0 and not x > 0:
            raise _invalid(name, x, "must be > 0 when model.n_aileron > 0")
        if not x >= 0:
            raise _invalid(name, x, "must be >= 0")
    keys = "mass static_moment_pitch static_moment_aileron inertia_pitch inertia_aileron"
    w = {k: values[f"wing.{k}"] for k in keys.split()}
    b, a, c = values["wing.semichord"], values["wing.elastic_axis"], values["wing.hinge"]
    if any(v is None for v in (*w.values(), a, b, c)):
        return
    m, s_a, s_b, i_a, i_b = (w[k] for k in keys.split())
    if n_aileron == 0:
        if not m * i_a > s_a**2:
            raise ValueError(
                f"wing.static_moment_pitch = {_fmt(s_a)} is invalid: the section mass matrix "
                f"is not positive definite; need static_moment_pitch^2 < mass * inertia_pitch "
                f"(= {_fmt(m * i_a)}) (kg m/m)"
            )
        return
    coupling = i_b + b * (c - a) * s_b
    ms = np.array([[m, s_a, s_b], [s_a, i_a, coupling], [s_b, coupling, i_b]])
    smallest = float(np.linalg.eigvalsh(ms)[0])
    if not smallest > 0:
        raise ValueError(
            "wing.static_moment_pitch, wing.static_moment_aileron, wing.inertia_pitch, "
            "wing.inertia_aileron: the section mass matrix [[m, S_a, S_b], [S_a, I_a, "
            "I_b + b(c-a)S_b], [S_b, I_b + b(c-a)S_b, I_b]] is not positive definite "
            f"(smallest eigenvalue {smallest:.6g}); reduce the static moments or raise the "
            "inertias"
        )


def _check_array(name: str, value: Any) -> np.ndarray | None:
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} is invalid: must be a list of numbers") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} is invalid: must be a 1-D list, got shape {arr.shape}")
    for i, x in enumerate(arr):
        if not math.isfinite(x):
            raise _invalid(f"{name}[{i}]", float(x), "must be a finite number")
    return arr


def _check_dampers(cfg: Config) -> None:
    l_span = _scalar("wing.semispan", cfg.wing.semispan)
    positions = _check_array("dampers.positions", cfg.dampers.positions)
    sizes = _check_array("dampers.viscous_size", cfg.dampers.viscous_size)
    if positions is not None and l_span is not None:
        for i, y in enumerate(positions):
            if not 0 <= y <= l_span:
                raise ValueError(
                    f"dampers.positions[{i}] = {_fmt(float(y))} is invalid: must lie in "
                    f"[0, {_fmt(l_span)}] m (the semispan)"
                )
    if sizes is not None:
        n_pos = np.shape(cfg.dampers.positions)[0] if np.ndim(cfg.dampers.positions) else 0
        if sizes.shape[0] != n_pos:
            raise ValueError(
                f"dampers.viscous_size is invalid: has {sizes.shape[0]} values but "
                f"dampers.positions has {n_pos}; give one per damper or a single number"
            )
        for i, x in enumerate(sizes):
            if not x >= 0:
                raise _invalid(f"dampers.viscous_size[{i}]", float(x), "must be >= 0")


def _check_rest(cfg: Config, values: dict[str, float | None]) -> None:
    n = values["mr.n"]
    if n is not None and not n >= 1:
        raise _invalid("mr.n", n, "must be >= 1 (Bouc-Wen exponent)", unit=False)
    deg = values["simulation.initial_aileron_deg"]
    if deg is not None and not abs(deg) < 90:
        raise _invalid("simulation.initial_aileron_deg", deg, "must satisfy -90 < value < 90")
    lo, hi = values["flutter.speed_min"], values["flutter.speed_max"]
    if lo is not None and hi is not None and not hi > lo:
        raise _invalid("flutter.speed_max", hi, f"must be > flutter.speed_min = {_fmt(lo)}")
    _check_int("flutter.n_speeds", cfg.flutter.n_speeds, *_INT_RANGES["flutter.n_speeds"])


def validate(cfg: Config) -> Config:
    """Check every value of ``cfg`` once, in plain Python, before any jitted physics runs.

    Raises ValueError with a one-line message that starts with the offending ``section.key``
    and says what is allowed; returns ``cfg`` unchanged when it is valid. Leaves that are JAX
    tracers are skipped (there is no value to check under a trace). Also requires float64
    (:func:`require_x64`).
    """
    require_x64()
    _check_model(cfg.model)
    values = _check_scalars(cfg)
    _check_wing(values, cfg.model.n_aileron)
    _check_dampers(cfg)
    _check_rest(cfg, values)
    return cfg


# --------------------------------------------------------------------------- writing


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
    ``control.design_speed`` is omitted when None, since TOML has no null (all presets schedule
    the design, so the reloaded value is None again).
    """
    lines = []
    if cfg.name in params.PRESETS:
        lines.append(f"preset = {_toml_value(cfg.name)}")
    else:
        lines.append(f"# built from {cfg.name!r}, which is not a preset; every key is written")
        lines.append(f"preset = {_toml_value(DEFAULT_PRESET)}")
    for section, keys in _schema().items():
        module = getattr(cfg, section)
        lines.append("")
        lines.append(f"[{section}]")
        for key in keys:
            value = getattr(module, key)
            if value is None:
                continue
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- flat keys

_GRADIENT_SECTIONS = ("wing", "air", "dampers")
_KEY_RE = re.compile(r"^([a-z_]+)\.([A-Za-z_0-9]+)(?:\[(\d+)\])?$")


def flat_float_keys(cfg: Config) -> list[str]:
    """Names of every float leaf of wing, air and dampers, in field order.

    Arrays give one name per element (``dampers.positions[0]``); this is the key set of the
    ``gradient`` object that ``harwing flutter --gradient`` reports (SPEC 10).
    """
    schema = _schema()
    keys = []
    for section in _GRADIENT_SECTIONS:
        module = getattr(cfg, section)
        for key, kind in schema[section].items():
            if kind == _ARRAY:
                keys += [f"{section}.{key}[{i}]" for i in range(np.shape(getattr(module, key))[0])]
            elif kind in (_FLOAT, _OPT_FLOAT) and getattr(module, key) is not None:
                keys.append(f"{section}.{key}")
    return keys


def get_value(cfg: Config, key: str) -> Any:
    """The leaf named ``section.key`` (or element ``section.key[i]``) of ``cfg``, unconverted.

    Works on any pytree shaped like a Config, such as the gradient ``jax.grad`` returns.
    """
    match = _KEY_RE.match(key)
    if not match:
        raise ValueError(f"{key}: expected SECTION.KEY or SECTION.KEY[INDEX]")
    section, name, index = match.groups()
    schema = _schema()
    if section not in schema or name not in schema[section]:
        raise _unknown(section, name)
    value = getattr(getattr(cfg, section), name)
    if index is None:
        return value
    n = np.shape(value)[0] if np.ndim(value) else 0
    if schema[section][name] != _ARRAY or int(index) >= n:
        raise ValueError(f"{key}: index out of range; {section}.{name} has {n} values")
    return value[int(index)]
