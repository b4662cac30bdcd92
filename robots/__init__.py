"""Humanoid robots: a URDF turned into a Pinocchio model plus the facts a walker needs."""

from ._builtin import ROBOTS, load, share_dir
from ._constants import GRAVITY
from ._errors import RobotError
from ._robot import Foot, Robot, Side, SoleSpec, from_urdf
from ._version import __version__

__all__ = [
    "GRAVITY",
    "ROBOTS",
    "Foot",
    "Robot",
    "RobotError",
    "Side",
    "SoleSpec",
    "__version__",
    "from_urdf",
    "load",
    "share_dir",
]
