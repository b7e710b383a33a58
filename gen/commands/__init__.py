"""One module per area, each with ``register(registry)`` (see :mod:`robocordic.gen.cli`); :mod:`.common` holds what
they share."""
