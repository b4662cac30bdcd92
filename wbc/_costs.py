"""Cost terms: weighted activations of residuals, with analytic Gauss-Newton derivatives.

A term is ``weight * a(r(x, u))`` with a residual ``r`` (``nr`` entries) and an
activation ``a``. Its gradient and Gauss-Newton Hessian in ``z = (dq, dv, u)`` are
``weight * J^T a'(r)`` and ``weight * J^T a''(r) J`` with ``J = dr/dz`` (only the
columns ``span`` of ``z`` the residual depends on are stored).

Residuals read the robot's kinematics from a `Kinematics` context that the stage
fills once per knot (forward kinematics, frame placements, CoM, Jacobians), so that
ten terms on one robot share a single kinematics pass.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import operator

import numpy as np
import pinocchio as pin

from . import _kernels
from ._errors import WBCError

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


# --------------------------------------------------------------------------- activations


class Activation(abc.ABC):
    """Scalar function ``a(r)`` of a residual.

    Its Hessian in ``r`` has the form ``diag(h) - c g g^T`` (``g = a'(r)``), which covers
    the weighted quadratic (``c = 0``) and the smooth-abs, and lets residuals with a
    structured Jacobian assemble ``J^T a'' J`` cheaply.
    """

    @abc.abstractmethod
    def value(self, r: np.ndarray) -> float: ...

    @abc.abstractmethod
    def local(self, r: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, float]:
        """``(a(r), g = a'(r), h, c)`` with ``a''(r) = diag(h) - c g g^T``."""

    def derivatives(
        self, r: np.ndarray, J: np.ndarray, grad: np.ndarray, hess: np.ndarray, scale: float
    ) -> float:
        """Add ``scale * J^T a'(r)`` to ``grad`` and ``scale * J^T a''(r) J`` to ``hess``."""
        value, g, h, c = self.local(r)
        _add_gauss_newton(J, g, h, c, grad, hess, scale)
        return value


def _add_gauss_newton(J, g, h, c, grad, hess, scale):
    jg = g @ J
    grad += scale * jg
    hess += J.T @ ((scale * h)[:, None] * J)
    if c:
        hess -= (scale * c) * np.outer(jg, jg)


class Quadratic(Activation):
    """``a(r) = 0.5 Σ_i w_i r_i²`` (``w`` = 1 if not given)."""

    def __init__(self, weights: np.ndarray | None = None) -> None:
        self.w = None if weights is None else np.asarray(weights, dtype=float)
        if self.w is not None and np.any(self.w < 0):
            raise WBCError("activation weights must be >= 0")
        self._ones: np.ndarray | None = None

    def value(self, r: np.ndarray) -> float:
        return 0.5 * float(r @ r) if self.w is None else 0.5 * float((self.w * r) @ r)

    def local(self, r):
        if self.w is None:
            if self._ones is None or self._ones.shape != r.shape:
                self._ones = np.ones(r.shape)
            return 0.5 * float(r @ r), r, self._ones, 0.0
        wr = self.w * r
        return 0.5 * float(wr @ r), wr, self.w, 0.0


class SmoothAbs(Activation):
    """``a(r) = sqrt(Σ_i w_i r_i² + p²) - p`` (Tassa 2012): quadratic near 0, linear far.

    Args:
        p: the transition scale (in residual units), > 0.
        weights: per-component weights ``w`` (default 1).
    """

    def __init__(self, p: float, weights: np.ndarray | None = None) -> None:
        if not p > 0:
            raise WBCError(f"smooth-abs scale p must be positive, got {p!r}")
        self.p = float(p)
        self.w = None if weights is None else np.asarray(weights, dtype=float)

    def value(self, r: np.ndarray) -> float:
        wr2 = float(r @ r) if self.w is None else float((self.w * r) @ r)
        return np.sqrt(wr2 + self.p * self.p) - self.p

    def local(self, r):
        # a' = W r / s, a'' = W / s - (W r)(W r)^T / s³ = diag(w / s) - a' a'^T / s:
        # positive definite for p > 0.
        wr = r if self.w is None else self.w * r
        s = np.sqrt(float(wr @ r) + self.p * self.p)
        w = np.ones(r.shape) if self.w is None else self.w
        return s - self.p, wr / s, w / s, 1.0 / s


class Barrier(Activation):
    """``a(r) = 0.5 Σ_i w_i max(r_i, 0)²``: penalizes only positive residuals (``r <= 0`` wanted).

    For inequality residuals such as `ContactWrenchResidual`.
    """

    def __init__(self, weights: np.ndarray | None = None) -> None:
        self.w = None if weights is None else np.asarray(weights, dtype=float)

    def value(self, r: np.ndarray) -> float:
        e = np.maximum(r, 0.0)
        return 0.5 * float(e @ e) if self.w is None else 0.5 * float((self.w * e) @ e)

    def local(self, r):
        active = (r > 0).astype(float)
        w = active if self.w is None else self.w * active
        e = w * r
        return 0.5 * float(e @ r), e, w, 0.0


class AugmentedLagrangian(Activation):
    """The augmented Lagrangian of inequalities ``r <= 0`` (Rockafellar's form)::

        a(r) = 0.5 Σ_i (max(r_i + μ_i, 0)² - μ_i²),    μ = λ / ρ >= 0

    with the term's weight as the penalty ρ and ``shift`` the scaled multipliers μ, one
    per row, updated by the caller between solves (`update`: ``μ ← max(μ + r, 0)``, the
    first-order multiplier step). With μ = 0 it is `Barrier`. As the multipliers settle,
    the minimizer satisfies the inequalities exactly with a finite ρ, where a penalty
    needs ρ → ∞; its gradient ``ρ max(r + μ, 0)`` is the multiplier λ of the row.
    """

    def __init__(self, nr: int) -> None:
        self.shift = np.zeros(int(nr))
        self.w = None

    def value(self, r: np.ndarray) -> float:
        e = np.maximum(r + self.shift, 0.0)
        return 0.5 * float(e @ e - self.shift @ self.shift)

    def local(self, r):
        e = np.maximum(r + self.shift, 0.0)
        active = (e > 0).astype(float)
        return 0.5 * float(e @ e - self.shift @ self.shift), e, active, 0.0

    def update(self, r: np.ndarray, cap: float = np.inf) -> None:
        """Multiplier step at the solution's residual ``r``, μ kept in [0, cap]."""
        np.clip(self.shift + r, 0.0, cap, out=self.shift)

    def reset(self) -> None:
        self.shift[:] = 0.0


# --------------------------------------------------------------------------- residuals


class Residual(abc.ABC):
    """``r(x, u)`` with ``nr`` entries; ``span`` = the columns of z = (dq, dv, u) it depends on.

    ``reference`` (when present) is an array updated in place between solves.
    """

    nr: int
    need: Need = Need.NONE

    def span(self, nv: int, nu: int) -> slice:
        """Columns of ``z`` the residual depends on (default: dq)."""
        return slice(0, nv)

    def init_jacobian(self, J: np.ndarray) -> None:
        """Write the constant part of the Jacobian once, when the buffer is created."""
        return None

    def add_gauss_newton(self, J, g, h, c, grad, hess, scale) -> None:
        """Add ``scale J^T g`` to grad and ``scale J^T (diag(h) - c g g^T) J`` to hess.

        Residuals with a structured Jacobian override this for speed.
        """
        _add_gauss_newton(J, g, h, c, grad, hess, scale)

    @abc.abstractmethod
    def calc(self, kin: Kinematics, x: np.ndarray, u: np.ndarray | None, r: np.ndarray) -> None:
        """Write the residual into ``r`` (nr,)."""

    @abc.abstractmethod
    def jacobian(self, kin: Kinematics, x: np.ndarray, u: np.ndarray | None, J: np.ndarray) -> None:
        """Write ``dr/dz[span]`` into ``J`` (nr, width of span); ``calc`` was called just before."""


def _vec(value, n: int, what: str) -> np.ndarray:
    a = np.zeros(n) if value is None else np.array(value, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise WBCError(f"{what} must have {n} entries, got shape {np.shape(value)}")
    return a


class StateResidual(Residual):
    """``r = x ⊖ x_ref`` (ndx,): state regularization (Crocoddyl's ResidualModelState)."""

    def __init__(self, state, reference: np.ndarray) -> None:
        self.state = state
        self.nq, self.nv = state.nq, state.nv
        self.nr = state.ndx
        self.reference = _vec(reference, state.nx, "state reference")
        # Only the free flyer has nq != nv: dDifference is then identity outside its base block.
        self._structured = self.nq == self.nv + 1

    def span(self, nv, nu):
        return slice(0, 2 * nv)

    def calc(self, kin, x, u, r):
        self.state.difference(self.reference, x, out=r)

    def init_jacobian(self, J):
        J[self.nv :, self.nv :] = np.eye(self.nv)
        self._diag = np.arange(self.nr)
        self._jg = np.zeros(self.nr)

    def jacobian(self, kin, x, u, J):
        nv, nq = self.nv, self.nq
        J[:nv, :nv] = pin.dDifference(self.state.model, self.reference[:nq], x[:nq], pin.ARG1)

    def add_gauss_newton(self, J, g, h, c, grad, hess, scale):
        if not self._structured:
            return _add_gauss_newton(J, g, h, c, grad, hess, scale)
        # Free flyer: J = blockdiag(Jb (6x6), I): only the base block is not diagonal.
        Jb = J[:6, :6]
        jg = self._jg
        jg[:] = g
        jg[:6] = g[:6] @ Jb
        grad += scale * jg
        hess[self._diag, self._diag] += scale * h
        hess[:6, :6] += Jb.T @ ((scale * h[:6])[:, None] * Jb)
        hess[:6, :6] -= np.diag(scale * h[:6])
        if c:
            hess -= (scale * c) * np.outer(jg, jg)
        return None


class _IdentityJacobian:
    """For residuals ``r = z[span] - ref``: J is the identity on the span (never stored
    densely in the Gauss-Newton step)."""

    def init_jacobian(self, J):
        J[:] = np.eye(self.nr)
        self._diag = np.arange(self.nr)

    def jacobian(self, kin, x, u, J):
        pass

    def add_gauss_newton(self, J, g, h, c, grad, hess, scale):
        # J = I
        grad += scale * g
        hess[self._diag, self._diag] += scale * h
        if c:
            hess -= (scale * c) * np.outer(g, g)


class ControlResidual(_IdentityJacobian, Residual):
    """``r = u - u_ref`` (nu,)."""

    def __init__(self, nu: int, reference: np.ndarray | None = None) -> None:
        self.nr = nu
        self.reference = _vec(reference, nu, "control reference")

    def span(self, nv, nu):
        return slice(2 * nv, 2 * nv + nu)

    def calc(self, kin, x, u, r):
        np.subtract(u, self.reference, out=r)



class JointVelocityResidual(_IdentityJacobian, Residual):
    """``r = v_joints - ref`` (nv - 6,): the actuated joints' velocities."""

    def __init__(self, nv: int, reference: np.ndarray | None = None) -> None:
        self.nr = nv - 6
        self.reference = _vec(reference, self.nr, "joint velocity reference")

    def span(self, nv, nu):
        return slice(nv + 6, 2 * nv)

    def calc(self, kin, x, u, r):
        np.subtract(x[kin.nq + 6 :], self.reference, out=r)



class CoMPositionResidual(Residual):
    """``r = c(q) - c_ref`` (3,), world frame. [m]"""

    nr = 3
    need = Need.COM

    def __init__(self, reference: np.ndarray | None = None) -> None:
        self.reference = _vec(reference, 3, "CoM reference")

    def calc(self, kin, x, u, r):
        np.subtract(kin.data.com[0], self.reference, out=r)

    def jacobian(self, kin, x, u, J):
        J[:] = kin.data.Jcom


class CoMVelocityResidual(Residual):
    """``r = ċ(q, v) - ċ_ref`` (3,), world frame. [m/s]"""

    nr = 3
    need = Need.COM | Need.VELOCITY

    def __init__(self, reference: np.ndarray | None = None) -> None:
        self.reference = _vec(reference, 3, "CoM velocity reference")

    def span(self, nv, nu):
        return slice(0, 2 * nv)

    def calc(self, kin, x, u, r):
        np.subtract(kin.data.vcom[0], self.reference, out=r)

    def jacobian(self, kin, x, u, J):
        nv = kin.nv
        J[:, :nv] = kin.dvcom_dq
        J[:, nv:] = kin.data.Jcom


class DCMResidual(Residual):
    """``r = c_xy + ċ_xy / ω - ξ_ref`` (2,): the horizontal divergent component of motion
    (capture point) of the LIPM of natural frequency ``ω``, world frame. [m]

    Tracking the DCM instead of the CoM position and velocity separately leaves the
    stable component ``c - ċ / ω`` free: the CoM may lag or lead its planned path while
    its capture point, which alone decides whether the next footholds can catch it,
    stays on the plan's.
    """

    nr = 2
    need = Need.COM | Need.VELOCITY

    def __init__(self, omega: float, reference: np.ndarray | None = None) -> None:
        if not omega > 0:
            raise WBCError(f"DCM natural frequency must be positive, got {omega!r}")
        self.omega = float(omega)
        self.reference = _vec(reference, 2, "DCM reference")

    def span(self, nv, nu):
        return slice(0, 2 * nv)

    def calc(self, kin, x, u, r):
        d = kin.data
        r[:] = d.com[0][:2] + d.vcom[0][:2] / self.omega - self.reference

    def jacobian(self, kin, x, u, J):
        nv = kin.nv
        Jc = kin.data.Jcom[:2]
        J[:, :nv] = Jc + kin.dvcom_dq[:2] / self.omega
        J[:, nv:] = Jc / self.omega


class CentroidalAngularMomentumResidual(Residual):
    """``r = L(q, v) - L_ref`` (3,): the robot's angular momentum about its CoM, world
    axes. [N m s]

    The LIPM has none, and its rate moves the contact's CoP away from the ZMP of the CoM
    motion by ``L̇ / (m g)``. Without a price on it the prediction tracks the planned CoM
    to millimetres by swinging the torso against the legs (found at 0.7 m/s on G1: a
    roll rate of 8-13 N m through single support, the CoP 2.4-7 cm outside the ZMP of
    the predicted CoM, on the outer edge of a 5 cm sole that the real foot then rolled
    over).

    Computes the centroidal dynamics on a data object of its own (Pinocchio's
    derivatives overwrite the kinematics the other residuals read).
    """

    nr = 3
    need = Need.NONE

    def __init__(self, model, reference: np.ndarray | None = None) -> None:
        self.reference = _vec(reference, 3, "angular momentum reference")
        self._data = model.createData()
        self._zero_a = np.zeros(model.nv)

    def span(self, nv, nu):
        return slice(0, 2 * nv)

    def calc(self, kin, x, u, r):
        h = pin.computeCentroidalMomentum(kin.model, self._data, kin.q, kin.v)
        np.subtract(h.angular, self.reference, out=r)

    def jacobian(self, kin, x, u, J):
        nv = kin.nv
        dh_dq, _, _, dh_dv = pin.computeCentroidalDynamicsDerivatives(
            kin.model, self._data, kin.q, kin.v, self._zero_a
        )
        J[:, :nv] = dh_dq[3:]
        J[:, nv:] = dh_dv[3:]


class FramePositionResidual(Residual):
    """``r = p_f(q)[axes] - ref`` in the world frame (e.g. a foot, or the torso height). [m]"""

    need = Need.FRAMES

    def __init__(self, frame_id: int, reference=None, axes=(0, 1, 2)) -> None:
        self.frame_id = int(frame_id)
        self.axes = np.array(axes, dtype=int)
        self.nr = len(self.axes)
        self.reference = _vec(reference, self.nr, "frame position reference")

    def calc(self, kin, x, u, r):
        np.subtract(kin.data.oMf[self.frame_id].translation[self.axes], self.reference, out=r)

    def jacobian(self, kin, x, u, J):
        Jf = pin.getFrameJacobian(kin.model, kin.data, self.frame_id, LWA)
        J[:] = Jf[self.axes]


class FrameVelocityResidual(Residual):
    """``r = ν_f(q, v)[components] - ref``: spatial velocity of a frame at its origin,
    world-aligned axes, components 0-2 linear [m/s], 3-5 angular [rad/s].

    Foot velocity: components (0, 1, 2); pelvis angular velocity (3, 4, 5); torso
    vertical velocity (2,); foot yaw rate (5,).
    """

    need = Need.FRAMES | Need.VELOCITY | Need.VELOCITY_DERIVATIVES

    def __init__(self, frame_id: int, reference=None, components=(0, 1, 2)) -> None:
        self.frame_id = int(frame_id)
        self.components = np.array(components, dtype=int)
        self.nr = len(self.components)
        self.reference = _vec(reference, self.nr, "frame velocity reference")

    def span(self, nv, nu):
        return slice(0, 2 * nv)

    def calc(self, kin, x, u, r):
        vel = pin.getFrameVelocity(kin.model, kin.data, self.frame_id, LWA).vector
        np.subtract(vel[self.components], self.reference, out=r)

    def jacobian(self, kin, x, u, J):
        np.take(kin.frame_velocity_jacobian(self.frame_id), self.components, axis=0, out=J)


class _FrameBatch:
    """The stacked frame terms of a cost model (`FrameVelocityResidual`,
    `RelativeOrientationResidual`, `FrameVerticalResidual`, `FramePositionResidual`) at
    once: each frame's placement, LOCAL velocity and its derivatives (or LOCAL Jacobian)
    are read from Pinocchio once, and one compiled call (`wbc._kernels.frame_terms`)
    writes every term's rows of the stacked residual and Jacobian."""

    def __init__(self, residuals: list[Residual], rows: list[int], nv: int) -> None:
        frames: dict[int, bool] = {}  # frame -> needs the velocity derivatives
        for res in residuals:
            velocity = type(res) is FrameVelocityResidual
            for fid in self._frames_of(res):
                frames[fid] = frames.get(fid, False) or velocity
        self.frames = tuple(frames)
        self.velocity_frames = tuple(
            (k, fid) for k, fid in enumerate(self.frames) if frames[fid]
        )
        self.jacobian_frames = tuple(
            (k, fid) for k, fid in enumerate(self.frames) if not frames[fid]
        )
        index = {fid: k for k, fid in enumerate(self.frames)}
        code, fa, fb, comp0, comp1, comps, ref0 = [], [], [], [], [], [], []
        self.referenced = []
        n_refs = 0
        for res in residuals:
            code.append(_FRAME_CODES[type(res)])
            ids = self._frames_of(res)
            fa.append(index[ids[0]])
            fb.append(index[ids[-1]])
            if type(res) is FrameVelocityResidual:
                sel = res.components
            elif type(res) is FramePositionResidual:
                sel = res.axes
            else:  # orientation terms: all three (or two) rows, no selection
                sel = ()
            comp0.append(len(comps))
            comps.extend(int(c) for c in sel)
            comp1.append(len(comps))
            ref0.append(n_refs)
            if hasattr(res, "reference"):
                self.referenced.append(res)
                n_refs += res.nr
        n = len(self.frames)
        self.T, self.vl = np.zeros((n, 4, 4)), np.zeros((n, 6))
        self.DQ, self.DV = np.zeros((n, 6, nv)), np.zeros((n, 6, nv))
        self.refs = np.zeros(n_refs)
        i64 = np.int64
        self.layout = (
            np.array(code, dtype=i64), np.array(fa, dtype=i64), np.array(fb, dtype=i64),
            np.array(rows, dtype=i64), np.array(comp0, dtype=i64), np.array(comp1, dtype=i64),
            np.array(comps, dtype=i64),
        )
        self.ref0 = np.array(ref0, dtype=i64)

    @staticmethod
    def _frames_of(res) -> tuple[int, ...]:
        if type(res) is RelativeOrientationResidual:
            return (res.frame_a, res.frame_b)
        return (res.frame_id,)

    def evaluate(self, kin: Kinematics, r_dense: np.ndarray, J_dense: np.ndarray, diff: bool):
        m, d = kin.model, kin.data
        T, vl, oMf = self.T, self.vl, kin.oMf
        for k, fid in enumerate(self.frames):
            T[k] = oMf[fid].homogeneous
        for k, fid in self.velocity_frames:
            vl[k] = pin.getFrameVelocity(m, d, fid, LOCAL).vector
            if diff:
                self.DQ[k], self.DV[k] = pin.getFrameVelocityDerivatives(m, d, fid, LOCAL)
        if diff:
            for k, fid in self.jacobian_frames:
                self.DV[k] = pin.getFrameJacobian(m, d, fid, LOCAL)
        if self.referenced:
            np.concatenate([res.reference for res in self.referenced], out=self.refs)
        _kernels.frame_terms(
            T, vl, self.DQ, self.DV, *self.layout, self.refs, self.ref0, diff, r_dense, J_dense
        )


class RelativeOrientationResidual(Residual):
    """``r = log3(R_a^T R_b)`` (3,): how far frame b's orientation is from frame a's. [rad]"""

    nr = 3
    need = Need.FRAMES

    def __init__(self, frame_a: int, frame_b: int) -> None:
        self.frame_a, self.frame_b = int(frame_a), int(frame_b)

    def calc(self, kin, x, u, r):
        self._R = R = kin.rotation(self.frame_a).T @ kin.rotation(self.frame_b)
        r[:] = pin.log3(R)

    def jacobian(self, kin, x, u, J):
        R = self._R  # from calc, just before
        Ja = kin.angular_jacobian(self.frame_a)
        Jb = kin.angular_jacobian(self.frame_b)
        J[:] = pin.Jlog3(R) @ (Jb - R.T @ Ja)


class FrameVerticalResidual(Residual):
    """``r = (R_f e_z)[x, y]`` (2,): the world x, y components of a frame's z axis
    (zero when that axis is vertical)."""

    nr = 2
    need = Need.FRAMES
    _SKEW_EZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])

    def __init__(self, frame_id: int) -> None:
        self.frame_id = int(frame_id)

    def calc(self, kin, x, u, r):
        r[:] = kin.rotation(self.frame_id)[:2, 2]

    def jacobian(self, kin, x, u, J):
        R = kin.rotation(self.frame_id)
        Jw = kin.angular_jacobian(self.frame_id)
        # d(R e_z) = R (ω × e_z) = -R [e_z]× ω
        J[:] = -(R[:2] @ self._SKEW_EZ) @ Jw


class JointLimitResidual(Residual):
    """Inequalities ``r <= 0`` keeping the actuated joints inside their position limits
    less a margin: ``q_j - (q_max,j - m)`` then ``(q_min,j + m) - q_j`` for every 1-DoF
    joint after the free flyer, (2 nj,). Use with `Barrier` or `AugmentedLagrangian`.
    [rad, m]

    The rigid-body prediction knows no joint limits: without this a fast walk's
    prediction straightens G1's knees past their stop (found at 0.7 m/s: the swing knee
    pressed its -0.087 rad limit with 20-50 N m while the prediction flexed through it).
    """

    def __init__(self, model, margin: float = 0.0) -> None:
        if not margin >= 0:
            raise WBCError(f"joint limit margin must be >= 0, got {margin!r}")
        qi, vi, lo, hi = [], [], [], []
        for j in range(2, model.njoints):  # joint 1 is the free flyer
            joint = model.joints[j]
            if joint.nq != 1 or joint.nv != 1:
                continue
            a, b = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            if not (np.isfinite(a) and np.isfinite(b) and b - a > 2 * margin):
                continue
            qi.append(joint.idx_q)
            vi.append(joint.idx_v)
            lo.append(a + margin)
            hi.append(b - margin)
        self.q_index = np.array(qi, dtype=int)
        self.v_index = np.array(vi, dtype=int)
        self.lower, self.upper = np.array(lo), np.array(hi)
        self.nj = len(qi)
        self.nr = 2 * self.nj

    def calc(self, kin, x, u, r):
        q = x[self.q_index]
        np.subtract(q, self.upper, out=r[: self.nj])
        np.subtract(self.lower, q, out=r[self.nj :])

    def init_jacobian(self, J):
        rows = np.arange(self.nj)
        J[rows, self.v_index] = 1.0
        J[self.nj + rows, self.v_index] = -1.0

    def jacobian(self, kin, x, u, J):
        pass

    def add_gauss_newton(self, J, g, h, c, grad, hess, scale):
        # J = [E; -E] with E selecting the joints' tangent coordinates.
        n, cols = self.nj, self.v_index
        jg = g[:n] - g[n:]
        grad[cols] += scale * jg
        hess[cols, cols] += scale * (h[:n] + h[n:])
        if c:
            full = np.zeros(grad.shape)
            full[cols] = jg
            hess -= (scale * c) * np.outer(full, full)


class ContactWrenchResidual(Residual):
    """Inequalities ``r <= 0`` on a sole's contact wrench (force f, torque τ in the sole frame):

    ``±f_x - μ f_z``, ``±f_y - μ f_z`` (friction pyramid), ``±τ_y - l f_z``,
    ``±τ_x - w f_z`` (CoP inside the sole of half length ``l``, half width ``w``) and
    ``-f_z`` (unilaterality); (9,). Zero when the sole is not in contact. Use with
    `Barrier`. [N, N m]
    """

    nr = 9
    need = Need.FORCES

    def __init__(self, side, mu: float, half_length: float, half_width: float) -> None:
        if not (mu > 0 and half_length > 0 and half_width > 0):
            raise WBCError(
                f"friction coefficient and sole half extents must be positive, got mu={mu!r}, "
                f"{half_length!r} x {half_width!r} m"
            )
        self.side = side
        A = np.zeros((9, 6))
        for row, (i, s) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1)]):
            A[row, i], A[row, 2] = s, -mu
        for row, (i, s, ext) in enumerate(
            [(4, 1, half_length), (4, -1, half_length), (3, 1, half_width), (3, -1, half_width)],
            start=4,
        ):
            A[row, i], A[row, 2] = s, -ext
        A[8, 2] = -1.0
        self.A = A

    def span(self, nv, nu):
        return slice(0, 2 * nv + nu)

    def _rows(self, kin):
        try:
            i = kin.contact_sides.index(self.side)
        except ValueError:
            return None
        return slice(6 * i, 6 * i + 6)

    def calc(self, kin, x, u, r):
        rows = self._rows(kin)
        if rows is None:
            r[:] = 0.0
        else:
            np.matmul(self.A, kin.forces[rows], out=r)

    def jacobian(self, kin, x, u, J):
        rows = self._rows(kin)
        if rows is None:
            J[:] = 0.0
        else:
            np.matmul(self.A, kin.dforces[rows], out=J)


#: The residuals `_FrameBatch` evaluates (exactly these types), by their kernel code.
_FRAME_CODES = {
    FrameVelocityResidual: _kernels.FRAME_VELOCITY,
    RelativeOrientationResidual: _kernels.RELATIVE_ORIENTATION,
    FrameVerticalResidual: _kernels.FRAME_VERTICAL,
    FramePositionResidual: _kernels.FRAME_POSITION,
}


# --------------------------------------------------------------------------- terms and sums


@dataclasses.dataclass(eq=False)
class CostTerm:
    """``weight * activation(residual)``; ``weight`` may be changed between solves."""

    name: str
    residual: Residual
    weight: float = 1.0
    activation: Activation = dataclasses.field(default_factory=Quadratic)

    def __post_init__(self) -> None:
        if not self.weight >= 0:
            raise WBCError(f"cost term {self.name!r}: weight must be >= 0, got {self.weight!r}")


class CostData:
    """Residual and Jacobian buffers of one cost model at one knot.

    Terms whose residual has its own (structured) `Residual.add_gauss_newton` keep a
    private Jacobian; all others are stacked, in term order, into one residual vector
    ``r_dense`` and one (nr_dense, nz) Jacobian ``J_dense``. The residuals of terms with
    an identity Jacobian (`ControlResidual`, `JointVelocityResidual`) are stacked into
    ``r_ident``. Each stacked term's ``r[i]`` and ``J[i]`` are views of these.
    """

    def __init__(self, terms: list[CostTerm], nv: int, nu: int) -> None:
        nz = 2 * nv + nu
        self.nv = nv
        self.spans = [t.residual.span(nv, nu) for t in terms]
        self.structured = [
            type(t.residual).add_gauss_newton is not Residual.add_gauss_newton for t in terms
        ]
        identity = [isinstance(t.residual, _IdentityJacobian) for t in terms]
        n_dense = sum(t.residual.nr for t, st in zip(terms, self.structured, strict=True) if not st)
        n_ident = sum(t.residual.nr for t, i in zip(terms, identity, strict=True) if i)
        self.r_dense = np.zeros(n_dense)
        self.J_dense = np.zeros((n_dense, nz))
        self.r_ident = np.zeros(n_ident)
        self.r, self.J, self.rows, self.ident_rows = [], [], [], []
        row = row_i = 0
        for t, sp, st, ident in zip(terms, self.spans, self.structured, identity, strict=True):
            nr = t.residual.nr
            if st:
                if ident:
                    self.r.append(self.r_ident[row_i : row_i + nr])
                    self.ident_rows.append(slice(row_i, row_i + nr))
                    row_i += nr
                else:
                    self.r.append(np.zeros(nr))
                    self.ident_rows.append(None)
                self.J.append(np.zeros((nr, sp.stop - sp.start)))
                self.rows.append(None)
            else:
                self.r.append(self.r_dense[row : row + nr])
                self.J.append(self.J_dense[row : row + nr, sp])
                self.rows.append(slice(row, row + nr))
                self.ident_rows.append(None)
                row += nr
        self.values = np.zeros(len(terms))
        for t, J in zip(terms, self.J, strict=True):
            t.residual.init_jacobian(J)
        # Scratch of the compiled kernel: one term's activation gradient, the upper
        # triangle of the Gauss-Newton Hessian.
        self.g = np.zeros(max([t.residual.nr for t in terms], default=0))
        self.H = np.zeros((nz, nz))
        self._plans: dict[tuple, _Plan] = {}

    def plan(self, terms: list[CostTerm], key: tuple) -> _Plan:
        """The evaluation plan for the weights ``key`` (the weight of each term)."""
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) > 64:  # weights changed freely: do not grow without bound
                self._plans.clear()
            plan = self._plans[key] = _Plan(self, terms)
        return plan


#: Activations the compiled kernel evaluates, by its code for them.
_KERNEL_KINDS = {
    Quadratic: _kernels.QUADRATIC,
    Barrier: _kernels.BARRIER,
    SmoothAbs: _kernels.SMOOTH_ABS,
}


class _Plan:
    """How a `CostModel` evaluates one CostData for one set of weights.

    The stacked frame terms are evaluated together (`_FrameBatch`), every other active
    residual by its term. The activations and Gauss-Newton products of the stacked and
    identity-Jacobian terms with a quadratic, barrier or smooth-abs activation go to one
    compiled call (`wbc._kernels.accumulate`), with their layout (rows, column spans,
    weights) in the arrays made here; other activations (user-defined) and structured
    residuals go term by term, in term order.
    """

    def __init__(self, cd: CostData, terms: list[CostTerm]) -> None:
        active = [(i, t) for i, t in enumerate(terms) if t.weight != 0]
        self.inactive = np.array([i for i, t in enumerate(terms) if t.weight == 0], dtype=int)
        frame_terms = [
            (i, t) for i, t in active
            if type(t.residual) in _FRAME_CODES and cd.rows[i] is not None
        ]
        self.batches = []
        if frame_terms:
            rows = [cd.rows[i].start for i, _ in frame_terms]
            residuals = [t.residual for _, t in frame_terms]
            self.batches.append(_FrameBatch(residuals, rows, cd.nv))
        in_batch = {i for i, _ in frame_terms}
        self.residual_calls = [
            (t.residual, cd.r[i], cd.J[i]) for i, t in active if i not in in_batch
        ]
        self.activation_calls = []
        compiled = []
        w_dense, w_ident = np.ones(cd.r_dense.shape), np.ones(cd.r_ident.shape)
        # Augmented Lagrangians run in the kernel as barriers on the shifted residual
        # r + μ (their value less the constant 0.5 w μ·μ): (term, rows, array, activation).
        self.shifts = []
        for i, t in active:
            kind = _KERNEL_KINDS.get(type(t.activation))
            rows = cd.rows[i] if cd.rows[i] is not None else cd.ident_rows[i]
            if isinstance(t.activation, AugmentedLagrangian) and rows is not None:
                kind = _kernels.BARRIER
                arr = cd.r_dense if cd.rows[i] is not None else cd.r_ident
                buffer = np.zeros(rows.stop - rows.start)  # the unshifted residual
                self.shifts.append((i, rows, arr, t.activation, t.weight, buffer))
            if kind is None or rows is None:
                self.activation_calls.append((i, t, t.residual, cd.r[i], cd.J[i]))
                continue
            dense = cd.rows[i] is not None
            if t.activation.w is not None:
                (w_dense if dense else w_ident)[rows] = t.activation.w
            p = t.activation.p if kind == _kernels.SMOOTH_ABS else 0.0
            sp = cd.spans[i]
            compiled.append((kind, i, rows.start, rows.stop, sp.start, sp.stop, dense,
                             t.weight, p))
        cols = list(zip(*compiled, strict=True)) or [()] * 9
        ints = [np.array(c, dtype=np.int64) for c in cols[:6]]
        self.kernel_layout = (
            w_dense, w_ident, *ints, np.array(cols[6], dtype=np.bool_),
            np.array(cols[7], dtype=float), np.array(cols[8], dtype=float),
        )


def _shift(shifts) -> None:
    """Shift the augmented Lagrangians' residuals by their multipliers, for the kernel,
    keeping the unshifted values in each term's buffer."""
    for _, rows, arr, act, _, buffer in shifts:
        buffer[:] = arr[rows]
        arr[rows] += act.shift


def _unshift(shifts, values) -> float:
    """Restore the residuals `_shift` moved; correct the terms' values by the augmented
    Lagrangians' constant -0.5 w μ·μ; return the total correction."""
    correction = 0.0
    for i, rows, arr, act, weight, buffer in shifts:
        arr[rows] = buffer
        c = 0.5 * weight * float(act.shift @ act.shift)
        values[i] -= c
        correction += c
    return correction


_WEIGHT = operator.attrgetter("weight")
_NO_Z, _NO_ZZ = np.zeros(0), np.zeros((0, 0))  # calc: no derivatives to add to


class CostModel:
    """A sum of named cost terms (names unique); ``costs["com"]`` gives a term.

    Term weights and residual references may change between evaluations. The terms'
    activations, residual types and row layout are read into an evaluation plan the
    first time a set of weights is evaluated (`CostData.plan`): to change an activation
    or a residual's frames, build a new model rather than change them in place.
    """

    def __init__(self, terms: list[CostTerm] | tuple[CostTerm, ...] = ()) -> None:
        self.terms: list[CostTerm] = []
        self._index: dict[str, int] = {}
        self._need, self._need_key = Need.NONE, ()
        for t in terms:
            self.add(t)

    def add(self, term: CostTerm) -> CostTerm:
        if term.name in self._index:
            raise WBCError(f"duplicate cost term name {term.name!r}")
        self._index[term.name] = len(self.terms)
        self.terms.append(term)
        return term

    def __getitem__(self, name: str) -> CostTerm:
        try:
            return self.terms[self._index[name]]
        except KeyError:
            raise WBCError(
                f"no cost term {name!r}; terms: {', '.join(self._index) or 'none'}"
            ) from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def _key(self) -> tuple:
        return tuple(map(_WEIGHT, self.terms))

    @property
    def need(self) -> Need:
        """What the active terms (weight > 0) need computed (cached on the weights)."""
        key = tuple(map(_WEIGHT, self.terms))
        if key != self._need_key:
            need = Need.NONE
            for t in self.terms:
                if t.weight > 0:
                    need |= t.residual.need
            self._need, self._need_key = need, key
        return self._need

    def create_data(self, nv: int, nu: int) -> CostData:
        return CostData(self.terms, nv, nu)

    def calc(self, cd: CostData, kin: Kinematics, x, u) -> float:
        plan = cd.plan(self.terms, self._key())
        values = cd.values
        values[plan.inactive] = 0.0
        rd = cd.r_dense
        for batch in plan.batches:
            batch.evaluate(kin, rd, cd.J_dense, False)
        for res, r, _ in plan.residual_calls:
            res.calc(kin, x, u, r)
        _shift(plan.shifts)
        total = _kernels.accumulate(
            rd, cd.J_dense, cd.r_ident, *plan.kernel_layout, 1.0, False, values, _NO_Z,
            _NO_ZZ, cd.g, cd.H,
        )
        total -= _unshift(plan.shifts, values)
        for i, t, _, r, _ in plan.activation_calls:
            values[i] = t.weight * t.activation.value(r)
            total += values[i]
        return total

    def calc_diff(
        self, cd: CostData, kin: Kinematics, x, u, Lz: np.ndarray, Lzz: np.ndarray, scale: float
    ) -> float:
        """Add ``scale *`` gradient and Gauss-Newton Hessian to ``Lz``, ``Lzz``; return the cost."""
        plan = cd.plan(self.terms, self._key())
        values = cd.values
        values[plan.inactive] = 0.0
        rd, Jd = cd.r_dense, cd.J_dense
        for batch in plan.batches:
            batch.evaluate(kin, rd, Jd, True)
        for res, r, J in plan.residual_calls:
            res.calc(kin, x, u, r)
            res.jacobian(kin, x, u, J)
        _shift(plan.shifts)
        total = _kernels.accumulate(
            rd, Jd, cd.r_ident, *plan.kernel_layout, scale, True, values, Lz, Lzz, cd.g, cd.H
        )
        total -= _unshift(plan.shifts, values)
        for i, t, res, r, J in plan.activation_calls:
            v, g, h, c = t.activation.local(r)
            sp = cd.spans[i]
            res.add_gauss_newton(J, g, h, c, Lz[sp], Lzz[sp, sp], scale * t.weight)
            values[i] = t.weight * v
            total += values[i]
        return total
