"""Exceptions of the robots package."""


class RobotError(ValueError):
    """A robot could not be loaded: bad name, missing file, unknown frame, bad pose."""
