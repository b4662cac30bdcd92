"""The paper's whole-body cost as data: weights in a frozen dataclass, terms built from it.

Terms (Sec. II-B of the paper, after Erez et al. 2013), with their names in the
`CostModel`:

- ``com``, ``left_foot``, ``right_foot``: CoM and sole positions, smooth-abs. [m]
- ``com_velocity``, ``left_foot_velocity``, ``right_foot_velocity``: quadratic; with
  ``foot_vertical_velocity`` > 0 the feet's vertical component gets that weight added
  (one term, weighted per component). [m/s]
- ``dcm``: the horizontal capture point ``c + ċ / ω`` (ω of the robot's standing CoM
  height), quadratic; off by default (``dcm``, ``terminal_dcm``). With
  ``terminal_com_scale`` < 1 the terminal knot tracks the capture point instead of
  pinning the CoM position and velocity. [m]
- ``torque`` (u → 0), ``joint_velocity``, ``pelvis_angular_velocity``,
  ``torso_vertical_velocity``, ``left_foot_yaw_rate``, ``right_foot_yaw_rate``.
- ``pelvis_torso_alignment``, ``pelvis_left_foot_alignment``,
  ``pelvis_right_foot_alignment``: relative orientations. [rad]
- ``torso_vertical``, ``left_foot_vertical``, ``right_foot_vertical``: z axes vertical.
- ``torso_height``: the torso frame's height (the LIPM's fixed value + offset). [m]
- ``state`` (x → x_ref, weighted) and ``control`` (u → u_ref) regularization.
- ``left_wrench``, ``right_wrench``: optional CoP-in-sole and friction-pyramid penalties.
- ``joint_limits``: the actuated joints inside their position limits less
  ``joint_limit_margin`` (off by default). [rad]
- ``angular_momentum``: the centroidal angular momentum towards 0, quadratic (off by
  default): its rate moves the CoP off the ZMP of the CoM motion. [N m s]
  ``angular_momentum_x`` adds a weight on its world-x component alone (the roll axis of
  a walk along x, whose rate moves the CoP sideways on the narrow sole).

With ``contact_constraints="augmented_lagrangian"`` the wrench and joint-limit
inequalities of the running knots are augmented Lagrangians (their weight the penalty),
whose multipliers the caller steps between solves (the MPC does).

A weight of 0 leaves a term in the model but skips it (no cost of evaluation), so a
weight can be turned on later without rebuilding. References are per knot, set in
place with `set_references`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._activations import (
    AugmentedLagrangian,
    Barrier,
    Quadratic,
    SmoothAbs,
)
from ._costs import CostModel, CostTerm
from ._errors import WBCError
from ._multibody import MultibodyDynamics
from ._residuals import (
    CentroidalAngularMomentumResidual,
    CoMPositionResidual,
    CoMVelocityResidual,
    ContactWrenchResidual,
    ControlResidual,
    DCMResidual,
    FramePositionResidual,
    FrameVelocityResidual,
    FrameVerticalResidual,
    JointLimitResidual,
    JointVelocityResidual,
    RelativeOrientationResidual,
    StateResidual,
)


@dataclasses.dataclass(frozen=True, kw_only=True)
class WholeBodyWeights:
    """Weights of the whole-body cost (running knots; the terminal knot multiplies them
    by ``terminal_scale``, and its CoM position and velocity weights also by
    ``terminal_com_scale``; ``terminal_dcm`` is the terminal capture-point weight as it
    stands). Units of each weight: cost per squared residual unit.
    """

    com: float = 1e3
    com_smoothing: float = 0.01  # [m] smooth-abs scale p
    com_vertical_scale: float = 1.0  # factor on the CoM height's share of ``com``
    foot: float = 1e3
    foot_smoothing: float = 0.01  # [m]
    com_velocity: float = 10.0
    foot_velocity: float = 10.0
    foot_vertical_velocity: float = 0.0  # added on the swing feet's vertical velocity alone
    torque: float = 1e-4
    joint_velocity: float = 1e-2
    pelvis_angular_velocity: float = 1.0
    torso_vertical_velocity: float = 1.0
    foot_yaw_rate: float = 1.0
    pelvis_torso_alignment: float = 10.0
    pelvis_foot_alignment: float = 10.0
    torso_vertical: float = 10.0
    foot_vertical: float = 10.0
    torso_height: float = 100.0
    state: float = 0.0
    control: float = 0.0
    wrench: float = 0.0
    friction: float = 0.5  # friction coefficient of the pyramid in the wrench penalty
    sole_margin: float = 0.0  # [m] the CoP box of the wrench terms is the sole less this
    torsion_friction: float = 0.0  # μ of the sole's yaw-torque limits in the wrench terms; 0: none
    joint_limits: float = 0.0
    joint_limit_margin: float = 0.02  # [rad] (or m: prismatic joints)
    angular_momentum: float = 0.0
    angular_momentum_x: float = 0.0  # added on the world-x (roll) component alone
    dcm: float = 0.0
    terminal_dcm: float = 0.0
    terminal_com_scale: float = 1.0
    terminal_scale: float = 10.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and value >= 0 and np.isfinite(value)):
                raise WBCError(f"whole-body weight {f.name} must be finite and >= 0, got {value!r}")
        for name in ("com_smoothing", "foot_smoothing", "friction"):
            if getattr(self, name) <= 0:
                raise WBCError(f"{name} must be positive, got {getattr(self, name)!r}")


#: The treatments of the contact-wrench inequalities (`whole_body_costs`).
CONTACT_CONSTRAINTS = ("penalty", "augmented_lagrangian")


def whole_body_costs(
    dynamics: MultibodyDynamics,
    weights: WholeBodyWeights | None = None,
    *,
    terminal: bool = False,
    state_weights: np.ndarray | None = None,
    x_ref: np.ndarray | None = None,
    contact_constraints: str = "penalty",
) -> CostModel:
    """Build one knot's `CostModel` with every term of the paper (see module docstring).

    Args:
        dynamics: the robot's `MultibodyDynamics`.
        weights: term weights; defaults if None.
        terminal: the terminal knot (control-dependent terms dropped, weights scaled).
        state_weights: per-coordinate weights of the ``state`` term, (ndx,) (default 1).
        x_ref: reference of the ``state`` term, (nx,) (default: the standing state).
        contact_constraints: how the ``*_wrench`` inequalities enter: ``"penalty"`` (a
            `Barrier`, weight ``wrench``) or ``"augmented_lagrangian"`` (an
            `AugmentedLagrangian` of penalty ``wrench``, whose multipliers the caller
            updates between solves).
    """
    if contact_constraints not in CONTACT_CONSTRAINTS:
        raise WBCError(
            f"contact_constraints must be one of {', '.join(CONTACT_CONSTRAINTS)}, "
            f"got {contact_constraints!r}"
        )
    w = weights or WholeBodyWeights()
    robot = dynamics.robot
    m = robot.model
    scale = w.terminal_scale if terminal else 1.0
    torso = m.getFrameId(robot.torso_frame)
    pelvis = m.getFrameId(robot.base_frame)
    feet = {f.side.value: f for f in robot.feet}
    if x_ref is None:
        x_ref = np.concatenate([robot.q_standing, np.zeros(robot.nv)])
    com_scale = scale * (w.terminal_com_scale if terminal else 1.0)
    com0 = robot.com(robot.q_standing)
    omega = float(np.sqrt(9.81 / robot.com_height))
    terms = [
        CostTerm(
            "com",
            CoMPositionResidual(com0),
            com_scale * w.com,
            SmoothAbs(
                w.com_smoothing,
                None
                if w.com_vertical_scale == 1.0
                else np.array([1.0, 1.0, w.com_vertical_scale]),
            ),
        ),
        CostTerm("com_velocity", CoMVelocityResidual(), com_scale * w.com_velocity),
        CostTerm(
            "dcm", DCMResidual(omega, com0[:2]), w.terminal_dcm if terminal else w.dcm
        ),
    ]
    placements = robot.sole_placements(robot.q_standing)
    # One term for both foot-velocity weights: the vertical component gets the sum (and
    # without the vertical one the plain quadratic of before).
    foot_velocity, foot_shares = _component_added(w.foot_velocity, w.foot_vertical_velocity, 2)

    def foot_velocity_activation() -> Quadratic:
        return Quadratic() if w.foot_vertical_velocity == 0 else Quadratic(foot_shares)

    for name, foot in feet.items():
        terms += [
            CostTerm(
                f"{name}_foot",
                FramePositionResidual(foot.frame_id, placements[foot.side].translation),
                scale * w.foot,
                SmoothAbs(w.foot_smoothing),
            ),
            CostTerm(
                f"{name}_foot_velocity",
                FrameVelocityResidual(foot.frame_id),
                scale * foot_velocity,
                foot_velocity_activation(),
            ),
            CostTerm(
                f"{name}_foot_yaw_rate",
                FrameVelocityResidual(foot.frame_id, None, (5,)),
                scale * w.foot_yaw_rate,
            ),
            CostTerm(
                f"pelvis_{name}_foot_alignment",
                RelativeOrientationResidual(pelvis, foot.frame_id),
                scale * w.pelvis_foot_alignment,
            ),
            CostTerm(
                f"{name}_foot_vertical",
                FrameVerticalResidual(foot.frame_id),
                scale * w.foot_vertical,
            ),
        ]
    data = m.createData()
    pin.framesForwardKinematics(m, data, robot.q_standing)
    terms += [
        CostTerm("joint_velocity", JointVelocityResidual(robot.nv), scale * w.joint_velocity),
        CostTerm(
            "pelvis_angular_velocity",
            FrameVelocityResidual(pelvis, None, (3, 4, 5)),
            scale * w.pelvis_angular_velocity,
        ),
        CostTerm(
            "torso_vertical_velocity",
            FrameVelocityResidual(torso, None, (2,)),
            scale * w.torso_vertical_velocity,
        ),
        CostTerm(
            "pelvis_torso_alignment",
            RelativeOrientationResidual(pelvis, torso),
            scale * w.pelvis_torso_alignment,
        ),
        CostTerm("torso_vertical", FrameVerticalResidual(torso), scale * w.torso_vertical),
        CostTerm(
            "torso_height",
            FramePositionResidual(torso, [data.oMf[torso].translation[2]], axes=(2,)),
            scale * w.torso_height,
        ),
        CostTerm(
            "state", StateResidual(dynamics.state, x_ref), scale * w.state, Quadratic(state_weights)
        ),
    ]
    limits = JointLimitResidual(m, w.joint_limit_margin)
    terms.append(
        CostTerm(
            "joint_limits",
            limits,
            scale * w.joint_limits,
            AugmentedLagrangian(limits.nr)
            if contact_constraints == "augmented_lagrangian" and not terminal
            else Barrier(),
        )
    )
    if not terminal:
        terms += [
            CostTerm("torque", ControlResidual(dynamics.nu), w.torque),
            CostTerm("control", ControlResidual(dynamics.nu), w.control),
        ]
        for name, foot in feet.items():
            wrench = ContactWrenchResidual(
                foot.side,
                w.friction,
                0.5 * foot.length - w.sole_margin,
                0.5 * foot.width - w.sole_margin,
                w.torsion_friction,
            )
            terms.append(
                CostTerm(
                    f"{name}_wrench",
                    wrench,
                    w.wrench,
                    Barrier()
                    if contact_constraints == "penalty"
                    else AugmentedLagrangian(wrench.nr),
                )
            )
    # One term for both weights: the world-x component gets the sum.
    total, shares = _component_added(w.angular_momentum, w.angular_momentum_x, 0)
    terms.append(
        CostTerm(
            "angular_momentum", CentroidalAngularMomentumResidual(m), scale * total,
            Quadratic(shares),
        )
    )
    return CostModel(terms)


def _component_added(base: float, extra: float, component: int) -> tuple[float, np.ndarray]:
    """The weight and per-component activation weights of one 3-vector term holding two
    weights: ``base`` on every component and ``extra`` added on ``component``."""
    total = base + extra
    shares = np.full(3, base / total if total > 0 else 1.0)
    shares[component] = 1.0
    return total, shares


def set_references(
    costs: CostModel,
    *,
    com: np.ndarray | None = None,
    com_velocity: np.ndarray | None = None,
    foot_positions: dict | None = None,
    foot_velocities: dict | None = None,
    torso_height: float | None = None,
    state: np.ndarray | None = None,
    control: np.ndarray | None = None,
) -> None:
    """Write one knot's references in place (None leaves a reference unchanged).

    Args:
        costs: a `CostModel` from `whole_body_costs`.
        com, com_velocity: world CoM position [m] and velocity [m/s], (3,).
        foot_positions, foot_velocities: ``{Side: (3,)}`` sole positions [m] and
            linear velocities [m/s], world frame.
        torso_height: torso frame height. [m]
        state: (nx,) reference of the ``state`` term; control: (nu,) of ``control``.
    """

    def put(name, value):
        if value is None or name not in costs:
            return
        ref = costs[name].residual.reference
        value = np.asarray(value, dtype=float).reshape(-1)
        if value.shape != ref.shape:
            raise WBCError(f"reference of {name!r} must have {ref.size} entries, got {value.size}")
        ref[:] = value

    put("com", com)
    put("com_velocity", com_velocity)
    for side, p in (foot_positions or {}).items():
        put(f"{side.value}_foot", p)
    for side, v in (foot_velocities or {}).items():
        put(f"{side.value}_foot_velocity", v)
    put("torso_height", None if torso_height is None else [torso_height])
    put("state", state)
    put("control", control)
