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
    p.add_argument("--velocity-ramp", type=float, default=0.0, metavar="S",
                   help="ramp the reference velocity up over S seconds from the start of the "
                   "walk (and down after its stop); default 0, the paper's step (as walk)")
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
    p.add_argument(
        "--push-capacity",
        metavar="START[:STOP[:STEP]]",
        default=None,
        help="also bound the largest push the plan can recover from (planner.push_capacity, "
        "the LIPM's capture condition), for push starts START to STOP every STEP [s] "
        "(default STEP 0.1), with the plan's footholds and with the footholds adapted; "
        "writes push_capacity.png",
    )
    p.add_argument("--push-direction", metavar="DX,DY", default="0,1",
                   help="with --push-capacity: push direction in the ground plane "
                   "(default 0,1: to the left)")
    p.add_argument("--push-duration", type=float, default=0.2, metavar="S",
                   help="with --push-capacity: push duration [s] (default 0.2)")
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
    capacity = _push_capacity(args, plan, robot.mass)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(plan.to_json(indent=1))
    from planner.plots import save_figures

    files = [out / "plan.json", *save_figures(plan, out)]
    if capacity is not None:
        files.append(_capacity_figure(plan, capacity, out))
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
    if capacity is not None:
        fixed, adapted = capacity
        summary["push_capacity"] = {
            "direction": [float(v) for v in fixed[0].direction],
            "duration": fixed[0].duration,
            "mass": fixed[0].mass,
            "rows": [
                {
                    "start": f.start,
                    "stance": _stance(plan, f.start),
                    "force_fixed": f.force,
                    "impulse_fixed": f.impulse,
                    "force_adapted": a.force,
                    "impulse_adapted": a.impulse,
                }
                for f, a in zip(fixed, adapted, strict=True)
            ],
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
    if capacity is not None:
        cap = summary["push_capacity"]
        dx, dy = cap["direction"]
        print(
            f"push       largest recoverable push along ({dx:+.2f}, {dy:+.2f}) for "
            f"{cap['duration']:g} s, LIPM bound ({cap['mass']:.1f} kg):"
        )
        print("           start [s]  stance  plan's footholds [N]  footholds adapted [N]")
        for r in cap["rows"]:
            print(
                f"           {r['start']:9.2f}  {r['stance']:>6}  {r['force_fixed']:20.1f}"
                f"  {r['force_adapted']:21.1f}"
            )
    print("files      " + ", ".join(summary["files"]))
    return 0


def _push_capacity(args: argparse.Namespace, plan, mass: float):
    """The ``--push-capacity`` bounds, (fixed, adapted) lists, or None without it."""
    if args.push_capacity is None:
        return None
    import numpy as np

    import planner

    from . import CLIError

    form = "START[:STOP[:STEP]] in seconds, e.g. 4.5:5.4:0.1"
    try:
        parts = [float(v) for v in args.push_capacity.split(":")]
    except ValueError:
        raise CLIError(f"bad --push-capacity {args.push_capacity!r}: expected {form}") from None
    if not 1 <= len(parts) <= 3:
        raise CLIError(f"bad --push-capacity {args.push_capacity!r}: expected {form}")
    t0 = parts[0]
    t1 = parts[1] if len(parts) > 1 else t0
    step = parts[2] if len(parts) > 2 else 0.1
    if not (step > 0 and t1 >= t0):
        raise CLIError(
            f"bad --push-capacity {args.push_capacity!r}: STOP must be >= START and STEP > 0"
        )
    try:
        direction = tuple(float(v) for v in args.push_direction.split(","))
    except ValueError:
        direction = ()
    if len(direction) != 2:
        raise CLIError(f"bad --push-direction {args.push_direction!r}: expected DX,DY")
    starts = np.round(np.arange(t0, t1 + 0.5 * step, step), 9)
    kw = dict(duration=args.push_duration, direction=direction)
    fixed = [planner.push_capacity(plan, mass, start=t, **kw) for t in starts]
    adapted = [planner.push_capacity(plan, mass, start=t, adapt_footholds=True, **kw)
               for t in starts]
    return fixed, adapted


def _stance(plan, t: float) -> str:
    s = plan.sample(t).stance
    return "double" if s is None else s.value


def _capacity_figure(plan, capacity, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from planner.plots import plot_push_capacity

    fixed, adapted = capacity
    fig, ax = plt.subplots(figsize=(8, 3.8))
    plot_push_capacity(plan, fixed, ax, adapted=adapted)
    fig.tight_layout()
    path = out / "push_capacity.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
