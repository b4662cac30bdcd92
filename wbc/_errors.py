"""The package's exception root."""


class WBCError(ValueError):
    """Bad input to the whole-body controller or its iLQG core (shapes, names, bounds)."""
