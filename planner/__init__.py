"""The first stage: LIPM trajectory optimization of the CoM and footsteps (eq. 1).

After Khadiv et al. 2017, "Pattern generation for walking on slippery terrains": one
QP over the whole walk whose costs trade velocity tracking (α) against ZMP centring (β)
and required friction (γ), per axis, under ZMP-in-support, reachable-step and
polyhedral friction-cone constraints, solved with ProxSuite. `push_capacity` bounds the
push a plan can recover from (the LIPM's capture condition).
"""

from ._capacity import PushCapacity, push_capacity
from ._errors import PlannerError
from ._lipm import GRAVITY
from ._plan import FootState, Footstep, Plan, PlanSample
from ._planner import DEFAULT_ZMP_MARGIN, PlannerProblem, build_problem, plan
from ._qp import FAMILIES, PlannerQP, solve_proxqp
from ._receding import (
    RecedingPlanner,
    RecedingSettings,
    RecedingStats,
    ReplannedPlan,
    ReplanResult,
    WindowQP,
)
from ._settings import Gait, Weights

__all__ = [
    "DEFAULT_ZMP_MARGIN",
    "FAMILIES",
    "GRAVITY",
    "FootState",
    "Footstep",
    "Gait",
    "Plan",
    "PlanSample",
    "PlannerError",
    "PlannerProblem",
    "PlannerQP",
    "PushCapacity",
    "RecedingPlanner",
    "RecedingSettings",
    "RecedingStats",
    "ReplanResult",
    "ReplannedPlan",
    "Weights",
    "WindowQP",
    "build_problem",
    "plan",
    "push_capacity",
    "solve_proxqp",
]
