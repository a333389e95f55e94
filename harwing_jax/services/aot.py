"""Compiled programs kept between runs, for a fast start of the command line.

JAX's persistent compilation cache (:mod:`harwing_jax.services.resources`) saves XLA's compile, but
every new process still traces and lowers the program, about 0.7 s for a flutter search.
:func:`call` saves that too: the first run exports the traced program (``jax.export``) to the cache
folder, keyed by everything that shapes it (the package's sources, the JAX version, the
settings, the shapes); later runs load and call it. An unreadable entry is traced afresh
and rewritten. The folder is the user's own, trusted as JAX trusts its compilation cache.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.tree_util as jtu
import numpy as np

from .resources import cache_dir

__all__ = ["call"]


@functools.cache
def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _sources() -> list[Path]:
    """Every source file of the package, which any exported program may have traced."""
    package = Path(__file__).resolve().parents[1]
    return sorted(package.rglob("*.py"))


@functools.cache
def _source_digest() -> str:
    # An editable checkout keeps its version number while its code changes, so the key
    # hashes the package's own sources (all of them: a program traces the analysis and
    # model code too): an edited file can never reuse a stale program.
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for path in _sources():
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _key(name: str, static: tuple, treedef, flat: list) -> str:
    parts = [
        name,
        _source_digest(),
        jax.__version__,
        _version("jaxlib"),
        jax.default_backend(),  # an export for one platform refuses to run on another
        repr(static),
        str(treedef),
        repr([(np.shape(x), np.asarray(x).dtype.str) for x in flat]),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def call(name: str, fn: Callable, args: Any, static: tuple, out_like: Any) -> Any:
    """``fn(args, *static)`` through a compiled program cached on disk.

    ``args`` is a pytree of arrays (the traced inputs), ``static`` hashable settings baked
    into the program, and ``out_like`` a pytree with the structure of the result (its leaves
    are ignored), so that a cached program is called without tracing anything.
    """
    flat, treedef = jtu.tree_flatten(args)
    out_def = jtu.tree_structure(out_like)
    shapes = tuple((np.shape(x), np.asarray(x).dtype.str) for x in flat)
    try:
        # A call with the same name, settings and shapes as an earlier one in this process
        # finds its program here, without hashing the sources and settings again.
        memo = (name, static, treedef, shapes)
        program = _BY_CALL.get(memo)
    except TypeError:  # unhashable settings: the digest below is the key
        memo, program = None, None
    if program is None:
        key = _key(name, static, treedef, flat)
        if key not in _LOADED:
            _LOADED[key] = _compiled(key, fn, static, treedef, flat, out_def.num_leaves)
        program = _LOADED[key]
        if memo is not None:
            _BY_CALL[memo] = program
    leaves = program(*flat)
    return jtu.tree_unflatten(out_def, list(leaves))


_LOADED: dict[str, Callable] = {}
"""Programs already loaded in this process, by their cache key."""
_BY_CALL: dict[tuple, Callable] = {}
"""The same programs by (name, settings, structure, shapes) of the calls that used them."""


def _compiled(key, fn, static, treedef, flat, n_out):
    def flat_fn(*leaves):
        return jtu.tree_leaves(fn(jtu.tree_unflatten(treedef, list(leaves)), *static))

    # The exported StableHLO is stored rather than the executable: XLA's CPU executables
    # do not survive serialisation reliably (their fused kernels go missing on reload),
    # while an exported module is lowered again in about 0.05 s and then compiled from
    # JAX's persistent compilation cache.
    root = cache_dir()
    path = None if root is None else root / "exported" / f"{key}.bin"
    exported = None
    if path is not None and path.is_file():
        try:
            exported = jax.export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # noqa: BLE001 - a damaged cache entry is rebuilt, not fatal
            exported = None
    if exported is None:
        specs = [jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype) for x in flat]
        exported = jax.export.export(jax.jit(flat_fn))(*specs)
        if path is not None:
            try:
                data = exported.serialize()
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_bytes(data)
                tmp.replace(path)
            except (OSError, ImportError):
                pass  # a read-only cache only costs the next run the trace
    if len(exported.out_avals) != n_out:  # pragma: no cover - the key covers the structure
        raise RuntimeError("a cached program returns a different structure; clear the cache")
    return jax.jit(exported.call)
