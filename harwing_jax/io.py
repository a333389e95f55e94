"""Atomic writers for results: a reader never sees a half-written file."""

from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
from typing import Any

import numpy as np

__all__ = ["write_atomic", "write_text", "write_json", "write_npz", "write_run", "jsonable"]


def write_atomic(path, write) -> pathlib.Path:
    """Call ``write(binary_file)`` on a temporary file beside ``path``, then rename it."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        # mkstemp creates the file 0600; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text(path, text: str) -> pathlib.Path:
    return write_atomic(path, lambda f: f.write(text.encode()))


def jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray) or hasattr(value, "__array__"):
        return jsonable(np.asarray(value).tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_json(path, obj: Any) -> pathlib.Path:
    return write_text(path, json.dumps(jsonable(obj), indent=2) + "\n")


def write_npz(path, **arrays) -> pathlib.Path:
    return write_atomic(
        path, lambda f: np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
    )


def write_run(out, result: dict, config_toml: str, **arrays) -> None:
    """The standard contents of an ``--out`` directory: result.json, the resolved
    configuration as config.toml and, when given, the arrays as arrays.npz."""
    out = pathlib.Path(out)
    write_json(out / "result.json", result)
    write_text(out / "config.toml", config_toml)
    if arrays:
        write_npz(out / "arrays.npz", **arrays)
