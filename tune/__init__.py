"""Bayesian optimization of the planner weights (paper section III), scenarios, runs, reports.

`optimize` tunes a `Scenario` (a preset such as ``s2-push`` or a TOML file, see
`load_scenario`) by Bayesian optimization of J(δ) (eq. 2); each run is a directory whose
SQLite database keeps every finished evaluation, so a killed run resumes with nothing
lost. `evaluate_points` evaluates fixed weights as such a run. `run_walk` composes
plan → MPC → episode. `write_report` draws the paper's figures and a meshcat HTML replay
of a run; ``robustwalk reproduce`` (`tune._reproduce`) runs the paper's three scenarios
and reports them against its published results.
"""

from ._bo import BayesianOptimizer
from ._errors import TuneError
from ._executors import EvaluationPool, ExecutorKind
from ._objective import (
    CostParts,
    EvalStatus,
    Evaluation,
    Objective,
    QuadraticObjective,
    WalkObjective,
    evaluation_seed,
    make_objective,
    walk_cost,
)
from ._optimize import OptimizeResult, Progress, evaluate_points, load_run, optimize
from ._presets import PRESETS
from ._report import report_summary, write_replay_html, write_report
from ._scenario import (
    ControllerKind,
    ObjectiveKind,
    ObjectiveSpec,
    PushSpec,
    Scenario,
    Simulator,
    WeightSpace,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)
from ._store import Record, RunStore
from ._walk import EvaluationTimeout, WalkResult, mpc_available, run_walk

__all__ = [
    "PRESETS",
    "BayesianOptimizer",
    "ControllerKind",
    "CostParts",
    "EvalStatus",
    "Evaluation",
    "EvaluationPool",
    "EvaluationTimeout",
    "ExecutorKind",
    "Objective",
    "ObjectiveKind",
    "ObjectiveSpec",
    "OptimizeResult",
    "Progress",
    "PushSpec",
    "QuadraticObjective",
    "Record",
    "RunStore",
    "Scenario",
    "Simulator",
    "TuneError",
    "WalkObjective",
    "WalkResult",
    "WeightSpace",
    "evaluate_points",
    "evaluation_seed",
    "load_run",
    "load_scenario",
    "make_objective",
    "mpc_available",
    "optimize",
    "report_summary",
    "run_walk",
    "scenario_from_dict",
    "scenario_to_toml",
    "walk_cost",
    "write_replay_html",
    "write_report",
]
