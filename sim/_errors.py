"""Exceptions of the sim package."""


class SimError(ValueError):
    """A simulation request is invalid: unknown backend or link, bad push, bad state shape."""
