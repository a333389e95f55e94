"""What the computations may use: grid sizes, memory, and the compilation cache.

Memory is estimated from the sizes before anything is allocated, so that a request that
cannot fit is refused with a one-line message (CLI exit 2) instead of an XLA allocation
failure after minutes of work. The limit and the refusal are
:mod:`harwing_jax.budget`'s (``HARWING_MEMORY_LIMIT_GB``), shared with every other estimate.

The persistent compilation cache (``enable_compilation_cache``) keeps XLA's compiled programs
between runs, in ``$HARWING_CACHE_DIR`` or else ``$XDG_CACHE_HOME/harwing_jax`` (by default
``~/.cache/harwing_jax``); ``HARWING_NO_CACHE=1`` turns it off. The command line turns it
on; so does the Python API, when :mod:`harwing_jax.services` is first imported (a cache
directory the user gave JAX is kept): the README's first snippet then compiles once, not
on every run.
"""

from __future__ import annotations

import math
import os
import pathlib

from ..budget import check_bytes

__all__ = [
    "PROBES_PER_DECADE",
    "cache_dir",
    "check_memory",
    "enable_compilation_cache",
    "grid_size",
    "run_memory",
    "sweep_chunk",
]

PROBES_PER_DECADE = 8
"""Below this density a geometric grid can step over a crossing on the paper's wing (a
ratio of about 1.33 between probes is the coarsest that never did in the tests)."""


def grid_size(n_speeds: int, speed_min: float, speed_max: float) -> int:
    """The probes of a search: ``flutter.n_speeds``, raised to at least
    PROBES_PER_DECADE per decade of the range (so a wide range is searched as finely as a
    narrow one, and gives the same answer).

    The range is :func:`harwing_jax.config.check_speed_range`'s (at most 12 decades, so at
    most 97 probes); a range that is not two finite speeds 0 < speed_min < speed_max is
    refused here too (ValueError), never turned into an infinite number of probes."""
    lo, hi = float(speed_min), float(speed_max)
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ValueError(
            f"flutter.speed_min, flutter.speed_max = {lo!r}, {hi!r} is invalid: the search "
            "range must be finite with 0 < speed_min < speed_max (m/s)"
        )
    decades = math.log10(hi) - math.log10(lo)  # no overflow of the ratio hi / lo
    return max(int(n_speeds), math.ceil(PROBES_PER_DECADE * decades) + 1)


def _per_solve(n_states: int) -> int:
    # As and its speed derivative, LAPACK's workspace, the left and right eigenvectors, the
    # residual and the derivative's product with them (n x n complex each), and room for
    # XLA's copies.
    return 8 * n_states**2 * 20


def check_memory(
    n_states: int,
    *,
    probes: int,
    what: str,
    eigenvalues_only: bool = False,
    batch: int = 1,
    count: str = "flutter.n_speeds",
) -> None:
    """ValueError if ``what`` would need more memory than :func:`memory_limit`.

    ``probes`` counts the speeds (or members) whose eigenvalues are kept, ``count`` names
    what sets that number; ``batch`` the systems solved side by side. The message blames
    whichever of the two, the kept eigenvalues or the model's matrices, needs more."""
    kept = 16 * n_states * probes * (1 if eigenvalues_only else 3) * max(batch, 1)
    solves = _per_solve(n_states) * max(batch, 1)
    if kept >= solves:
        cause, remedy = count, f"use fewer {count.rsplit('.', 1)[-1].replace('n_', '')}"
    else:
        cause, remedy = "model.n_strips", "use fewer strips, modes or dampers"
    check_bytes(kept + solves, what=f"{what} with {n_states} states", cause=cause, remedy=remedy)


def run_memory(n_save: int, floats_per_sample: int, members: int = 1) -> int:
    """Bytes of ``members`` time-domain runs side by side that keep ``floats_per_sample``
    floats at each of ``n_save`` saved instants: the saved arrays three times (the scan's
    stacked output, its concatenation with the initial state, and the copy handed back to
    the host). A 2000 s run with 64 dampers is estimated at 10.2 GiB; its
    process was measured at 8.3 GB resident (issue 13)."""
    return 3 * 8 * int(n_save) * int(floats_per_sample) * max(int(members), 1)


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


def enable_compilation_cache(keep_users: bool = False) -> pathlib.Path | None:
    """Switch on JAX's persistent compilation cache (see the module docstring); a cache
    directory that cannot be created leaves caching off rather than failing the run.
    ``keep_users``: leave a cache directory the user set in JAX already as it is (the
    Python API; the command line always uses its own)."""
    import jax

    if keep_users and jax.config.jax_compilation_cache_dir:
        return pathlib.Path(jax.config.jax_compilation_cache_dir)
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
