"""Real-time factor of the whole-body MPC walking in the simulator, split by where time goes.

``realtime_factor`` is simulated seconds per wall second on one core (run with
``OMP_NUM_THREADS=1``; > 1 is faster than real time), ``wall_per_sim_s`` its inverse.
``solver_s`` is the wall time inside the iLQG re-solves of the loop (``MPCStats.solve_time``
less the first solves at the controller's reset, ``first_solve_s``, which come before the
episode's clock starts; linearization included), ``ms_per_solve`` its mean per re-solve,
``linearization_s`` its part in ``calc_diff``, ``policy_s`` the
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
    robot_argument,
    weights_from_args,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None, metavar="SCENARIO",
                        help="walk this preset (or scenario TOML file) instead: its robot, "
                        "gait, MPC, start weights, fixed pushes and friction (no random "
                        "draws), e.g. s1-nominal (the paper's 1.0 m/s walk on the presets' "
                        "MPC); only --robot, --sim, --duration and --repeat go with it")
    parser.add_argument("--robot", default=None,
                        help=ROBOT_HELP + " (default: g1, or the scenario's)")
    parser.add_argument("--sim", default=None,
                        help="simulator: pybullet or mujoco (default: pybullet, or the "
                        "scenario's)")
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
    # What each option is when not given: ``--scenario`` refuses the others.
    parser.set_defaults(option_defaults=vars(parser.parse_args([])))


def _check_timing(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise TuneError(f"--duration must be > 0 s, got {args.duration:g}")
    if args.repeat < 1:
        raise TuneError(f"--repeat must be >= 1, got {args.repeat}")


#: The options ``--scenario`` leaves to the command line.
_WITH_SCENARIO = {"scenario", "robot", "sim", "duration", "repeat", "json", "func", "command",
                  "bench", "verbose", "option_defaults"}


def _scenario_walk(args: argparse.Namespace, defaults: dict[str, Any]) -> dict[str, Any]:
    """The walk of ``--scenario``: robot, gait, weights, MPC, pushes and friction."""
    from .._presets import load_scenario, with_robot

    given = sorted(k for k, v in vars(args).items()
                   if k not in _WITH_SCENARIO and v != defaults.get(k))
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise TuneError(f"{flag} does not go with --scenario (the scenario sets it); only "
                        "--robot, --sim, --duration and --repeat do")
    scenario = load_scenario(args.scenario)
    if args.robot is not None:
        scenario = with_robot(scenario, robot_argument(args.robot))
    return walk_of(scenario, parse_simulator(args.sim) if args.sim else None)


def walk_of(scenario: Any, simulator: Simulator | None = None) -> dict[str, Any]:
    """What `_timed_walk` walks for a scenario: its robot, gait, start weights, MPC, fixed
    pushes and friction, on ``simulator`` (None: the scenario's)."""
    return {
        "robot": parse_robot(scenario.robot),
        "gait": scenario.gait,
        "weights": scenario.weights.to_planner(scenario.weights.start_point()),
        "simulator": simulator or scenario.backend,
        "settings": scenario.controller_settings,
        "pushes": scenario.pushes,
        "friction": scenario.friction,
        "mu_max": scenario.mu_max,
    }


def run(args: argparse.Namespace) -> dict:
    """The walk of the paper (step in place, walk at --velocity, step in place) under the
    default `wbc.MPCSettings` (or ``--iterations``), without pushes, on ground of friction 1;
    or ``--scenario``'s walk."""
    _check_timing(args)
    if args.scenario is not None:
        walk = _scenario_walk(args, getattr(args, "option_defaults", {}))
        robot, simulator = walk["robot"], walk["simulator"]
    else:
        robot, simulator = parse_robot(args.robot or "g1"), parse_simulator(args.sim or "pybullet")
        args.t_start = args.t_stop = None
        walk = {"robot": robot, "gait": gait_from_args(args), "weights": weights_from_args(args),
                "simulator": simulator, "settings": mpc_settings_from_args(args),
                "pushes": (), "friction": 1.0, "mu_max": args.mu_max}
    runs = [_timed_walk(walk, args) for _ in range(args.repeat)]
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
                                             "multiple_shooting", "hold_tail",
                                             "contact_constraints")}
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


def _timed_walk(walk: dict[str, Any], args: argparse.Namespace) -> tuple[Any, dict]:
    from .._walk import run_walk

    robot, simulator = walk["robot"], walk["simulator"]
    r = run_walk(robot, walk["gait"], walk["weights"], duration=args.duration,
                 backend=simulator, mu_max=walk["mu_max"], pushes=walk["pushes"],
                 friction=walk["friction"], controller_settings=walk["settings"])
    ep, stats = r.episode, r.stats
    simulated = ep.duration
    wall = ep.wall_s
    # The first solve (at the controller's reset) comes before the episode's clock starts.
    solver = stats.solve_time - stats.reset_time
    linearization = stats.linearization_time - stats.reset_linearization_time
    resolves = stats.solves - stats.reset_solves
    per = (lambda x: x / simulated) if simulated > 0 else (lambda x: math.nan)
    return r, {
        "robot": robot.name,
        "sim": simulator.value,
        "scenario": args.scenario,
        "velocity": walk["gait"].velocity,
        "duration_requested": args.duration,
        "fell": bool(ep.fell),
        "fall_time": None if not ep.fell else float(ep.fall_time),
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_factor": simulated / wall if wall > 0 else math.nan,
        "wall_per_sim_s": per(wall),
        "solver_s": solver,
        "linearization_s": linearization,
        "first_solve_s": stats.reset_time,
        "policy_s": stats.policy_time,
        "sim_s": ep.sim_wall_s,
        "other_s": wall - solver - stats.policy_time - ep.sim_wall_s,
        "solver_per_sim_s": per(solver),
        "linearization_per_sim_s": per(linearization),
        "sim_per_sim_s": per(ep.sim_wall_s),
        "solves": stats.solves,
        "iterations": stats.iterations,
        "failures": stats.failures,
        "longest_failure_run": stats.longest_failure_run,
        "stranded": stats.stranded,
        "late_touchdowns": stats.late_touchdowns,
        "ms_per_solve": 1e3 * solver / resolves if resolves else math.nan,
        "knots": r.controller.settings.knots,
    }


def _reference_wall_per_sim_s(robot, simulator: Simulator, duration: float) -> float:
    """Wall seconds per simulated second of the episode loop standing under
    `sim.PDController` (same process)."""
    import sim

    with sim.make_backend(simulator.value, robot) as b:
        ep = sim.run_episode(b, sim.PDController(robot), duration=duration)
    return ep.wall_s / ep.duration
