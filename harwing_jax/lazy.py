"""Names a package exposes but imports on first use (PEP 562 ``__getattr__``)."""

from __future__ import annotations

import importlib

__all__ = ["load"]


def load(namespace: dict, lazy: dict, name: str):
    """``namespace[name]``, imported from ``lazy[name] = (module, attribute or None)`` and
    kept there, so the next access is a plain lookup."""
    try:
        module, attribute = lazy[name]
    except KeyError:
        raise AttributeError(
            f"module {namespace['__name__']!r} has no attribute {name!r}"
        ) from None
    value = importlib.import_module(module)
    if attribute is not None:
        value = getattr(value, attribute)
    namespace[name] = value
    return value
