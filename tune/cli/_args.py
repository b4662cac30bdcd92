"""Argument parsing shared by the commands and the benchmarks: weights, gait and cadence,
pushes, robot and simulator names, the MPC's and the re-planner's options, integers, and
the options of one walk that ``walk`` and ``compare`` share.

Every parser raises `TuneError` (a one-line user error, exit code 2) or, as an argparse
``type``, `argparse.ArgumentTypeError`, naming the option, the value and what is valid.
"""

from __future__ import annotations

import argparse
import math
import re
from typing import Any, NamedTuple

from .._errors import TuneError
from .._scenario import Simulator

#: v_des of ``plan``, ``walk`` and ``bench mpc`` when not given: the presets' speed, the one
#: this MPC walks G1 at with the paper's weights (the paper's own is 1.0 m/s). [m/s]
DEFAULT_VELOCITY = 0.5


def default_walk_window(duration: float) -> tuple[float, float]:
    """The paper's profile for an episode of ``duration`` s: step in place, walk from
    min(2, duration / 5) s, stop as long before the end. Returns (t_start, t_stop). [s]"""
    t_start = min(2.0, duration / 5)
    return t_start, duration - t_start


def add_weight_arguments(
    p: argparse.ArgumentParser, *, alpha: float = 1.0, beta: float = 70.0, gamma: float = 30.0
) -> None:
    """``--alpha/--beta/--gamma`` (both axes) and their ``-x``/``-y`` overrides. The
    defaults are the paper's robust weights (β = 70, γ = 30), which the MPC walks on G1
    at v_des = 0.5 m/s; β = γ = 0 plans a walk it cannot hold (see the README's Status)."""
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

    duration = args.duration
    default_start, _ = default_walk_window(duration)
    t_start = args.t_start if args.t_start is not None else default_start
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


#: ``FX,FY,FZ@START:DURATION`` (N, s).
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PUSH = re.compile(
    rf"^\s*({_NUMBER}),({_NUMBER}),({_NUMBER})@({_NUMBER}):({_NUMBER})\s*$"
)


_PUSH_FORM = "FX,FY,FZ@START:DURATION (N on the torso, s), e.g. 0,60,0@4.9:0.2"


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


#: The MPC's cost-weight options (``--joint-limits`` ...): flag and help; each becomes a
#: `wbc.WholeBodyWeights` override of the field named like the flag.
_WEIGHT_OPTIONS: tuple[tuple[str, str], ...] = (
    ("--joint-limits", "weight (penalty ρ) of the joint position limits in the prediction "
     "(default 0: off; 1e4 with --contact-constraints augmented_lagrangian)"),
    ("--angular-momentum", "weight of the centroidal angular momentum in the prediction "
     "(default 0: off)"),
    ("--angular-momentum-x", "weight added on the angular momentum's world-x (roll) "
     "component alone (default 0: off; 10 in the 1.0 m/s walks: its rate puts the CoP on "
     "the outer sole edge)"),
    ("--foot-vertical", "weight keeping the soles' z axes vertical in the prediction "
     "(default: wbc.WholeBodyWeights, 10; 100 in the 1.0 m/s walks: a swing sole pitched "
     "20 deg and struck the ground toe first)"),
    ("--foot-velocity", "weight of the swing feet's velocity tracking in the prediction "
     "(default: wbc.WholeBodyWeights, 10)"),
    ("--foot-vertical-velocity", "weight added on the swing feet's vertical velocity alone "
     "(default 0: off; 90 in G1's 1.0 m/s walks: the swing foot lagged its descent and "
     "struck the ground at 0.3 m/s)"),
)


def add_mpc_arguments(p: argparse.ArgumentParser) -> None:
    """The MPC options shared by ``walk`` and ``bench mpc``."""
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help="iLQG iterations per 20 ms re-solve (default: wbc.MPCSettings, 1; "
                   "2 survives more pushes at about 1.6x the wall time)")
    p.add_argument("--multiple-shooting", action="store_true",
                   help="warm-start each re-solve from the previous prediction's states as "
                   "shooting nodes (FDDP; no diverged re-solves; use with --iterations 3)")
    p.add_argument("--hold-tail", action="store_true",
                   help="with --multiple-shooting: the knots each shift appends start from "
                   "torques holding their node still, their next node rolled out (G1's "
                   "1.0 m/s walk: 2.8 line-search trials per iteration become 1.2)")
    p.add_argument("--contact-constraints", default=None,
                   choices=("penalty", "augmented_lagrangian"),
                   help="how the prediction keeps its contact wrenches in the sole's CoP "
                   "box and friction pyramid (default: wbc.MPCSettings, penalty)")
    for flag, text in _WEIGHT_OPTIONS:
        p.add_argument(flag, type=float, default=None, metavar="W", help=text)
    p.add_argument("--horizon", type=float, default=None, metavar="S",
                   help="prediction horizon, a multiple of the 20 ms knots (default: "
                   "wbc.MPCSettings, 0.4 s)")
    p.add_argument("--torsion-friction", type=float, default=None, metavar="MU",
                   help="friction coefficient of the soles' yaw-torque limits in the "
                   "prediction's contact wrench cone (default 0: no yaw-torque limit)")
    p.add_argument("--contact-friction", type=float, default=None, metavar="MU",
                   help="friction coefficient of the prediction's friction pyramid "
                   "(default: wbc.WholeBodyWeights, 0.5); on a slippery floor give the "
                   "floor's μ, with --torsion-friction MU for its yaw-torque limits")
    p.add_argument("--locked-gains", default=None, metavar="KP,KD",
                   help="PD gains [N m/rad, N m s/rad] holding the joints the prediction "
                   "keeps rigid (the arms), capped per joint for stability at the "
                   "simulator rate (default: wbc.MPCSettings, 40,1; 500,10 holds G1's "
                   "arms as the prediction assumes)")


def parse_gains(text: str) -> tuple[float, float]:
    """``KP,KD`` of ``--locked-gains``, or a `TuneError` naming the value."""
    try:
        kp, kd = (float(x) for x in text.split(","))
    except ValueError:
        raise TuneError(f"bad --locked-gains {text!r}: expected KP,KD, e.g. 500,10") from None
    if not (math.isfinite(kp) and math.isfinite(kd) and kp >= 0 and kd >= 0):
        raise TuneError(f"bad --locked-gains {text!r}: KP and KD must be finite and >= 0")
    return kp, kd


def mpc_settings_from_args(args: argparse.Namespace) -> Any:
    """`wbc.MPCSettings` from the ``add_mpc_arguments`` options (None: the defaults).

    Weight options become ``weight_overrides``, which the MPC puts over the walked robot's
    own default weights.

    Raises:
        TuneError: ``--iterations`` below 1, ``--joint-limits``, ``--angular-momentum``,
            ``--angular-momentum-x``, ``--foot-vertical``, ``--foot-velocity``,
            ``--foot-vertical-velocity`` or ``--torsion-friction`` negative or not finite,
            ``--contact-friction`` not positive, a bad ``--locked-gains``.
    """
    shooting = bool(getattr(args, "multiple_shooting", False))
    hold_tail = bool(getattr(args, "hold_tail", False))
    constraints = getattr(args, "contact_constraints", None)
    fields = [flag[2:].replace("-", "_") for flag, _ in _WEIGHT_OPTIONS] + ["torsion_friction"]
    overrides = {
        field: getattr(args, field) for field in fields if getattr(args, field, None) is not None
    }
    contact_friction = getattr(args, "contact_friction", None)
    if contact_friction is not None:
        if not (math.isfinite(contact_friction) and contact_friction > 0):
            raise TuneError(f"bad --contact-friction {contact_friction:g}: must be finite "
                            "and > 0")
        overrides["friction"] = contact_friction
    horizon = getattr(args, "horizon", None)
    gains = getattr(args, "locked_gains", None)
    if gains is not None:
        gains = parse_gains(gains)
    if hold_tail and not shooting:
        raise TuneError("--hold-tail needs --multiple-shooting (it shapes the shooting nodes)")
    if (args.iterations is None and not shooting and constraints is None and not overrides
            and horizon is None and gains is None):
        return None
    if args.iterations is not None and args.iterations < 1:
        raise TuneError(f"bad --iterations {args.iterations}: must be an integer >= 1")
    for field, value in overrides.items():
        if not (math.isfinite(value) and value >= 0):
            flag = "--" + field.replace("_", "-")
            raise TuneError(f"bad {flag} {value:g}: must be finite and >= 0")
    import wbc

    extra: dict[str, Any] = {} if args.iterations is None else {"iterations": args.iterations}
    if constraints is not None:
        extra["contact_constraints"] = constraints
    if overrides:  # over the walked robot's own default weights
        extra["weight_overrides"] = {k: float(v) for k, v in overrides.items()}
    if horizon is not None:
        extra["horizon"] = horizon
    if gains is not None:
        extra["locked_kp"], extra["locked_kd"] = gains
    try:
        return wbc.MPCSettings(multiple_shooting=shooting, hold_tail=hold_tail, **extra)
    except wbc.WBCError as e:
        raise TuneError(f"bad MPC option: {e}") from None


#: The ``--replan-*`` options: (flag, `planner.RecedingSettings` field, strictly positive,
#: what a valid value is).
_REPLAN_OPTIONS = (
    ("--replan-period", "period", True, "> 0 s, a multiple of the planner knot (e.g. 0.1 or 0.5)"),
    ("--replan-deadband", "dcm_deadband", False, ">= 0 m"),
    ("--replan-swing-freeze", "swing_freeze", False, ">= 0 s"),
)


def replan_settings_from_args(args: argparse.Namespace) -> Any:
    """`planner.RecedingSettings` from ``--replan`` and the ``--replan-*`` options (None:
    no re-plan).

    Raises:
        TuneError: a ``--replan-*`` option without ``--replan``, a period not > 0, a dead
            band or freeze time < 0.
    """
    given = {flag: getattr(args, flag[2:].replace("-", "_"), None)
             for flag, *_ in _REPLAN_OPTIONS}
    if not getattr(args, "replan", False):
        for flag, value in given.items():
            if value is not None:
                raise TuneError(f"{flag} needs --replan")
        return None
    import planner

    fields: dict[str, float] = {}
    for flag, field, strict, valid in _REPLAN_OPTIONS:
        value = given[flag]
        if value is None:
            continue
        if not (math.isfinite(value) and (value > 0 if strict else value >= 0)):
            raise TuneError(f"bad {flag} {value:g}: must be {valid}")
        fields[field] = value
    return planner.RecedingSettings(**fields)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def seed_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def format_weights(weights: dict) -> str:
    """``"beta = 70, gamma = 30"``: a weight vector as the commands print it."""
    return ", ".join(f"{k} = {v:.4g}" for k, v in weights.items())


def add_walk_arguments(p: argparse.ArgumentParser) -> None:
    """The options of one walk (robot, gait, weights, pushes, friction, MPC, re-planning)
    that ``walk`` and ``compare`` share; the simulator and the outputs are each command's."""
    p.add_argument("--robot", default="g1", help=ROBOT_HELP + " (default: g1)")
    p.add_argument("--velocity", type=float, default=DEFAULT_VELOCITY,
                   help=f"v_des [m/s] (default {DEFAULT_VELOCITY:g})")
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
                   "knot (0.1 s; 0.05 s on the 1.0 m/s walk's 0.35 + 0.05 s cadence); "
                   "default 0.1")
    p.add_argument("--replan-deadband", type=float, default=None, metavar="M",
                   help="with --replan: the measured DCM error per axis the re-plan leaves to "
                   "the MPC [m] (default 0.02; with 0.005, --replan-period 0.05 and "
                   "--replan-swing-freeze 0 G1 at 1.0 m/s walks 11 of 12 sideways pushes "
                   "of 20-25 N, 2 of 12 without)")
    p.add_argument("--replan-swing-freeze", type=float, default=None, metavar="S",
                   help="with --replan: a swing landing within S seconds keeps its foothold "
                   "(default 0.1)")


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
    settings = mpc_settings_from_args(args)
    replan = replan_settings_from_args(args)
    if replan is not None:
        k = round(replan.period / gait.dt)
        if k < 1 or abs(replan.period - k * gait.dt) > 1e-9:
            raise TuneError(f"bad --replan-period {replan.period:g}: must be a whole multiple "
                            f"of the planner knot {gait.dt:g} s (e.g. 0.1 or 0.5)")
    return WalkSetup(robot, gait, weights, pushes, settings, replan)
