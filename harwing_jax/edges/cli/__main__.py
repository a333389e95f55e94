"""``python -m harwing_jax.edges.cli``: the ``harwing`` command."""

import sys

from .app import main

sys.exit(main())
