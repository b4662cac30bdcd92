"""Small facts read from a URDF that simulators need and Pinocchio does not keep."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

#: Mass given to URDF links that have no ``<inertial>`` (Pinocchio counts them as 0). [kg]
MASSLESS_LINK_MASS = 1e-5


@functools.cache
def links_without_inertial(urdf_path: Path) -> frozenset[str]:
    """Names of the links that have no ``<inertial>`` element (Pinocchio: mass 0)."""
    root = ET.parse(urdf_path).getroot()
    return frozenset(
        link.get("name", "") for link in root.iter("link") if link.find("inertial") is None
    )
