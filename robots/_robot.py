"""The `Robot`: a Pinocchio model plus the facts a walking controller needs."""

from __future__ import annotations

import dataclasses
import difflib
import enum
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._errors import RobotError

#: Largest height of a sole above the ground in the standing pose still counted as "on it".
_GROUND_TOLERANCE = 2e-3  # [m]


class Side(enum.Enum):
    """Which foot."""

    LEFT = "left"
    RIGHT = "right"

    @property
    def other(self) -> Side:
        return Side.RIGHT if self is Side.LEFT else Side.LEFT


@dataclasses.dataclass(frozen=True, kw_only=True)
class SoleSpec:
    """How to place a foot's sole frame, given to `from_urdf`.

    The sole frame has its origin at the centre of the sole rectangle, on the
    contact surface, with its axes parallel to those of ``parent_frame``
    (x forward along the foot, z up out of the sole when standing).

    Attributes:
        parent_frame: an existing frame of the URDF (link or joint) the sole is fixed to.
        offset: sole centre in ``parent_frame`` coordinates. [m]
        length: sole extent along its x axis. [m]
        width: sole extent along its y axis. [m]
    """

    parent_frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    length: float  # [m]
    width: float  # [m]

    def __post_init__(self) -> None:
        if not (self.length > 0 and self.width > 0):
            raise RobotError(
                f"sole of {self.parent_frame!r}: length and width must be positive, "
                f"got {self.length} x {self.width} m"
            )
        if len(self.offset) != 3:
            raise RobotError(f"sole offset must have 3 components, got {self.offset!r}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Foot:
    """One foot of a loaded robot.

    Attributes:
        side: left or right.
        frame: name of the sole frame in the Pinocchio model (centre of the sole, on its surface).
        frame_id: its index in ``model.frames``.
        joint_id: the Pinocchio joint that carries the foot.
        placement_in_joint: sole frame in the parent joint's frame (for contact models).
        parent_link: the URDF link the sole belongs to (for simulators).
        length: sole extent along the sole x axis. [m]
        width: sole extent along the sole y axis. [m]
    """

    side: Side
    frame: str
    frame_id: int
    joint_id: int
    placement_in_joint: pin.SE3
    parent_link: str
    length: float  # [m]
    width: float  # [m]

    @property
    def half_extents(self) -> np.ndarray:
        """(half length, half width) of the sole rectangle. [m]"""
        return np.array([0.5 * self.length, 0.5 * self.width])

    def corners_in_sole(self) -> np.ndarray:
        """The four sole corners in the sole frame, shape (4, 3), counter-clockwise. [m]"""
        hx, hy = self.half_extents
        return np.array([[hx, hy, 0.0], [-hx, hy, 0.0], [-hx, -hy, 0.0], [hx, -hy, 0.0]])


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Robot:
    """A humanoid loaded for walking.

    Attributes:
        name: short name (``"g1"``, ``"talos"``, or the user's).
        model: Pinocchio model with a free-flyer root and one sole frame per foot.
        urdf_path: the URDF the model was built from (simulators load it too).
        package_dirs: directories that resolve ``package://`` mesh URIs.
        feet: (left, right).
        q_standing: standing configuration, soles flat on the ground z = 0, shape (nq,).
        torso_frame: frame whose height and orientation the controller regulates.
        base_frame: the root link's frame (pelvis).
        mass: total mass. [kg]
        com_height: CoM height above the ground in ``q_standing``. [m]
        effort_limit: torque bound of each actuated joint, shape (nu,). [N m]
        velocity_limit: speed bound of each actuated joint, shape (nu,). [rad/s]
        joint_names: actuated joints in Pinocchio (and URDF simulator) order.
        mpc_locked_joints: the joints a whole-body controller's prediction should hold
            rigid (a robot TOML file's ``locked_joints``); None: the controller's default.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    package_dirs: tuple[Path, ...]
    feet: tuple[Foot, Foot]
    q_standing: np.ndarray
    torso_frame: str
    base_frame: str
    mass: float  # [kg]
    com_height: float  # [m]
    effort_limit: np.ndarray  # [N m]
    velocity_limit: np.ndarray  # [rad/s]
    joint_names: tuple[str, ...]
    mpc_locked_joints: tuple[str, ...] | None = None
    _locked: tuple[str, ...] = dataclasses.field(default=(), repr=False)
    _full: Robot | None = dataclasses.field(default=None, repr=False)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def nu(self) -> int:
        """Number of actuated joints (all but the free flyer)."""
        return self.model.nv - 6

    def foot(self, side: Side | str) -> Foot:
        """The foot on ``side`` (a `Side` or ``"left"``/``"right"``)."""
        side = _side(side)
        return self.feet[0] if side is Side.LEFT else self.feet[1]

    def create_data(self) -> pin.Data:
        return self.model.createData()

    def sole_placements(self, q: np.ndarray, data: pin.Data | None = None) -> dict[Side, pin.SE3]:
        """World placement of each sole frame at configuration ``q``."""
        data = data if data is not None else self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        return {f.side: data.oMf[f.frame_id].copy() for f in self.feet}

    def com(self, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """World CoM position at ``q``, shape (3,). [m]"""
        data = data if data is not None else self.model.createData()
        return pin.centerOfMass(self.model, data, q).copy()

    @property
    def locked_joints(self) -> tuple[str, ...]:
        """Joints of the full URDF that this model holds rigid (see `with_locked_joints`)."""
        return self._locked

    @property
    def full(self) -> Robot:
        """The robot with every joint free (itself when nothing is locked)."""
        return self._full if self._full is not None else self

    def with_locked_joints(self, names: Sequence[str]) -> Robot:
        """A reduced robot whose joints ``names`` are held rigid at their standing angle.

        A controller can plan on the reduced model (fewer states, and none of the very
        light links that make long integration steps unstable) while the simulator runs
        the full URDF: ``joint_names`` of the result is the subset still actuated.

        Raises:
            RobotError: a name that is not an actuated joint (close matches listed).
        """
        base = self.full
        if not names:
            return base
        model = base.model
        ids = []
        for name in names:
            if name not in base.joint_names:
                close = difflib.get_close_matches(name, base.joint_names, n=5, cutoff=0.5)
                hint = f"; close matches: {', '.join(close)}" if close else ""
                raise RobotError(f"cannot lock {name!r}: not an actuated joint{hint}")
            ids.append(model.getJointId(name))
        reduced = pin.buildReducedModel(model, sorted(set(ids)), np.asarray(base.q_standing))
        keep = [i for i, n in enumerate(base.joint_names) if n not in set(names)]
        q = np.concatenate([base.q_standing[:7], base.q_standing[7:][keep]])
        feet = []
        for foot in base.feet:
            fid = reduced.getFrameId(foot.frame)
            frame = reduced.frames[fid]
            feet.append(
                dataclasses.replace(
                    foot,
                    frame_id=fid,
                    joint_id=frame.parentJoint,
                    placement_in_joint=frame.placement.copy(),
                )
            )
        effort, velocity = base.effort_limit[keep], base.velocity_limit[keep]
        for arr in (q, effort, velocity):
            arr.setflags(write=False)
        return dataclasses.replace(
            base,
            model=reduced,
            feet=(feet[0], feet[1]),
            q_standing=q,
            effort_limit=effort,
            velocity_limit=velocity,
            joint_names=tuple(base.joint_names[i] for i in keep),
            _locked=tuple(n for n in base.joint_names if n in set(names)),
            _full=base,
        )

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, mass={self.mass:.1f} kg, "
            f"com_height={self.com_height:.3f} m)"
        )


def _side(side: Side | str) -> Side:
    if isinstance(side, Side):
        return side
    try:
        return Side(side)
    except ValueError:
        raise RobotError(f"unknown foot side {side!r}; valid: 'left', 'right'") from None


def _check_meshes(urdf_path: Path, dirs: tuple[Path, ...]) -> None:
    """Every mesh the URDF names must resolve, or simulators fail later with less to go on."""
    text = urdf_path.read_text(errors="replace")
    for uri in dict.fromkeys(re.findall(r'<mesh[^>]*filename="([^"]+)"', text)):
        if uri.startswith("package://"):
            rel = uri[len("package://") :]
            if not any((d / rel).is_file() for d in dirs):
                where = ", ".join(str(d) for d in dirs) or "no package_dirs given"
                raise RobotError(
                    f"mesh {uri} of {urdf_path.name} does not resolve in the package "
                    f"directories ({where})"
                )
        else:
            path = Path(uri.removeprefix("file://"))
            if not path.is_absolute():
                path = urdf_path.parent / path
            if not path.is_file():
                raise RobotError(f"mesh {uri} of {urdf_path.name} not found at {path}")


def _frame_id(model: pin.Model, name: str, what: str) -> int:
    if not model.existFrame(name):
        names = [f.name for f in model.frames]
        close = difflib.get_close_matches(name, names, n=5, cutoff=0.5)
        hint = f"; close matches: {', '.join(close)}" if close else ""
        raise RobotError(f"{what}: frame {name!r} does not exist in the model{hint}")
    return model.getFrameId(name)


def from_urdf(
    urdf_path: str | Path,
    *,
    name: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    left_sole: SoleSpec,
    right_sole: SoleSpec,
    torso_frame: str,
    standing: Mapping[str, float] | np.ndarray | str | None = None,
    srdf_path: str | Path | None = None,
) -> Robot:
    """Load any humanoid URDF as a `Robot`.

    Args:
        urdf_path: the robot's URDF.
        name: a short name; defaults to the URDF file stem.
        package_dirs: directories that resolve ``package://`` URIs (the parent of the
            package folder). Each must exist.
        left_sole, right_sole: where the soles are (see `SoleSpec`).
        torso_frame: the upper-body frame the controller keeps upright.
        standing: the standing pose: a mapping joint name -> angle [rad] applied on top of
            the neutral pose, a full joint vector of length nq (base part ignored), or the
            name of an SRDF reference configuration (needs ``srdf_path``). The base is
            then placed so that both soles rest on z = 0, centred between the feet.
        srdf_path: SRDF with reference configurations (e.g. ``half_sitting``).

    Raises:
        RobotError: missing files, unknown frames or joints, or a standing pose that does
            not put both soles flat on the ground.
    """
    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        raise RobotError(f"URDF not found: {urdf_path}")
    dirs = tuple(Path(d) for d in package_dirs)
    for d in dirs:
        if not d.is_dir():
            raise RobotError(f"package directory not found: {d} (needed to resolve meshes)")
    _check_meshes(urdf_path, dirs)
    try:
        model = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError) as e:
        raise RobotError(f"Pinocchio could not parse {urdf_path}: {e}") from e

    torso_id = _frame_id(model, torso_frame, "torso_frame")
    del torso_id
    base_frame = model.frames[model.getFrameId(model.names[1])].name if model.njoints > 1 else ""
    # The root link is the child frame of the free-flyer joint.
    for f in model.frames:
        if f.parentJoint == 1 and f.type == pin.FrameType.BODY:
            base_frame = f.name
            break

    feet = []
    for side, spec in ((Side.LEFT, left_sole), (Side.RIGHT, right_sole)):
        parent_id = _frame_id(model, spec.parent_frame, f"{side.value} sole parent")
        parent = model.frames[parent_id]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(spec.offset, dtype=float))
        sole_name = f"{side.value}_sole"
        if model.existFrame(sole_name):
            sole_name = f"{side.value}_sole_rw"
        frame_id = model.addFrame(
            pin.Frame(sole_name, parent.parentJoint, parent_id, placement, pin.FrameType.OP_FRAME)
        )
        link = parent.name
        # Walk up to the nearest BODY frame: that is the URDF link a simulator knows.
        cur = parent
        while cur.type != pin.FrameType.BODY and cur.parentFrame != 0:
            cur = model.frames[cur.parentFrame]
        if cur.type == pin.FrameType.BODY:
            link = cur.name
        feet.append(
            Foot(
                side=side,
                frame=sole_name,
                frame_id=frame_id,
                joint_id=parent.parentJoint,
                placement_in_joint=placement.copy(),
                parent_link=link,
                length=float(spec.length),
                width=float(spec.width),
            )
        )

    q = _standing_configuration(model, standing, srdf_path)
    data = model.createData()
    q = _place_on_ground(model, data, q, feet)

    nu = model.nv - 6
    effort = np.array(model.effortLimit[6:], dtype=float)
    velocity = np.array(model.velocityLimit[6:], dtype=float)
    if effort.shape != (nu,) or np.any(effort <= 0):
        raise RobotError(f"the URDF must give a positive effort limit to every joint, got {effort}")
    joint_names = tuple(model.names[j] for j in range(2, model.njoints))
    mass = float(pin.computeTotalMass(model))
    com = pin.centerOfMass(model, data, q)
    q.setflags(write=False)
    effort.setflags(write=False)
    velocity.setflags(write=False)
    return Robot(
        name=name or urdf_path.stem,
        model=model,
        urdf_path=urdf_path,
        package_dirs=dirs,
        feet=(feet[0], feet[1]),
        q_standing=q,
        torso_frame=torso_frame,
        base_frame=base_frame,
        mass=mass,
        com_height=float(com[2]),
        effort_limit=effort,
        velocity_limit=velocity,
        joint_names=joint_names,
    )


def _standing_configuration(
    model: pin.Model,
    standing: Mapping[str, float] | np.ndarray | str | None,
    srdf_path: str | Path | None,
) -> np.ndarray:
    q = pin.neutral(model)
    if standing is None:
        return q
    if isinstance(standing, str):
        if srdf_path is None:
            raise RobotError(
                f"standing pose {standing!r} names an SRDF configuration: give srdf_path"
            )
        srdf_path = Path(srdf_path)
        if not srdf_path.is_file():
            raise RobotError(f"SRDF not found: {srdf_path}")
        pin.loadReferenceConfigurations(model, str(srdf_path), False)
        rc = model.referenceConfigurations
        if standing not in rc:
            known = [k for k in rc.keys()] if hasattr(rc, "keys") else [p.key() for p in rc]
            raise RobotError(
                f"SRDF {srdf_path.name} has no configuration {standing!r}; "
                f"it has: {', '.join(known)}"
            )
        return np.array(rc[standing], dtype=float)
    if isinstance(standing, np.ndarray) or (
        isinstance(standing, Sequence) and not isinstance(standing, Mapping)
    ):
        arr = np.asarray(standing, dtype=float)
        if arr.shape != (model.nq,):
            raise RobotError(
                f"standing configuration must have shape ({model.nq},), got {arr.shape}"
            )
        return arr.copy()
    for joint, angle in standing.items():
        if not model.existJointName(joint):
            names = list(model.names)
            close = difflib.get_close_matches(joint, names, n=5, cutoff=0.5)
            hint = f"; close matches: {', '.join(close)}" if close else ""
            raise RobotError(f"standing pose: joint {joint!r} does not exist{hint}")
        jmodel = model.joints[model.getJointId(joint)]
        if jmodel.nq != 1:
            raise RobotError(f"standing pose: joint {joint!r} is not a 1-DoF joint")
        q[jmodel.idx_q] = float(angle)
    return q


def _place_on_ground(
    model: pin.Model, data: pin.Data, q: np.ndarray, feet: list[Foot]
) -> np.ndarray:
    """Put the base so that both soles rest on z = 0, their midpoint at the origin."""
    q = q.copy()
    q[:3] = 0.0
    q[3:7] = (0.0, 0.0, 0.0, 1.0)
    pin.framesForwardKinematics(model, data, q)
    soles = [data.oMf[f.frame_id] for f in feet]
    for foot, sole in zip(feet, soles, strict=True):
        tilt = float(np.degrees(np.arccos(np.clip(sole.rotation[2, 2], -1.0, 1.0))))
        if tilt > 1.0:
            raise RobotError(
                f"standing pose puts the {foot.side.value} sole at {tilt:.1f} deg from flat; "
                "both soles must be flat on the ground"
            )
    heights = [s.translation[2] for s in soles]
    if abs(heights[0] - heights[1]) > _GROUND_TOLERANCE:
        raise RobotError(
            "standing pose does not put both soles on the ground: sole heights differ by "
            f"{abs(heights[0] - heights[1]) * 1e3:.1f} mm (left {heights[0]:.4f} m, "
            f"right {heights[1]:.4f} m)"
        )
    mid = 0.5 * (soles[0].translation + soles[1].translation)
    q[0] -= mid[0]
    q[1] -= mid[1]
    q[2] -= min(heights)
    pin.framesForwardKinematics(model, data, q)
    return q
