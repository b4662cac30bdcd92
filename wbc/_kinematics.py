"""The kinematics of one knot, computed once by the stage for all its residuals
(forward kinematics, frame placements, CoM, Jacobians), and what a residual needs of it."""

from __future__ import annotations

import enum

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
LOCAL = pin.ReferenceFrame.LOCAL


class Need(enum.Flag):
    """What a residual needs the stage to compute before it is called."""

    NONE = 0
    VELOCITY = enum.auto()  #: forward kinematics with v (else positions only)
    FRAMES = enum.auto()  #: frame placements
    COM = enum.auto()  #: CoM position (and velocity with VELOCITY)
    VELOCITY_DERIVATIVES = enum.auto()  #: computeForwardKinematicsDerivatives
    FORCES = enum.auto()  #: contact forces and their derivatives


#: Flat indices in a (6, 3) array of the entries of [v]x (rows 0-2) and [w]x (rows 3-5),
#: in the order -z, y, z, -x, -y, x.
_SKEW_ENTRIES = np.array([1, 2, 3, 5, 6, 7, 10, 11, 12, 14, 15, 16])


class Kinematics:
    """The kinematics of one knot, computed by the stage for its residuals.

    Attributes:
        model, data: the Pinocchio model and a data object for kinematics only.
        oMf: ``data.oMf``, the frame placements (fetched once).
        q, v: configuration (nq,) and velocity (nv,) at which ``data`` was computed.
        diff: True in ``calc_diff`` (Jacobians available), False in ``calc``.
        forces: contact wrenches of the soles in contact, in each sole frame, (6 * nc,).
        dforces: their derivatives with respect to (dq, dv, u), (6 * nc, 2 nv + nu).
        contact_sides: the sides in contact, in the order of ``forces``.
    """

    def __init__(self, model: pin.Model, nu: int) -> None:
        self.model = model
        self.data = model.createData()
        self.oMf = self.data.oMf  # the frame placements' vector (fetched once)
        self.nq, self.nv, self.nu = model.nq, model.nv, nu
        self.q = np.zeros(model.nq)
        self.v = np.zeros(model.nv)
        self.diff = False
        self.forces = np.zeros(0)
        self.dforces = np.zeros((0, 2 * model.nv + nu))
        self.contact_sides: tuple = ()
        self._zero_a = np.zeros(model.nv)
        self.dvcom_dq = np.zeros((3, model.nv))
        self._rotations: dict[int, np.ndarray] = {}
        self._angular_jacobians: dict[int, np.ndarray] = {}
        self._velocity_jacobians: dict[int, np.ndarray] = {}  # this pass's, by frame
        self._batch_buffers: dict[tuple, tuple] = {}

    def compute(self, q: np.ndarray, v: np.ndarray, need: Need, diff: bool) -> None:
        m, d = self.model, self.data
        self.q, self.v, self.diff = q, v, diff
        self._rotations.clear()
        self._angular_jacobians.clear()
        self._velocity_jacobians.clear()
        if diff and Need.VELOCITY_DERIVATIVES in need:
            pin.computeForwardKinematicsDerivatives(m, d, q, v, self._zero_a)
        elif Need.VELOCITY in need:
            pin.forwardKinematics(m, d, q, v)
        else:
            pin.forwardKinematics(m, d, q)
        if Need.FRAMES in need:
            pin.updateFramePlacements(m, d)
        if Need.COM in need:
            level = (
                pin.KinematicLevel.VELOCITY
                if Need.VELOCITY in need
                else pin.KinematicLevel.POSITION
            )
            pin.centerOfMass(m, d, level, True)
            if diff and Need.VELOCITY in need:
                # Before jacobianCenterOfMass, which overwrites what this derivative reads.
                self.dvcom_dq[:] = pin.getCenterOfMassVelocityDerivatives(m, d)
        if diff:
            if Need.VELOCITY_DERIVATIVES not in need:
                pin.computeJointJacobians(m, d)
            if Need.COM in need:
                pin.jacobianCenterOfMass(m, d, True)

    def rotation(self, frame_id: int) -> np.ndarray:
        """World rotation of a frame (3, 3), read once per pass (needs `Need.FRAMES`)."""
        R = self._rotations.get(frame_id)
        if R is None:
            R = self._rotations[frame_id] = self.data.oMf[frame_id].rotation
        return R

    def angular_jacobian(self, frame_id: int) -> np.ndarray:
        """Angular rows of a frame's LOCAL Jacobian (3, nv), once per pass (in ``diff``)."""
        J = self._angular_jacobians.get(frame_id)
        if J is None:
            J = pin.getFrameJacobian(self.model, self.data, frame_id, LOCAL)[3:]
            self._angular_jacobians[frame_id] = J
        return J

    def frame_velocity_jacobian(self, frame_id: int) -> np.ndarray:
        """``d ν_f / d(dq, dv)`` (6, 2 nv): derivative of a frame's spatial velocity at its
        origin in world-aligned axes (linear, then angular), computed once per pass and
        shared by the terms on that frame (needs `Need.VELOCITY_DERIVATIVES`)."""
        J = self._velocity_jacobians.get(frame_id)
        if J is None:
            J = self.frame_velocity_jacobians((frame_id,))[0]
        return J

    def frame_velocity_jacobians(self, frame_ids: tuple[int, ...]) -> np.ndarray:
        """`frame_velocity_jacobian` of several frames at once, stacked (n, 6, 2 nv): the
        same operations on stacked arrays, so the same numbers in a fraction of the NumPy
        calls. `frame_velocity_jacobian` returns them for the rest of the pass."""
        # Pinocchio's LOCAL_WORLD_ALIGNED velocity derivative misses the rotation of the
        # axes with q; rotate the LOCAL derivatives ourselves:
        # ν_w = R ν_l  =>  dν_w = R dν_l - R [ν_l]× dθ,  dθ = J_l,ang dq
        # (dν_l/dv is the LOCAL frame Jacobian J_l).
        buffers = self._batch_buffers.get(frame_ids)
        nv, n = self.nv, len(frame_ids)
        if buffers is None:
            skew = (18 * np.arange(n)[:, None] + _SKEW_ENTRIES[None, :]).ravel()
            buffers = self._batch_buffers[frame_ids] = (
                np.zeros((n, 6, nv)), np.zeros((n, 6, nv)), np.zeros((n, 3, 3)),
                np.zeros((n, 6, 3)), np.zeros((n, 6, 2 * nv)), skew,
            )
        DQ, DV, Rs, S, J, skew = buffers
        m, d = self.model, self.data
        entries = []
        for k, fid in enumerate(frame_ids):
            DQ[k], DV[k] = pin.getFrameVelocityDerivatives(m, d, fid, LOCAL)
            Rs[k] = self.rotation(fid)
            vx, vy, vz, wx, wy, wz = pin.getFrameVelocity(m, d, fid, LOCAL).vector.tolist()
            entries += (-vz, vy, vz, -vx, -vy, vx, -wz, wy, wz, -wx, -wy, wx)
        S.flat[skew] = entries  # [[v]x; [w]x] per frame; their zeros are never written
        A = DQ - S @ DV[:, 3:]
        R = Rs[:, None]
        np.matmul(R, A.reshape(n, 2, 3, nv), out=J[:, :, :nv].reshape(n, 2, 3, nv))
        np.matmul(R, DV.reshape(n, 2, 3, nv), out=J[:, :, nv:].reshape(n, 2, 3, nv))
        for k, fid in enumerate(frame_ids):
            self._velocity_jacobians[fid] = J[k]
        return J
