"""Services: a run as a user describes it (a :class:`~harwing_jax.params.Config`), checked
once and handed to the pure programs of :mod:`harwing_jax.programs`; reports in plain
numbers."""
