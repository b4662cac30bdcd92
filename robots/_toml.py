"""A humanoid described by a small TOML file, loaded like a built-in one.

The file (every path relative to the file itself, or a ``package://PKG/...`` URI that
the package directories resolve)::

    name = "talos"                        # optional; default: the file's stem
    urdf = "package://example-robot-data/robots/talos_data/robots/talos_reduced.urdf"
    srdf = "package://example-robot-data/robots/talos_data/srdf/talos.srdf"  # optional
    package_dirs = ["meshes_root"]        # optional; resolve package:// URIs (the
                                          # installed example-robot-data is searched last)
    torso_frame = "torso_2_link"
    standing = "half_sitting"             # an SRDF configuration, or a table below
    locked_joints = ["arm_left_1_joint"]  # optional: joints the whole-body MPC's
                                          # prediction holds rigid (default: arms, head)

    [left_sole]                           # and [right_sole]: the sole rectangle
    frame = "left_sole_link"              # the URDF frame it is fixed to
    offset = [0.0, 0.0, 0.0]              # its centre in that frame [m] (default 0)
    length = 0.20                         # along the frame's x [m]
    width = 0.11                          # along its y [m]

``standing`` may instead be a table ``[standing]`` of joint name = angle [rad] on top
of the neutral pose (then no ``srdf`` is needed). A bad file raises `RobotError`
naming the file, the field and the valid choices.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ._errors import RobotError
from ._robot import Robot, SoleSpec, from_urdf
from ._share import share_dir

#: Fields of a robot TOML file, in the order the docs list them.
FIELDS: tuple[str, ...] = (
    "name", "urdf", "srdf", "package_dirs", "torso_frame", "standing", "locked_joints",
    "left_sole", "right_sole",
)
#: Fields every robot TOML file must have.
REQUIRED: tuple[str, ...] = ("urdf", "torso_frame", "left_sole", "right_sole")
#: Fields of a ``[left_sole]`` / ``[right_sole]`` table.
SOLE_FIELDS: tuple[str, ...] = ("frame", "offset", "length", "width")


def is_robot_file(path: str | os.PathLike) -> bool:
    """True if ``path`` names a robot TOML file: a ``.toml`` path (it need not exist yet).

    A scenario file is a TOML file too; `looks_like_robot_toml` tells them apart by content.
    """
    return isinstance(path, os.PathLike | str) and str(path).lower().endswith(".toml")


def looks_like_robot_toml(path: str | os.PathLike) -> bool:
    """True if ``path`` is a readable TOML file with a ``urdf`` field (scenarios have none)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "urdf" in data


class _FieldError(Exception):
    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")


def _string(data: Mapping[str, Any], key: str, where: str = "") -> str:
    value = data[key]
    if not isinstance(value, str) or not value:
        raise _FieldError(where + key, f"expected a non-empty string, got {value!r}")
    return value


def _number(data: Mapping[str, Any], key: str, where: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _FieldError(where + key, f"expected a finite number, got {value!r}")
    return float(value)


def _strings(data: Mapping[str, Any], key: str) -> tuple[str, ...]:
    value = data[key]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise _FieldError(key, f"expected a list of strings, got {value!r}")
    return tuple(value)


def _check_keys(data: Mapping[str, Any], valid: tuple[str, ...], where: str) -> None:
    for key in data:
        if key not in valid:
            raise _FieldError(
                where + key, f"unknown field; valid fields: {', '.join(valid)}"
            )


def _package_dirs(data: Mapping[str, Any], base: Path) -> tuple[Path, ...]:
    dirs = [base / d for d in _strings(data, "package_dirs")] if "package_dirs" in data else []
    for d in dirs:
        if not d.is_dir():
            raise _FieldError("package_dirs", f"directory not found: {d}")
    try:
        installed = share_dir()
    except RobotError:  # example-robot-data not installed: only the file's own dirs
        return tuple(dirs)
    return tuple(dirs) + ((installed,) if installed not in dirs else ())


def _resolve(text: str, key: str, base: Path, dirs: tuple[Path, ...]) -> Path:
    """A path relative to the TOML file, or a ``package://`` URI found in ``dirs``."""
    if text.startswith("package://"):
        rel = text[len("package://") :]
        for d in dirs:
            if (d / rel).is_file():
                return d / rel
        where = ", ".join(str(d) for d in dirs) or "none"
        raise _FieldError(key, f"{text} is in none of the package directories ({where})")
    path = base / Path(text).expanduser()
    if not path.is_file():
        raise _FieldError(key, f"file not found: {path}")
    return path


def _sole(data: Mapping[str, Any], key: str) -> SoleSpec:
    table = data[key]
    if not isinstance(table, Mapping):
        raise _FieldError(key, f"expected a table [{key}] with {', '.join(SOLE_FIELDS)}")
    where = f"{key}."
    _check_keys(table, SOLE_FIELDS, where)
    for k in ("frame", "length", "width"):
        if k not in table:
            raise _FieldError(where + k, "missing")
    offset = table.get("offset", [0.0, 0.0, 0.0])
    if (
        not isinstance(offset, list)
        or len(offset) != 3
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in offset)
    ):
        raise _FieldError(where + "offset", f"expected 3 numbers [m], got {offset!r}")
    length, width = _number(table, "length", where), _number(table, "width", where)
    for k, v in (("length", length), ("width", width)):
        if v <= 0:
            raise _FieldError(where + k, f"must be > 0 m, got {v:g}")
    return SoleSpec(
        parent_frame=_string(table, "frame", where),
        offset=tuple(float(x) for x in offset),
        length=length,
        width=width,
    )


def _standing(data: Mapping[str, Any]) -> Mapping[str, float] | str | None:
    if "standing" not in data:
        return None
    value = data["standing"]
    if isinstance(value, str):
        if "srdf" not in data:
            raise _FieldError("standing", f"{value!r} names an SRDF configuration: give srdf")
        return value
    if isinstance(value, Mapping):
        return {joint: _number(value, joint, "standing.") for joint in value}
    raise _FieldError(
        "standing", f"expected an SRDF configuration name or a table joint = angle, got {value!r}"
    )


def load_toml(path: str | os.PathLike) -> Robot:
    """Load the robot a TOML file describes (format: the module docstring).

    Raises:
        RobotError: missing or unreadable file, bad TOML, a missing, unknown or bad field
            (the message names the file, the field and the valid choices), or anything
            `from_urdf` rejects (unknown frames or joints, a pose off the ground).
    """
    path = Path(path)
    if not path.is_file():
        raise RobotError(f"robot file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise RobotError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RobotError(f"{path}: cannot read: {e}") from None
    base = path.parent
    try:
        _check_keys(data, FIELDS, "")
        for key in REQUIRED:
            if key not in data:
                raise _FieldError(key, f"missing (required: {', '.join(REQUIRED)})")
        dirs = _package_dirs(data, base)
        urdf = _resolve(_string(data, "urdf"), "urdf", base, dirs)
        srdf = _resolve(_string(data, "srdf"), "srdf", base, dirs) if "srdf" in data else None
        name = _string(data, "name") if "name" in data else path.stem
        torso = _string(data, "torso_frame")
        left, right = _sole(data, "left_sole"), _sole(data, "right_sole")
        standing = _standing(data)
        locked = _strings(data, "locked_joints") if "locked_joints" in data else None
    except _FieldError as e:
        raise RobotError(f"{path}: {e}") from None
    try:
        robot = from_urdf(
            urdf,
            name=name,
            package_dirs=dirs,
            left_sole=left,
            right_sole=right,
            torso_frame=torso,
            standing=standing,
            srdf_path=srdf,
        )
    except RobotError as e:
        raise RobotError(f"{path}: {e}") from None
    if locked is not None:
        unknown = [j for j in locked if j not in robot.joint_names]
        if unknown:
            raise RobotError(
                f"{path}: locked_joints: {', '.join(map(repr, unknown))} not actuated "
                f"joints of {urdf.name}; valid: {', '.join(robot.joint_names)}"
            )
        import dataclasses

        robot = dataclasses.replace(robot, mpc_locked_joints=locked)
    return robot
