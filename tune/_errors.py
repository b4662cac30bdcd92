"""Exceptions of the tune package."""


class TuneError(ValueError):
    """A tuning request the user must fix: bad scenario, bad run directory, bad option."""
