"""wbc: the whole-body controller's iLQG core (control-limited iLQG on Pinocchio dynamics)."""

from ._activations import (
    Activation,
    AugmentedLagrangian,
    Barrier,
    Quadratic,
    SmoothAbs,
)
from ._boxqp import BoxQPResult, box_qp
from ._costs import CostModel, CostTerm
from ._errors import WBCError
from ._kinematics import Kinematics, Need
from ._mpc import (
    MPC,
    MPC_WEIGHTS,
    MPCSettings,
    MPCStats,
    default_locked_joints,
    default_weights,
)
from ._multibody import ContactSet, ContactStage, DynamicsSettings, MultibodyDynamics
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
    Residual,
    StateResidual,
)
from ._solver import Problem, Result, SolverSettings, Status, WarmStart, shift, solve
from ._stage import StageData, StageModel
from ._state import MultibodyState, VectorState
from ._wholebody import WholeBodyWeights, set_references, whole_body_costs

__all__ = [
    "MPC",
    "MPC_WEIGHTS",
    "Activation",
    "AugmentedLagrangian",
    "Barrier",
    "BoxQPResult",
    "CentroidalAngularMomentumResidual",
    "CoMPositionResidual",
    "CoMVelocityResidual",
    "ContactSet",
    "ContactStage",
    "ContactWrenchResidual",
    "ControlResidual",
    "CostModel",
    "CostTerm",
    "DCMResidual",
    "DynamicsSettings",
    "FramePositionResidual",
    "FrameVelocityResidual",
    "FrameVerticalResidual",
    "JointLimitResidual",
    "JointVelocityResidual",
    "Kinematics",
    "MPCSettings",
    "MPCStats",
    "MultibodyDynamics",
    "MultibodyState",
    "Need",
    "Problem",
    "Quadratic",
    "RelativeOrientationResidual",
    "Residual",
    "Result",
    "SmoothAbs",
    "SolverSettings",
    "StageData",
    "StageModel",
    "StateResidual",
    "Status",
    "VectorState",
    "WBCError",
    "WarmStart",
    "WholeBodyWeights",
    "box_qp",
    "default_locked_joints",
    "default_weights",
    "set_references",
    "shift",
    "solve",
    "whole_body_costs",
]
