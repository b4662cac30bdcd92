"""The whole-body MPC: iLQG over a short horizon that tracks a `planner.Plan` with torques.

Every ``replan_period`` seconds the controller re-solves, from the measured state, a
shooting problem of ``horizon / knot_dt`` knots whose contact sets, CoM, swing-foot and
torso references come from the plan; it warm-starts from the previous solution shifted
in time and runs at most ``iterations`` iLQG iterations. Between re-solves (at the
simulator rate) it applies the Riccati policy::

    u(t) = u*_j + K_j (x(t) ⊖ x*(t)),   clipped to the effort limits,

with ``x*(t)`` interpolated on the manifold between the predicted knots. The cost is
the paper's whole-body cost (section II.B); its weights are data (`MPCWeights`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
import pinocchio as pin

from ._costs import (
    CoMPositionResidual,
    CoMVelocityResidual,
    ControlResidual,
    CostModel,
    CostTerm,
    FramePositionResidual,
    FrameVelocityResidual,
    FrameVerticalResidual,
    JointVelocityResidual,
    Quadratic,
    RelativeOrientationResidual,
    SmoothAbs,
    StateResidual,
)
from ._errors import WBCError
from ._multibody import ContactSet, ContactStage, DynamicsSettings, MultibodyDynamics
from ._solver import Problem, Result, SolverSettings, Status, shift, solve

try:
    from robots import Side
except ImportError:  # pragma: no cover
    Side = None

_log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, kw_only=True)
class MPCWeights:
    """Weights of the whole-body cost (section II.B of the paper), per term.

    Running terms are multiplied by the knot spacing (Euler convention); the terminal
    knot uses the same weights times ``terminal_scale``.
    """

    com_position: float = 1e3  # CoM x, y, z tracking (smooth-abs) [1/m²]
    com_velocity: float = 1e1  # CoM velocity tracking [s²/m²]
    swing_foot_position: float = 1e4  # swing sole position tracking (smooth-abs)
    swing_foot_velocity: float = 1e1  # swing sole velocity tracking
    torque: float = 1e-3  # joint torques [1/(N m)²]
    joint_velocity: float = 1e-1  # joint velocities
    pelvis_angular_velocity: float = 1e0
    torso_vertical_velocity: float = 1e0
    foot_yaw_rate: float = 1e0
    alignment: float = 1e2  # pelvis-torso and pelvis-feet relative orientation
    vertical: float = 1e2  # torso and feet z axes vertical
    torso_height: float = 1e2
    posture: float = 1e0  # state regularization towards the standing pose
    terminal_scale: float = 10.0
    smooth_abs_p: float = 0.01  # [m] transition of the smooth-abs activation

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise WBCError(f"MPC weight {f.name} must be a finite number >= 0, got {value!r}")
        if self.smooth_abs_p <= 0:
            raise WBCError(f"smooth_abs_p must be > 0, got {self.smooth_abs_p}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class MPCSettings:
    """Receding-horizon settings.

    Attributes:
        horizon: prediction horizon. [s]
        knot_dt: knot spacing. [s]
        replan_period: simulated time between two re-solves (a multiple of the
            simulator step; at most ``knot_dt``). [s]
        iterations: iLQG iterations per re-solve (warm-started).
        initial_iterations: iterations of the first solve, at `reset`.
        max_solve_time: wall-time budget of one re-solve. [s]
        touchdown_height: a foot the plan puts on the ground but that is still higher
            than this is treated as swinging (late touch-down). [m]
        weights: the cost weights.
        dynamics: contact model of the prediction.
        posture_weights: per-component weights of the state regularization
            (ndx,), or None for the default (base orientation and joints).
    """

    horizon: float = 0.4  # [s]
    knot_dt: float = 0.02  # [s]
    replan_period: float = 0.02  # [s]
    iterations: int = 1
    initial_iterations: int = 20
    max_solve_time: float = math.inf  # [s]
    touchdown_height: float = 0.02  # [m]
    weights: MPCWeights = dataclasses.field(default_factory=MPCWeights)
    dynamics: DynamicsSettings = dataclasses.field(
        default_factory=lambda: DynamicsSettings(baumgarte_kp=0.0, baumgarte_kd=25.0)
    )

    def __post_init__(self) -> None:
        for name in ("horizon", "knot_dt", "replan_period", "max_solve_time", "touchdown_height"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0):
                raise WBCError(f"MPC {name} must be > 0, got {value!r}")
        n = self.horizon / self.knot_dt
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise WBCError(
                f"MPC horizon={self.horizon} s must be a whole multiple of knot_dt={self.knot_dt} s"
            )
        if self.replan_period > self.knot_dt + 1e-12:
            raise WBCError(
                f"replan_period={self.replan_period} s must not exceed knot_dt={self.knot_dt} s"
            )
        for name in ("iterations", "initial_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise WBCError(f"MPC {name} must be an integer >= 1, got {value!r}")

    @property
    def knots(self) -> int:
        return round(self.horizon / self.knot_dt)


@dataclasses.dataclass
class MPCStats:
    """Counters and wall times of a controller's life (for benchmarks and reports)."""

    solves: int = 0
    failures: int = 0
    iterations: int = 0
    solve_time: float = 0.0  # [s] total wall time in `solve`
    linearization_time: float = 0.0  # [s] part of it spent in calc_diff
    policy_time: float = 0.0  # [s] feedback evaluations between solves
    late_touchdowns: int = 0


class _Knot:
    """The cost terms of one knot, with handles to update their references."""

    def __init__(self, robot, dyn: MultibodyDynamics, w: MPCWeights, x_ref, posture_w, terminal):
        model = robot.model
        scale = w.terminal_scale if terminal else 1.0
        sa = SmoothAbs(w.smooth_abs_p)
        base = model.getFrameId(robot.base_frame)
        torso = model.getFrameId(robot.torso_frame)
        soles = {f.side: f.frame_id for f in robot.feet}
        self.com = CostTerm("com", CoMPositionResidual(), scale * w.com_position, sa)
        self.com_vel = CostTerm("com_vel", CoMVelocityResidual(), scale * w.com_velocity)
        self.foot_pos = {
            s: CostTerm(
                f"{s.value}_foot", FramePositionResidual(fid), 0.0, SmoothAbs(w.smooth_abs_p)
            )
            for s, fid in soles.items()
        }
        self.foot_vel = {
            s: CostTerm(f"{s.value}_foot_vel", FrameVelocityResidual(fid), 0.0)
            for s, fid in soles.items()
        }
        self.swing_w = (scale * w.swing_foot_position, scale * w.swing_foot_velocity)
        torso_h = float(robot.sole_placements(robot.q_standing)[Side.LEFT].translation[2])
        data = model.createData()
        pin.framesForwardKinematics(model, data, robot.q_standing)
        torso_h = float(data.oMf[torso].translation[2])
        self.torso_height = CostTerm(
            "torso_height",
            FramePositionResidual(torso, [torso_h], axes=(2,)),
            scale * w.torso_height,
        )
        terms = [
            self.com,
            self.com_vel,
            *self.foot_pos.values(),
            *self.foot_vel.values(),
            CostTerm("joint_vel", JointVelocityResidual(model.nv), scale * w.joint_velocity),
            CostTerm(
                "pelvis_ang_vel",
                FrameVelocityResidual(base, components=(3, 4, 5)),
                scale * w.pelvis_angular_velocity,
            ),
            CostTerm(
                "torso_vz",
                FrameVelocityResidual(torso, components=(2,)),
                scale * w.torso_vertical_velocity,
            ),
            *[
                CostTerm(
                    f"{s.value}_yaw_rate",
                    FrameVelocityResidual(fid, components=(5,)),
                    scale * w.foot_yaw_rate,
                )
                for s, fid in soles.items()
            ],
            CostTerm("align_torso", RelativeOrientationResidual(base, torso), scale * w.alignment),
            *[
                CostTerm(
                    f"align_{s.value}", RelativeOrientationResidual(base, fid), scale * w.alignment
                )
                for s, fid in soles.items()
            ],
            CostTerm("torso_vertical", FrameVerticalResidual(torso), scale * w.vertical),
            *[
                CostTerm(f"{s.value}_vertical", FrameVerticalResidual(fid), scale * w.vertical)
                for s, fid in soles.items()
            ],
            self.torso_height,
            CostTerm(
                "posture", StateResidual(dyn.state, x_ref), scale * w.posture, Quadratic(posture_w)
            ),
        ]
        if not terminal:
            terms.append(CostTerm("torque", ControlResidual(robot.nu), w.torque))
        self.costs = CostModel(terms)

    def set_references(self, sample, swinging: frozenset) -> None:
        c = self.com.residual.reference
        c[:2] = sample.com_position[:2]
        c[2] = sample.com_position[2]
        self.com_vel.residual.reference[:] = sample.com_velocity
        for side in self.foot_pos:
            foot = sample.feet[side]
            on = side in swinging
            self.foot_pos[side].weight = self.swing_w[0] if on else 0.0
            self.foot_vel[side].weight = self.swing_w[1] if on else 0.0
            if on:
                self.foot_pos[side].residual.reference[:] = foot.position
                self.foot_vel[side].residual.reference[:] = foot.velocity


class MPC:
    """Whole-body iLQG MPC tracking a plan: a controller ``(t, q, v) -> tau``.

    Args:
        robot: the `robots.Robot` (its model is the prediction model).
        plan: a `planner.Plan` (anything with ``sample(t)`` giving ``com_position``,
            ``com_velocity``, ``contacts``, ``feet[side].position/velocity``).
        settings: `MPCSettings`.

    The plan's time 0 is the episode's time 0. After the plan ends the controller
    keeps tracking its last sample (standing).
    """

    def __init__(self, robot, plan, settings: MPCSettings | None = None) -> None:
        self.robot = robot
        self.plan = plan
        self.settings = s = settings or MPCSettings()
        self.dynamics = dyn = MultibodyDynamics(robot, s.dynamics)
        self.state = dyn.state
        nv = robot.nv
        x_ref = np.concatenate([robot.q_standing, np.zeros(nv)])
        posture_w = np.concatenate(
            [[0.0] * 3, [10.0] * 3, [1.0] * (nv - 6), [1.0] * 6, [0.1] * (nv - 6)]
        )
        self._contacts_cache: dict[frozenset, ContactSet] = {}
        both = ContactSet.at(robot, robot.q_standing, (Side.LEFT, Side.RIGHT))
        self._knots = [
            _Knot(robot, dyn, s.weights, x_ref, posture_w, terminal=False) for _ in range(s.knots)
        ]
        self._terminal = _Knot(robot, dyn, s.weights, x_ref, posture_w, terminal=True)
        running = [ContactStage(dyn, k.costs, both, dt=s.knot_dt) for k in self._knots]
        terminal = ContactStage(dyn, self._terminal.costs, both, terminal=True)
        self._stages = [*running, terminal]
        self.problem = Problem(np.concatenate([robot.q_standing, np.zeros(nv)]), running, terminal)
        self._solver = SolverSettings(max_iterations=s.iterations, max_time=s.max_solve_time)
        self._solver_init = SolverSettings(max_iterations=s.initial_iterations)
        self.result: Result | None = None
        self.stats = MPCStats()
        self._t_solve = -math.inf
        self._x = np.zeros(robot.nq + nv)
        self._xi = np.zeros(robot.nq + nv)
        self._dx = np.zeros(2 * nv)
        self._u = np.zeros(robot.nu)
        self._data = robot.model.createData()
        self._sim_dt = 1e-3
        self._wrap_linearization()

    # -------------------------------------------------------------- instrumentation
    def _wrap_linearization(self) -> None:
        problem, stats = self.problem, self.stats
        inner = problem.calc_diff

        def timed(xs, us):
            t0 = time.perf_counter()
            inner(xs, us)
            stats.linearization_time += time.perf_counter() - t0

        problem.calc_diff = timed

    # -------------------------------------------------------------- controller API
    def set_dt(self, dt: float) -> None:
        self._sim_dt = float(dt)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """First solve from the measured state at time ``t`` (many iterations, cold start)."""
        x = self._x
        x[: self.robot.nq], x[self.robot.nq :] = q, v
        self._update_references(t, q)
        self.problem.set_x0(x)
        us0 = np.tile(
            self.dynamics.quasi_static(x, self._stages[0].contacts), (self.settings.knots, 1)
        )
        self.result = self._solve(us0, None, self._solver_init)
        self._t_solve = t

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        s = self.settings
        if self.result is None:
            self.reset(t, q, v)
        elif t - self._t_solve >= s.replan_period - 0.5 * self._sim_dt:
            self._replan(t, q, v)
        return self._policy(t, q, v)

    # -------------------------------------------------------------- internals
    def _contact_set(self, sides: frozenset, sample) -> ContactSet:
        key = sides
        cs = self._contacts_cache.get(key)
        if cs is None or self.settings.dynamics.baumgarte_kp > 0:
            placements = {}
            for side in (Side.LEFT, Side.RIGHT):
                if side in sides:
                    placements[side] = pin.SE3(np.eye(3), np.asarray(sample.feet[side].position))
            cs = ContactSet(placements)
            self._contacts_cache[key] = cs
        return cs

    def _update_references(self, t: float, q: np.ndarray) -> None:
        s = self.settings
        model, data = self.robot.model, self._data
        pin.framesForwardKinematics(model, data, q)
        # Late touch-down: a foot planned on the ground but still in the air at the
        # measured state swings on (towards its foothold) for the first knots.
        late = set()
        sample0 = self.plan.sample(t)
        for side in sample0.contacts:
            fid = self.robot.foot(side).frame_id
            if data.oMf[fid].translation[2] > self.plan.ground_height + s.touchdown_height:
                late.add(side)
        if late:
            self.stats.late_touchdowns += 1
        for k, (knot, stage) in enumerate(
            zip([*self._knots, self._terminal], self._stages, strict=True)
        ):
            sample = self.plan.sample(t + k * s.knot_dt)
            contacts = frozenset(sample.contacts)
            if late and k < 2:
                contacts = contacts - late
            if not contacts:  # never predict a flight phase: keep the planned stance foot
                contacts = frozenset(sample.contacts) or frozenset({Side.LEFT, Side.RIGHT})
            swinging = frozenset(Side) - contacts
            knot.set_references(sample, swinging)
            stage.set_contacts(self._contact_set(contacts, sample))

    def _solve(self, us_init, warm, settings: SolverSettings) -> Result:
        stats = self.stats
        t0 = time.perf_counter()
        if warm is None:
            result = solve(self.problem, None, us_init, settings)
        else:
            result = solve(self.problem, warm, settings=settings)
        stats.solve_time += time.perf_counter() - t0
        stats.solves += 1
        stats.iterations += result.iterations
        return result

    def _replan(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        s = self.settings
        x = self._x
        x[: self.robot.nq], x[self.robot.nq :] = q, v
        steps = max(0, min(self.settings.knots, round((t - self._t_solve) / s.knot_dt)))
        warm = shift(self.result, steps) if steps > 0 else shift(self.result, 0)
        self._update_references(t, q)
        self.problem.set_x0(x)
        try:
            result = self._solve(None, warm, self._solver)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
            _log.warning("MPC solve failed at t=%.3f s (%s); keeping the previous policy", t, e)
            self.stats.failures += 1
            return
        if result.status is Status.NO_DESCENT or not np.isfinite(result.cost):
            self.stats.failures += 1
            if not np.all(np.isfinite(result.us)):
                return
        self.result = result
        self._t_solve = t

    def _policy(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        r, s = self.result, self.settings
        nq = self.robot.nq
        x = self._x
        x[:nq], x[nq:] = q, v
        tau_k = (t - self._t_solve) / s.knot_dt
        j = min(int(tau_k), r.horizon - 1)
        frac = min(max(tau_k - j, 0.0), 1.0)
        # Nominal state between knots j and j + 1, on the manifold.
        dxk = self.state.difference(r.xs[j], r.xs[j + 1])
        xi = self.state.integrate(r.xs[j], frac * dxk)
        dx = self.state.difference(xi, x)
        u = np.add(r.us[j], r.K[j] @ dx, out=self._u)
        np.clip(u, r.u_lower[j], r.u_upper[j], out=u)
        self.stats.policy_time += time.perf_counter() - t0
        return u.copy()
