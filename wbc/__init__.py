"""wbc: the whole-body controller's iLQG core (control-limited iLQG on Pinocchio dynamics)."""

from ._boxqp import BoxQPResult, box_qp
from ._costs import (
    Activation,
    Barrier,
    CoMPositionResidual,
    CoMVelocityResidual,
    ContactWrenchResidual,
    ControlResidual,
    CostModel,
    CostTerm,
    FramePositionResidual,
    FrameVelocityResidual,
    FrameVerticalResidual,
    JointVelocityResidual,
    Kinematics,
    Need,
    Quadratic,
    RelativeOrientationResidual,
    Residual,
    SmoothAbs,
    StateResidual,
)
from ._errors import WBCError
from ._mpc import ARM_JOINT_WORDS, MPC, MPC_WEIGHTS, MPCSettings, MPCStats, default_locked_joints
from ._multibody import ContactSet, ContactStage, DynamicsSettings, MultibodyDynamics
from ._reference import ReferenceProblem, reference_problem
from ._solver import Problem, Result, SolverSettings, Status, WarmStart, shift, solve
from ._stage import LQStage, StageData, StageModel
from ._state import MultibodyState, VectorState
from ._wholebody import WholeBodyWeights, set_references, whole_body_costs

__all__ = [
    "ARM_JOINT_WORDS",
    "MPC",
    "MPC_WEIGHTS",
    "Activation",
    "Barrier",
    "BoxQPResult",
    "CoMPositionResidual",
    "CoMVelocityResidual",
    "ContactSet",
    "ContactStage",
    "ContactWrenchResidual",
    "ControlResidual",
    "CostModel",
    "CostTerm",
    "DynamicsSettings",
    "FramePositionResidual",
    "FrameVelocityResidual",
    "FrameVerticalResidual",
    "JointVelocityResidual",
    "Kinematics",
    "LQStage",
    "MPCSettings",
    "MPCStats",
    "MultibodyDynamics",
    "MultibodyState",
    "Need",
    "Problem",
    "Quadratic",
    "ReferenceProblem",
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
    "reference_problem",
    "set_references",
    "shift",
    "solve",
    "whole_body_costs",
]
