"""wbc: the whole-body controller's iLQG core (control-limited iLQG on Pinocchio dynamics)."""

from ._boxqp import BoxQPResult, box_qp
from ._errors import WBCError
from ._solver import Problem, Result, SolverSettings, Status, WarmStart, shift, solve
from ._stage import LQStage, StageData, StageModel
from ._state import MultibodyState, VectorState

__all__ = [
    "BoxQPResult",
    "LQStage",
    "MultibodyState",
    "Problem",
    "Result",
    "SolverSettings",
    "StageData",
    "StageModel",
    "Status",
    "VectorState",
    "WBCError",
    "WarmStart",
    "box_qp",
    "shift",
    "solve",
]
