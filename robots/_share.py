"""Where the installed robot descriptions are (example-robot-data's share directory)."""

from __future__ import annotations

import sysconfig
from pathlib import Path

from ._errors import RobotError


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
