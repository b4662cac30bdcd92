"""PyBullet backend (DIRECT by default)."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys

import numpy as np

from robots import GRAVITY, Robot, Side

from ._backend import Backend
from ._errors import SimError
from ._types import BackendKind, FootContact
from ._urdf import MASSLESS_LINK_MASS, links_without_inertial

_log = logging.getLogger(__name__)

_NO_POINTS = FootContact.from_points(np.empty((0, 3)), np.empty((0, 3)))



def _quat_to_rot(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
    ])


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout: PyBullet prints its build time and URDF warnings there,
    which would corrupt a CLI's ``--json`` output."""
    fd = 1  # C's stdout, whatever Python's sys.stdout is
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        # PyBullet writes both through Python's sys.stdout and C's stdout.
        with open(os.devnull, "wb") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), fd)
            yield
    finally:
        _flush_c_stdio()  # C stdio buffers when stdout is not a terminal
        os.dup2(saved, fd)
        os.close(saved)


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


class PyBulletBackend(Backend):
    """`Backend` on PyBullet: one physics client per backend, every call passes its id.

    Facts handled here (see STACK.md): inertias from the URDF file; links without
    ``<inertial>`` would weigh 1 kg, so they get `MASSLESS_LINK_MASS`; PyBullet's base
    pose and velocity are those of the base *inertial* frame and are converted to the URDF
    root frame; default velocity motors are disabled before torque control; external
    forces last one step and are re-applied by `Backend.step`; PyBullet multiplies the
    two bodies' friction coefficients, so every robot link has friction 1 and the ground
    has mu; rolling and spinning friction and PyBullet's default link damping are zero.
    """

    kind = BackendKind.PYBULLET

    def __init__(self, robot: Robot, *, dt: float = 1e-3, gui: bool = False) -> None:
        super().__init__(robot, dt=dt)
        self._cid = -1
        with _quiet_stdout():
            import pybullet as p

            self._p = p
            self._cid = p.connect(p.GUI if gui else p.DIRECT)
        if self._cid < 0:
            hint = " (GUI needs a display)" if gui else ""
            raise SimError(f"could not connect to PyBullet{hint}")
        self._contacts: tuple | None = None
        try:
            with _quiet_stdout():
                self._load()
        except Exception:
            self.close()
            raise

    def _load(self) -> None:
        p, cid, robot = self._p, self._cid, self.robot
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=0,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        self._plane = p.createMultiBody(0, shape, physicsClientId=cid)
        p.changeDynamics(self._plane, -1, lateralFriction=1.0, spinningFriction=0.0,
                         rollingFriction=0.0, restitution=0.0, physicsClientId=cid)
        q0 = robot.q_standing
        self._body = p.loadURDF(
            str(robot.urdf_path), basePosition=q0[:3].tolist(), baseOrientation=q0[3:7].tolist(),
            flags=p.URDF_USE_INERTIA_FROM_FILE, useFixedBase=False, physicsClientId=cid,
        )
        body = self._body
        base_name = p.getBodyInfo(body, physicsClientId=cid)[0].decode()
        self._links: dict[str, int] = {base_name: -1}
        joints: dict[str, int] = {}
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            self._links[info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                joints[info[1].decode()] = j
        missing = [n for n in robot.joint_names if n not in joints]
        if missing or len(joints) != robot.nu:
            extra = sorted(set(joints) - set(robot.joint_names))
            raise SimError(f"PyBullet's joints of {robot.urdf_path.name} differ from "
                           f"Pinocchio's: missing {missing}, extra {extra}")
        self._joints = [joints[n] for n in robot.joint_names]
        massless = links_without_inertial(robot.urdf_path)
        for name, idx in self._links.items():
            kwargs = {}
            if name in massless:
                kwargs = dict(mass=MASSLESS_LINK_MASS, localInertiaDiagonal=[1e-9] * 3)
            p.changeDynamics(body, idx, lateralFriction=1.0, spinningFriction=0.0,
                             rollingFriction=0.0, restitution=0.0, linearDamping=0.0,
                             angularDamping=0.0, jointDamping=0.0, physicsClientId=cid, **kwargs)
        for j in self._joints:
            p.changeDynamics(body, j, jointDamping=0.0, physicsClientId=cid)
        p.setJointMotorControlArray(body, self._joints, p.VELOCITY_CONTROL,
                                    forces=[0.0] * robot.nu, physicsClientId=cid)
        info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        # Base inertial frame in the root frame: PyBullet's base pose is that frame's.
        self._com_in_base = np.array(info[3])
        self._rot_com_in_base = _quat_to_rot(*info[4])
        self._rot_base_in_com = np.ascontiguousarray(self._rot_com_in_base.T)
        self._quat_com_in_base = tuple(info[4])
        self._feet = {side: frozenset(self._link_index(n) for n in names)
                      for side, names in self._foot_link_names().items()}
        self._foot_side = {i: side for side, idx in self._feet.items() for i in idx}
        self._foot_links = frozenset(self._foot_side)
        self.set_friction(1.0)
        self.reset(robot.q_standing)

    def _link_index(self, link: str) -> int:
        if link not in self._links:
            raise SimError(f"link {link!r} not in PyBullet's model of {self.robot.name}")
        return self._links[link]

    # -------------------------------------------------------------- Backend API
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        # Read once per simulator step: plain float arithmetic where NumPy's call
        # overhead would dominate (np.cross of two 3-vectors costs ~17 us).
        p, cid, body = self._p, self._cid, self._body
        pos_c, quat_c = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        lin_c, ang = p.getBaseVelocity(body, physicsClientId=cid)
        rot = _quat_to_rot(*quat_c) @ self._rot_base_in_com
        com_offset = rot @ self._com_in_base
        ox, oy, oz = com_offset.tolist()
        ax, ay, az = ang
        states = p.getJointStates(body, self._joints, physicsClientId=cid)
        nu = self.robot.nu
        q = np.empty(7 + nu)
        v = np.empty(6 + nu)
        q[0] = pos_c[0] - ox
        q[1] = pos_c[1] - oy
        q[2] = pos_c[2] - oz
        q[3:7] = _rot_to_quat(rot)
        # lin = lin_c - ang x com_offset, then both in the root frame.
        lin = np.array([lin_c[0] - (ay * oz - az * oy), lin_c[1] - (az * ox - ax * oz),
                        lin_c[2] - (ax * oy - ay * ox)])
        rot_t = rot.T
        v[:3] = rot_t @ lin
        v[3:6] = rot_t @ np.array(ang)
        q[7:] = [s[0] for s in states]
        v[6:] = [s[1] for s in states]
        return q, v

    def contact_wrenches(self) -> dict[Side, FootContact]:
        # Sums over a handful of points per foot, in plain floats (read every step): the
        # same sums, in the same order, as `FootContact.from_points`.
        sums: dict[Side, list] = {}
        foot_side = self._foot_side
        for c in self._contact_points():
            side = foot_side.get(c[3])
            if side is None:
                continue
            # position on the robot, normal, normal force, two friction directions and forces
            (px, py, pz), (nx, ny, nz), fn = c[6], c[7], c[9]
            f1, (ax, ay, az), f2, (bx, by, bz) = c[10], c[11], c[12], c[13]
            fx = nx * fn + f1 * ax + f2 * bx
            fy = ny * fn + f1 * ay + f2 * by
            fz = nz * fn + f1 * az + f2 * bz
            acc = sums.get(side)
            if acc is None:
                sums[side] = [1, fz, fx, fy, px * fz, py * fz, pz * fz]
            else:
                acc[0] += 1
                acc[1] += fz
                acc[2] += fx
                acc[3] += fy
                acc[4] += px * fz
                acc[5] += py * fz
                acc[6] += pz * fz
        out = {}
        for side in self._feet:
            acc = sums.get(side)
            if acc is None:
                out[side] = _NO_POINTS
                continue
            k, total, ftx, fty, cx, cy, cz = acc
            out[side] = FootContact.from_sums(k, total, (ftx, fty), (cx, cy, cz))
        return out

    def non_foot_contact(self) -> bool:
        for c in self._contact_points():
            if c[3] not in self._foot_links and (c[9] > 0.0 or c[8] <= 0.0):
                return True
        return False

    def _contact_points(self) -> tuple:
        """Robot-ground contact points of the last step (read once per step)."""
        if self._contacts is None:
            self._contacts = self._p.getContactPoints(self._body, self._plane,
                                                      physicsClientId=self._cid)
        return self._contacts

    def total_mass(self) -> float:
        return float(sum(self._p.getDynamicsInfo(self._body, i, physicsClientId=self._cid)[0]
                         for i in self._links.values()))

    # ---------------------------------------------------------------- internals
    def _reset(self, q: np.ndarray, v: np.ndarray) -> None:
        p, cid, body = self._p, self._cid, self._body
        rot = _quat_to_rot(*q[3:7])
        com_offset = rot @ self._com_in_base
        rot_c = rot @ self._rot_com_in_base
        ang = rot @ v[3:6]
        lin = rot @ v[:3] + np.cross(ang, com_offset)
        p.resetBasePositionAndOrientation(body, (q[:3] + com_offset).tolist(),
                                          _rot_to_quat(rot_c).tolist(), physicsClientId=cid)
        p.resetBaseVelocity(body, lin.tolist(), ang.tolist(), physicsClientId=cid)
        for i, j in enumerate(self._joints):
            p.resetJointState(body, j, float(q[7 + i]), float(v[6 + i]), physicsClientId=cid)
        # Contact points are otherwise those of the last step, before the reset.
        p.performCollisionDetection(physicsClientId=cid)
        self._contacts = None

    def _step(self, tau: np.ndarray) -> None:
        p = self._p
        p.setJointMotorControlArray(self._body, self._joints, p.TORQUE_CONTROL,
                                    forces=tau.tolist(), physicsClientId=self._cid)
        p.stepSimulation(physicsClientId=self._cid)
        self._contacts = None

    def _set_friction(self, mu: float) -> None:
        # PyBullet's combined friction is the product of both bodies' coefficients;
        # robot links have 1, so the ground's mu is the contact's.
        self._p.changeDynamics(self._plane, -1, lateralFriction=mu, physicsClientId=self._cid)

    def _link_handle(self, link: str, frame_id: int) -> object:
        return self._link_index(link)

    def _apply_force(self, handle: object, force: np.ndarray, point: np.ndarray) -> None:
        self._p.applyExternalForce(self._body, handle, force.tolist(), point.tolist(),
                                   self._p.WORLD_FRAME, physicsClientId=self._cid)

    def _close(self) -> None:
        if getattr(self, "_cid", -1) >= 0:
            try:
                self._p.disconnect(physicsClientId=self._cid)
            except self._p.error:
                pass
            self._cid = -1


def _rot_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w >= 0."""
    import pinocchio as pin

    quat = pin.Quaternion(rot).coeffs()  # (x, y, z, w)
    out = np.array(quat, dtype=float)
    if out[3] < 0:
        out = -out
    return out
