"""What the simulator runs when the planner's model is wrong: a perturbed URDF, a noisy sensor.

The planner and the MPC keep the nominal `robots.Robot`; only the simulator loads a copy
of its URDF whose torso link has another mass (inertia scaled with it) and another CoM
(`perturbed_robot`), and the controller reads the state through `NoisySensor`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import TuneError

__all__ = ["NoisySensor", "perturbed_robot"]


def _absolute_mesh(uri: str, robot: Any) -> str:
    if uri.startswith("package://"):
        rel = uri[len("package://") :]
        for d in robot.package_dirs:
            if (Path(d) / rel).is_file():
                return str(Path(d) / rel)
        raise TuneError(f"mesh {uri} does not resolve in {robot.package_dirs}")
    path = Path(uri.removeprefix("file://"))
    return str(path if path.is_absolute() else Path(robot.urdf_path).parent / path)


def _torso_link(robot: Any) -> str:
    import pinocchio as pin

    model = robot.model
    frame = model.frames[model.getFrameId(robot.torso_frame)]
    if frame.type == pin.FrameType.BODY:
        return frame.name
    # A fixed frame on the torso: the body frame of the same joint carries the inertia.
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == frame.parentJoint:
            return f.name
    raise TuneError(f"no link carries the torso frame {robot.torso_frame!r} of {robot.name}")


@contextlib.contextmanager
def perturbed_robot(
    robot: Any, *, mass_scale: float = 1.0, com_offset: Sequence[float] = (0.0, 0.0, 0.0)
) -> Iterator[Any]:
    """The robot with its URDF replaced by a copy whose torso link is perturbed.

    Yields a `robots.Robot` equal to ``robot`` (same Pinocchio model: what the controller
    believes) except ``urdf_path``, a temporary URDF (deleted on exit) whose torso link
    has mass × ``mass_scale`` (inertia scaled alike) and CoM moved by ``com_offset`` [m]
    in the link frame; mesh paths are made absolute. Use it only to build a simulator.
    """
    if mass_scale == 1.0 and not any(com_offset):
        yield robot
        return
    if not mass_scale > 0:
        raise TuneError(f"torso mass scale must be > 0, got {mass_scale:g}")
    link_name = _torso_link(robot)
    tree = ET.parse(robot.urdf_path)
    root = tree.getroot()
    for mesh in root.iter("mesh"):
        if mesh.get("filename"):
            mesh.set("filename", _absolute_mesh(mesh.get("filename"), robot))
    link = next((e for e in root.iter("link") if e.get("name") == link_name), None)
    inertial = None if link is None else link.find("inertial")
    if inertial is None:
        raise TuneError(f"link {link_name!r} of {robot.urdf_path.name} has no <inertial>")
    mass = inertial.find("mass")
    mass.set("value", repr(float(mass.get("value")) * mass_scale))
    inertia = inertial.find("inertia")
    if inertia is not None:
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            if inertia.get(key) is not None:
                inertia.set(key, repr(float(inertia.get(key)) * mass_scale))
    origin = inertial.find("origin")
    if origin is None:
        origin = ET.SubElement(inertial, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
    xyz = np.array([float(x) for x in origin.get("xyz", "0 0 0").split()])
    # The offset is in the link frame; the inertial origin's xyz is in the link frame too.
    xyz += np.asarray(com_offset, dtype=float)
    origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
    with tempfile.TemporaryDirectory(prefix="robustwalk-model-") as tmp:
        path = Path(tmp) / robot.urdf_path.name
        tree.write(path, encoding="unicode")
        yield dataclasses.replace(robot, urdf_path=path)


class NoisySensor:
    """A controller wrapper that adds Gaussian noise to the state the controller reads.

    ``q`` is moved on the manifold, ``q ⊕ n_q`` with n_q ~ N(0, std_q² I) in the
    tangent space (base position, base orientation, joints), ``v`` gets n_v ~
    N(0, std_v² I). The simulation itself (and its log) keeps the true state.

    Args:
        inner: the controller.
        model: the Pinocchio model of the robot (for ⊕).
        std_q: [m, rad]; std_v: [m/s, rad/s].
        seed: the noise stream's seed.
    """

    def __init__(self, inner: Any, model: Any, *, std_q: float, std_v: float, seed: int) -> None:
        self.inner = inner
        self.model = model
        self.std_q = float(std_q)
        self.std_v = float(std_v)
        self._rng = np.random.default_rng([int(seed), 0x5E45])

    def set_dt(self, dt: float) -> None:
        set_dt = getattr(self.inner, "set_dt", None)
        if callable(set_dt):
            set_dt(dt)

    def _noisy(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import pinocchio as pin

        nv = self.model.nv
        if self.std_q > 0:
            q = pin.integrate(self.model, q, self._rng.normal(0.0, self.std_q, nv))
        if self.std_v > 0:
            v = v + self._rng.normal(0.0, self.std_v, nv)
        return q, v

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self.inner.reset(t, *self._noisy(q, v))

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.inner(t, *self._noisy(q, v))

    def __getattr__(self, name: str) -> Any:  # MPC statistics and the like pass through
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)
