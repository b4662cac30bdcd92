"""Residuals ``r(x, u)`` with their analytic Jacobians, read from a `Kinematics`
context (state, control, CoM, DCM, angular momentum, frames, joint limits, contact
wrenches). With `Activation` and a weight they make the terms of a `CostModel`."""

from __future__ import annotations

import abc

import numpy as np
import pinocchio as pin

from . import _kernels
from ._activations import _add_gauss_newton
from ._errors import WBCError
from ._kinematics import LOCAL, LWA, Kinematics, Need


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

    With ``torsion_mu`` > 0 the eight yaw-torque rows of the rectangular sole's contact
    wrench cone follow (Caron, Pham, Nakamura 2015, with ``μ = torsion_mu``):
    ``τ_min <= τ_z <= τ_max``, ``τ_min = -μ (l + w) f_z + |w f_x - μ τ_x| + |l f_y - μ τ_y|``,
    ``τ_max = μ (l + w) f_z - |w f_x + μ τ_x| - |l f_y + μ τ_y|``, each absolute value
    expanded into its two signs; (17,). Without them the prediction may ask a sole for
    any yaw torque: at 1.0 m/s G1's stance foot spun on the ground (-4.5 rad/s) under
    the swing leg's yaw moment while the prediction held it still.
    """

    need = Need.FORCES

    def __init__(
        self, side, mu: float, half_length: float, half_width: float, torsion_mu: float = 0.0
    ) -> None:
        if not (mu > 0 and half_length > 0 and half_width > 0):
            raise WBCError(
                f"friction coefficient and sole half extents must be positive, got mu={mu!r}, "
                f"{half_length!r} x {half_width!r} m"
            )
        if not torsion_mu >= 0:
            raise WBCError(f"torsion friction coefficient must be >= 0, got {torsion_mu!r}")
        self.side = side
        self.nr = 17 if torsion_mu > 0 else 9
        A = np.zeros((self.nr, 6))
        for row, (i, s) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1)]):
            A[row, i], A[row, 2] = s, -mu
        for row, (i, s, ext) in enumerate(
            [(4, 1, half_length), (4, -1, half_length), (3, 1, half_width), (3, -1, half_width)],
            start=4,
        ):
            A[row, i], A[row, 2] = s, -ext
        A[8, 2] = -1.0
        if torsion_mu > 0:
            m_, X, Y = torsion_mu, half_length, half_width
            row = 9
            for tz in (-1.0, 1.0):  # -τ_z <= -τ_min, then τ_z <= τ_max
                for s1 in (1.0, -1.0):
                    for s2 in (1.0, -1.0):
                        # tz τ_z - μ (X + Y) f_z + s1 (Y f_x + tz μ τ_x) + s2 (X f_y + tz μ τ_y)
                        A[row, 5] = tz
                        A[row, 2] = -m_ * (X + Y)
                        A[row, 0], A[row, 3] = s1 * Y, s1 * tz * m_
                        A[row, 1], A[row, 4] = s2 * X, s2 * tz * m_
                        row += 1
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
