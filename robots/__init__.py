"""Humanoid robots: a URDF turned into a Pinocchio model plus the facts a walker needs.

`load` takes a built-in name (``g1``, ``talos``) or a robot TOML file (`load_toml`).
"""

from ._builtin import EXAMPLES_DIR, ROBOTS, load, resolve_name, share_dir
from ._constants import GRAVITY
from ._errors import RobotError
from ._robot import Foot, Robot, Side, SoleSpec, from_urdf
from ._toml import load_toml, looks_like_robot_toml
from ._version import __version__

__all__ = [
    "EXAMPLES_DIR",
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
    "load_toml",
    "looks_like_robot_toml",
    "resolve_name",
    "share_dir",
]
