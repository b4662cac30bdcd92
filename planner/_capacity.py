"""How hard a push a planned walk can take: the LIPM's capture bound on the push force.

Per horizontal axis the LIPM's divergent component of motion, the DCM ξ = c + ċ/ω,
obeys ξ̇ = ω (ξ − p) + f / (m ω) under an external force f on the CoM: the force acts
as a shift of the ZMP p by −f / (m ω²). ξ stays bounded (the robot does not fall) if and
only if

    ξ(t0) = ∫_{t0}^{∞} ω e^{−ω (t − t0)} (p(t) − f(t) / (m ω²)) dt,

the DCM is the discounted future of the effective ZMP (after the plan's end the feet
stand still and the ZMP stays in their support). With p(t) anywhere in the support of
the feet in contact at t, the right-hand side ranges over an interval whose ends are the
discounted integrals of the support's edges. A push of force F along d from t0 for D
seconds therefore stays recoverable while

    d_a F (1 − e^{−ω D}) / (m ω²) <= ∫ ω e^{−ω (t − t0)} edge_a(t) dt − ξ_a(t0)

on each axis a (with the edge on the push's side): the capacity is the discounted ZMP
slack left in the soles, over the push's discounted duration.

Two variants:

- **fixed footholds and timing** (the paper's mode, what the whole-body MPC tracks): the
  support is the plan's; the bound is closed form. No controller that keeps the plan's
  footholds and timing and moves only its ZMP can recover a larger push in this model.
- **adapted footholds** (what on-line re-planning may do): every foothold that lands at
  least ``reaction`` after the push starts is free within the plan's reachable-step box
  (no leg crossing); a linear programme (HiGHS) finds the footholds that maximize the
  slack. Timing stays the plan's.

It is a model's estimate, not a bound on the real robot. It is optimistic where it
simplifies: the ZMP may sit anywhere in the bounding box of the soles in contact (exact
in single support, the box hull in double support), with no ankle-torque limit and no
swing-leg dynamics. It is pessimistic where it leaves things out: the centroidal angular
momentum (the hip and arm strategy moves the centroidal moment pivot by L̇ / (m g);
``cmp_margin`` widens the support by such a shift for ``cmp_duration`` seconds after the
push starts), the CoM height and the normal force, which are the plan's. A whole-body
controller free to rotate its upper body can take more (measured, docs/DESIGN.md: G1's
default MPC at 0.5 m/s walked through 40 N × 0.2 s where this gives 22.9 N).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robots import Side

from ._errors import PlannerError
from ._plan import Plan

__all__ = ["PushCapacity", "push_capacity"]


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PushCapacity:
    """The largest push a plan can recover from in the LIPM (see `push_capacity`).

    Attributes:
        force: largest force along ``direction``. [N]
        impulse: ``force * duration``. [N s]
        start, duration: when the push starts and how long it lasts. [s]
        direction: unit push direction in the ground plane, shape (2,).
        adapted: whether the footholds after the push were free (else the plan's).
        limiting_axis: 0 (x) or 1 (y), the axis whose slack bounds the force.
        dcm: the plan's DCM at ``start``, shape (2,). [m]
        slack: per axis, the discounted support edge on the push's side minus the DCM,
            shape (2,) (inf on an axis the push does not act along). [m]
        footholds: the footholds the bound uses (the plan's, or the adapted ones),
            shape (M + 2, 2). [m]
        mass: the robot mass used. [kg]
    """

    force: float
    impulse: float
    start: float
    duration: float
    direction: np.ndarray
    adapted: bool
    limiting_axis: int
    dcm: np.ndarray
    slack: np.ndarray
    footholds: np.ndarray
    mass: float


def push_capacity(
    plan: Plan,
    mass: float,
    *,
    start: float,
    duration: float = 0.2,
    direction: tuple[float, float] | np.ndarray = (0.0, 1.0),
    adapt_footholds: bool = False,
    reaction: float = 0.1,
    sole_margin: float = 0.0,
    cmp_margin: float = 0.0,
    cmp_duration: float = 0.0,
) -> PushCapacity:
    """The largest constant push from ``start`` for ``duration`` the walk can recover from.

    Args:
        plan: the planned walk (its CoM state at ``start`` is the state pushed).
        mass: the robot's total mass. [kg]
        start: when the push starts, within the plan. [s]
        duration: how long the push lasts (> 0). [s]
        direction: push direction in the ground plane (normalized here).
        adapt_footholds: footholds landing at least ``reaction`` after ``start`` are free
            within the plan's reachable-step box; default the plan's footholds.
        reaction: with ``adapt_footholds``, how soon after the push starts a landing may
            move (>= 0). [s]
        sole_margin: the ZMP stays this far inside the sole edges (>= 0). [m]
        cmp_margin: widening of the support by the angular momentum's CMP shift (>= 0),
            for ``cmp_duration`` seconds from ``start``. [m]
        cmp_duration: see ``cmp_margin``. [s]

    Returns:
        A `PushCapacity`; ``force`` is 0 if the plan's state already has no slack.

    Raises:
        PlannerError: a bad argument (named), or the footholds' linear programme failed.
    """
    mass = _positive("mass", mass)
    duration = _positive("duration", duration)
    for name, value in (("reaction", reaction), ("sole_margin", sole_margin),
                        ("cmp_margin", cmp_margin), ("cmp_duration", cmp_duration)):
        if not (math.isfinite(value) and value >= 0.0):
            raise PlannerError(f"{name}={value!r} must be a finite number >= 0")
    start = float(start)
    if not (math.isfinite(start) and 0.0 <= start < plan.duration):
        raise PlannerError(
            f"start={start!r} s must lie in [0, {plan.duration:g}) s, the plan's duration"
        )
    d = np.asarray(direction, dtype=float).reshape(-1)
    if d.shape != (2,) or not np.all(np.isfinite(d)) or np.hypot(*d) == 0.0:
        raise PlannerError(f"direction={direction!r} must be a non-zero (x, y) pair")
    d = d / np.hypot(*d)
    half = 0.5 * np.asarray(plan.sole_size, dtype=float) - sole_margin
    if np.any(half < 0.0):
        raise PlannerError(
            f"sole_margin={sole_margin} m exceeds the sole's half size "
            f"{0.5 * np.asarray(plan.sole_size)} m"
        )

    omega = plan.omega
    s = plan.sample(start)
    xi0 = s.com_position[:2] + s.com_velocity[:2] / omega
    weights, contacts = _segments(plan, start, omega)
    # CMP widening: its discounted weight over [start, start + cmp_duration].
    cmp_weight = cmp_margin * (1.0 - math.exp(-omega * cmp_duration))
    push_weight = (1.0 - math.exp(-omega * duration)) / (mass * omega**2)

    footholds = np.array(plan.footholds_xy, dtype=float)
    free = np.zeros(len(footholds), bool)
    if adapt_footholds:
        for i, f in enumerate(plan.footsteps):
            free[i] = i >= 2 and f.t_start >= start + reaction - 1e-9
    slack = np.full(2, np.inf)
    force = np.inf
    axis_at = 0
    for a in range(2):
        if abs(d[a]) < 1e-12:
            continue
        sign = 1.0 if d[a] > 0 else -1.0
        if free.any():
            footholds[:, a] = _best_footholds(plan, a, sign, weights, contacts, free, half[a])
        edge = _discounted_edge(plan, a, sign, weights, contacts, footholds[:, a], half[a])
        slack[a] = sign * (edge - xi0[a]) + cmp_weight
        f_a = max(slack[a], 0.0) / (abs(d[a]) * push_weight)
        if f_a < force:
            force, axis_at = f_a, a
    return PushCapacity(
        force=float(force),
        impulse=float(force * duration),
        start=start,
        duration=duration,
        direction=d,
        adapted=bool(free.any()),
        limiting_axis=axis_at,
        dcm=xi0,
        slack=slack,
        footholds=footholds,
        mass=mass,
    )


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise PlannerError(f"{name}={value!r} must be a finite number > 0")
    return value


def _segments(plan: Plan, start: float, omega: float) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Discounted weights of the time segments from ``start`` on (the last to infinity)
    and, per segment, the footholds (indices) in contact."""
    steps = plan.footsteps
    cuts = sorted({start, *(t for f in steps for t in (f.t_start, f.t_end) if t > start)})
    cuts = [t for t in cuts if t <= plan.duration]
    weights, contacts = [], []
    for k, t0 in enumerate(cuts):
        t1 = cuts[k + 1] if k + 1 < len(cuts) else math.inf
        mid = t0 + 0.5 * (min(t1, plan.duration + 1.0) - t0)
        # The plan's last contacts stand forever after its end.
        on = tuple(i for i, f in enumerate(steps)
                   if f.t_start <= mid < f.t_end or (t1 == math.inf and f.t_end >= plan.duration))
        if not on:
            raise PlannerError(f"the plan has no foot on the ground at t = {mid:.3f} s")
        w = math.exp(-omega * (t0 - start)) - (0.0 if t1 == math.inf
                                                else math.exp(-omega * (t1 - start)))
        weights.append(w)
        contacts.append(on)
    return np.array(weights), contacts


def _extreme(plan: Plan, a: int, sign: float, on: tuple[int, ...]) -> int:
    """The foothold of ``on`` whose sole edge lies furthest along ``sign`` on axis ``a``
    (by the plan's footholds: laterally the left or right foot, forward the one ahead)."""
    if len(on) == 1:
        return on[0]
    if a == 1:
        side = Side.LEFT if sign > 0 else Side.RIGHT
        pick = [i for i in on if plan.footsteps[i].side is side]
        if pick:
            return pick[0]
    f = plan.footholds_xy
    return max(on, key=lambda i: sign * f[i, a])


def _discounted_edge(plan, a, sign, weights, contacts, f_a, half_a) -> float:
    return float(sum(w * (f_a[_extreme(plan, a, sign, on)] + sign * half_a)
                     for w, on in zip(weights, contacts, strict=True)))


def _best_footholds(plan, a, sign, weights, contacts, free, half_a) -> np.ndarray:
    """The footholds (axis a) within the reachable-step box that push the discounted
    support edge furthest along ``sign``: a linear programme."""
    from scipy.optimize import linprog

    f0 = np.asarray(plan.footholds_xy, dtype=float)[:, a]
    idx = np.flatnonzero(free)
    col = {int(i): c for c, i in enumerate(idx)}
    cost = np.zeros(len(idx))
    for w, on in zip(weights, contacts, strict=True):
        i = _extreme(plan, a, sign, on)
        if i in col:
            cost[col[i]] -= sign * w
    gait = plan.gait
    rows, bounds = [], []  # rows @ free <= bounds

    def diff(i: int, j: int, low: float, high: float) -> None:
        # low <= f[i] - f[j] <= high, with fixed footholds moved to the bounds.
        row = np.zeros(len(idx))
        shift = 0.0
        for k, coef in ((i, 1.0), (j, -1.0)):
            if k in col:
                row[col[k]] += coef
            else:
                shift += coef * f0[k]
        if not row.any():
            return
        if math.isfinite(high):
            rows.append(row)
            bounds.append(high - shift)
        if math.isfinite(low):
            rows.append(-row)
            bounds.append(shift - low)

    for i in range(2, len(f0)):
        if a == 0:
            diff(i, i - 1, gait.step_length_min, gait.step_length_max)
        elif plan.footsteps[i].side is Side.LEFT:
            diff(i, i - 1, gait.step_width_min, gait.step_width_max)
        else:
            diff(i, i - 1, -gait.step_width_max, -gait.step_width_min)
    if a == 0:
        # Keep the feet's order along the push where they share a double support, so
        # that the edge used above is the hull's.
        for on in contacts:
            if len(on) == 2:
                i = _extreme(plan, a, sign, on)
                j = on[0] if on[1] == i else on[1]
                if sign > 0:
                    diff(i, j, 0.0, np.inf)
                else:
                    diff(j, i, 0.0, np.inf)
    res = linprog(
        cost,
        A_ub=np.array(rows) if rows else None,
        b_ub=np.array(bounds) if rows else None,
        bounds=[(None, None)] * len(idx),
        method="highs",
    )
    if res.status != 0:
        raise PlannerError(f"the footholds' linear programme failed: {res.message}")
    out = f0.copy()
    out[idx] = res.x
    return out
