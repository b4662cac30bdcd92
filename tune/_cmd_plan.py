"""``robustwalk plan``: solve the first-stage QP of eq. (1) and draw the paper's figures."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def add_weight_arguments(
    p: argparse.ArgumentParser, *, alpha: float = 1.0, beta: float = 0.0, gamma: float = 0.0
) -> None:
    """``--alpha/--beta/--gamma`` (both axes) and their ``-x``/``-y`` overrides."""
    for name, default in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
        p.add_argument(
            f"--{name}",
            type=float,
            default=default,
            help=f"{name} on both axes (default {default:g})",
        )
        for axis in ("x", "y"):
            p.add_argument(
                f"--{name}-{axis}",
                type=float,
                default=None,
                help=f"{name} along {axis} (overrides --{name})",
            )


def weights_from_args(args: argparse.Namespace):
    """The `planner.Weights` of the arguments added by `add_weight_arguments`."""
    import planner

    def pair(name: str) -> tuple[float, float]:
        whole = getattr(args, name)
        return tuple(
            whole if getattr(args, f"{name}_{a}") is None else getattr(args, f"{name}_{a}")
            for a in ("x", "y")
        )

    return planner.Weights(alpha=pair("alpha"), beta=pair("beta"), gamma=pair("gamma"))


def add_cadence_arguments(p: argparse.ArgumentParser) -> None:
    """``--step-duration`` and ``--double-support`` (the gait's cadence)."""
    p.add_argument("--step-duration", type=float, default=None, metavar="S",
                   help="single-support time of a step [s] (default: planner.Gait's, 0.4)")
    p.add_argument("--double-support", type=float, default=None, metavar="S",
                   help="double-support time between steps [s] (default: planner.Gait's, 0.1)")
    p.add_argument("--lift-height", type=float, default=None, metavar="M",
                   help="swing-foot apex above the ground [m] (default: planner.Gait's, 0.05)")


def _knot(step_duration: float, double_support: float) -> float:
    """The planner sample time: the largest of 0.1 / 0.05 / 0.025 / 0.01 s that divides
    both durations.

    Raises:
        TuneError: no such sample time (a duration not a multiple of 0.01 s, or <= 0).
    """
    from ._errors import TuneError

    for name, d in (("--step-duration", step_duration), ("--double-support", double_support)):
        if not d > 0:
            raise TuneError(f"bad {name} {d:g}: must be > 0 s")
    for dt in (0.1, 0.05, 0.025, 0.01):
        if all(abs(d / dt - round(d / dt)) < 1e-6 for d in (step_duration, double_support)):
            return dt
    raise TuneError(
        f"bad --step-duration {step_duration:g} / --double-support {double_support:g}: "
        "both must be whole multiples of 0.01 s (the planner's sample time divides them)"
    )


def gait_from_args(args: argparse.Namespace):
    """The paper's `planner.Gait` from ``velocity``, ``duration``, ``t_start``, ``t_stop``:
    walking starts at min(2, duration / 5) s and stops as long before the end by default.
    ``step_duration`` / ``double_support`` (if given) set the cadence; the planner's
    sample time becomes the largest of 0.1 / 0.05 / 0.025 / 0.01 s that divides them."""
    import planner

    from ._errors import TuneError

    duration = args.duration
    t_start = args.t_start if args.t_start is not None else min(2.0, duration / 5)
    if args.t_start is not None and not 0 <= t_start < duration:
        raise TuneError(f"bad --t-start {t_start:g}: the walk must start in [0, --duration "
                        f"{duration:g}) s")
    t_stop = args.t_stop if args.t_stop is not None else duration - t_start
    if args.t_stop is not None and not t_start <= t_stop <= duration:
        raise TuneError(f"bad --t-stop {t_stop:g}: the walk must stop between its start "
                        f"{t_start:g} s and --duration {duration:g} s")
    cadence = {
        name: getattr(args, name)
        for name in ("step_duration", "double_support")
        if getattr(args, name, None) is not None
    }
    if cadence:
        defaults = planner.Gait()
        cadence["dt"] = _knot(
            cadence.get("step_duration", defaults.step_duration),
            cadence.get("double_support", defaults.double_support),
        )
    lift = getattr(args, "lift_height", None)
    if lift is not None:
        if not (math.isfinite(lift) and lift > 0):
            raise TuneError(f"bad --lift-height {lift:g}: must be > 0 m")
        cadence["lift_height"] = lift
    return planner.Gait(
        velocity=args.velocity, duration=duration, t_start_walk=t_start, t_stop_walk=t_stop,
        velocity_ramp=getattr(args, "velocity_ramp", 0.0), **cadence,
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan a walk (CoM, ZMP, footsteps) and write plan.json and figures",
        description="Solve the LIPM QP of eq. (1) for the paper's walk (step in place, walk "
        "at --velocity, step in place) and write DIR/plan.json, footsteps.png, "
        "com_velocity.png and rcof.png.",
    )
    from ._cmd_walk import ROBOT_HELP, robot_type

    p.add_argument("--robot", type=robot_type, default="g1", help=ROBOT_HELP + " (default: g1)")
    p.add_argument("--velocity", type=float, default=1.0, help="v_des [m/s] (default 1.0)")
    add_weight_arguments(p)
    p.add_argument("--mu-max", type=float, default=0.4, help="planner friction limit (0.4)")
    p.add_argument("--duration", type=float, default=10.0, help="walk duration [s] (10)")
    add_cadence_arguments(p)
    p.add_argument(
        "--t-start",
        type=float,
        default=None,
        help="start walking at [s] (default min(2, duration / 5))",
    )
    p.add_argument(
        "--t-stop",
        type=float,
        default=None,
        help="stop walking at [s] (default duration − t-start)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/plan"), help="output directory")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    import planner

    # Validate and plan before anything is written.
    weights = weights_from_args(args)
    gait = gait_from_args(args)
    duration = gait.duration
    from ._cmd_walk import parse_robot

    robot = parse_robot(args.robot)
    plan = planner.plan(robot, gait, weights, mu_max=args.mu_max)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(plan.to_json(indent=1))
    from planner.plots import save_figures

    files = [out / "plan.json", *save_figures(plan, out)]
    walking = (plan.times >= gait.t_start_walk) & (plan.times < gait.t_stop_walk)
    zmp_dist = np.abs(plan.zmp - plan.zmp_reference)
    single = np.array([len(plan.sample(t).contacts) == 1 for t in plan.times])
    summary = {
        "robot": robot.name,
        "files": [str(f) for f in files],
        "steps": plan.schedule.steps,
        "peak_rcof": float(plan.rcof.max()),
        "mu_max": plan.mu_max,
        "max_zmp_from_sole_centre_m": [float(v) for v in zmp_dist[single].max(axis=0)],
        "mean_velocity_walking": float(plan.com_velocity[walking, 0].mean())
        if walking.any()
        else 0.0,
        "v_des": gait.velocity,
        "mean_step_length_m": float(np.abs(plan.step_lengths()).mean()),
        "solve_time_ms": plan.info["solve_time_ms"],
        "variables": plan.info["variables"],
        "constraints": plan.info["equalities"] + plan.info["inequalities"],
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    dx, dy = summary["max_zmp_from_sole_centre_m"]
    print(
        f"plan       {robot.name}: {summary['steps']} steps over {duration:g} s, "
        f"{summary['variables']} variables, {summary['constraints']} constraints, "
        f"solved in {summary['solve_time_ms']:.1f} ms"
    )
    print(
        f"velocity   mean {summary['mean_velocity_walking']:.3f} m/s while walking "
        f"(v_des {gait.velocity:g} m/s), mean step {summary['mean_step_length_m']:.3f} m"
    )
    print(f"RCoF       peak {summary['peak_rcof']:.3f} (mu_max {plan.mu_max:g})")
    print(
        f"ZMP        max distance from the stance sole centre: x {dx * 1e3:.1f} mm, "
        f"y {dy * 1e3:.1f} mm (single support)"
    )
    print("files      " + ", ".join(summary["files"]))
    return 0
