"""Small helpers shared by the test modules: configuration edits, pytrees as arrays, the
jitted plant assembly, and in-process ``harwing`` calls with their checks."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json

import equinox as eqx
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from harwing_jax.model import assemble

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

assemble_jit = eqx.filter_jit(assemble)
""":func:`harwing_jax.model.assemble`, compiled once per configuration shape."""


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


# --------------------------------------------------------------------------- the command line


class Run:
    """Exit code and captured streams of one in-process ``harwing`` call."""

    def __init__(self, code: int, out: str, err: str):
        self.code, self.out, self.err = code, out, err

    @property
    def json(self) -> dict:
        return json.loads(self.out)

    @property
    def err_lines(self) -> list[str]:
        return self.err.strip().splitlines()

    def __repr__(self) -> str:  # shown by pytest when an assertion fails
        return f"Run(code={self.code!r}, out={self.out[-2000:]!r}, err={self.err[-2000:]!r})"


def harwing(*argv: str) -> Run:
    """``harwing ARGV`` in this process; argparse's SystemExit (--help, usage errors) included."""
    from harwing_jax.edges import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(list(argv))
        except SystemExit as e:
            code = 0 if e.code is None else e.code
    return Run(code, out.getvalue(), err.getvalue())


def harwing_ok(*argv: str) -> dict:
    run = harwing(*argv)
    assert run.code == 0, run
    return run.json


def assert_invalid(run: Run, *needles: str) -> None:
    """Exit code 2, nothing on stdout, one stderr line containing every needle."""
    assert run.code == 2, run
    assert run.out == "", run
    assert len(run.err_lines) == 1, run
    assert "Traceback" not in run.err, run
    for needle in needles:
        assert needle in run.err_lines[0], run


def assert_png(path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert len(data) > 1000, (path, len(data))
    assert data[:8] == PNG_SIGNATURE, path
