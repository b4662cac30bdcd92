"""The whole-body MPC: iLQG over a short horizon that tracks a `planner.Plan` with torques.

Every ``replan_period`` seconds the controller re-solves, from the measured state, a
shooting problem of ``horizon / knot_dt`` knots whose contact sets, CoM, swing-foot and
torso references come from the plan; it warm-starts from the previous solution shifted
in time and runs at most ``iterations`` iLQG iterations. Between re-solves (at the
simulator rate) it applies the Riccati policy::

    u(t) = u*_j + K_j (x(t) ⊖ x*(t)),   clipped to the effort limits,

with ``x*(t)`` interpolated on the manifold between the predicted knots. The cost is
the paper's whole-body cost (section II.B); its weights are data (`WholeBodyWeights`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import types
from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin

from robots import Side

from ._errors import WBCError
from ._multibody import ContactSet, ContactStage, DynamicsSettings, MultibodyDynamics
from ._solver import Problem, Result, SolverSettings, Status, shift, solve
from ._wholebody import CONTACT_CONSTRAINTS, WholeBodyWeights, whole_body_costs

_log = logging.getLogger(__name__)


#: Default whole-body weights of the MPC: the paper's terms, plus a CoP-in-sole,
#: unilateral and friction penalty on the predicted contact wrenches, without which the
#: rigid 6D contact model believes a foot can pull or hold any ankle torque (found on
#: G1 in PyBullet: without it the feet roll as soon as the weight shifts), and a torque
#: regularization of 1e-2 (with 1e-4 the predicted torques and contact forces alternated
#: from knot to knot after each lift-off, and the feet slipped on low friction).
MPC_WEIGHTS = WholeBodyWeights(wrench=1.0, torque=1e-2)

#: G1 (``robots.load("g1")``), on which `MPC_WEIGHTS` were tuned: its total mass [kg] and
#: standing CoM height [m], to the last bit, so that `default_weights` rescales by them
#: without loading G1 (and G1 itself gets `MPC_WEIGHTS` exactly; tested against the URDF).
_REFERENCE_MASS = 33.34114202  # [kg]
_REFERENCE_COM_HEIGHT = 0.6792725320628171  # [m]


def default_weights(robot) -> WholeBodyWeights:
    """`MPC_WEIGHTS` sized for ``robot`` (anything with ``mass`` [kg] and ``com_height`` [m]).

    The torque weight is scaled by ``(m g h of G1 / m g h)²`` and the contact-wrench
    weight by ``(m g of G1 / m g)²``, so that torques and forces of the same size relative
    to the robot cost the same as on G1 (the other terms are in metres and radians).
    With G1's weights unchanged Talos, 2.7 times heavier, fell at 1.4 s while stepping
    in place; rescaled, it walks the 10 s profile. G1 gets `MPC_WEIGHTS` exactly.
    """
    weight = robot.mass / _REFERENCE_MASS
    moment = weight * robot.com_height / _REFERENCE_COM_HEIGHT
    return dataclasses.replace(
        MPC_WEIGHTS,
        torque=MPC_WEIGHTS.torque / moment**2,
        wrench=MPC_WEIGHTS.wrench / weight**2,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class MPCSettings:
    """Receding-horizon settings.

    Attributes:
        horizon: prediction horizon. [s]
        knot_dt: knot spacing. [s]
        replan_period: simulated time between two re-solves (a multiple of the
            simulator step; at most ``knot_dt``). [s]
        iterations: iLQG iterations per re-solve (warm-started).
        multiple_shooting: warm-start each re-solve from the shifted prediction's states
            as shooting nodes (gaps allowed, closed by the line search: FDDP) instead of
            rolling the shifted policy out from the measured state. No re-solve then
            diverges; with one iteration the closed loop is weaker than the default
            (measured: five walks the single-shooting default holds fall), with three it
            walks G1's β = γ = 0 plan at 0.5 m/s that single shooting falls with 1–8
            iterations (docs/DESIGN.md).
        hold_tail: the knots the shift appends at the horizon's end start from the
            torques that hold their node still on its contacts (quasi-static), and their
            next node is rolled out with them, instead of repeating the last control and
            node. Repeated, the gap each shift left at the last knot (largest component
            6.3 in the median, a velocity; G1 at 1.0 m/s) made most full steps of the
            multiple-shooting line search diverge at the horizon's end: 2.8 trials per
            iteration, 37 % of the full steps accepted; held, 1.2 trials and 88 %
            (docs/DESIGN.md, "Issue 14, twelfth session").
        initial_iterations: iterations of the first solve, at `reset`.
        max_solve_time: wall-time budget of one re-solve. [s]
        regularization: floor of the iLQG's regularization: one warm iteration per
            tick with a tiny regularization takes steps the next tick cannot undo.
        touchdown_height: a foot the plan puts on the ground but that is still higher
            than this is treated as swinging (late touch-down). [m]
        weights: the cost weights; None: `default_weights` of the robot (`MPC_WEIGHTS`
            rescaled to its size).
        weight_overrides: ``{WholeBodyWeights field: value}`` put over ``weights`` (or over
            the robot's defaults when ``weights`` is None): a scenario's
            ``[controller_settings.weights]`` table, robot-independent.
        dynamics: contact model of the prediction. The default Baumgarte gains make the
            contact error deadbeat at the 20 ms knots (``kd = 1 / knot_dt``, critically
            damped ``kp = kd² / 4``, towards the planned foothold): with a velocity gain
            only (25 /s) a sole in contact kept half its velocity per knot and drifted, a
            foot landing in the air stayed there, and the prediction fell apart at the
            first walking step even on its own model.
        locked_joints: joints the prediction model holds rigid (they get joint PD +
            gravity compensation at the simulator rate instead). None: every joint whose
            name contains one of `ARM_JOINT_WORDS` (the arms: their light links make the
            prediction's 20 ms steps unstable and they barely matter for the LIPM).
        locked_kp, locked_kd: PD gains of the locked joints, capped per joint so that
            explicit 1 ms steps stay stable (``kd <= 0.5 m_jj / dt``, ``kp <= kd² / m_jj``),
            computed implicitly where the coupled arm needs it (`locked_damping_filter`).
            The defaults leave G1's shoulders and elbows at 6-29 N m/rad, far softer than
            the rigid arms the prediction assumes: at 1.0 m/s the arms swung and every
            walk fell; ``500, 10`` holds them (the 1.0 m/s walks). The defaults are kept
            for the walks and tunings measured with them.
        ankle_torque_scale: if set, the prediction bounds the ankle pitch / roll torques
            to this fraction of what the sole can transmit (m g times half its length /
            width), a crude stand-in for the CoP limit; None keeps the effort limits.
        contact_constraints: how the prediction's contact wrenches are kept in the
            sole's CoP box, unilateral and in the friction pyramid: ``"penalty"`` (a
            quadratic penalty of weight ``weights.wrench``) or ``"augmented_lagrangian"``
            (penalty ``weights.wrench`` plus one multiplier per inequality and knot,
            stepped after every re-solve at the solution and shifted with the warm
            start, so that the constraints are met exactly once they settle).
        multiplier_cap: upper bound of the scaled multipliers λ/ρ. [N, N m]
        contact_anchor: where the prediction's contact stabilization holds a sole:
            ``"plan"`` (at its planned foothold, flat) or ``"measured"`` (a sole in
            stance at the measured state is held at its measured placement for the rest
            of that stance; later stances at the plan's footholds).
        posture_weights: per-component weights of the ``state`` regularization (its
            weight is 0 by default), one per tangent coordinate of the prediction
            model's state (2 nv: base position, base orientation, joints, then their
            velocities), or None for the default (0 on the base position, 10 on its
            orientation, 1 on the joints and the base velocities, 0.1 on the joint
            velocities).
        feedback_taps: the policy applies the mean of the Riccati feedback ``K dx`` of
            its last ``feedback_taps`` calls (one per simulator step); 1 applies it as it
            is. Two taps cancel a period-2 oscillation at the simulator's rate: the
            feedback on the stiff contacts of a double support chattered there at
            1.0 m/s (G1, 1 kHz: the knee torque alternating by 7 N m and the feet's
            normal forces by 100-200 N from one millisecond to the next). Off by
            default: it did not make those walks more robust (docs/DESIGN.md, "Issue
            14, eighth session").
    """

    horizon: float = 0.4  # [s]
    knot_dt: float = 0.02  # [s]
    replan_period: float = 0.02  # [s]
    iterations: int = 1
    multiple_shooting: bool = False
    hold_tail: bool = False
    initial_iterations: int = 20
    max_solve_time: float = math.inf  # [s]
    regularization: float = 1e-4  # smallest Q_uu regularization of the iLQG
    touchdown_height: float = 0.02  # [m]
    weights: WholeBodyWeights | None = None
    weight_overrides: Mapping[str, float] | None = None
    locked_joints: tuple[str, ...] | None = None
    ankle_torque_scale: float | None = None
    contact_constraints: str = "penalty"
    multiplier_cap: float = 1e3
    contact_anchor: str = "plan"
    posture_weights: tuple[float, ...] | None = None
    feedback_taps: int = 1
    locked_kp: float = 40.0  # [N m/rad]
    locked_kd: float = 1.0  # [N m s/rad], capped per joint for stability at the sim rate
    dynamics: DynamicsSettings = dataclasses.field(
        default_factory=lambda: DynamicsSettings(baumgarte_kp=625.0, baumgarte_kd=50.0)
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
        if self.hold_tail and not self.multiple_shooting:
            raise WBCError("MPC hold_tail needs multiple_shooting (it shapes the shooting nodes)")
        if self.contact_constraints not in CONTACT_CONSTRAINTS:
            raise WBCError(
                f"MPC contact_constraints must be one of {', '.join(CONTACT_CONSTRAINTS)}, "
                f"got {self.contact_constraints!r}"
            )
        if self.posture_weights is not None:
            w = np.asarray(self.posture_weights, dtype=float)
            if w.ndim != 1 or not np.all(np.isfinite(w) & (w >= 0)):
                raise WBCError(
                    f"MPC posture_weights must be finite weights >= 0, got {self.posture_weights!r}"
                )
        if self.contact_anchor not in ("plan", "measured"):
            raise WBCError(
                f"MPC contact_anchor must be one of plan, measured, got {self.contact_anchor!r}"
            )
        if not self.multiplier_cap > 0:
            raise WBCError(f"MPC multiplier_cap must be > 0, got {self.multiplier_cap!r}")
        for name in ("iterations", "initial_iterations", "feedback_taps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise WBCError(f"MPC {name} must be an integer >= 1, got {value!r}")
        if self.weight_overrides is not None:
            if not isinstance(self.weight_overrides, Mapping):
                raise WBCError(
                    "MPC weight_overrides must map WholeBodyWeights fields to values, "
                    f"got {self.weight_overrides!r}"
                )
            valid = [f.name for f in dataclasses.fields(WholeBodyWeights)]
            unknown = sorted(set(self.weight_overrides) - set(valid))
            if unknown:
                raise WBCError(
                    f"MPC weight_overrides: unknown whole-body weight {unknown[0]!r}; "
                    f"valid: {', '.join(valid)}"
                )
            WholeBodyWeights(**self.weight_overrides)  # the values' checks
            object.__setattr__(
                self, "weight_overrides", types.MappingProxyType(dict(self.weight_overrides))
            )

    def __getstate__(self) -> dict[str, Any]:
        # A mappingproxy does not pickle; process pools and Dask send settings to workers.
        state = dict(self.__dict__)
        if state.get("weight_overrides") is not None:
            state["weight_overrides"] = dict(state["weight_overrides"])
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        if self.weight_overrides is not None:
            object.__setattr__(
                self, "weight_overrides", types.MappingProxyType(dict(self.weight_overrides))
            )

    @property
    def knots(self) -> int:
        return round(self.horizon / self.knot_dt)

    def resolve_weights(self, robot) -> WholeBodyWeights:
        """The whole-body weights an MPC on ``robot`` runs with: ``weights`` (or the
        robot's `default_weights`) with ``weight_overrides`` put over them."""
        weights = self.weights if self.weights is not None else default_weights(robot)
        if self.weight_overrides:
            weights = dataclasses.replace(weights, **self.weight_overrides)
        return weights


#: Words that mark a joint as an arm joint (locked by default in the prediction model).
ARM_JOINT_WORDS: tuple[str, ...] = ("shoulder", "elbow", "wrist", "arm", "gripper", "hand", "head")


def default_locked_joints(robot) -> tuple[str, ...]:
    """The arm (and head) joints of ``robot``, by name."""
    return tuple(n for n in robot.joint_names if any(w in n for w in ARM_JOINT_WORDS))


@dataclasses.dataclass
class MPCStats:
    """Counters and wall times of a controller's life (for benchmarks and reports)."""

    solves: int = 0
    failures: int = 0
    iterations: int = 0
    solve_time: float = 0.0  # [s] total wall time in `solve`
    linearization_time: float = 0.0  # [s] part of it spent in calc_diff
    policy_time: float = 0.0  # [s] feedback evaluations between solves
    reset_time: float = 0.0  # [s] the part of solve_time spent at `MPC.reset` (first solves)
    reset_linearization_time: float = 0.0  # [s] the part of linearization_time there
    reset_solves: int = 0  # the part of solves there
    late_touchdowns: int = 0
    stranded: int = 0  # multiple-shooting re-solves that accepted no step (see `MPC`)
    failure_run: int = 0  # consecutive failed re-solves up to now
    longest_failure_run: int = 0  # the longest such run

    def count(self, failed: bool) -> None:
        """Record the outcome of one re-solve."""
        if failed:
            self.failures += 1
            self.failure_run += 1
            self.longest_failure_run = max(self.longest_failure_run, self.failure_run)
        else:
            self.failure_run = 0


class _Knot:
    """One knot's whole-body cost, with handles to switch the swing-foot terms."""

    def __init__(
        self,
        dyn: MultibodyDynamics,
        weights: WholeBodyWeights,
        x_ref,
        posture_w,
        terminal: bool,
        contact_constraints: str = "penalty",
    ) -> None:
        self.costs = whole_body_costs(
            dyn,
            weights,
            terminal=terminal,
            state_weights=posture_w,
            x_ref=x_ref,
            contact_constraints=contact_constraints,
        )
        # The augmented Lagrangians of the running knot: (activation, term index, the
        # side whose contact the inequalities belong to, or None).
        self.multipliers = []
        if contact_constraints == "augmented_lagrangian" and not terminal:
            names = [(f"{side.value}_wrench", side) for side in (Side.LEFT, Side.RIGHT)]
            for name, side in [*names, ("joint_limits", None)]:
                term = self.costs[name]
                self.multipliers.append((term.activation, self.costs.terms.index(term), side))
        self._swing_terms = {
            side: [self.costs[f"{side.value}_foot"], self.costs[f"{side.value}_foot_velocity"]]
            for side in (Side.LEFT, Side.RIGHT)
        }
        self._swing_weights = {
            side: [t.weight for t in terms] for side, terms in self._swing_terms.items()
        }
        # The reference arrays, written in place at every re-solve (what `set_references`
        # does, without its per-call checks: the plan's samples have the right shapes).
        self._com_refs = [self.costs[n].residual.reference for n in ("com", "com_velocity")]
        self._dcm = self.costs["dcm"]
        self._swing_refs = {
            side: [t.residual.reference for t in terms] for side, terms in self._swing_terms.items()
        }

    def set_references(self, sample, swinging: frozenset) -> None:
        com, com_velocity = self._com_refs
        com[:] = sample.com_position
        com_velocity[:] = sample.com_velocity
        if self._dcm.weight:
            dcm = self._dcm.residual
            dcm.reference[:] = sample.com_position[:2] + sample.com_velocity[:2] / dcm.omega
        feet = sample.feet
        for side in swinging:
            position, velocity = self._swing_refs[side]
            position[:] = feet[side].position
            velocity[:] = feet[side].velocity
        for side, terms in self._swing_terms.items():
            on = side in swinging
            for term, w in zip(terms, self._swing_weights[side], strict=True):
                term.weight = w if on else 0.0


def _usable(result: Result) -> bool:
    """A solve whose policy can be applied: finite cost, torques, states and gains (a
    rollout that blew up can leave a finite cost of 1e267 with NaN gains)."""
    return bool(
        np.isfinite(result.cost)
        and np.all(np.isfinite(result.us))
        and np.all(np.isfinite(result.xs))
        and np.all(np.isfinite(result.K))
    )


#: The largest eigenvalue of dt M⁻¹ K_d up to which the locked joints' damping stays
#: explicit (see `locked_damping_filter`; explicit damping diverges at 2).
LOCKED_DAMPING_STEP = 1.5


def locked_damping_filter(
    mass_matrix: np.ndarray, dofs: np.ndarray, kd: np.ndarray, dt: float = 1e-3
) -> np.ndarray | None:
    """The implicit form of the locked joints' PD where the explicit one would diverge.

    A joint's own inertia (the per-joint cap on ``m_jj``) is not the inertia its torque
    accelerates: the arm's joints are coupled, and a torque on the elbow also turns the
    wrist. At 1 ms steps the explicit damping of the locked joints, v' = (I − dt M⁻¹ K_d) v
    on the locked block of M⁻¹ (the rest of the robot held), diverges once an eigenvalue
    of dt M⁻¹ K_d passes 2. G1's arms at ``kd = 10`` had 3.0 there (Talos's 2.1): they
    buzzed at the sampling rate against their torque limits (the acceleration changed
    sign at every step, the shoulder-yaw, elbow and wrist torques saturated half the
    time, the wrists moved at 5-6 rad/s RMS), and in MuJoCo that once blew up the
    simulation (docs/DESIGN.md, "Issue 14, eleventh session").

    Past `LOCKED_DAMPING_STEP` the PD torque is computed against the velocity it causes,
    τ = −K_p e − K_d (v + dt M⁻¹ τ), i.e. τ = (I + dt K_d M⁻¹)⁻¹ (−K_p e − K_d v): the
    damped step becomes v' = (I + dt M⁻¹ K_d)⁻¹ v, stable for any gain, with the same
    K_d at the arm's own slow motions. Returns that matrix (I + dt K_d M⁻¹)⁻¹, or None
    where the explicit PD is stable (the default gains: G1 1.0, Talos 0.6; unchanged).
    ``mass_matrix``: the whole symmetric M (nv, nv) at the standing pose.
    """
    step = dt * np.linalg.inv(mass_matrix)[np.ix_(dofs, dofs)]
    largest = float(np.max(np.abs(np.linalg.eigvals(step * kd[None, :]))))
    if largest <= LOCKED_DAMPING_STEP:
        return None
    return np.linalg.inv(np.eye(len(dofs)) + kd[:, None] * step)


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
        self.settings = s = settings or MPCSettings()
        full = self.full_robot = robot.full
        locked = default_locked_joints(full) if s.locked_joints is None else s.locked_joints
        robot = self.robot = full.with_locked_joints(locked)
        self.plan = plan
        self._init_locked(full, robot)
        self.dynamics = dyn = MultibodyDynamics(robot, s.dynamics)
        self.state = dyn.state
        nv = robot.nv
        x_ref = np.concatenate([robot.q_standing, np.zeros(nv)])
        if s.posture_weights is None:
            posture_w = np.concatenate(
                [[0.0] * 3, [10.0] * 3, [1.0] * (nv - 6), [1.0] * 6, [0.1] * (nv - 6)]
            )
        else:
            posture_w = np.asarray(s.posture_weights, dtype=float)
            if posture_w.shape != (2 * nv,):
                raise WBCError(
                    f"MPC posture_weights must have 2 nv = {2 * nv} entries for this "
                    f"prediction model ({len(robot.locked_joints)} joints locked), "
                    f"got {posture_w.size}"
                )
        self.weights = weights = s.resolve_weights(robot)
        self._contacts_cache: dict[frozenset, ContactSet] = {}
        self._samples: dict[float, object] = {}  # plan samples by time (`_sample`)
        self._samples_plan = plan
        self._dxk, self._dxk_of, self._dxk_j = None, None, -1  # `_policy`'s knot difference
        both = ContactSet.at(robot, robot.q_standing, (Side.LEFT, Side.RIGHT))
        self._knots = [
            _Knot(dyn, weights, x_ref, posture_w, False, s.contact_constraints)
            for _ in range(s.knots)
        ]
        self._terminal = _Knot(dyn, weights, x_ref, posture_w, terminal=True)
        running = [ContactStage(dyn, k.costs, both, dt=s.knot_dt) for k in self._knots]
        terminal = ContactStage(dyn, self._terminal.costs, both, terminal=True)
        self._stages = [*running, terminal]
        if s.ankle_torque_scale is not None:
            # The sole can only transmit m g (half extent) about each axis: bound the
            # ankle torques of the prediction to that, times the scale.
            weight = robot.mass * 9.81
            foot = robot.feet[0]
            for i, name in enumerate(robot.joint_names):
                if "ankle_roll" in name:
                    lim = s.ankle_torque_scale * weight * 0.5 * foot.width
                elif "ankle_pitch" in name:
                    lim = s.ankle_torque_scale * weight * 0.5 * foot.length
                else:
                    continue
                for st in running:
                    st.u_lower[i] = max(st.u_lower[i], -lim)
                    st.u_upper[i] = min(st.u_upper[i], lim)
        self.problem = Problem(np.concatenate([robot.q_standing, np.zeros(nv)]), running, terminal)
        self._solver = SolverSettings(
            max_iterations=s.iterations,
            max_time=s.max_solve_time,
            refresh_gains=False,
            reg_init=s.regularization,
            reg_min=s.regularization,
            multiple_shooting=s.multiple_shooting,
        )
        self._solver_init = SolverSettings(max_iterations=s.initial_iterations)
        self.result: Result | None = None
        self._tail_datas = None  # stage data for `_hold_tail`'s rollouts
        self._last_solved: Result | None = None
        self.stats = MPCStats()
        self._t_solve = -math.inf
        self._x = np.zeros(robot.nq + nv)
        self._u = np.zeros(robot.nu)
        # `_policy`'s last feedback terms when they are averaged (``feedback_taps`` > 1).
        self._fb_history = np.zeros((s.feedback_taps, robot.nu)) if s.feedback_taps > 1 else None
        self._fb_count = 0
        self._data = robot.model.createData()
        self._sim_dt = 1e-3
        # The augmented Lagrangian's multiplier steps evaluate the accepted solution in
        # buffers of their own (the solver's stay as it left them).
        self._al = bool(self._knots[0].multipliers)
        self._al_datas = [st.create_data() for st in running] if self._al else []
        self._wrap_linearization()

    def _init_locked(self, full, robot) -> None:
        s = self.settings
        names = list(full.joint_names)
        keep = np.array([names.index(n) for n in robot.joint_names], dtype=int)
        locked = np.array([names.index(n) for n in robot.locked_joints], dtype=int)
        self._keep, self._locked = keep, locked
        self._qi = np.concatenate([np.arange(7), 7 + keep])
        self._vi = np.concatenate([np.arange(6), 6 + keep])
        self._lq, self._lv = 7 + locked, 6 + locked
        self._q_lock = np.array(full.q_standing[self._lq])
        fdata = full.model.createData()
        M = pin.crba(full.model, fdata, np.asarray(full.q_standing))
        M = np.triu(M) + np.triu(M, 1).T  # CRBA fills the upper half
        m_jj = np.diag(M)[self._lv]
        # Critically damped where possible, and never so stiff that explicit 1 ms steps
        # of these light links oscillate (Kd dt / m < 0.5).
        kd = np.minimum(s.locked_kd, 0.5 * m_jj / 1e-3)
        self._kp = np.minimum(s.locked_kp, kd**2 / (4 * m_jj) * 4)
        self._kd = kd
        self._pd_filter = locked_damping_filter(M, self._lv, kd)
        self._fdata = fdata
        self._locked_upper = np.array(full.effort_limit, dtype=float)[self._locked]
        self._locked_lower = -self._locked_upper
        self._zero_v = np.zeros(full.nv)
        self._tau = np.zeros(full.nu)

    def _locked_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        g = pin.computeGeneralizedGravity(self.full_robot.model, self._fdata, q)
        pd = self._kp * (self._q_lock - q[self._lq]) - self._kd * v[self._lv]
        if self._pd_filter is not None:
            pd = self._pd_filter @ pd
        tau = g[self._lv] + pd
        np.maximum(tau, self._locked_lower, out=tau)
        return np.minimum(tau, self._locked_upper, out=tau)

    # -------------------------------------------------------------- instrumentation
    def _wrap_linearization(self) -> None:
        # Per stage: the solver linearizes some stages during its rollout, not only in
        # `Problem.calc_diff`.
        stats = self.stats

        def timed(inner):
            def calc_diff(data, x, u):
                t0 = time.perf_counter()
                inner(data, x, u)
                stats.linearization_time += time.perf_counter() - t0

            return calc_diff

        for stage in self._stages:
            stage.calc_diff = timed(stage.calc_diff)

    # -------------------------------------------------------------- controller API
    def set_dt(self, dt: float) -> None:
        self._sim_dt = float(dt)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """First solve from the measured state at time ``t`` (many iterations, cold start).

        ``q`` (nq,), ``v`` (nv,) are the full robot's, in Pinocchio's convention.
        """
        self._reset(t, q[self._qi], v[self._vi])

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Joint torques (full robot's nu,) at time ``t`` for the measured ``(q, v)``."""
        qr, vr = q[self._qi], v[self._vi]
        s = self.settings
        if self.result is None:
            self._reset(t, qr, vr)
        elif t - self._t_attempt >= s.replan_period - 0.5 * self._sim_dt:
            self._replan(t, qr, vr)
        tau = self._tau
        tau[self._keep] = self._policy(t, qr, vr)
        tau[self._locked] = self._locked_torques(q, v)
        return tau.copy()

    def _reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        stats = self.stats
        solve0, linearization0, solves0 = stats.solve_time, stats.linearization_time, stats.solves
        try:
            self._reset_solve(t, q, v)
        finally:
            stats.reset_time += stats.solve_time - solve0
            stats.reset_linearization_time += stats.linearization_time - linearization0
            stats.reset_solves += stats.solves - solves0

    def _reset_solve(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        x = self._x
        x[: self.robot.nq], x[self.robot.nq :] = q, v
        self._update_references(t, q)
        self.problem.set_x0(x)
        # Each knot starts from the torques that hold the measured pose on its contacts.
        us0 = np.array([self.dynamics.quasi_static(x, st.contacts) for st in self._stages[:-1]])
        result = self._solve(us0, None, self._solver_init)
        # The open-loop rollout of those torques can diverge over a long horizon (0.8 s
        # on G1: NaN; a finite 2.5e301 from which no step descends; a "converged" 1.2e10
        # on 0.3 + 0.1 s steps): also start from the measured state held at every knot,
        # as the nodes of a multiple-shooting solve, and keep that one if it is usable
        # and at most half the cost (the rollout's solve is kept otherwise: the same
        # first solve as before on the walks where it was fine).
        still = np.tile(x, (self.settings.knots + 1, 1))
        shooting = dataclasses.replace(self._solver_init, multiple_shooting=True)
        held = self._solve(us0, still, shooting)
        if _usable(held) and (not _usable(result) or held.cost < 0.5 * result.cost):
            result = held
        if not _usable(result):
            raise WBCError(f"the MPC's first solve at t = {t:.3f} s diverged (cost {result.cost})")
        self.result = result
        self._t_solve = self._t_attempt = t
        self._fb_count = 0
        self._sides = [st.contacts.sides for st in self._stages[:-1]]
        self._step_multipliers(result)

    # -------------------------------------------------------------- internals
    def _contact_set(self, sides: frozenset, sample) -> ContactSet:
        order = [side for side in (Side.LEFT, Side.RIGHT) if side in sides]
        key = sides
        if self.settings.dynamics.baumgarte_kp > 0:  # the footholds matter too
            key = (sides, *(tuple(sample.feet[side].position) for side in order))
        cs = self._contacts_cache.get(key)
        if cs is None:
            cs = ContactSet({
                side: pin.SE3(np.eye(3), np.asarray(sample.feet[side].position)) for side in order
            })
            if len(self._contacts_cache) > 256:  # footholds of steps long gone
                self._contacts_cache.clear()
            self._contacts_cache[key] = cs
        return cs

    def _update_references(self, t: float, q: np.ndarray) -> None:
        s = self.settings
        model, data = self.robot.model, self._data
        pin.framesForwardKinematics(model, data, q)
        # Late touch-down: a foot planned on the ground but still in the air at the
        # measured state swings on (towards its foothold) for the first knots.
        late = set()
        samples = self._samples
        for old in [tk for tk in samples if tk < round(t, 9)]:
            del samples[old]
        sample0 = self._sample(t)
        for side in sample0.contacts:
            fid = self.robot.foot(side).frame_id
            if data.oMf[fid].translation[2] > self.plan.ground_height + s.touchdown_height:
                late.add(side)
        if late:
            self.stats.late_touchdowns += 1
        # The soles in stance now are held where they are measured, for as long as their
        # stance lasts in the horizon (``contact_anchor = "measured"``).
        anchors = {}
        if s.contact_anchor == "measured":
            for side in sample0.contacts:
                if side not in late:
                    M = data.oMf[self.robot.foot(side).frame_id]
                    anchors[side] = pin.SE3(M.rotation.copy(), M.translation.copy())
        continuing = set(anchors)
        anchored: dict[tuple, ContactSet] = {}  # one per planned set and anchored sides
        for k, (knot, stage) in enumerate(
            zip([*self._knots, self._terminal], self._stages, strict=True)
        ):
            sample = self._sample(t + k * s.knot_dt)
            contacts = frozenset(sample.contacts)
            if late and k < 2:
                contacts = contacts - late
            if not contacts:  # never predict a flight phase: keep the planned stance foot
                contacts = frozenset(sample.contacts) or frozenset({Side.LEFT, Side.RIGHT})
            swinging = frozenset(Side) - contacts
            knot.set_references(sample, swinging)
            cs = self._contact_set(contacts, sample)
            continuing &= contacts
            if continuing:
                planned, key = cs, (id(cs), frozenset(continuing))
                cs = anchored.get(key)
                if cs is None:
                    placements = dict(planned.placements)
                    placements.update({side: anchors[side] for side in continuing})
                    cs = anchored[key] = ContactSet(placements)
            stage.set_contacts(cs)

    def _sample(self, t: float):
        """``plan.sample(t)`` at ``t`` rounded to the nanosecond, remembered by that time:
        successive re-solves ask for the same knot times (about nine in ten samples are
        repeats).

        The rounding makes a knot time the same instant in every re-solve. Unrounded,
        the re-solve at 4.68 s asked for its knot 1 at 4.68 + 0.02 = 4.699999999999999 s
        (double support) and the one at 4.70 s for its knot 0 at 4.7 s (single support,
        the plan's phase switch): the knot on every contact switch changed its contact
        set under the warm start, lost its torques, gains and multipliers, and was the
        knot applied next. At one logged lift-off its predicted CoP lay outside the sole
        (G1, 1.0 m/s: (-9.7, +4.0) cm on the 17 x 5 cm sole) and the stance foot rolled
        12 degrees (docs/DESIGN.md, "Issue 14, seventh session"; a tilt of about 10
        degrees after each left lift-off remains with the fix, cause not found).
        """
        t = round(t, 9)
        if self._samples_plan is not self.plan:  # a new plan was set: forget the old one
            self._samples.clear()
            self._samples_plan = self.plan
        sample = self._samples.get(t)
        if sample is None:
            sample = self._samples[t] = self.plan.sample(t)
        return sample

    def _solve(self, us_init, warm, settings: SolverSettings) -> Result:
        stats = self.stats
        t0 = time.perf_counter()
        # A diverging rollout overflows on the way; the result is checked for it.
        with np.errstate(over="ignore", invalid="ignore"):
            if warm is None:
                result = solve(self.problem, None, us_init, settings)
            elif isinstance(warm, np.ndarray):  # shooting nodes
                result = solve(self.problem, warm, us_init, settings)
            else:
                result = solve(self.problem, warm, settings=settings)
        stats.solve_time += time.perf_counter() - t0
        self._last_solved = result
        stats.solves += 1
        stats.iterations += result.iterations
        return result

    def _replan(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self._t_attempt = t
        # Numerical trouble inside the controller (an SVD that does not converge on a
        # state gone wild, an overflow) is a failed re-solve, never an exception out of
        # the control loop: the previous policy is kept.
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                result = self._attempt(t, q, v)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as e:
            _log.debug("MPC re-solve failed at t=%.3f s (%s)", t, e)
            result = None
        if result is None:
            self.stats.count(True)
            _log.debug("MPC solve at t=%.3f s diverged; keeping the previous policy", t)
            return
        self.stats.count(result.status is Status.NO_DESCENT)
        self.result = result
        self._t_solve = t
        self._sides = [st.contacts.sides for st in self._stages[:-1]]
        self._step_multipliers(result)

    def _attempt(self, t: float, q: np.ndarray, v: np.ndarray) -> Result | None:
        s = self.settings
        x = self._x
        x[: self.robot.nq], x[self.robot.nq :] = q, v
        steps = max(0, min(s.knots, round((t - self._t_solve) / s.knot_dt)))
        warm = shift(self.result, steps)
        prev_sides = [self._sides[min(k + steps, s.knots - 1)] for k in range(s.knots)]
        self._update_references(t, q)
        self._shift_multipliers(steps, prev_sides)
        # A knot whose contact set changed under the shift gets the torques that hold
        # its predicted pose on the new contacts: the old ones (say, double-support
        # torques on a leg that now swings) would throw the rollout far away.
        for k, stage in enumerate(self._stages[:-1]):
            if stage.contacts.sides != prev_sides[k]:
                warm.us[k] = self.dynamics.quasi_static(warm.xs[k], stage.contacts)
                warm.K[k] = 0.0
        if s.hold_tail and steps:
            self._hold_tail(warm, steps)
        self.problem.set_x0(x)
        # Warm start with the shifted solution; if it cannot be used from the measured
        # state, retry open loop, then from torques that hold the measured pose.
        attempts = (
            lambda: self._solve(None, warm, self._solver),
            lambda: self._solve(warm.us, None, self._solver),
            lambda: self._solve(
                np.array([self.dynamics.quasi_static(x, st.contacts) for st in self._stages[:-1]]),
                None,
                self._solver,
            ),
        )
        for attempt in attempts:
            try:
                candidate = attempt()
            except (np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
                _log.debug("MPC solve failed at t=%.3f s (%s)", t, e)
                continue
            if _usable(candidate):
                # A multiple-shooting solve that accepted no step returns the warm
                # start's nodes: their first state is not the measured one. It is kept
                # (its feedback acts on the measured state), and counted: at 1.0 m/s
                # every re-solve from 3.1 s on was one, 0.3 rad and 4-16 rad/s away,
                # until the fall. Rolling the shifted policy out from the measured
                # state instead (single shooting) made 0.7 m/s walks fall.
                if not np.array_equal(candidate.xs[0], x):
                    self.stats.stranded += 1
                return candidate
        return None

    def _hold_tail(self, warm, steps: int) -> None:
        """The knots the shift appended at the horizon's end (``hold_tail``): torques that
        hold their node still on its contacts, and the next node rolled out with them."""
        n = self.settings.knots
        if self._tail_datas is None:
            self._tail_datas = [st.create_data() for st in self._stages[:-1]]
        for k in range(max(0, n - steps), n):
            st, d = self._stages[k], self._tail_datas[k]
            warm.us[k] = self.dynamics.quasi_static(warm.xs[k], st.contacts)
            warm.K[k] = 0.0
            st.calc(d, warm.xs[k], np.clip(warm.us[k], st.u_lower, st.u_upper))
            if np.all(np.isfinite(d.xnext)):
                warm.xs[k + 1] = d.xnext

    def _step_multipliers(self, result: Result) -> None:
        """The augmented Lagrangian's multiplier step at the accepted solution."""
        if not self._al:
            return
        cap = self.settings.multiplier_cap
        # The solver's last evaluation, when it was of this result, holds its residuals.
        fresh = result.evaluated and result is self._last_solved
        datas = self.problem.datas if fresh else self._al_datas
        with np.errstate(over="ignore", invalid="ignore"):
            for k, (knot, stage, data) in enumerate(
                zip(self._knots, self._stages[:-1], datas, strict=True)
            ):
                if not fresh:
                    stage.calc(data, result.xs[k], result.us[k])
                for activation, i, side in knot.multipliers:
                    r = data.costs.r[i]
                    if (side is None or side in stage.contacts.sides) and np.all(np.isfinite(r)):
                        activation.update(r, cap)
                    else:
                        activation.reset()

    def _shift_multipliers(self, steps: int, prev_sides: list) -> None:
        """Shift the multipliers with the warm start; a contact new at its knot starts at 0."""
        if not self._al:
            return
        knots = self._knots
        n = len(knots)
        if steps:
            old = [[a.shift.copy() for a, _, _ in knot.multipliers] for knot in knots]
            for k, knot in enumerate(knots):
                for j, (activation, _, _) in enumerate(knot.multipliers):
                    if k + steps < n:
                        activation.shift[:] = old[k + steps][j]
                    else:  # a new knot: its neighbour's multipliers are the best guess
                        activation.shift[:] = old[n - 1][j]
        for k, (knot, stage) in enumerate(zip(knots, self._stages[:-1], strict=True)):
            for activation, _, side in knot.multipliers:
                if side is not None and (
                    side not in stage.contacts.sides or side not in prev_sides[k]
                ):
                    activation.reset()

    def _policy(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        r, s = self.result, self.settings
        nq = self.robot.nq
        x = self._x
        x[:nq], x[nq:] = q, v
        tau_k = (t - self._t_solve) / s.knot_dt
        j = min(int(tau_k), r.horizon - 1)
        frac = min(max(tau_k - j, 0.0), 1.0)
        # Nominal state between knots j and j + 1, on the manifold (their difference is
        # the same for every simulator step in the interval).
        if self._dxk_of is not r or self._dxk_j != j:
            self._dxk = self.state.difference(r.xs[j], r.xs[j + 1])
            self._dxk_of, self._dxk_j = r, j
        dxk = self._dxk
        xi = self.state.integrate(r.xs[j], frac * dxk)
        dx = self.state.difference(xi, x)
        feedback = r.K[j] @ dx
        if self._fb_history is not None:
            # The mean of the last ``feedback_taps`` feedback terms (see `MPCSettings`).
            history = self._fb_history
            if self._fb_count == 0:  # the first call after a reset fills every tap
                history[:] = feedback
            else:
                history[self._fb_count % len(history)] = feedback
            self._fb_count += 1
            feedback = history.mean(axis=0)
        u = np.add(r.us[j], feedback, out=self._u)
        np.maximum(u, r.u_lower[j], out=u)  # np.clip, without its Python wrapper
        np.minimum(u, r.u_upper[j], out=u)
        self.stats.policy_time += time.perf_counter() - t0
        return u.copy()
