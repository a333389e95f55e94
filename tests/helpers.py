"""Small helpers shared by the test modules."""

import dataclasses

import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np


def with_wing(cfg, **changes):
    return dataclasses.replace(cfg, wing=dataclasses.replace(cfg.wing, **changes))


def with_model(cfg, **changes):
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, **changes))


def with_dampers(cfg, positions, sizes):
    d = dataclasses.replace(
        cfg.dampers, positions=np.asarray(positions, float), viscous_size=np.asarray(sizes, float)
    )
    return dataclasses.replace(cfg, dampers=d)


def as_arrays(tree):
    """Every float leaf a float64 JAX array: new values then reuse a compiled function, and
    equinox's filtered transforms differentiate them."""
    return jtu.tree_map(lambda x: jnp.asarray(x, dtype=float), tree)
