"""What the computations may use: grid sizes, memory, and the compilation cache.

Memory is estimated from the sizes before anything is allocated, so that a request that
cannot fit is refused with a one-line message (CLI exit 2) instead of an XLA allocation
failure after minutes of work. The limit is ``HARWING_MEMORY_LIMIT_GB`` (gigabytes) if set,
else half the machine's memory, at most 16 GiB.

The persistent compilation cache (``enable_compilation_cache``) keeps XLA's compiled programs
between runs, in ``$HARWING_CACHE_DIR`` or else ``$XDG_CACHE_HOME/harwing_jax`` (by default
``~/.cache/harwing_jax``); ``HARWING_NO_CACHE=1`` turns it off.
"""

from __future__ import annotations

import math
import os
import pathlib

__all__ = [
    "PROBES_PER_DECADE",
    "cache_dir",
    "check_memory",
    "enable_compilation_cache",
    "grid_size",
    "memory_limit",
    "sweep_chunk",
]

PROBES_PER_DECADE = 8
"""Below this density a geometric grid can step over a crossing on the paper's wing (a
ratio of about 1.33 between probes is the coarsest that never did in the tests)."""
_GIB = 1024**3


def grid_size(n_speeds: int, speed_min: float, speed_max: float) -> int:
    """The probes of a search: ``flutter.n_speeds``, raised to at least
    PROBES_PER_DECADE per decade of the range (so a wide range is searched as finely as a
    narrow one, and gives the same answer)."""
    decades = math.log10(speed_max / speed_min)
    return max(int(n_speeds), math.ceil(PROBES_PER_DECADE * decades) + 1)


def memory_limit() -> int:
    """Bytes a single computation may use."""
    text = os.environ.get("HARWING_MEMORY_LIMIT_GB")
    if text:
        try:
            value = float(text)
        except ValueError:
            raise ValueError(
                f"HARWING_MEMORY_LIMIT_GB = {text!r} is invalid: must be a number of gigabytes"
            ) from None
        if not value > 0:
            raise ValueError(f"HARWING_MEMORY_LIMIT_GB = {text!r} is invalid: must be > 0")
        return int(value * _GIB)
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        physical = 8 * _GIB
    return int(min(physical // 2, 16 * _GIB))


def _per_solve(n_states: int) -> int:
    # Two n x n real matrices in, LAPACK's Hessenberg workspace, the n x n complex distance
    # matrix that matches eigenvalues between solves, and room for XLA's copies.
    return 8 * n_states**2 * 12


def check_memory(
    n_states: int, *, probes: int, what: str, eigenvalues_only: bool = False, batch: int = 1
) -> None:
    """ValueError if ``what`` would need more memory than :func:`memory_limit`.

    ``probes`` counts the speeds whose eigenvalues are kept; ``batch`` the systems solved
    side by side."""
    kept = 16 * n_states * probes * (1 if eigenvalues_only else 3) * max(batch, 1)
    need = kept + _per_solve(n_states) * max(batch, 1)
    limit = memory_limit()
    if need > limit:
        raise ValueError(
            f"model.n_strips: {what} with {n_states} states needs about {need / _GIB:.1f} GiB, "
            f"more than the limit of {limit / _GIB:.1f} GiB (HARWING_MEMORY_LIMIT_GB); use "
            "fewer strips, modes or speeds"
        )


def sweep_chunk(n_states: int) -> int:
    """State matrices eigen-solved side by side in a sweep: about 64 MiB of them."""
    return int(max(1, min(256, (64 * 1024**2) // _per_solve(n_states))))


def cache_dir() -> pathlib.Path | None:
    """Where compiled programs are kept between runs, or None if caching is off."""
    if os.environ.get("HARWING_NO_CACHE", "") not in ("", "0"):
        return None
    if os.environ.get("HARWING_CACHE_DIR"):
        return pathlib.Path(os.environ["HARWING_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "harwing_jax"


def enable_compilation_cache() -> pathlib.Path | None:
    """Switch on JAX's persistent compilation cache (see the module docstring); a cache
    directory that cannot be created leaves caching off rather than failing the run."""
    import jax

    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
