"""Atomic writers for results: a reader never sees a half-written file."""

from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
from typing import Any

import numpy as np

__all__ = [
    "Staged",
    "check_out",
    "jsonable",
    "write_atomic",
    "write_figure",
    "write_json",
    "write_npz",
    "write_run",
    "write_text",
]


def write_figure(path, figure, dpi: int = 130) -> pathlib.Path:
    """A matplotlib figure as PNG at ``path``, atomically (folders created)."""
    return write_atomic(
        path, lambda f: figure.savefig(f, format="png", dpi=dpi, bbox_inches="tight")
    )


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


def check_out(out) -> pathlib.Path:
    """``--out`` checked before any computation: ValueError unless it is (or can become) a
    directory that can be written."""
    out = pathlib.Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a directory")
    parent = out.parent if not out.exists() else out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"out: cannot create or write {out} (no write access to {parent})")
    return out


class Staged:
    """Write a command's outputs into a temporary folder (hidden inside ``out`` when it
    exists, else beside it) and move them into ``out`` only when the command succeeds, so
    that a failure leaves ``out`` as it was.

    ``with Staged(out) as tmp: ...`` writes under ``tmp``; on success every file is moved
    into ``out`` (atomically, file by file, subfolders kept); on any exception the
    temporary folder is removed and ``out`` is untouched."""

    def __init__(self, out):
        self.out = check_out(out)
        self.tmp: pathlib.Path | None = None

    def __enter__(self) -> pathlib.Path:
        # Stage where check_out found write access: inside an existing ``out`` (its parent
        # may be read-only, e.g. --out /tmp), else beside it.
        home = self.out if self.out.is_dir() else self.out.parent
        home.mkdir(parents=True, exist_ok=True)
        self.tmp = pathlib.Path(
            tempfile.mkdtemp(dir=home, prefix=f".{self.out.name}.", suffix=".tmp")
        )
        return self.tmp

    def __exit__(self, kind, value, traceback) -> None:
        import shutil

        assert self.tmp is not None
        try:
            if kind is None:
                self.out.mkdir(parents=True, exist_ok=True)
                for path in sorted(self.tmp.rglob("*")):
                    if path.is_file():
                        target = self.out / path.relative_to(self.tmp)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        os.replace(path, target)
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)
