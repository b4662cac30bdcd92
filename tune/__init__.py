"""Bayesian optimization of the planner weights (paper section III), scenarios, runs, reports.

`optimize` tunes a `Scenario` (a preset such as ``s2-push`` or a TOML file, see
`load_scenario`) by Bayesian optimization of J(δ) (eq. 2); each run is a directory whose
SQLite database keeps every finished evaluation, so a killed run resumes with nothing
lost. `evaluate_points` evaluates fixed weights as such a run. `run_walk` is the one
composition of plan → controller → episode (the objective, ``robustwalk walk`` and
``bench mpc`` use it) and `score_walk` the one scoring of J. `write_report` draws the
paper's figures and a meshcat HTML replay of a run; ``robustwalk reproduce``
(`tune._reproduce`) runs the paper's three scenarios and reports them against its
published results. The command line and the benchmarks are the subpackage `tune.cli`.
Beyond the paper: disturbances as distributions (`DisturbanceSpec`) with K episodes per
evaluation on common random numbers, risk aggregates (`Aggregate`: mean, CVaR, worst),
safe exploration (`SafeBayesianOptimizer`), `evaluate_weights` and `transfer`.
"""

from ._bo import BayesianOptimizer, SafeBayesianOptimizer
from ._compare import SimulatorComparison, compare_simulators
from ._disturbance import (
    Disturbance,
    DisturbanceSpec,
    ModelErrorSpec,
    PushDistribution,
    SensorNoiseSpec,
    episode_seed,
)
from ._errors import TuneError
from ._evaluate import WeightsEvaluation, evaluate_weights, transfer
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
    score_walk,
    velocity_reference,
    walk_cost,
)
from ._optimize import OptimizeResult, Progress, evaluate_points, load_run, optimize
from ._presets import (
    G1_PAPER_SPEED_MPC,
    PAPER_SPEED_MPC,
    PRESETS,
    TALOS_PAPER_SPEED_MPC,
    SpeedSetup,
    load_scenario,
    paper_speed,
    with_robot,
)
from ._report import report_summary, write_replay_html, write_report
from ._risk import Aggregate, cvar, wilson_interval
from ._scenario import (
    ControllerKind,
    ObjectiveKind,
    ObjectiveSpec,
    Scenario,
    Simulator,
    WeightSpace,
    scenario_from_dict,
    scenario_to_toml,
)
from ._store import Record, RunStore
from ._walk import EvaluationTimeout, WalkResult, run_walk

__all__ = [
    "G1_PAPER_SPEED_MPC",
    "PAPER_SPEED_MPC",
    "PRESETS",
    "TALOS_PAPER_SPEED_MPC",
    "Aggregate",
    "BayesianOptimizer",
    "ControllerKind",
    "CostParts",
    "Disturbance",
    "DisturbanceSpec",
    "EvalStatus",
    "Evaluation",
    "EvaluationPool",
    "EvaluationTimeout",
    "ExecutorKind",
    "ModelErrorSpec",
    "Objective",
    "ObjectiveKind",
    "ObjectiveSpec",
    "OptimizeResult",
    "Progress",
    "PushDistribution",
    "QuadraticObjective",
    "Record",
    "RunStore",
    "SafeBayesianOptimizer",
    "Scenario",
    "SensorNoiseSpec",
    "Simulator",
    "SimulatorComparison",
    "SpeedSetup",
    "TuneError",
    "WalkObjective",
    "WalkResult",
    "WeightSpace",
    "WeightsEvaluation",
    "compare_simulators",
    "cvar",
    "episode_seed",
    "evaluate_points",
    "evaluate_weights",
    "evaluation_seed",
    "load_run",
    "load_scenario",
    "make_objective",
    "optimize",
    "paper_speed",
    "report_summary",
    "run_walk",
    "scenario_from_dict",
    "scenario_to_toml",
    "score_walk",
    "transfer",
    "velocity_reference",
    "walk_cost",
    "wilson_interval",
    "with_robot",
    "write_replay_html",
    "write_report",
]
