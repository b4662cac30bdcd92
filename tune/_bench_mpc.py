"""Real-time factor of the whole-body MPC walking in the simulator, split by where time goes.

The RTF is wall seconds per simulated second on one core (run with
``OMP_NUM_THREADS=1``). ``solver_s`` is the wall time inside the iLQG solves
(``MPCStats.solve_time``, linearization included), ``linearization_s`` its part in
``calc_diff``, ``policy_s`` the Riccati feedback evaluations between solves, ``sim_s``
the wall time inside ``Backend.step`` (the simulator alone, pushes included), and
``other_s`` the rest of the loop (state and contact read-out, CoM, logging, torque
assembly). ``reference_rtf`` is the same episode loop on the same simulator under the
joint PD controller of `sim` (standing), measured in the same process: on a noisy
machine ``rtf_over_reference`` travels better than the RTF itself.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from ._errors import TuneError
from ._scenario import Simulator


class MPCEpisode(NamedTuple):
    """What `run_mpc_episode` returns."""

    plan: Any  # planner.Plan
    controller: Any  # wbc.MPC
    episode: Any  # sim.Episode
    sim_s: float  # [s] wall time inside Backend.step
    replanning: Any = None  # tune._replan.Replanning when the walk re-planned online


class _TimedStep:
    """Wraps a backend's ``step`` to add up the wall time spent in it."""

    def __init__(self, step: Callable) -> None:
        self._step = step
        self.total = 0.0  # [s]

    def __call__(self, tau):
        t0 = time.perf_counter()
        try:
            return self._step(tau)
        finally:
            self.total += time.perf_counter() - t0


def run_mpc_episode(
    robot: Any,
    gait: Any,
    weights: Any,
    *,
    duration: float,
    pushes: Sequence[Any] = (),
    friction: float = 1.0,
    backend: Simulator | str = Simulator.PYBULLET,
    mu_max: float = 0.4,
    seed: int = 0,
    settings: Any = None,
    progress: Callable[[float, float], None] | None = None,
    replan: Any = None,
    plan: Any = None,
) -> MPCEpisode:
    """plan → `wbc.MPC` → `sim.run_episode`, keeping the controller and the simulator time.

    Like `tune.run_walk` with the MPC, but it also returns the controller (for its
    `MPCStats`), times ``Backend.step`` and forwards a progress callback.

    Args:
        robot: a `robots.Robot`.
        gait, weights: the `planner.Gait` and `planner.Weights`.
        duration: simulated time. [s]
        pushes: `sim.Push` items.
        friction: ground friction coefficient of the simulator.
        backend: the simulator.
        mu_max: the planner's friction limit.
        seed: the episode seed.
        settings: `wbc.MPCSettings`, or None for the defaults.
        progress: ``progress(t, duration)``, called about a hundred times.
        replan: a `planner.RecedingSettings` to re-plan the LIPM QP online from the
            measured CoM (`tune._replan.Replanning`); None (default) plans once.
        plan: the `planner.Plan` of ``robot``, ``gait``, ``weights`` and ``mu_max`` if
            already solved (``compare`` gives every simulator the same one); None: plan.

    Raises:
        planner.PlannerError: infeasible plan.
        TuneError: the MPC is not available.
    """
    import planner
    import sim
    import wbc

    if not hasattr(wbc, "MPC"):
        raise TuneError("the walking controller wbc.MPC is not available in this build")
    simulator = Simulator(backend) if isinstance(backend, str) else backend
    if plan is None:
        plan = planner.plan(robot, gait, weights, mu_max=mu_max)
    from ._walk import robot_mpc_settings

    mpc = wbc.MPC(robot, plan, robot_mpc_settings(robot, settings or wbc.MPCSettings()))
    controller = mpc
    if replan is not None:
        from ._replan import make_replanning

        controller = make_replanning(robot, gait, weights, plan, mpc, replan, mu_max=mu_max)
    with sim.make_backend(simulator.value, robot) as b:
        timed = _TimedStep(b.step)
        b.step = timed  # our own backend instance: the runner calls b.step(tau)
        episode = sim.run_episode(
            b, controller, duration=float(duration), pushes=tuple(pushes), friction=friction,
            seed=seed, progress=progress,
        )
    return MPCEpisode(plan, mpc, episode, timed.total,
                      controller if replan is not None else None)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ._cmd_plan import add_weight_arguments
    from ._cmd_walk import ROBOT_HELP

    parser.add_argument("--robot", default="g1", help=ROBOT_HELP + " (default: g1)")
    parser.add_argument("--sim", default="pybullet",
                        help="simulator: pybullet or mujoco (default: pybullet)")
    parser.add_argument("--velocity", type=float, default=0.5,
                        help="v_des of the walk [m/s] (default: 0.5; 0 = step in place)")
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds (default: 10)")
    parser.add_argument("--mu-max", type=float, default=0.4, help="planner friction limit")
    parser.add_argument("--repeat", type=int, default=1,
                        help="walks timed; the medians are reported (default: 1)")
    # The paper's robust weights: the plan this MPC walks for the whole 10 s on G1
    # (beta = gamma = 0 falls at ~2.6 s, which would time 2.6 s, not the walk).
    add_weight_arguments(parser, beta=70.0, gamma=30.0)
    parser.add_argument("--velocity-ramp", type=float, default=0.0, metavar="S",
                        help="ramp the reference velocity over S seconds (default 0)")
    from ._cmd_plan import add_cadence_arguments
    from ._cmd_walk import add_mpc_arguments

    add_cadence_arguments(parser)
    add_mpc_arguments(parser)


def _check(args: argparse.Namespace) -> tuple[Any, Simulator]:
    from ._cmd_walk import parse_robot, parse_simulator

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise TuneError(f"--duration must be > 0 s, got {args.duration:g}")
    if args.repeat < 1:
        raise TuneError(f"--repeat must be >= 1, got {args.repeat}")
    simulator = parse_simulator(args.sim)
    return parse_robot(args.robot), simulator


def run(args: argparse.Namespace) -> dict:
    """The walk of the paper (step in place, walk at --velocity, step in place) under the
    default `wbc.MPCSettings` (or ``--iterations``), without pushes, on ground of friction 1."""
    from ._cmd_plan import weights_from_args

    robot, simulator = _check(args)

    from ._cmd_plan import gait_from_args
    from ._cmd_walk import mpc_settings_from_args

    args.t_start = args.t_stop = None
    gait = gait_from_args(args)
    settings = mpc_settings_from_args(args, robot)
    runs = [
        _timed_walk(robot, gait, weights_from_args(args), args, simulator, settings)
        for _ in range(args.repeat)
    ]
    r, out = runs[0]
    for key in _MEDIAN_KEYS:
        out[key] = statistics.median(o[key] for _, o in runs)
    out["repeat"] = args.repeat
    falls = [o["fall_time"] for _, o in runs if o["fell"]]
    out["fell"], out["fall_time"] = bool(falls), (falls[0] if falls else None)
    out["reference_rtf"] = _reference_rtf(robot, simulator, min(args.duration, 5.0))
    out["rtf_over_reference"] = out["rtf"] / out["reference_rtf"]
    # Keep the MPC settings that shape the cost of a solve next to the figures.
    s = r.controller.settings
    out["mpc"] = {k: getattr(s, k) for k in ("horizon", "knot_dt", "replan_period", "iterations",
                                             "multiple_shooting", "contact_constraints")}
    out["mpc"]["joint_limits"] = r.controller.weights.joint_limits
    return out


#: Figures of `run` reported as the median over ``--repeat`` walks.
_MEDIAN_KEYS = (
    "wall_s", "rtf", "solver_s", "linearization_s", "policy_s", "sim_s", "other_s",
    "solver_rtf", "linearization_rtf", "sim_rtf", "ms_per_solve",
)


def _timed_walk(robot, gait, weights, args, simulator, settings) -> tuple[MPCEpisode, dict]:
    r = run_mpc_episode(robot, gait, weights, duration=args.duration,
                        backend=simulator, mu_max=args.mu_max, settings=settings)
    ep, stats = r.episode, r.controller.stats
    simulated = ep.duration
    wall = ep.wall_s
    per = (lambda x: x / simulated) if simulated > 0 else (lambda x: math.nan)
    return r, {
        "robot": robot.name,
        "sim": simulator.value,
        "velocity": args.velocity,
        "duration_requested": args.duration,
        "fell": bool(ep.fell),
        "fall_time": None if not ep.fell else float(ep.fall_time),
        "simulated_s": simulated,
        "wall_s": wall,
        "rtf": per(wall),
        "solver_s": stats.solve_time,
        "linearization_s": stats.linearization_time,
        "policy_s": stats.policy_time,
        "sim_s": r.sim_s,
        "other_s": wall - stats.solve_time - stats.policy_time - r.sim_s,
        "solver_rtf": per(stats.solve_time),
        "linearization_rtf": per(stats.linearization_time),
        "sim_rtf": per(r.sim_s),
        "solves": stats.solves,
        "iterations": stats.iterations,
        "failures": stats.failures,
        "longest_failure_run": stats.longest_failure_run,
        "stranded": stats.stranded,
        "late_touchdowns": stats.late_touchdowns,
        "ms_per_solve": 1e3 * stats.solve_time / stats.solves if stats.solves else math.nan,
        "knots": r.controller.settings.knots,
    }


def _reference_rtf(robot, simulator: Simulator, duration: float) -> float:
    """RTF of the episode loop standing under `sim.PDController` (same process)."""
    import sim

    with sim.make_backend(simulator.value, robot) as b:
        ep = sim.run_episode(b, sim.PDController(robot), duration=duration)
    return ep.wall_s / ep.duration
