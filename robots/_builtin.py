"""Built-in humanoids, from the URDFs shipped by ``example-robot-data``."""

from __future__ import annotations

import functools
import sysconfig
from collections.abc import Callable
from pathlib import Path

from ._errors import RobotError
from ._robot import Robot, SoleSpec, from_urdf


def share_dir() -> Path:
    """``.../cmeel.prefix/share``: the package directory for ``package://example-robot-data``."""
    for key in ("purelib", "platlib"):
        d = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share"
        if (d / "example-robot-data").is_dir():
            return d
    raise RobotError(
        "example-robot-data is not installed (pip install 'example-robot-data>=6'); "
        "it ships the G1 and Talos URDFs"
    )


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


def load(name: str = "g1") -> Robot:
    """Load a built-in humanoid by name (``"g1"``, the default, or ``"talos"``).

    The result is cached per process; a `Robot` is immutable, so sharing it is safe.

    Raises:
        RobotError: unknown name (the message lists the known ones).
    """
    if not isinstance(name, str) or name.lower() not in _BUILTIN:
        raise RobotError(f"unknown robot {name!r}; known robots: {', '.join(ROBOTS)}")
    return _load_cached(name.lower())
