"""Real-time factor of the whole-body MPC walking in the simulator, split by where time goes.

``realtime_factor`` is simulated seconds per wall second on one core (run with
``OMP_NUM_THREADS=1``; > 1 is faster than real time), ``wall_per_sim_s`` its inverse.
``solver_s`` is the wall time inside the iLQG solves (``MPCStats.solve_time``,
linearization included), ``linearization_s`` its part in ``calc_diff``, ``policy_s`` the
Riccati feedback evaluations between solves, ``sim_s`` the wall time inside
``Backend.step`` (the simulator alone, pushes included; `sim.Episode.sim_wall_s`), and
``other_s`` the rest of the loop (state and contact read-out, CoM, logging, torque
assembly); the ``*_per_sim_s`` figures are the same per simulated second.
``reference_wall_per_sim_s`` is the same episode loop on the same simulator under the joint
PD controller of `sim` (standing), measured in the same process: on a noisy machine
``wall_over_reference`` travels better than the figures themselves. The keys ``rtf``,
``solver_rtf``, ``linearization_rtf``, ``sim_rtf``, ``reference_rtf`` and
``rtf_over_reference`` (wall seconds per simulated second, despite the name) are
deprecated aliases of the ``wall_per_sim_s`` figures, kept for older scripts.
"""

from __future__ import annotations

import argparse
import math
import statistics
from typing import Any

from .._errors import TuneError
from .._scenario import Simulator
from ._args import (
    DEFAULT_VELOCITY,
    ROBOT_HELP,
    add_cadence_arguments,
    add_mpc_arguments,
    add_weight_arguments,
    gait_from_args,
    mpc_settings_from_args,
    parse_robot,
    parse_simulator,
    weights_from_args,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="g1", help=ROBOT_HELP + " (default: g1)")
    parser.add_argument("--sim", default="pybullet",
                        help="simulator: pybullet or mujoco (default: pybullet)")
    parser.add_argument("--velocity", type=float, default=DEFAULT_VELOCITY,
                        help=f"v_des of the walk [m/s] (default: {DEFAULT_VELOCITY:g}; "
                        "0 = step in place)")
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
    add_cadence_arguments(parser)
    add_mpc_arguments(parser)


def _check(args: argparse.Namespace) -> tuple[Any, Simulator]:
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise TuneError(f"--duration must be > 0 s, got {args.duration:g}")
    if args.repeat < 1:
        raise TuneError(f"--repeat must be >= 1, got {args.repeat}")
    simulator = parse_simulator(args.sim)
    return parse_robot(args.robot), simulator


def run(args: argparse.Namespace) -> dict:
    """The walk of the paper (step in place, walk at --velocity, step in place) under the
    default `wbc.MPCSettings` (or ``--iterations``), without pushes, on ground of friction 1."""
    robot, simulator = _check(args)
    args.t_start = args.t_stop = None
    gait = gait_from_args(args)
    settings = mpc_settings_from_args(args)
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
    reference = _reference_wall_per_sim_s(robot, simulator, min(args.duration, 5.0))
    out["reference_wall_per_sim_s"] = reference
    out["reference_realtime_factor"] = 1.0 / reference
    out["wall_over_reference"] = out["wall_per_sim_s"] / reference
    # Deprecated names (wall seconds per simulated second), kept for older scripts.
    for old, new in _DEPRECATED.items():
        out[old] = out[new]
    # Keep the MPC settings that shape the cost of a solve next to the figures.
    s = r.controller.settings
    out["mpc"] = {k: getattr(s, k) for k in ("horizon", "knot_dt", "replan_period", "iterations",
                                             "multiple_shooting", "contact_constraints")}
    out["mpc"]["joint_limits"] = r.controller.weights.joint_limits
    return out


#: Figures of `run` reported as the median over ``--repeat`` walks.
_MEDIAN_KEYS = (
    "wall_s", "realtime_factor", "wall_per_sim_s", "solver_s", "linearization_s", "policy_s",
    "sim_s", "other_s", "solver_per_sim_s", "linearization_per_sim_s", "sim_per_sim_s",
    "ms_per_solve",
)
#: Deprecated key → the key it repeats.
_DEPRECATED = {
    "rtf": "wall_per_sim_s",
    "solver_rtf": "solver_per_sim_s",
    "linearization_rtf": "linearization_per_sim_s",
    "sim_rtf": "sim_per_sim_s",
    "reference_rtf": "reference_wall_per_sim_s",
    "rtf_over_reference": "wall_over_reference",
}


def _timed_walk(robot, gait, weights, args, simulator, settings) -> tuple[Any, dict]:
    from .._walk import run_walk

    r = run_walk(robot, gait, weights, duration=args.duration, backend=simulator,
                 mu_max=args.mu_max, controller_settings=settings)
    ep, stats = r.episode, r.stats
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
        "realtime_factor": simulated / wall if wall > 0 else math.nan,
        "wall_per_sim_s": per(wall),
        "solver_s": stats.solve_time,
        "linearization_s": stats.linearization_time,
        "policy_s": stats.policy_time,
        "sim_s": ep.sim_wall_s,
        "other_s": wall - stats.solve_time - stats.policy_time - ep.sim_wall_s,
        "solver_per_sim_s": per(stats.solve_time),
        "linearization_per_sim_s": per(stats.linearization_time),
        "sim_per_sim_s": per(ep.sim_wall_s),
        "solves": stats.solves,
        "iterations": stats.iterations,
        "failures": stats.failures,
        "longest_failure_run": stats.longest_failure_run,
        "stranded": stats.stranded,
        "late_touchdowns": stats.late_touchdowns,
        "ms_per_solve": 1e3 * stats.solve_time / stats.solves if stats.solves else math.nan,
        "knots": r.controller.settings.knots,
    }


def _reference_wall_per_sim_s(robot, simulator: Simulator, duration: float) -> float:
    """Wall seconds per simulated second of the episode loop standing under
    `sim.PDController` (same process)."""
    import sim

    with sim.make_backend(simulator.value, robot) as b:
        ep = sim.run_episode(b, sim.PDController(robot), duration=duration)
    return ep.wall_s / ep.duration
