"""The edges: the ``harwing`` command, ``reproduce``, figures, writers and the benchmark."""
