"""Contact-constrained multibody stages: the G1 (any `robots.Robot`) with soles in 6D contact.

Dynamics of one knot, with ``nc`` soles in rigid 6D contact (nc = 0, 1, 2)::

    M(q) a + h(q, v) = S^T u + J_c(q)^T λ + J_b(q)^T f,     J_c a + J̇_c v = -K_d J_c v - K_p e(q)

(Pinocchio's ``constraintDynamics``; K_d, K_p are the Baumgarte gains; the contact
velocity and acceleration are spatial, in the sole frame). ``S^T u = (0_6, u)``: the
controls are the actuated joints' torques, bounded by the effort limits. ``f`` is a
known external force (`MultibodyDynamics.external_force`, world frame, zero by default)
at the floating base's origin: ``J_b^T f = (R^T f, 0_3, 0)``, R the base's orientation
(its dependence on q is left out of the derivatives). With no contact it is ``aba``.
Integration is semi-implicit Euler::

    v' = v + a dt,     q' = q ⊕ v' dt

The running cost is ``dt * l(x, u)`` (Crocoddyl's Euler convention), the terminal cost
``l(x)``. A stage's contact set may change between solves (`ContactStage.set_contacts`)
without rebuilding anything. Each knot's data (`ContactStageData`) owns its Pinocchio
buffers (`DynamicsData`: a kinematics context and one constrained-dynamics workspace per
contact combination, made when first needed), so what one knot computed stays readable
after the others are evaluated; `MultibodyDynamics` keeps one more set for calls made
outside a knot.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping

import numpy as np
import pinocchio as pin

from robots import Side

from . import _kernels
from ._costs import CostModel
from ._errors import WBCError
from ._kinematics import Kinematics, Need
from ._stage import StageData, StageModel
from ._state import MultibodyState


@dataclasses.dataclass(frozen=True, kw_only=True)
class DynamicsSettings:
    """Contact model settings.

    Attributes:
        baumgarte_kp: position gain of the contact stabilization. [1/s²]
        baumgarte_kd: velocity gain of the contact stabilization. [1/s]
        damping: proximal damping of the contact KKT solve (0: exact rigid contact).
    """

    baumgarte_kp: float = 0.0  # [1/s^2]
    baumgarte_kd: float = 50.0  # [1/s]
    damping: float = 0.0

    def __post_init__(self) -> None:
        for name in ("baumgarte_kp", "baumgarte_kd", "damping"):
            if not getattr(self, name) >= 0:
                raise WBCError(f"{name} must be >= 0, got {getattr(self, name)!r}")


@dataclasses.dataclass(frozen=True, eq=False)
class ContactSet:
    """Which soles are in rigid 6D contact, and where (reference world placement of each sole).

    The placement is what the Baumgarte position gain pulls the sole towards; with
    ``baumgarte_kp = 0`` only the set of sides matters.
    """

    placements: Mapping[object, pin.SE3] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for side, M in self.placements.items():
            if Side is not None and not isinstance(side, Side):
                raise WBCError(f"contact side must be a robots.Side, got {side!r}")
            if not isinstance(M, pin.SE3):
                raise WBCError(f"placement of the {side} sole must be a pin.SE3, got {type(M)}")
        # Read at every stage evaluation: computed once.
        sides = tuple(s for s in (Side.LEFT, Side.RIGHT) if s in self.placements)
        object.__setattr__(self, "_sides", sides)

    @property
    def sides(self) -> tuple:
        """The sides in contact, left first."""
        return self._sides

    @classmethod
    def at(cls, robot, q: np.ndarray, sides: Iterable) -> ContactSet:
        """The given soles in contact where they are at configuration ``q``."""
        placements = robot.sole_placements(q)
        return cls({s: placements[s] for s in sides})

    @classmethod
    def none(cls) -> ContactSet:
        return cls({})


class _ContactWorkspace:
    """Pinocchio buffers for one combination of soles in contact."""

    def __init__(self, dyn: MultibodyDynamics, sides: tuple) -> None:
        m = dyn.model
        self.sides = sides
        self.data = m.createData()
        self.models = pin.StdVec_RigidConstraintModel()
        self.datas = pin.StdVec_RigidConstraintData()
        for side in sides:
            foot = dyn.robot.foot(side)
            c = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_6D,
                m,
                foot.joint_id,
                foot.placement_in_joint,
                0,
                pin.SE3.Identity(),
                pin.ReferenceFrame.LOCAL,
            )
            gains = c.m_baumgarte_parameters
            gains.Kp = dyn.settings.baumgarte_kp
            gains.Kd = dyn.settings.baumgarte_kd
            c.m_baumgarte_parameters = gains
            self.models.append(c)
        for c in self.models:
            self.datas.append(c.createData())
        # The vector's elements, fetched once (iterating it wraps each element anew).
        self.model_list = list(self.models)
        self.nc = 6 * len(sides)
        if sides:
            pin.initConstraintDynamics(m, self.data, self.models, self.datas)


class DynamicsData:
    """The Pinocchio buffers of one knot: its `Kinematics` context and a constrained-
    dynamics workspace per combination of soles in contact (made when first needed)."""

    def __init__(self, dyn: MultibodyDynamics) -> None:
        self._dyn = dyn
        self.kinematics = Kinematics(dyn.model, dyn.nu)
        self._workspaces: dict[tuple, _ContactWorkspace] = {}

    def workspace(self, sides: tuple) -> _ContactWorkspace:
        ws = self._workspaces.get(sides)
        if ws is None:
            ws = self._workspaces[sides] = _ContactWorkspace(self._dyn, sides)
        return ws


class MultibodyDynamics:
    """A robot's contact dynamics, shared by all stages of a problem (buffers made once).

    Args:
        robot: a `robots.Robot` (free flyer, ``feet`` with sole placements).
        settings: contact model settings.
    """

    def __init__(self, robot, settings: DynamicsSettings | None = None) -> None:
        self.robot = robot
        self.model: pin.Model = robot.model
        self.settings = settings or DynamicsSettings()
        self.state = MultibodyState(self.model)
        self.nq, self.nv = self.model.nq, self.model.nv
        self.nu = self.nv - 6
        self.effort_limit = np.array(robot.effort_limit, dtype=float)
        self.prox = pin.ProximalSettings(1e-12, self.settings.damping, 1)
        self.tau = np.zeros(self.nv)
        #: A known horizontal push on the robot (world frame, at the base's origin) that
        #: the prediction carries at every knot. [N]
        self.external_force = np.zeros(3)
        self._aba_data = self.model.createData()
        self._own = DynamicsData(self)  # for calls made outside a knot

    @property
    def kinematics(self) -> Kinematics:
        """The kinematics context of calls made outside a knot (a knot has its own)."""
        return self._own.kinematics

    def create_data(self) -> DynamicsData:
        """Pinocchio buffers for one knot."""
        return DynamicsData(self)

    def workspace(self, sides: tuple, data: DynamicsData | None = None) -> _ContactWorkspace:
        return (data or self._own).workspace(sides)

    def _prepare(self, contacts: ContactSet, data: DynamicsData | None) -> _ContactWorkspace:
        ws = self.workspace(contacts.sides, data)
        if self.settings.baumgarte_kp > 0:
            for c, side in zip(ws.model_list, ws.sides, strict=True):
                c.joint2_placement = contacts.placements[side]
        return ws

    def _generalized(self, q, u) -> np.ndarray:
        """τ = S^T u + J_b^T f (see the module doc)."""
        tau = self.tau
        tau[6:] = u
        f = self.external_force
        if f.any():
            # R^T f with R the base's rotation (unit quaternion x, y, z, w at q[3:7]).
            tau[:3] = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix().T @ f
        else:
            tau[:3] = 0.0
        return tau

    def acceleration(
        self, q, v, u, contacts: ContactSet, data: DynamicsData | None = None
    ) -> np.ndarray:
        """Joint acceleration ``a`` (nv,) for torques ``u`` (nu,) on the actuated joints,
        computed in ``data`` (a knot's buffers; None: the dynamics' own)."""
        tau = self._generalized(q, u)
        ws = self._prepare(contacts, data)
        if ws.nc == 0:
            return pin.aba(self.model, ws.data, q, v, tau)
        return pin.constraintDynamics(
            self.model, ws.data, q, v, tau, ws.models, ws.datas, self.prox
        )

    def derivatives(self, q, v, u, contacts: ContactSet, data: DynamicsData | None = None):
        """``(a, da/dq, da/dv, da/dτ, λ, dλ/dq, dλ/dv, dλ/dτ)``: arrays owned by Pinocchio's
        data in ``data`` (copy before the next call with the same buffers). λ: sole
        wrenches (6 nc,) in the sole frames."""
        tau = self._generalized(q, u)
        ws = self._prepare(contacts, data)
        m, d = self.model, ws.data
        if ws.nc == 0:
            a = pin.aba(m, d, q, v, tau)
            pin.computeABADerivatives(m, d, q, v, tau)
            Minv = d.Minv
            Minv[np.tril_indices(self.nv, -1)] = Minv.T[np.tril_indices(self.nv, -1)]
            return a, d.ddq_dq, d.ddq_dv, Minv, None, None, None, None
        a = pin.constraintDynamics(m, d, q, v, tau, ws.models, ws.datas, self.prox)
        a_q, a_v, a_tau, l_q, l_v, l_tau = pin.computeConstraintDynamicsDerivatives(
            m, d, ws.models, ws.datas, self.prox
        )
        return a, a_q, a_v, a_tau, d.lambda_c, l_q, l_v, l_tau

    def quasi_static(self, x: np.ndarray, contacts: ContactSet) -> np.ndarray:
        """Torques (nu,) holding ``x``'s configuration still on the contacts: the minimum-norm
        ``(u, λ)`` with ``S^T u + J_c^T λ = g(q)`` (without contact: the joint part of g)."""
        q = x[: self.nq]
        m = self.model
        d = self._aba_data
        g = pin.rnea(m, d, q, np.zeros(self.nv), np.zeros(self.nv))
        if not contacts.sides:
            return g[6:].copy()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        Js = [
            pin.getFrameJacobian(m, d, self.robot.foot(s).frame_id, pin.LOCAL)
            for s in contacts.sides
        ]
        A = np.zeros((self.nv, self.nu + 6 * len(Js)))
        A[6:, : self.nu] = np.eye(self.nu)
        A[:, self.nu :] = np.vstack(Js).T
        sol = np.linalg.lstsq(A, g, rcond=None)[0]
        return sol[: self.nu]


class ContactStageData(StageData):
    """`StageData` plus the cost buffers and the contact wrenches of the knot."""

    def __init__(self, stage: ContactStage) -> None:
        super().__init__(stage.nx, stage.ndx, stage.nu)
        self.costs = stage.costs.create_data(stage.dynamics.nv, stage.nu)
        self.dynamics = stage.dynamics.create_data()  # this knot's Pinocchio buffers
        self.a = np.zeros(stage.dynamics.nv)
        self.forces = np.zeros(12)  # sole wrenches of the contacts, (6 nc,) used


class ContactStage(StageModel):
    """One knot of a whole-body problem: contact dynamics (or terminal) + costs.

    Args:
        dynamics: shared `MultibodyDynamics`.
        costs: this knot's `CostModel` (its terms' references and weights may change).
        contacts: soles in contact at this knot.
        dt: time step (running stages). [s]
        terminal: True for the terminal knot (no dynamics; cost not multiplied by dt).
    """

    def __init__(
        self,
        dynamics: MultibodyDynamics,
        costs: CostModel,
        contacts: ContactSet,
        *,
        dt: float = 0.01,
        terminal: bool = False,
    ) -> None:
        if not terminal and not dt > 0:
            raise WBCError(f"dt must be positive, got {dt!r} s")
        self.dynamics = dynamics
        self.state = dynamics.state
        self.nu = dynamics.nu
        self.costs = costs
        self.dt = float(dt)
        self.terminal = bool(terminal)
        self.cost_scale = 1.0 if terminal else self.dt
        self.u_lower = -dynamics.effort_limit.copy()
        self.u_upper = dynamics.effort_limit.copy()
        self.contacts = ContactSet.none()
        self.set_contacts(contacts)
        self._eye_v = np.eye(dynamics.nv)
        # Only the free flyer has nq != nv: dIntegrate is then identity outside its 6x6 block.
        self._structured = dynamics.nq == dynamics.nv + 1

    def set_contacts(self, contacts: ContactSet) -> None:
        """Change the soles in contact at this knot (no reallocation)."""
        if not isinstance(contacts, ContactSet):
            raise WBCError(f"contacts must be a ContactSet, got {type(contacts).__name__}")
        self.contacts = contacts

    def _store_forces(self, kin: Kinematics, ws: _ContactWorkspace, derivatives) -> None:
        """Copy the contact wrenches (and their derivatives in z) for wrench residuals."""
        sides = self.contacts.sides
        kin.contact_sides = sides
        nc = 6 * len(sides)
        if kin.forces.shape != (nc,):
            kin.forces = np.zeros(nc)
            kin.dforces = np.zeros((nc, kin.dforces.shape[1]))
        if not nc:
            return
        if derivatives is None:
            kin.forces[:] = ws.data.lambda_c
            return
        lam, l_q, l_v, l_tau = derivatives
        nv = self.dynamics.nv
        kin.forces[:] = lam
        kin.dforces[:, :nv] = l_q
        kin.dforces[:, nv : 2 * nv] = l_v
        kin.dforces[:, 2 * nv :] = l_tau[:, 6:]

    def create_data(self) -> ContactStageData:
        return ContactStageData(self)

    def calc(self, data: ContactStageData, x: np.ndarray, u: np.ndarray | None) -> float:
        dyn = self.dynamics
        nq = dyn.nq
        q, v = x[:nq], x[nq:]
        kin = data.dynamics.kinematics
        need = self.costs.need
        if not self.terminal:
            a = dyn.acceleration(q, v, u, self.contacts, data.dynamics)
            vn = data.xnext[nq:]
            np.multiply(a, self.dt, out=vn)
            vn += v
            data.xnext[:nq] = pin.integrate(dyn.model, q, vn * self.dt)
            if Need.FORCES in need:
                self._store_forces(kin, data.dynamics.workspace(self.contacts.sides), None)
        else:
            kin.contact_sides = ()
        kin.compute(q, v, need, False)
        data.cost = self.cost_scale * self.costs.calc(data.costs, kin, x, u)
        return data.cost

    def calc_diff(self, data: ContactStageData, x: np.ndarray, u: np.ndarray | None) -> None:
        dyn = self.dynamics
        nq, nv, dt = dyn.nq, dyn.nv, self.dt
        q, v = x[:nq], x[nq:]
        kin = data.dynamics.kinematics
        need = self.costs.need
        kin.contact_sides = ()
        if not self.terminal:
            a, a_q, a_v, a_tau, lam, l_q, l_v, l_tau = dyn.derivatives(
                q, v, u, self.contacts, data.dynamics
            )
            if Need.FORCES in need:
                ws = data.dynamics.workspace(self.contacts.sides)
                self._store_forces(kin, ws, (lam, l_q, l_v, l_tau))
            vn = data.xnext[nq:]
            np.multiply(a, dt, out=vn)
            vn += v
            dq = vn * dt
            data.xnext[:nq] = pin.integrate(dyn.model, q, dq)
            F = data.Fxu
            Jq = pin.dIntegrate(dyn.model, q, dq, pin.ARG0)
            Jv = pin.dIntegrate(dyn.model, q, dq, pin.ARG1)
            # dq' = Jq dq + Jv dt dv'
            if self._structured:
                _kernels.free_flyer_step_jacobian(a_q, a_v, a_tau, dt, Jq, Jv, F)
            else:
                Fv = F[nv:]
                np.multiply(a_q, dt, out=Fv[:, :nv])
                np.multiply(a_v, dt, out=Fv[:, nv : 2 * nv])
                Fv[:, nv : 2 * nv] += self._eye_v
                np.multiply(a_tau[:, 6:], dt, out=Fv[:, 2 * nv :])
                Fq = F[:nv]
                np.matmul(Jv, Fv, out=Fq)
                Fq *= dt
                Fq[:, :nv] += Jq
        data.Lz[:] = 0.0
        data.Lzz[:] = 0.0
        kin.compute(q, v, need, True)
        value = self.costs.calc_diff(data.costs, kin, x, u, data.Lz, data.Lzz, self.cost_scale)
        data.cost = self.cost_scale * value
