"""``python -m harwing_jax.edges.cli``: the ``harwing`` command."""

from .app import entry

entry()
