"""``harwing benchmark``: the paired, interleaved timings of this package against the best
a SciPy user would write (:mod:`.baseline_numpy`), one module per group of rows."""

from .suite import run

__all__ = ["run"]
