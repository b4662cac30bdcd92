"""``robustwalk plan``: solve the first-stage QP of eq. (1) and draw the paper's figures."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._args import (
    DEFAULT_VELOCITY,
    ROBOT_HELP,
    add_cadence_arguments,
    add_weight_arguments,
    gait_from_args,
    parse_robot,
    robot_type,
    weights_from_args,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan a walk (CoM, ZMP, footsteps) and write plan.json and figures",
        description="Solve the LIPM QP of eq. (1) for the paper's walk (step in place, walk "
        "at --velocity, step in place) and write DIR/plan.json, footsteps.png, "
        "com_velocity.png and rcof.png.",
    )
    p.add_argument("--robot", type=robot_type, default="g1", help=ROBOT_HELP + " (default: g1)")
    p.add_argument("--velocity", type=float, default=DEFAULT_VELOCITY,
                   help=f"v_des [m/s] (default {DEFAULT_VELOCITY:g}, as walk)")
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
