"""``robustwalk walk``: one closed-loop episode (plan → MPC → simulator), its log and figures."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any, NamedTuple

from ._errors import TuneError
from ._scenario import Scenario, Simulator

#: ``FX,FY,FZ@START:DURATION`` (N, s).
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PUSH = re.compile(
    rf"^\s*({_NUMBER}),({_NUMBER}),({_NUMBER})@({_NUMBER}):({_NUMBER})\s*$"
)
_PUSH_FORM = "FX,FY,FZ@START:DURATION (N on the torso, s), e.g. 0,60,0@4.9:0.2"

#: λ and the height threshold of J (eq. 2): the scenario defaults, so that `cost`
#: matches what `robustwalk tune` would score.
_LAMBDA = Scenario.__dataclass_fields__["lambda_"].default
_THRESHOLD = Scenario.__dataclass_fields__["fall_threshold"].default


def parse_push(text: str) -> Any:
    """A ``--push`` value as a `sim.Push` on the robot's torso.

    Raises:
        TuneError: not of the form `_PUSH_FORM`, a negative start or a duration <= 0.
    """
    import sim

    m = _PUSH.match(text)
    if m is None:
        raise TuneError(f"bad --push {text!r}: expected {_PUSH_FORM}")
    fx, fy, fz, start, duration = (float(g) for g in m.groups())
    if start < 0 or duration <= 0:
        raise TuneError(f"bad --push {text!r}: START must be >= 0 and DURATION > 0 s")
    return sim.Push(force=(fx, fy, fz), start=start, duration=duration)


#: The ``--robot`` help of every command.
ROBOT_HELP = "built-in robot (g1, talos) or a robot TOML file, e.g. robots/examples/talos.toml"


def robot_argument(text: str) -> str:
    """A ``--robot`` value in canonical form: a built-in name, or a robot TOML file's
    absolute path (what a scenario stores and worker processes load).

    Raises:
        TuneError: neither (the message lists the valid names), or no such file.
    """
    import robots

    try:
        return robots.resolve_name(text)
    except robots.RobotError as e:
        if str(text).lower().endswith(".toml"):
            raise TuneError(f"bad --robot {text!r}: {e}") from None
        raise TuneError(
            f"unknown --robot {text!r}; valid: {', '.join(sorted(robots.ROBOTS))}, "
            "or a robot TOML file (a path ending in .toml)"
        ) from None


def robot_type(text: str) -> str:
    """`robot_argument` as an argparse ``type=`` (a bad name exits 2 with the usage)."""
    try:
        return robot_argument(text)
    except TuneError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def parse_robot(name: str) -> Any:
    """The robot ``--robot name`` names (see `robot_argument`), loaded.

    Raises:
        TuneError: an unknown name or a missing file.
        robots.RobotError: a robot file with a bad field (naming file and field).
    """
    import robots

    return robots.load(robot_argument(name))


def parse_simulator(name: str) -> Simulator:
    """The `Simulator` named ``name``, or a `TuneError` listing the valid names."""
    try:
        return Simulator(name)
    except ValueError:
        valid = ", ".join(s.value for s in Simulator)
        raise TuneError(f"unknown --sim {name!r}; valid: {valid}") from None


def add_mpc_arguments(p: argparse.ArgumentParser) -> None:
    """The MPC options shared by ``walk`` and ``bench mpc``."""
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help="iLQG iterations per 20 ms re-solve (default: wbc.MPCSettings, 1; "
                   "2 survives more pushes at about 1.6x the wall time)")
    p.add_argument("--multiple-shooting", action="store_true",
                   help="warm-start each re-solve from the previous prediction's states as "
                   "shooting nodes (FDDP; no diverged re-solves; use with --iterations 3)")
    p.add_argument("--contact-constraints", default=None,
                   choices=("penalty", "augmented_lagrangian"),
                   help="how the prediction keeps its contact wrenches in the sole's CoP "
                   "box and friction pyramid (default: wbc.MPCSettings, penalty)")
    p.add_argument("--joint-limits", type=float, default=None, metavar="W",
                   help="weight (penalty ρ) of the joint position limits in the prediction "
                   "(default 0: off; 1e4 with --contact-constraints augmented_lagrangian)")


def mpc_settings_from_args(args: argparse.Namespace, robot: Any = None) -> Any:
    """`wbc.MPCSettings` from the ``add_mpc_arguments`` options (None: the defaults).

    ``robot`` sizes the default whole-body weights when ``--joint-limits`` changes them.

    Raises:
        TuneError: ``--iterations`` below 1, ``--joint-limits`` negative or not finite.
    """
    shooting = bool(getattr(args, "multiple_shooting", False))
    constraints = getattr(args, "contact_constraints", None)
    limits = getattr(args, "joint_limits", None)
    if args.iterations is None and not shooting and constraints is None and limits is None:
        return None
    if args.iterations is not None and args.iterations < 1:
        raise TuneError(f"bad --iterations {args.iterations}: must be an integer >= 1")
    if limits is not None and not (math.isfinite(limits) and limits >= 0):
        raise TuneError(f"bad --joint-limits {limits:g}: must be a finite weight >= 0")
    import dataclasses

    import wbc

    extra = {} if args.iterations is None else {"iterations": args.iterations}
    if constraints is not None:
        extra["contact_constraints"] = constraints
    if limits is not None:
        base = wbc.default_weights(robot) if robot is not None else wbc.MPC_WEIGHTS
        extra["weights"] = dataclasses.replace(base, joint_limits=float(limits))
    return wbc.MPCSettings(multiple_shooting=shooting, **extra)


def replan_settings_from_args(args: argparse.Namespace) -> Any:
    """`planner.RecedingSettings` from ``--replan`` / ``--replan-period`` (None: no re-plan).

    Raises:
        TuneError: ``--replan-period`` without ``--replan``, or not > 0.
    """
    period = getattr(args, "replan_period", None)
    if not getattr(args, "replan", False):
        if period is not None:
            raise TuneError("--replan-period needs --replan")
        return None
    import planner

    if period is None:
        return planner.RecedingSettings()
    if not (math.isfinite(period) and period > 0):
        raise TuneError(
            f"bad --replan-period {period:g}: must be > 0 s, a multiple of the planner knot "
            "(e.g. 0.1 or 0.5)"
        )
    return planner.RecedingSettings(period=period)


def add_walk_arguments(p: argparse.ArgumentParser) -> None:
    """The options of one walk (robot, gait, weights, pushes, friction, MPC, re-planning)
    that ``walk`` and ``compare`` share; the simulator and the outputs are each command's."""
    from ._cmd_plan import add_cadence_arguments, add_weight_arguments

    p.add_argument("--robot", default="g1", help=ROBOT_HELP + " (default: g1)")
    p.add_argument("--velocity", type=float, default=0.5, help="v_des [m/s] (default 0.5)")
    add_weight_arguments(p)
    p.add_argument("--mu-max", type=float, default=0.4, help="planner friction limit (0.4)")
    p.add_argument("--duration", type=float, default=10.0, help="walk duration [s] (10)")
    p.add_argument("--t-start", type=float, default=None,
                   help="start walking at [s] (default min(2, duration / 5))")
    p.add_argument("--t-stop", type=float, default=None,
                   help="stop walking at [s] (default duration − t-start)")
    p.add_argument("--velocity-ramp", type=float, default=0.0, metavar="S",
                   help="ramp the reference velocity up over S seconds from the start of the "
                   "walk (and down after its stop); default 0, the paper's step")
    add_cadence_arguments(p)
    p.add_argument("--push", action="append", default=[], metavar="FX,FY,FZ@START:DURATION",
                   help="a push on the torso, world frame [N] from START for DURATION [s]; "
                   "repeatable")
    p.add_argument("--friction", type=float, default=1.0, help="ground friction μ (default 1)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    add_mpc_arguments(p)
    p.add_argument("--replan", action="store_true",
                   help="re-plan the LIPM QP online from the measured CoM (receding window, "
                   "planner.RecedingSettings); default: plan once, as the paper")
    p.add_argument("--replan-period", type=float, default=None, metavar="S",
                   help="with --replan: seconds between re-plans, a multiple of the planner "
                   "knot 0.1 s (default 0.1: every knot; 0.5: every step)")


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


def tracking_cost(episode: Any, plan: Any, gait: Any, duration: float) -> Any:
    """J(δ) of the episode and its parts, as `robustwalk tune` scores it (`walk_cost`)."""
    import numpy as np

    from ._objective import walk_cost
    from ._walk import episode_arrays

    def v_des(ts: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(ts)
        out = np.zeros((ts.size, 2))
        out[:, 0] = [gait.velocity_reference(float(s)) for s in ts]
        return out

    log = episode_arrays(episode)
    return walk_cost(
        log["t"], log["com_vel"][:, :2], v_des, duration=duration,
        h_final=float(log["com"][-1, 2]) if len(log["com"]) else math.nan,
        h_des=float(plan.com_height), lambda_=_LAMBDA, threshold=_THRESHOLD,
        fell=bool(episode.fell),
    )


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


class WalkSetup(NamedTuple):
    """What the `add_walk_arguments` options ask for, validated (`walk_setup_from_args`)."""

    robot: Any  # robots.Robot
    gait: Any  # planner.Gait
    weights: Any  # planner.Weights
    pushes: list[Any]  # sim.Push
    settings: Any  # wbc.MPCSettings or None (the defaults)
    replan: Any  # planner.RecedingSettings or None (plan once)


def walk_setup_from_args(args: argparse.Namespace) -> WalkSetup:
    """The walk the `add_walk_arguments` options describe, validated before anything runs.

    Raises:
        TuneError: a bad push, friction, duration, robot, MPC or re-planning option.
        planner.PlannerError: bad weights or gait.
    """
    from ._cmd_plan import gait_from_args, weights_from_args

    pushes = [parse_push(text) for text in args.push]
    if not (math.isfinite(args.friction) and args.friction > 0):
        raise TuneError(f"bad --friction {args.friction:g}: the ground's μ must be > 0")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise TuneError(f"bad --duration {args.duration:g}: must be > 0 s")
    for text, push in zip(args.push, pushes, strict=True):
        if push.start >= args.duration:
            raise TuneError(f"bad --push {text}: it starts at {push.start:g} s, after the "
                            f"walk's end (--duration {args.duration:g} s)")
    robot = parse_robot(args.robot)
    weights = weights_from_args(args)
    gait = gait_from_args(args)
    settings = mpc_settings_from_args(args, robot)
    replan = replan_settings_from_args(args)
    if replan is not None:
        k = round(replan.period / gait.dt)
        if k < 1 or abs(replan.period - k * gait.dt) > 1e-9:
            raise TuneError(f"bad --replan-period {replan.period:g}: must be a whole multiple "
                            f"of the planner knot {gait.dt:g} s (e.g. 0.1 or 0.5)")
    return WalkSetup(robot, gait, weights, pushes, settings, replan)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ._bench_mpc import run_mpc_episode

    # Validate everything, and plan, before anything is written.
    simulator = parse_simulator(args.sim)
    robot, gait, weights, pushes, settings, replan = walk_setup_from_args(args)

    with tqdm(total=round(args.duration, 3), unit="s", desc="walk", disable=None,
              file=sys.stderr, bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<"
              "{remaining}]") as bar:

        def progress(t: float, _duration: float) -> None:
            bar.update(t - bar.n)

        result = run_mpc_episode(
            robot, gait, weights, duration=args.duration, pushes=pushes,
            friction=args.friction, backend=simulator, mu_max=args.mu_max, seed=args.seed,
            settings=settings, progress=progress, replan=replan,
        )
    plan, episode, stats = result.plan, result.episode, result.controller.stats
    parts = tracking_cost(episode, plan, gait, args.duration)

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
        sim_s=result.sim_s,
        mpc={"iterations_per_solve": result.controller.settings.iterations,
             "multiple_shooting": result.controller.settings.multiple_shooting,
             "contact_constraints": result.controller.settings.contact_constraints,
             "joint_limits": result.controller.weights.joint_limits,
             "solves": stats.solves, "failures": stats.failures,
             "longest_failure_run": stats.longest_failure_run,
             "iterations": stats.iterations, "solve_s": stats.solve_time,
             "linearization_s": stats.linearization_time, "policy_s": stats.policy_time,
             "late_touchdowns": stats.late_touchdowns, "stranded": stats.stranded},
        files=[str(f) for f in files],
    )
    if result.replanning is not None:
        summary["replan"] = result.replanning.summary()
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
    print(f"time      {episode.wall_s:.1f} s wall, RTF {summary['rtf']:.2f}; "
          f"{stats.solves} solves, {stats.failures} failed")
    if "replan" in summary:
        rp = summary["replan"]
        print(f"replan    {rp['replans']} re-plans, {rp['failures']} failed, median "
              f"{rp['median_solve_ms']:.2f} ms; footholds moved up to "
              f"{rp['max_foothold_change']:.3f} m")
    print("files     " + ", ".join(summary["files"]))
    return 0
