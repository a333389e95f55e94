"""Timings of this code against the NumPy/SciPy baseline (the same as `harwing benchmark`).

python studies/benchmark.py [--quick]
"""

import json
import sys

import jax

jax.config.update("jax_enable_x64", True)

from harwing_jax.edges.benchmark import run  # noqa: E402


def main(argv):
    result = run(
        quick="--quick" in argv, progress=lambda m: print(f"[benchmark] {m}", file=sys.stderr)
    )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main(sys.argv[1:])
