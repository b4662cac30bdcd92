"""`plan`: build the QP of eq. (1) for a robot and a gait, solve it, check it."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping

import numpy as np

from robots import Robot, Side

from ._errors import PlannerError
from ._lipm import GRAVITY
from ._plan import Plan
from ._qp import FAMILIES, FEASIBILITY_TOLERANCE, AxisData, PlannerQP, build_qp, solve_proxqp
from ._schedule import Schedule, build_schedule
from ._settings import Gait, Weights, _finite

_log = logging.getLogger(__name__)

#: Default ZMP safety margin inside the sole edges. [m]
DEFAULT_ZMP_MARGIN = 0.005
#: Largest height difference between the initial soles (the planner walks on flat ground). [m]
_FLAT_TOLERANCE = 2e-3

_FAMILY_TEXT = {
    "zmp": "the ZMP-in-support constraint",
    "friction": "the friction cone",
    "reachability": "the reachable step box",
    "boundary": "the initial-state and terminal-rest conditions",
}


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PlannerProblem:
    """Everything `plan` solves, inspectable (the benchmark solves ``qp`` elsewhere too).

    Attributes:
        qp: the QP matrices.
        gait: the gait with the robot-dependent defaults (step widths) filled in.
        schedule: contact schedule.
        axes: per-axis affine maps from the variables to knot quantities.
        initial_state: (c, ċ, z) per axis, shape (2, 3).
        initial_footholds: F[0], F[1] (xy), shape (2, 2).
        omega, com_height, ground_height, sole_size, mu_max, zmp_margin: the model.
    """

    qp: PlannerQP
    gait: Gait
    weights: Weights
    schedule: Schedule
    axes: tuple[AxisData, AxisData]
    initial_state: np.ndarray
    initial_footholds: np.ndarray
    omega: float
    com_height: float
    ground_height: float
    sole_size: tuple[float, float]
    mu_max: float
    zmp_margin: float
    robot_name: str


def _vector(name: str, value, sizes: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PlannerError(f"{name} must be an array of numbers, got {value!r}") from None
    if arr.size not in sizes:
        raise PlannerError(
            f"{name} must have {' or '.join(map(str, sizes))} components, got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise PlannerError(f"{name} must be finite, got {arr}")
    return arr


def build_problem(
    robot: Robot,
    gait: Gait,
    weights: Weights,
    *,
    mu_max: float = 0.4,
    zmp_margin: float = DEFAULT_ZMP_MARGIN,
    initial_com: np.ndarray | None = None,
    initial_com_velocity: np.ndarray | None = None,
    initial_com_acceleration: np.ndarray | None = None,
    initial_feet: Mapping[Side, np.ndarray] | None = None,
) -> PlannerProblem:
    """Validate the request and assemble the QP (see `plan` for the arguments)."""
    if not isinstance(gait, Gait):
        raise PlannerError(f"gait must be a planner.Gait, got {type(gait).__name__}")
    if not isinstance(weights, Weights):
        raise PlannerError(f"weights must be a planner.Weights, got {type(weights).__name__}")
    mu_max = _finite("mu_max", mu_max, low=0.0, strict=True)
    zmp_margin = _finite("zmp_margin", zmp_margin, low=0.0)
    left, right = robot.foot(Side.LEFT), robot.foot(Side.RIGHT)
    length = min(left.length, right.length)
    width = min(left.width, right.width)
    half = np.array([0.5 * length - zmp_margin, 0.5 * width - zmp_margin])
    if np.any(half <= 0):
        raise PlannerError(
            f"zmp_margin={zmp_margin} m leaves no room inside the {length} x {width} m sole; "
            f"valid: 0 <= zmp_margin < {0.5 * min(length, width)} m"
        )

    # Initial footholds: measured, or the standing pose.
    if initial_feet is None:
        placements = robot.sole_placements(robot.q_standing)
        feet = {s: np.asarray(placements[s].translation, float) for s in Side}
    else:
        try:
            feet = {s: _vector(f"initial_feet[{s.value}]", initial_feet[s], (2, 3)) for s in Side}
        except (KeyError, TypeError):
            raise PlannerError(
                "initial_feet must map robots.Side.LEFT and Side.RIGHT to positions"
            ) from None
    heights = [f[2] if f.size == 3 else 0.0 for f in feet.values()]
    if abs(heights[0] - heights[1]) > _FLAT_TOLERANCE:
        raise PlannerError(
            f"the initial soles are at different heights ({heights[0]:.3f} m and "
            f"{heights[1]:.3f} m): the planner walks on flat ground only"
        )
    ground = float(np.mean(heights))
    feet_xy = {s: f[:2].copy() for s, f in feet.items()}
    standing_width = float(feet_xy[Side.LEFT][1] - feet_xy[Side.RIGHT][1])
    if standing_width <= 0:
        raise PlannerError(
            f"the left foot must be to the left of the right foot (y_left − y_right = "
            f"{standing_width:.3f} m)"
        )

    step_width = gait.step_width if gait.step_width is not None else standing_width
    wmin = gait.step_width_min if gait.step_width_min is not None else 0.75 * step_width
    wmax = gait.step_width_max if gait.step_width_max is not None else step_width + 0.1
    if not wmin <= step_width <= wmax:
        raise PlannerError(
            f"step_width={step_width:.3f} m must lie in [step_width_min, step_width_max] = "
            f"[{wmin:.3f}, {wmax:.3f}] m"
        )
    if wmin < width:
        raise PlannerError(
            f"step_width_min={wmin:.3f} m is below the sole width {width} m: the soles would "
            "overlap"
        )
    gait = dataclasses.replace(
        gait, step_width=step_width, step_width_min=wmin, step_width_max=wmax
    )

    # Initial CoM state: measured, or at rest above the standing CoM.
    com_height = robot.com_height
    if initial_com is None:
        standing_com = robot.com(robot.q_standing)
        placements = robot.sole_placements(robot.q_standing)
        mid0 = 0.5 * (placements[Side.LEFT].translation + placements[Side.RIGHT].translation)
        c0 = standing_com[:2] - mid0[:2] + 0.5 * (feet_xy[Side.LEFT] + feet_xy[Side.RIGHT])
    else:
        com = _vector("initial_com", initial_com, (2, 3))
        c0 = com[:2]
        if com.size == 3:
            com_height = float(com[2] - ground)
    if not com_height > 0:
        raise PlannerError(f"the CoM must be above the ground, got height {com_height} m")
    omega = math.sqrt(GRAVITY / com_height)
    cd0 = (
        np.zeros(2)
        if initial_com_velocity is None
        else _vector("initial_com_velocity", initial_com_velocity, (2, 3))[:2]
    )
    cdd0 = (
        np.zeros(2)
        if initial_com_acceleration is None
        else _vector("initial_com_acceleration", initial_com_acceleration, (2, 3))[:2]
    )
    z0 = c0 - cdd0 / omega**2
    if np.hypot(*cdd0) / GRAVITY > mu_max + 1e-9:
        raise PlannerError(
            f"the initial CoM acceleration needs a friction coefficient "
            f"{np.hypot(*cdd0) / GRAVITY:.3f} above mu_max={mu_max}"
        )
    _check_initial_zmp(z0, feet_xy, length, width)

    schedule = build_schedule(gait)
    n = gait.knots
    first = gait.first_swing
    footholds0 = np.array([feet_xy[first], feet_xy[first.other]])
    times = np.arange(1, n + 1) * gait.dt
    vref = np.zeros((n, 2))
    vref[:, 0] = [gait.velocity_reference(t) for t in times]
    initial_state = np.array([[c0[a], cd0[a], z0[a]] for a in range(2)])
    qp, axes = build_qp(
        omega=omega,
        dt=gait.dt,
        schedule=schedule,
        n=n,
        initial_state=initial_state,
        initial_footholds=footholds0,
        velocity_reference=vref,
        alpha=weights.alpha,
        beta=weights.beta,
        gamma=weights.gamma,
        mu_max=mu_max,
        zmp_half_extents=half,
        step_length=(gait.step_length_min, gait.step_length_max),
        step_width=(wmin, step_width, wmax),
    )
    return PlannerProblem(
        qp=qp,
        gait=gait,
        weights=weights,
        schedule=schedule,
        axes=(axes[0], axes[1]),
        initial_state=initial_state,
        initial_footholds=footholds0,
        omega=omega,
        com_height=com_height,
        ground_height=ground,
        sole_size=(length, width),
        mu_max=mu_max,
        zmp_margin=zmp_margin,
        robot_name=robot.name,
    )


def _check_initial_zmp(
    z0: np.ndarray, feet: Mapping[Side, np.ndarray], length: float, width: float
) -> None:
    """The measured ZMP must lie in the hull of the two initial soles."""
    from scipy.spatial import ConvexHull

    hx, hy = 0.5 * length, 0.5 * width
    corners = np.array(
        [
            f + np.array([sx * hx, sy * hy])
            for f in feet.values()
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
    )
    hull = ConvexHull(corners)
    # equations: normal · p + offset <= 0 inside
    worst = float(np.max(hull.equations[:, :2] @ z0 + hull.equations[:, 2]))
    if worst > 1e-9:
        raise PlannerError(
            f"the initial ZMP ({z0[0]:.3f}, {z0[1]:.3f}) m (from the initial CoM and its "
            f"acceleration) is {worst * 1e3:.1f} mm outside the support of the initial feet"
        )


def plan(
    robot: Robot,
    gait: Gait | None = None,
    weights: Weights | None = None,
    *,
    mu_max: float = 0.4,
    zmp_margin: float = DEFAULT_ZMP_MARGIN,
    initial_com: np.ndarray | None = None,
    initial_com_velocity: np.ndarray | None = None,
    initial_com_acceleration: np.ndarray | None = None,
    initial_feet: Mapping[Side, np.ndarray] | None = None,
) -> Plan:
    """Plan a walk: solve eq. (1) for the CoM motion and the footsteps.

    Args:
        robot: gives the sole size, the standing feet and CoM, and the LIPM height.
        gait: the walk (default `Gait()`: the paper's 10 s step-walk-step at 1 m/s).
        weights: α, β, γ per axis (default `Weights.uniform()`: α = 1, β = γ = 0).
        mu_max: friction-cone limit of the planner (the paper uses 0.4).
        zmp_margin: the ZMP stays this far inside the sole edges. [m]
        initial_com: measured CoM, (x, y) or (x, y, z) [m]; with z, its height above the
            ground sets the LIPM height. Default: the robot's standing CoM.
        initial_com_velocity: measured, (2,) or (3,) [m/s]; default at rest.
        initial_com_acceleration: measured, (2,) or (3,) [m/s²]; default 0.
        initial_feet: measured sole centres {Side: (2,) or (3,)} [m]; default the
            standing pose's.

    Returns:
        The `Plan`; its ``info`` holds the solver status, iterations and timings.

    Raises:
        PlannerError: invalid input (the message names the field and the valid range), or
            an infeasible request (the message names the constraint family at fault).
    """
    gait = Gait() if gait is None else gait
    weights = Weights.uniform() if weights is None else weights
    problem = build_problem(
        robot,
        gait,
        weights,
        mu_max=mu_max,
        zmp_margin=zmp_margin,
        initial_com=initial_com,
        initial_com_velocity=initial_com_velocity,
        initial_com_acceleration=initial_com_acceleration,
        initial_feet=initial_feet,
    )
    x, info = solve_proxqp(problem.qp)
    if info.status != "PROXQP_SOLVED" or not info.feasible:
        raise PlannerError(_diagnose(problem, info))
    return plan_from_solution(
        problem,
        x,
        info={
            "solver": "proxqp-dense",
            "status": info.status,
            "iterations": info.iterations,
            "solve_time_ms": info.solve_time_ms,
            "setup_time_ms": info.setup_time_ms,
            "objective": info.objective,
            "variables": problem.qp.n,
            "equalities": problem.qp.n_eq,
            "inequalities": problem.qp.n_in,
            "max_violation": max(info.violations.values()),
        },
    )


def plan_from_solution(problem: PlannerProblem, x: np.ndarray, *, info=None) -> Plan:
    """Turn a QP solution into a `Plan` (knot states by the condensed maps)."""
    qp = problem.qp
    n, m = qp.knots, qp.steps
    c = np.empty((n + 1, 2))
    cd = np.empty((n + 1, 2))
    z = np.empty((n + 1, 2))
    u = np.empty((n, 2))
    footholds = np.empty((m + 2, 2))
    footholds[:2] = problem.initial_footholds
    for a, ax in enumerate(problem.axes):
        xa = x[qp.axis_slice(a)]
        za = xa[:n]
        footholds[2:, a] = xa[n:]
        c[0, a], cd[0, a], z[0, a] = problem.initial_state[a]
        c[1:, a] = ax.c0 + ax.gc @ za
        cd[1:, a] = ax.cd0 + ax.gcd @ za
        z[1:, a] = za
    u[:] = np.diff(z, axis=0) / problem.gait.dt
    return Plan(
        gait=problem.gait,
        weights=problem.weights,
        mu_max=problem.mu_max,
        zmp_margin=problem.zmp_margin,
        robot_name=problem.robot_name,
        com_height=problem.com_height,
        ground_height=problem.ground_height,
        sole_size=problem.sole_size,
        com=c,
        com_velocity=cd,
        zmp=z,
        zmp_velocity=u,
        footholds=footholds,
        info=info,
    )


def _diagnose(problem: PlannerProblem, info) -> str:
    """Name the constraint family that makes the request infeasible."""
    g = problem.gait
    request = (
        f"v_des={g.velocity:g} m/s, mu_max={problem.mu_max:g}, "
        f"step {g.step_duration:g} s + {g.double_support:g} s double support"
    )
    culprits = []
    for family in FAMILIES:
        relaxed = problem.qp.without(family)
        _, rinfo = solve_proxqp(relaxed)
        if rinfo.status == "PROXQP_SOLVED" and rinfo.feasible:
            culprits.append(family)
    if culprits:
        names = " or ".join(_FAMILY_TEXT[f] for f in culprits)
        detail = ""
        if "friction" in culprits and "reachability" not in culprits:
            detail = (
                f": the friction cone mu_max={problem.mu_max:g} cannot produce the CoM "
                "accelerations this gait needs (the CoM must sway over each stance foot)"
            )
        return (
            f"infeasible walking request ({request}): relaxing {names} alone would make it "
            f"feasible{detail}"
        )
    worst = max(info.violations, key=info.violations.get)
    return (
        f"infeasible walking request ({request}): ProxSuite status {info.status}; the "
        f"largest violation is in {_FAMILY_TEXT[worst]} "
        f"({info.violations[worst]:.3g}, tolerance {FEASIBILITY_TOLERANCE:g})"
    )
