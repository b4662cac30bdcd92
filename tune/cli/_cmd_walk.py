"""``robustwalk walk``: one closed-loop episode (plan → MPC → simulator), its log and figures."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from ._args import add_walk_arguments, parse_simulator, walk_setup_from_args


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "walk",
        help="simulate one walk under the MPC and write its log and figures",
        description="Plan the paper's walk (step in place, walk at --velocity, step in place) "
        "with the weights given, track it with the whole-body MPC in the simulator under "
        "the pushes and the ground friction given, and write DIR/episode.npz, plan.json, "
        "summary.json, com_velocity.png, footsteps.png and rcof.png.",
    )
    add_walk_arguments(p)
    p.add_argument("--sim", default="pybullet", help="simulator: pybullet or mujoco")
    p.add_argument("--out", type=Path, default=Path("runs/walk"), help="output directory")
    p.add_argument("--no-figures", action="store_true", help="write the log only")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def _forward_velocity(episode: Any, start: float = 3.0, stop: float = 8.0) -> dict | None:
    """Mean forward CoM velocity over [start, stop] s of the episode (cut at its end or
    fall), the paper's S1(a) measure: ``{"from_s", "to_s", "mean"}``, None before ``start``."""
    import numpy as np

    t = np.asarray(episode.t)
    inside = (t >= start) & (t <= stop)
    if not inside.any():
        return None
    return {"from_s": start, "to_s": float(min(stop, t[inside][-1])),
            "mean": float(np.mean(np.asarray(episode.com_vel)[inside, 0]))}


def save_walk_figures(plan: Any, episode: Any, directory: Path, *, dpi: int = 120) -> list[Path]:
    """footsteps.png, com_velocity.png and rcof.png: the plan with the measured data."""
    from planner.plots import save_figures

    # Every 10th sample (10 ms at 1 kHz) is plenty for a figure.
    sl = slice(None, None, 10)
    t = episode.t[sl]
    measured = {
        "footsteps": dict(measured_zmp=episode.zmp[sl], measured_com=episode.com[sl, :2]),
        "com_velocity": dict(measured_t=t, measured_velocity=episode.com_vel[sl, :2]),
        "rcof": dict(measured_t=t, measured_rcof=episode.rcof[sl], friction=episode.friction),
    }
    fall_time = episode.fall_time if episode.fell else None
    return save_figures(plan, directory, dpi=dpi, measured=measured, fall_time=fall_time)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .._objective import score_walk, velocity_reference
    from .._walk import run_walk

    # Validate everything, and plan, before anything is written.
    simulator = parse_simulator(args.sim)
    robot, gait, weights, pushes, settings, replan = walk_setup_from_args(args)

    with tqdm(total=round(args.duration, 3), unit="s", desc="walk", disable=None,
              file=sys.stderr, bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<"
              "{remaining}]") as bar:

        def progress(t: float, _duration: float) -> None:
            bar.update(t - bar.n)

        result = run_walk(
            robot, gait, weights, duration=args.duration, pushes=pushes,
            friction=args.friction, backend=simulator, mu_max=args.mu_max, seed=args.seed,
            controller_settings=settings, progress=progress, replan=replan,
        )
    plan, episode, mpc, stats = result.plan, result.episode, result.controller, result.stats
    parts = score_walk(plan, episode, velocity_reference(gait), duration=args.duration)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "plan.json", out / "episode.npz", out / "summary.json"]
    files[0].write_text(plan.to_json())
    episode.save(files[1])
    if not args.no_figures:
        files += save_walk_figures(plan, episode, out)
    summary = episode.summary()
    summary.update(
        tracking=parts.tracking,
        cost=parts.cost,
        penalty=parts.penalty,
        v_des=gait.velocity,
        weights={"alpha": list(weights.alpha), "beta": list(weights.beta),
                 "gamma": list(weights.gamma)},
        mu_max=args.mu_max,
        sim_s=episode.sim_wall_s,
        forward_velocity=_forward_velocity(episode),
        mpc={"iterations_per_solve": mpc.settings.iterations,
             "multiple_shooting": mpc.settings.multiple_shooting,
             "hold_tail": mpc.settings.hold_tail,
             "contact_constraints": mpc.settings.contact_constraints,
             "joint_limits": mpc.weights.joint_limits,
             "angular_momentum": mpc.weights.angular_momentum,
             "angular_momentum_x": mpc.weights.angular_momentum_x,
             "foot_vertical": mpc.weights.foot_vertical,
             "foot_velocity": mpc.weights.foot_velocity,
             "foot_vertical_velocity": mpc.weights.foot_vertical_velocity,
             "torsion_friction": mpc.weights.torsion_friction,
             "contact_friction": mpc.weights.friction,
             "locked_gains": [mpc.settings.locked_kp, mpc.settings.locked_kd],
             "horizon": mpc.settings.horizon,
             "solves": stats.solves, "failures": stats.failures,
             "longest_failure_run": stats.longest_failure_run,
             "iterations": stats.iterations, "solve_s": stats.solve_time,
             "linearization_s": stats.linearization_time, "policy_s": stats.policy_time,
             "late_touchdowns": stats.late_touchdowns, "stranded": stats.stranded},
        files=[str(f) for f in files],
    )
    if result.replanning is not None:
        summary["replan"] = result.replanning.summary()
    for row, push in zip(summary["pushes"], episode.pushes, strict=True):
        row["lipm_capacity"] = _lipm_capacity(plan, robot.mass, push)
    files[2].write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
        return 0
    if episode.fell:
        status = f"FELL at {episode.fall_time:.3f} s ({episode.fall_reason.value})"
    else:
        status = f"walked {episode.duration:g} s without falling"
    print(f"walk      {robot.name} in {simulator.value}: {status}")
    print(f"tracking  Σ‖v − v_des‖² dt = {parts.tracking:.4g} m²/s  (J = {parts.cost:.4g})")
    print(f"CoM       final height {summary['final_com_height']:.3f} m "
          f"(plan {plan.com_height:.3f} m); max RCoF {summary['max_rcof'] or math.nan:.3f} "
          f"(ground μ {args.friction:g})")
    print(f"time      {episode.wall_s:.1f} s wall, real-time factor "
          f"{summary['realtime_factor']:.2f} ({summary['wall_per_sim_s']:.2f} s wall per "
          f"simulated s); {stats.solves} solves, {stats.failures} failed")
    for row in summary["pushes"]:
        cap = row["lipm_capacity"]
        if cap is not None:
            print(f"push      {cap['horizontal_force']:.1f} N at {row['start']:g} s for "
                  f"{row['duration']:g} s; the plan's LIPM capacity along it "
                  f"{cap['force_fixed']:.1f} N (footholds adapted {cap['force_adapted']:.1f} N)")
    if "replan" in summary:
        rp = summary["replan"]
        print(f"replan    {rp['replans']} re-plans, {rp['failures']} failed, median "
              f"{rp['median_solve_ms']:.2f} ms; footholds moved up to "
              f"{rp['max_foothold_change']:.3f} m")
    print("files     " + ", ".join(summary["files"]))
    return 0


def _lipm_capacity(plan, mass: float, push) -> dict | None:
    """The largest push along ``push``'s horizontal direction, at its start and for its
    duration, that the plan can recover from in the LIPM (`planner.push_capacity`), with
    the plan's footholds and adapted; None for a vertical push or one after the plan."""
    import planner

    fx, fy = float(push.force[0]), float(push.force[1])
    if math.hypot(fx, fy) == 0.0 or not 0.0 <= push.start < plan.duration:
        return None
    kw = dict(start=push.start, duration=push.duration, direction=(fx, fy))
    fixed = planner.push_capacity(plan, mass, **kw)
    adapted = planner.push_capacity(plan, mass, adapt_footholds=True, **kw)
    return {"horizontal_force": math.hypot(fx, fy), "force_fixed": fixed.force,
            "force_adapted": adapted.force}
