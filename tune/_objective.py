"""The objective J(δ) (paper eq. 2) and the evaluation record every objective returns.

    J(δ) = Σ_i ‖v_real,i − v_des,i‖² dt + λ φ(h_N),   φ = max(|h_N − h_des| − threshold, 0)

v is the horizontal CoM velocity (x, y) in the world frame, v_des the gait's reference
velocity (v_des(t) along x, 0 along y). An episode that stops early at a fall counts its
remaining time with v_real = 0, and a fall always pays at least λ·threshold, so falling
is never cheaper than walking. An evaluation that cannot run to the end (infeasible
plan, simulator blow-up, time-out, dead worker) scores `fall_cost`: v_real = 0 throughout
and the CoM on the ground.

An objective is any picklable callable ``(weights, seed) -> Evaluation`` with a
``fall_cost`` attribute (`Objective`). `WalkObjective` simulates the closed loop,
`QuadraticObjective` is a cheap known function for tests and benchmarks; `optimize`,
persistence, executors, resume and reports are the same for both.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._errors import TuneError
from ._scenario import DEFAULT_FALL_THRESHOLD, DEFAULT_LAMBDA, ObjectiveKind, Scenario
from ._walk import episode_arrays

__all__ = [
    "CostParts",
    "EvalStatus",
    "Evaluation",
    "Objective",
    "QuadraticObjective",
    "WalkObjective",
    "evaluation_seed",
    "make_objective",
    "score_walk",
    "velocity_reference",
    "walk_cost",
]

_log = logging.getLogger(__name__)

#: Samples per second kept in an evaluation's trace (CoM velocity, height, q for replay).
TRACE_RATE = 50.0  # [Hz]


class EvalStatus(enum.Enum):
    """How an evaluation ended. Anything but OK is scored as a fall."""

    OK = "ok"
    PLAN_INFEASIBLE = "plan-infeasible"
    SIM_ERROR = "sim-error"
    TIMEOUT = "timeout"
    WORKER_DIED = "worker-died"
    ERROR = "error"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Evaluation:
    """The outcome of one evaluation of J at one weight point.

    Attributes:
        cost: J = tracking + penalty.
        tracking: Σ ‖v_real − v_des‖² dt. [m²/s]
        penalty: λ φ(h_N).
        fell: the robot fell (or the evaluation failed and was scored as a fall).
        status: how it ended.
        wall_time: wall time of the evaluation. [s]
        seed: the seed it ran with.
        message: why it failed, if it did.
        info: small JSON-able facts (the episode summary, ...).
        trace: arrays to save with the run (t, com_vel, com_height, q, footsteps, ...), or None.
    """

    cost: float
    tracking: float
    penalty: float
    fell: bool
    status: EvalStatus
    wall_time: float  # [s]
    seed: int
    message: str = ""
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    trace: dict[str, np.ndarray] | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.cost):
            raise TuneError(f"evaluation cost must be finite, got {self.cost}")

    @classmethod
    def failure(
        cls, status: EvalStatus, *, fall_cost: float, seed: int, wall_time: float, message: str
    ) -> Evaluation:
        """An evaluation that did not run to the end, scored as a fall."""
        return cls(
            cost=fall_cost,
            tracking=0.0,
            penalty=fall_cost,
            fell=True,
            status=status,
            wall_time=wall_time,
            seed=seed,
            message=message,
        )


@runtime_checkable
class Objective(Protocol):
    """A picklable callable scoring one weight point; never raises for a bad point."""

    fall_cost: float

    def __call__(self, weights: dict[str, float], seed: int) -> Evaluation: ...


def evaluation_seed(run_seed: int, call: int) -> int:
    """The seed of evaluation ``call`` of a run with seed ``run_seed`` (uint32, deterministic)."""
    return int(np.random.SeedSequence([int(run_seed), int(call)]).generate_state(1)[0])


@dataclasses.dataclass(frozen=True, kw_only=True)
class CostParts:
    """J and its two parts (see the module docstring)."""

    cost: float
    tracking: float  # [m²/s]
    penalty: float


def walk_cost(
    t: np.ndarray,
    com_vel_xy: np.ndarray,
    v_des: Callable[[np.ndarray], np.ndarray],
    *,
    duration: float,
    h_final: float,
    h_des: float,
    lambda_: float,
    threshold: float,
    fell: bool,
) -> CostParts:
    """J(δ) of one episode log (paper eq. 2).

    Args:
        t: sample times, increasing, shape (n,). [s]
        com_vel_xy: horizontal CoM velocity at those times, world frame, shape (n, 2). [m/s]
        v_des: reference horizontal CoM velocity, times (m,) -> (m, 2). [m/s]
        duration: the episode's nominal length; time after the last sample counts with
            v_real = 0 (an episode that fell early). [s]
        h_final: CoM height at the last sample. [m]
        h_des: the planned CoM height. [m]
        lambda_: weight of the fall penalty.
        threshold: height error tolerated before φ > 0. [m]
        fell: the episode reports a fall (then φ >= threshold).
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(com_vel_xy, dtype=float).reshape(-1, 2)
    if t.shape[0] != v.shape[0]:
        raise TuneError(f"t has {t.shape[0]} samples but com_vel {v.shape[0]}")
    tracking = 0.0
    if t.size:
        # Each sample holds until the next one (the last one for one mean step).
        step = np.diff(t, append=t[-1] + (np.median(np.diff(t)) if t.size > 1 else 0.0))
        err = v - v_des(t)
        if not np.all(np.isfinite(err)):
            raise TuneError("CoM velocity log contains NaN or inf")
        tracking = float(np.sum(np.sum(err**2, axis=1) * step))
        t_end = float(t[-1] + step[-1])
    else:
        t_end = 0.0
    tracking += _rest_tracking(v_des, t_end, duration)
    if not math.isfinite(h_final):
        phi = max(h_des - threshold, threshold)
    else:
        phi = max(abs(h_final - h_des) - threshold, 0.0)
        if fell:
            phi = max(phi, threshold)
    penalty = lambda_ * phi
    return CostParts(cost=tracking + penalty, tracking=tracking, penalty=penalty)


def _rest_tracking(
    v_des: Callable[[np.ndarray], np.ndarray], t_from: float, t_to: float, dt: float = 1e-2
) -> float:
    """∫ ‖v_des‖² dt over [t_from, t_to]: the tracking error of standing still (or lying)."""
    if t_to <= t_from:
        return 0.0
    n = max(1, math.ceil((t_to - t_from) / dt))
    ts = t_from + (np.arange(n) + 0.5) * (t_to - t_from) / n
    return float(np.sum(v_des(ts) ** 2) * (t_to - t_from) / n)


def velocity_reference(gait: Any) -> Callable[[np.ndarray], np.ndarray]:
    """v_des(t) of a `planner.Gait`, times (m,) -> (m, 2): (v(t), 0) (ramps included),
    0 while stepping in place. [m/s]"""

    def v_des(ts: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(ts)
        out = np.zeros((ts.size, 2))
        out[:, 0] = [gait.velocity_reference(float(s)) for s in ts]
        return out

    return v_des


def score_walk(
    plan: Any,
    episode: Any,
    v_des: Callable[[np.ndarray], np.ndarray],
    *,
    duration: float,
    lambda_: float = DEFAULT_LAMBDA,
    threshold: float = DEFAULT_FALL_THRESHOLD,
    log: Mapping[str, np.ndarray] | None = None,
) -> CostParts:
    """J(δ) of a walked episode (`walk_cost` on its log): the one scoring of a walk, used
    by the objective and by ``robustwalk walk``.

    Args:
        plan: the `planner.Plan` walked (its CoM height is h_des).
        episode: the `sim.Episode`.
        v_des: the reference velocity (`velocity_reference` of the gait).
        duration: the episode's nominal length. [s]
        lambda_, threshold: λ and the height tolerance of J (the scenario's defaults).
        log: `episode_arrays` of the episode, if the caller has them already.
    """
    log = episode_arrays(episode) if log is None else log
    return walk_cost(
        log["t"],
        log["com_vel"][:, :2],
        v_des,
        duration=duration,
        h_final=float(log["com"][-1, 2]) if len(log["com"]) else math.nan,
        h_des=float(plan.com_height),
        lambda_=lambda_,
        threshold=threshold,
        fell=bool(episode.fell),
    )


def _gait_velocity(scenario: Scenario) -> Callable[[np.ndarray], np.ndarray]:
    """v_des(t) of the scenario's gait."""
    return velocity_reference(scenario.make_gait())


def _fall_cost_from(
    v_des: Callable[[np.ndarray], np.ndarray], scenario: Scenario, h_des: float
) -> float:
    return _rest_tracking(v_des, 0.0, scenario.duration) + scenario.lambda_ * max(
        h_des - scenario.fall_threshold, scenario.fall_threshold
    )


class QuadraticObjective:
    """A cheap known function in weight space: Σ ((w − w*) / (high − low))², minimum 0 at w*.

    It stands for the walk in tests and benchmarks, through the very same `optimize`,
    persistence and executors. Crash hooks: evaluations whose seed is in ``crash_seeds``
    kill their process with ``os._exit`` (only on the first attempt if ``marker_dir`` is
    set: a marker file there records that it crashed once).

    Args:
        scenario: gives the weight space and, in ``scenario.objective``, the minimum,
            the crash calls and a per-evaluation sleep.
        seed: the run seed (maps crash calls to evaluation seeds).
        marker_dir: where crash-once markers go (the run directory).
    """

    def __init__(
        self, scenario: Scenario, *, seed: int | None = None, marker_dir: Path | None = None
    ) -> None:
        space = scenario.weights
        spec = scenario.objective
        self.names = space.tuned
        self.bounds = dict(space.bounds)
        self.minimum = {
            n: spec.minimum.get(n, lo + 0.3 * (hi - lo)) for n, (lo, hi) in self.bounds.items()
        }
        run_seed = scenario.seed if seed is None else seed
        self.crash_seeds = frozenset(evaluation_seed(run_seed, c) for c in spec.crash_calls)
        self.marker_dir = None if (marker_dir is None or not spec.crash_once) else str(marker_dir)
        self.sleep = spec.sleep
        #: Each term is at most 1: a "fall" costs more than any point.
        self.fall_cost = float(len(self.names)) + 1.0

    def value(self, weights: Mapping[str, float]) -> float:
        return float(
            sum(
                ((weights[n] - self.minimum[n]) / (hi - lo)) ** 2
                for n, (lo, hi) in self.bounds.items()
            )
        )

    def __call__(self, weights: dict[str, float], seed: int) -> Evaluation:
        t0 = time.perf_counter()
        if seed in self.crash_seeds:
            self._maybe_crash(seed)
        if self.sleep:
            time.sleep(self.sleep)
        cost = self.value(weights)
        return Evaluation(
            cost=cost,
            tracking=cost,
            penalty=0.0,
            fell=False,
            status=EvalStatus.OK,
            wall_time=time.perf_counter() - t0,
            seed=seed,
        )

    def _maybe_crash(self, seed: int) -> None:
        if self.marker_dir is not None:
            marker = Path(self.marker_dir) / f".crashed-{seed}"
            if marker.exists():
                return
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()
        _log.warning("objective crash hook: killing worker process %d", os.getpid())
        os._exit(13)


@lru_cache(maxsize=4)
def _robot(name: str) -> Any:
    """The robot, loaded once per worker process."""
    import robots

    return robots.load(name)


def scenario_robot(scenario: Scenario) -> Any:
    """The scenario's `robots.Robot`, loaded once per process.

    Raises:
        TuneError: the robot does not load (an unknown name, a bad file), naming the field.
    """
    import robots

    try:
        return _robot(scenario.robot)
    except robots.RobotError as e:
        raise TuneError(f"scenario {scenario.name!r}: robot: {e}") from None


class WalkObjective:
    """J(δ) of the scenario's closed loop: plan → controller → simulated episode.

    Args:
        scenario: the scenario (robot, gait, disturbances, λ, threshold, timeout, ...).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._v_des = _gait_velocity(scenario)
        # h_des is the plan's CoM height; before any plan, the robot's standing CoM height.
        self._h_guess = float(scenario_robot(scenario).com_height)
        self.fall_cost = _fall_cost_from(self._v_des, scenario, self._h_guess)

    def __getstate__(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "fall_cost": self.fall_cost, "h": self._h_guess}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.scenario = state["scenario"]
        self.fall_cost = state["fall_cost"]
        self._h_guess = state["h"]
        self._v_des = _gait_velocity(self.scenario)

    def __call__(self, weights: dict[str, float], seed: int) -> Evaluation:
        import planner

        from ._walk import EvaluationTimeout, run_walk

        s = self.scenario
        t0 = time.perf_counter()
        pushes, friction, disturbance = s.pushes, s.friction, None
        if s.random is not None:
            # The episode's draw depends on its seed only (common random numbers).
            disturbance = s.random.draw(seed)
            pushes = (*s.pushes, *disturbance.pushes)
            if disturbance.friction is not None:
                friction = disturbance.friction
        extra = {} if disturbance is None else {"disturbance": disturbance.to_dict()}

        def failed(status: EvalStatus, message: str) -> Evaluation:
            _log.info("evaluation %s failed (%s): %s", weights, status.value, message)
            return dataclasses.replace(
                Evaluation.failure(
                    status,
                    fall_cost=self.fall_cost,
                    seed=seed,
                    wall_time=time.perf_counter() - t0,
                    message=message,
                ),
                info=dict(extra),
            )

        try:
            settings = self.controller_settings(weights)
            result = run_walk(
                _robot(s.robot),
                s.make_gait(),
                s.weights.to_planner(weights),
                duration=s.duration,
                pushes=pushes,
                friction=friction,
                backend=s.backend,
                mu_max=s.mu_max,
                seed=seed,
                controller=s.controller,
                controller_settings=settings,
                timeout=s.timeout,
                replan=planner.RecedingSettings() if s.replan else None,
                disturbance=disturbance,
            )
        except planner.PlannerError as e:
            return failed(EvalStatus.PLAN_INFEASIBLE, str(e))
        except EvaluationTimeout as e:
            return failed(EvalStatus.TIMEOUT, str(e))
        except (FloatingPointError, ArithmeticError, RuntimeError, ValueError) as e:
            # Simulator or controller blow-ups: scored as a fall, never an exception.
            return failed(EvalStatus.SIM_ERROR, f"{type(e).__name__}: {e}")
        try:
            evaluation = self._score(result, weights, seed, time.perf_counter() - t0)
            if extra:
                evaluation = dataclasses.replace(evaluation, info={**evaluation.info, **extra})
        except TuneError as e:
            return failed(EvalStatus.SIM_ERROR, str(e))
        body = getattr(result.controller, "weights", None)
        if any(n.startswith("wbc.") for n in s.weights.controller_names) and body is not None:
            # The whole-body weights the MPC ran with, every field (defaults included).
            info = {**evaluation.info, "wbc_weights": dataclasses.asdict(body)}
            evaluation = dataclasses.replace(evaluation, info=info)
        return evaluation

    def controller_settings(self, weights: Mapping[str, float]) -> Any:
        """The scenario's `wbc.MPCSettings` with the point's ``wbc.*`` / ``mpc.*`` values
        put in (`tune._controller_space.apply`); the scenario's own if it tunes none
        (None for the PD controller)."""
        s = self.scenario
        if not s.weights.controller_names:
            return s.controller_settings
        from ._controller_space import apply

        return apply(s.controller_settings, s.weights.controller_values(weights))

    def _score(self, result: Any, weights: dict[str, float], seed: int, wall: float) -> Evaluation:
        s = self.scenario
        plan, episode = result.plan, result.episode
        log = episode_arrays(episode)
        parts = score_walk(
            plan, episode, self._v_des, duration=s.duration, lambda_=s.lambda_,
            threshold=s.fall_threshold, log=log,
        )
        trace = _trace(log, self._v_des, plan)
        try:
            info = dict(episode.summary())
        except Exception as e:  # a summary is nice to have, never worth a failed evaluation
            info = {"summary_error": str(e)}
        info["plan"] = _plan_facts(plan, s.make_gait())
        return Evaluation(
            cost=parts.cost,
            tracking=parts.tracking,
            penalty=parts.penalty,
            fell=bool(episode.fell),
            status=EvalStatus.OK,
            wall_time=wall,
            seed=seed,
            info=info,
            trace=trace,
        )


def _trace(log: Mapping[str, np.ndarray], v_des: Callable, plan: Any) -> dict[str, np.ndarray]:
    """A small subsampled copy of the episode for reports and the replay."""
    t = log["t"]
    if t.size > 1:
        dt = float(np.median(np.diff(t)))
        stride = max(1, round(1.0 / (TRACE_RATE * dt)))
    else:
        stride = 1
    idx = np.arange(0, t.size, stride)
    trace = {
        "t": t[idx],
        "com_vel": log["com_vel"][idx],
        "com": log["com"][idx],
        "q": log["q"][idx],
        "v_des": v_des(t[idx]) if t.size else np.zeros((0, 2)),
    }
    if "rcof" in log and t.size:
        # The largest measured RCoF of each kept sample's window: slips are short peaks.
        rcof = np.asarray(log["rcof"], dtype=float)
        ends = np.append(idx[1:], t.size)
        trace["rcof"] = np.array(
            [_nanmax(rcof[a:b]) for a, b in zip(idx, ends, strict=True)], dtype=float
        )
    try:
        steps = plan.footsteps
        trace["footsteps"] = np.asarray(
            [np.asarray(getattr(f, "position", f), dtype=float).ravel()[:3] for f in steps]
        )
        trace["footstep_side"] = np.asarray([getattr(f.side, "value", "") == "left" for f in steps])
        trace["sole_size"] = np.asarray(plan.sole_size, dtype=float)
        # Planned CoM and ZMP at the trace times, for the footstep figure.
        samples = [plan.sample(float(x)) for x in trace["t"]]
        trace["plan_com"] = np.asarray([np.asarray(sm.com_position)[:3] for sm in samples])
        trace["plan_zmp"] = np.asarray([np.asarray(sm.zmp)[:2] for sm in samples])
        trace["plan_rcof"] = np.asarray([float(sm.rcof) for sm in samples])
        # The whole plan at its knots, also past a fall (the footstep and RCoF figures).
        trace["plan_times"] = np.asarray(plan.times, dtype=float)
        trace["plan_zmp_knots"] = np.asarray(plan.zmp, dtype=float)[:, :2]
        trace["plan_com_knots"] = np.asarray(plan.com, dtype=float)[:, :2]
        trace["plan_rcof_knots"] = np.asarray(plan.rcof, dtype=float)
    except Exception as e:  # plan attribute names are the planner's; a report can do without
        _log.debug("no footsteps in trace: %s", e)
    return trace


def _plan_facts(plan: Any, gait: Any) -> dict[str, float | None]:
    """What the plan asks of the closed loop, in a few numbers: its peak RCoF and its mean
    forward CoM velocity while walking (t_start_walk to t_stop_walk)."""
    try:
        times = np.asarray(plan.times, dtype=float)
        walking = (times >= gait.t_start_walk) & (times <= gait.t_stop_walk)
        vx = np.asarray(plan.com_velocity, dtype=float)[:, 0]
        return {
            "max_rcof": float(np.max(plan.rcof)),
            "walk_velocity": float(np.mean(vx[walking])) if walking.any() else None,
        }
    except Exception as e:  # plan attribute names are the planner's; a report can do without
        _log.debug("no plan facts: %s", e)
        return {}


def _nanmax(x: np.ndarray) -> float:
    finite = x[np.isfinite(x)]
    return float(finite.max()) if finite.size else math.nan


def make_objective(
    scenario: Scenario, *, seed: int | None = None, run_dir: Path | None = None
) -> Objective:
    """The objective the scenario asks for (``scenario.objective.kind``)."""
    if scenario.objective.kind is ObjectiveKind.QUADRATIC:
        return QuadraticObjective(scenario, seed=seed, marker_dir=run_dir)
    return WalkObjective(scenario)


def evaluate_safely(objective: Objective, weights: dict[str, float], seed: int) -> Evaluation:
    """Run one evaluation in a worker; any exception becomes a scored ERROR evaluation."""
    t0 = time.perf_counter()
    try:
        result = objective(weights, seed)
        if not isinstance(result, Evaluation):
            raise TuneError(f"objective returned {type(result).__name__}, not an Evaluation")
        return result
    except Exception as e:
        _log.exception("evaluation at %s raised", weights)
        return Evaluation.failure(
            EvalStatus.ERROR,
            fall_cost=float(objective.fall_cost),
            seed=seed,
            wall_time=time.perf_counter() - t0,
            message=f"{type(e).__name__}: {e}",
        )
