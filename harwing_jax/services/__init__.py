"""Services: a run as a user describes it (a :class:`~harwing_jax.params.Config`), checked
once and handed to the pure programs of :mod:`harwing_jax.programs`; reports in plain
numbers.

Each service is imported on first use (PEP 562), so that a flutter call does not load the
time domain or the optimisers. Importing it turns on the persistent compilation cache
(:func:`.resources.enable_compilation_cache`; ``HARWING_NO_CACHE=1`` keeps it off), so that
the Python API, like the command line, compiles a program once and not in every session."""

from .resources import enable_compilation_cache as _enable_compilation_cache

_enable_compilation_cache(keep_users=True)

_LAZY = {
    name: (f"harwing_jax.services.{name}", None)
    for name in (
        "api",
        "batch",
        "calibration",
        "describing",
        "design",
        "initial_condition",
        "prepare",
        "runner",
        "stability_map",
        "sweep",
        "timedomain",
    )
}


def __getattr__(name: str):
    from ..lazy import load

    return load(globals(), _LAZY, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
