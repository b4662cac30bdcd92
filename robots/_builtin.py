"""Built-in humanoids, from the URDFs shipped by ``example-robot-data``."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path

from ._errors import RobotError
from ._robot import Robot, SoleSpec, from_urdf
from ._share import share_dir


def _robots_dir() -> Path:
    return share_dir() / "example-robot-data" / "robots"


def _g1() -> Robot:
    # G1 has no sole frame: its sole is four 5 mm collision spheres at
    # x in {-0.05, 0.12}, y = +-0.025..0.03, z = -0.03 in the ankle-roll frame.
    # The sole rectangle is their hull at the contact surface (z = -0.035).
    sole = dict(offset=(0.035, 0.0, -0.035), length=0.17, width=0.05)
    standing = {}
    for side in ("left", "right"):
        # Neutral G1 has straight knees: bend them so the CoM can move freely.
        standing |= {
            f"{side}_hip_pitch_joint": -0.3,
            f"{side}_knee_joint": 0.6,
            f"{side}_ankle_pitch_joint": -0.3,
            f"{side}_elbow_joint": 0.3,
        }
    standing |= {"left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2}
    return from_urdf(
        _robots_dir() / "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        name="g1",
        package_dirs=[share_dir()],
        left_sole=SoleSpec(parent_frame="left_ankle_roll_link", **sole),
        right_sole=SoleSpec(parent_frame="right_ankle_roll_link", **sole),
        torso_frame="torso_link",
        standing=standing,
    )


def _talos() -> Robot:
    d = _robots_dir() / "talos_data"
    sole = dict(offset=(0.0, 0.0, 0.0), length=0.20, width=0.11)
    return from_urdf(
        d / "robots/talos_reduced.urdf",
        name="talos",
        package_dirs=[share_dir()],
        left_sole=SoleSpec(parent_frame="left_sole_link", **sole),
        right_sole=SoleSpec(parent_frame="right_sole_link", **sole),
        torso_frame="torso_2_link",
        standing="half_sitting",
        srdf_path=d / "srdf/talos.srdf",
    )


_BUILTIN: dict[str, Callable[[], Robot]] = {"g1": _g1, "talos": _talos}

#: Names `load` accepts.
ROBOTS: tuple[str, ...] = tuple(_BUILTIN)


@functools.cache
def _load_cached(name: str) -> Robot:
    return _BUILTIN[name]()


@functools.cache
def _load_file_cached(path: Path, _stamp: tuple[int, int]) -> Robot:
    from ._toml import load_toml

    return load_toml(path)


#: Where the example robot TOML files ship (``talos.toml``: Talos as a file).
EXAMPLES_DIR: Path = Path(__file__).parent / "examples"


def resolve_name(name: str | os.PathLike) -> str:
    """The canonical form of a `load` argument: a built-in name in lower case, or the
    absolute path of a robot TOML file (so that another process or directory loads the
    same robot).

    Raises:
        RobotError: neither a built-in name nor an existing ``.toml`` file.
    """
    from ._toml import is_robot_file

    if is_robot_file(name):
        path = Path(name).expanduser()
        if not path.is_file():
            raise RobotError(f"robot file not found: {path}")
        return str(path.resolve())
    if isinstance(name, str) and name.lower() in _BUILTIN:
        return name.lower()
    raise RobotError(
        f"unknown robot {name!r}; known robots: {', '.join(ROBOTS)}, "
        "or a robot TOML file (a path ending in .toml)"
    )


def load(name: str | os.PathLike = "g1") -> Robot:
    """Load a built-in humanoid by name (``"g1"``, the default, or ``"talos"``), or the
    one a robot TOML file describes (a path ending in ``.toml``; see `robots._toml`).

    The result is cached per process (a file's, until the file changes); a `Robot` is
    immutable, so sharing it is safe.

    Raises:
        RobotError: unknown name (the message lists the known ones), or a bad robot file
            (the message names the file, the field and the valid choices).
    """
    key = resolve_name(name)
    if key in _BUILTIN:
        return _load_cached(key)
    path = Path(key)
    st = path.stat()
    return _load_file_cached(path, (st.st_mtime_ns, st.st_size))
