"""Eq. (1) on a receding window: re-plan the CoM and the next footsteps from a measured state.

At a planner knot k0 (time t0 = k0 dt) the walk is re-planned over the window of knots
k0 + 1 .. k_e, k_e = min(k0 + N_w, N), with the same α, β, γ cost terms, the same
regularizations and the same ZMP-in-support, friction-cone and reachable-step
constraints as the offline QP (`planner._qp`), restricted to those knots:

- the CoM state at k0 is the measured one (c, ċ per axis: both LIPM modes, the DCM
  ξ = c + ċ/ω and the stable mode ζ = c − ċ/ω), the ZMP at k0 the current plan's (the
  ZMP is continuous);
- footholds already landed, the current stance foot among them, are fixed; so is the
  target of a swing that lands within ``swing_freeze``; every other foothold the
  window's knots use is free within its reachable box;
- the timing (the contact schedule) is the offline plan's.

Terminal condition (the anticipative tail of Scianca et al. 2020, "MPC for humanoid gait
generation: stability and feasibility"): beyond the window the ZMP follows the current
plan's, which is feasible and brings the walk to rest. The window's DCM at k_e must then
be the current plan's DCM there, ξ_{k_e} = ξ_plan(k_e) (the backward integral of that
tail ZMP: the only DCM from which the tail keeps the pendulum bounded), its ZMP at k_e
the plan's, and the first tail foothold stays reachable from the last free one. So the
spliced walk (window, then tail) is a complete plan that satisfies every constraint
and ends at rest; without disturbance the next window's shifted solution is feasible
(recursive feasibility). A window that reaches the walk's end uses the offline terminal
rest instead (ζ_N = ξ_N = z_N, centred). The tail keeps its ZMP; its CoM follows from
the new state at k_e exactly (the DCM is unchanged there, the stable mode's difference
decays as e^(−ω t)).

The matrices of the window QP depend only on the window's structure (its length, the
contact phases it covers relative to k0, which footholds are free); the measured state,
the fixed footholds, the tail and the velocity reference enter its vectors only. One
ProxSuite dense solver is kept per structure: when a structure repeats (every step of a
steady walk), only g, b, l, u are updated and the solve is warm-started with the
previous solution (the current plan's ZMP and footholds, the previous solve's
multipliers for the same knots and footholds: its active set).

The references handed to a tracking controller stay continuous: `ReplannedPlan`
adds to the new plan the difference between the previous reference and the new plan at
t0 (CoM position, velocity, acceleration; swing-foot position, velocity, acceleration),
decaying to zero along a quintic over ``blend`` seconds (a swing foot's by its landing).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from robots import Side

from ._errors import PlannerError
from ._lipm import GRAVITY, condense
from ._plan import FootState, Plan, PlanSample
from ._planner import PlannerProblem
from ._qp import (
    CENTERED_REST,
    FEASIBILITY_TOLERANCE,
    FRICTION_SIDES,
    STEP_REGULARIZATION,
    U_REGULARIZATION,
    foothold_weights,
)
from ._settings import _finite

_log = logging.getLogger(__name__)

#: Weight of the squared translation of the tail (per axis). [1/m²]
TAIL_SHIFT_REGULARIZATION = 1e-2


@dataclasses.dataclass(frozen=True, kw_only=True)
class RecedingSettings:
    """How the walk is re-planned.

    Attributes:
        window: length of the re-planned window (a multiple of the gait's dt). [s]
        period: time between two re-plans (a multiple of the gait's dt); re-plans fall
            on the planner knots from the first lift-off on. [s]
        swing_freeze: a swing target that lands within this time is not moved. [s]
        blend: the references pass from the previous plan to the new one over this
            time (0: they jump to the new plan). [s]
        dcm_deadband: the window starts from the plan's state at k0 with its DCM
            moved by the measured DCM error less this dead band, per axis, and the plan's
            stable mode ζ (which needs no re-plan: its errors decay by themselves). Within
            the band the re-plan reproduces the current plan and the tracking controller
            corrects the error as without re-planning; with 0 the walk drifts with every
            tracking error (measured: G1 at 0.5 m/s, re-planned every knot from the
            measured CoM, drifted 3 cm sideways in 2 s and fell at 3.3 s). [m]
        warm_start: warm-start ProxSuite with the previous solution and multipliers
            (False: a cold solve every time, for comparison).
        fallback_steps: when the window is infeasible from the measured DCM (a push took
            it beyond what the footholds can catch), re-plan from the largest fraction of
            the DCM error (beyond the dead band) that is feasible, found by this many
            bisection steps (0: keep the previous reference, as before).
        eps_abs: ProxSuite's absolute tolerance.
        max_iter: ProxSuite's outer iteration cap.
    """

    window: float = 2.0  # [s]
    period: float = 0.1  # [s]
    swing_freeze: float = 0.1  # [s]
    blend: float = 0.2  # [s]
    dcm_deadband: float = 0.02  # [m]
    warm_start: bool = True
    fallback_steps: int = 0
    eps_abs: float = 1e-7
    max_iter: int = 100

    def __post_init__(self) -> None:
        _finite("window", self.window, low=0.0, strict=True)
        _finite("period", self.period, low=0.0, strict=True)
        _finite("swing_freeze", self.swing_freeze, low=0.0)
        _finite("blend", self.blend, low=0.0)
        _finite("dcm_deadband", self.dcm_deadband, low=0.0)
        _finite("eps_abs", self.eps_abs, low=0.0, strict=True)
        if not isinstance(self.warm_start, bool):
            raise PlannerError(f"warm_start must be True or False, got {self.warm_start!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int):
            raise PlannerError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if self.max_iter < 1:
            raise PlannerError(f"max_iter must be an integer >= 1, got {self.max_iter}")
        if (isinstance(self.fallback_steps, bool) or not isinstance(self.fallback_steps, int)
                or self.fallback_steps < 0):
            raise PlannerError(
                f"fallback_steps must be an integer >= 0, got {self.fallback_steps!r}"
            )


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReplanResult:
    """One re-plan.

    Attributes:
        plan: the reference to track from now on (the previous one if the solve failed).
        solved: the window QP was solved and its solution is feasible.
        status: ProxSuite's status (``PROXQP_SOLVED``, ...), or why nothing was solved.
        knot: k0, the window's first knot. window: its number of intervals.
        iterations: ProxSuite's outer iterations.
        solve_ms: wall time of the vector update and the solve. [ms]
        total_ms: wall time of the whole re-plan (build, solve, splice). [ms]
        new_structure: a new solver was set up (first time this window structure came).
        max_violation: largest constraint violation of the solution.
        dcm_error: measured minus planned DCM at k0, (x, y). [m]
        fraction: the fraction of the DCM error beyond the dead band the re-plan starts
            from (1; less after a fallback, see `RecedingSettings.fallback_steps`).
    """

    plan: ReplannedPlan
    solved: bool
    status: str
    knot: int
    window: int
    iterations: int
    solve_ms: float
    total_ms: float
    new_structure: bool
    max_violation: float
    dcm_error: np.ndarray
    fraction: float = 1.0


@dataclasses.dataclass
class RecedingStats:
    """Counts over the re-plans of a walk (times in ms)."""

    replans: int = 0
    failures: int = 0
    cold_retries: int = 0
    fallbacks: int = 0
    structures: int = 0
    iterations: int = 0
    solve_ms: list[float] = dataclasses.field(default_factory=list)
    total_ms: list[float] = dataclasses.field(default_factory=list)

    def summary(self) -> dict:
        med = (lambda v: float(np.median(v))) if self.solve_ms else (lambda v: math.nan)
        return {
            "replans": self.replans,
            "failures": self.failures,
            "cold_retries": self.cold_retries,
            "fallbacks": self.fallbacks,
            "structures": self.structures,
            "iterations": self.iterations,
            "median_solve_ms": med(self.solve_ms),
            "median_total_ms": med(self.total_ms) if self.total_ms else math.nan,
        }


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class WindowQP:
    """The window QP at one knot, in ProxSuite form (see `planner.PlannerQP`).

    Attributes:
        H, g, A, b, C, l, u: ``min ½ xᵀHx + gᵀx  s.t. Ax = b, l <= Cx <= u``.
        key: the structure key (equal keys: equal H, A, C).
        k0, nw: first knot and number of intervals.
        free: global indices of the free footholds.
        tail_footholds: the footholds after the window, translated with the tail.
        x_ids, eq_ids, in_ids: what each variable and row is, for warm starts.
        rows: the rows of each constraint family in C (``zmp``, ``friction``,
            ``reachability``).
        axes: per axis (c0, cd0, gc, gcd): knot CoM = c0 + gc @ z_axis.
        zeta_end_of: per axis (constant, row) giving ζ at k_e from the axis variables.
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    key: tuple
    k0: int
    nw: int
    free: tuple[int, ...]
    tail_footholds: tuple[int, ...]
    x_ids: tuple
    eq_ids: tuple
    in_ids: tuple
    rows: Mapping[str, slice]
    axes: tuple
    zeta_end_of: tuple

    @property
    def n(self) -> int:
        return self.H.shape[0]

    def violations(self, x: np.ndarray) -> dict[str, float]:
        """Largest violation of each family at ``x`` (``boundary`` = the equalities)."""
        cx = self.C @ x
        out = {}
        for name, r in self.rows.items():
            v = np.maximum(self.l[r] - cx[r], cx[r] - self.u[r])
            out[name] = float(max(0.0, v.max(initial=0.0)))
        out["boundary"] = float(np.abs(self.A @ x - self.b).max(initial=0.0))
        return out


class _Solved(NamedTuple):
    """One solve of a window: feasible, ProxSuite's status, the solution and its largest
    violation, iterations, whether its structure was new, the solver used."""

    ok: bool
    status: str
    x: np.ndarray
    violation: float
    iterations: int
    new: bool
    solver: _Solver


class _Solver:
    """One ProxSuite dense solver for one window structure, and its last solution."""

    def __init__(self, qp: WindowQP, settings: RecedingSettings) -> None:
        import proxsuite

        self.qp = proxsuite.proxqp.dense.QP(qp.n, qp.A.shape[0], qp.C.shape[0])
        s = self.qp.settings
        s.eps_abs = settings.eps_abs
        s.eps_rel = 0.0
        s.max_iter = settings.max_iter
        s.max_iter_in = 50
        s.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        self.qp.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
        self.initialized_with = qp
        self.warm = proxsuite.proxqp.InitialGuess.WARM_START
        self.cold = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS


class RecedingPlanner:
    """Re-plans a walk on a receding window from measured CoM states (see the module doc).

    Args:
        problem: the offline problem (`planner.build_problem`): gait, schedule, weights,
            constraints, LIPM model.
        plan: the plan the walk starts from (the offline solution of ``problem``).
        settings: `RecedingSettings`.

    ``plan`` (the attribute) is always the current spliced `Plan`, ``reference`` the
    `ReplannedPlan` a tracking controller should follow.
    """

    def __init__(
        self, problem: PlannerProblem, plan: Plan, settings: RecedingSettings | None = None
    ) -> None:
        self.settings = s = settings or RecedingSettings()
        if not isinstance(s, RecedingSettings):
            raise PlannerError(
                f"settings must be a planner.RecedingSettings, got {type(s).__name__}"
            )
        gait = problem.gait
        if plan.gait.knots != gait.knots or plan.schedule.steps != problem.schedule.steps:
            raise PlannerError("the plan does not belong to this problem (other gait)")
        self.problem = problem
        self.dt = dt = gait.dt
        self.window_knots = _knots("window", s.window, dt)
        self.period_knots = _knots("period", s.period, dt)
        self.freeze_knots = round(s.swing_freeze / dt)
        self.n = gait.knots
        sch = problem.schedule
        self.first_knot = sch.phases[0].k_end  # the first lift-off
        self.last_knot = sch.land_knot[-1] if sch.steps else self.n  # the last landing
        self._w = foothold_weights(sch, self.n)  # (N, M + 2)
        self._sign = np.array([1.0 if side is Side.LEFT else -1.0 for side in sch.sides])
        half = 0.5 * np.asarray(problem.sole_size) - problem.zmp_margin
        self._half = half
        # Tail knots whose CoM change enters the window's cost: a^j >= 1e-6.
        self._tail_knots = math.ceil(math.log(1e6) / (problem.omega * dt))
        self._vref = np.array([gait.velocity_reference(k * dt) for k in range(self.n + 1)])
        self.plan = plan
        self.reference = ReplannedPlan(plan)
        self.stats = RecedingStats()
        self._solvers: dict[tuple, _Solver] = {}
        self._last: tuple[WindowQP, np.ndarray, np.ndarray, np.ndarray] | None = None

    # ---------------------------------------------------------------- schedule
    def is_replan_knot(self, k: int) -> bool:
        """Whether the walk is re-planned at knot ``k``."""
        return (
            self.first_knot <= k < self.last_knot and (k - self.first_knot) % self.period_knots == 0
        )

    def replan_times(self) -> np.ndarray:
        """All re-plan times of the walk. [s]"""
        ks = [k for k in range(self.n) if self.is_replan_knot(k)]
        return np.round(np.array(ks, dtype=float) * self.dt, 9)

    # ---------------------------------------------------------------- build
    def build(
        self,
        k0: int,
        com: np.ndarray,
        com_velocity: np.ndarray,
        disturbance: np.ndarray | None = None,
    ) -> WindowQP:
        """The window QP at knot ``k0`` from the measured CoM (x, y) [m] and velocity [m/s].

        ``disturbance`` (shape (N + 1, 2), at every knot of the walk; None: zero) is a
        known horizontal external force on the CoM as the ZMP shift it amounts to in the
        LIPM, d = f / (m ω²) [m]: c̈ = ω² (c − z + d). The window's dynamics carry it
        (the ZMP knots z stay where the contact forces act: in the support boxes, in
        the friction cone's c − z); only the QP's vectors change.
        """
        if not self.first_knot <= k0 < self.last_knot:
            raise PlannerError(
                f"re-plan knot {k0} out of range: valid {self.first_knot} <= k0 < "
                f"{self.last_knot} (from the first lift-off to the last landing)"
            )
        pr, plan, dt = self.problem, self.plan, self.dt
        omega = pr.omega
        n_total = self.n
        nw = min(self.window_knots, n_total - k0)
        ke = k0 + nw
        at_end = ke == n_total
        sch = pr.schedule
        w = self._w[k0:ke]  # rows: knots k0 + 1 .. ke
        used = np.flatnonzero(np.any(w != 0.0, axis=0))
        free = tuple(
            int(i) for i in used if i >= 2 and sch.land_knot[i - 2] - k0 > self.freeze_knots
        )
        mf = len(free)
        # Not at the end: a translation s of the tail per axis (the LIPM and eq. (1) are
        # invariant to translations, so a translated tail is as feasible as the tail).
        ns = 0 if at_end else 1
        nv = nw + mf + ns
        js_s = nw + mf  # the translation's index in an axis block
        footholds = plan.footholds_xy
        fixed_cols = np.array([i for i in range(footholds.shape[0]) if i not in free], dtype=int)
        free_cols = np.array(free, dtype=int)
        tail_foot = (
            free[-1] + 1 if free and not at_end and free[-1] + 1 < footholds.shape[0] else None
        )
        lo_col, hi_col = int(used.min()), int(used.max()) + 1
        # The tail's knots whose cost the window changes: through the stable mode at k_e
        # (decaying as a^j; cut where a^j < 1e-6) and through the free footholds' boxes.
        n_tail = 0 if at_end else min(n_total - ke, self._tail_knots)
        w_tail = self._w[ke : ke + n_tail]  # rows: knots ke + 1 .. ke + n_tail
        tail_zmp = np.flatnonzero(np.any(w_tail[:, free_cols] != 0.0, axis=1)) if mf else []
        # Footholds of the tail (translated with it): after the window's last one.
        tail_cols = np.arange(hi_col if not free else free[-1] + 1, footholds.shape[0])
        shift = np.zeros(footholds.shape[0])
        shift[tail_cols] = 1.0
        key = (
            nw,
            at_end,
            n_tail,
            w[:, lo_col:hi_col].tobytes(),
            w_tail[:, lo_col:hi_col].tobytes(),
            tuple(i - lo_col for i in free),
            tail_foot is not None,
        )
        powers, m_zeta, m_xi = condense(omega, dt, nw)
        k2g = omega * omega / GRAVITY
        alpha, beta, gamma = pr.weights.alpha, pr.weights.beta, pr.weights.gamma
        gait = pr.gait
        wmin, wnom, wmax = gait.step_width_min, gait.step_width, gait.step_width_max
        tail_pow = powers[nw - np.arange(1, nw + 1)]  # a^(nw − j), j = 1..nw
        xi_plan = plan.com[ke] + plan.com_velocity[ke] / omega
        z_plan = plan.zmp
        c_meas = np.asarray(com, float)[:2]
        cd_meas = np.asarray(com_velocity, float)[:2]
        if disturbance is not None:
            disturbance = np.asarray(disturbance, float)
            if disturbance.shape != (n_total + 1, 2) or not np.all(np.isfinite(disturbance)):
                raise PlannerError(
                    f"disturbance must be a finite array of shape ({n_total + 1}, 2) (a ZMP "
                    f"shift per knot of the walk), got shape {disturbance.shape}"
                )
            if not np.any(disturbance[k0 : ke + 1]):
                disturbance = None

        h = np.zeros((2 * nv, 2 * nv))
        g = np.zeros(2 * nv)
        eq_rows, eq_rhs, eq_ids = [], [], []
        axes, zeta_end = [], []
        for a in range(2):
            sl = slice(a * nv, (a + 1) * nv)
            z0 = z_plan[k0, a]
            zeta0 = c_meas[a] - cd_meas[a] / omega
            xi0 = c_meas[a] + cd_meas[a] / omega
            gxi = m_xi[1:, 1:].copy()
            xi_c = m_xi[1:, 0] * z0
            row_xi0 = np.zeros(2 * nv)
            row_xi0[a * nv : a * nv + nw] = m_xi[0, 1:]
            rhs_xi0 = xi0 - m_xi[0, 0] * z0
            gxi = np.hstack([gxi, np.zeros((nw, mf + ns))])
            if not at_end:
                # ξ_nw = ξ_plan(k_e) + s instead of the rest condition ξ_N = z_N.
                gxi[:, nw - 1] -= tail_pow
                gxi[:, js_s] = tail_pow
                xi_c = xi_c + tail_pow * xi_plan[a]
                row_xi0[a * nv + nw - 1] -= powers[nw]
                row_xi0[a * nv + js_s] = powers[nw]
                rhs_xi0 -= powers[nw] * xi_plan[a]
            gzeta = np.hstack([m_zeta[1:, 1:], np.zeros((nw, mf + ns))])
            zeta_c = powers[1:] * zeta0 + m_zeta[1:, 0] * z0
            if disturbance is not None:
                # The modes are affine in the ZMP knots; the force replaces z by z − d.
                da = disturbance[k0 : ke + 1, a]
                xi_c = xi_c - gxi[:, :nw] @ da[1:] - m_xi[1:, 0] * da[0]
                zeta_c = zeta_c - m_zeta[1:, 1:] @ da[1:] - m_zeta[1:, 0] * da[0]
                rhs_xi0 += row_xi0[a * nv : a * nv + nw] @ da[1:] + m_xi[0, 0] * da[0]
            c0 = 0.5 * (xi_c + zeta_c)
            cd0 = 0.5 * omega * (xi_c - zeta_c)
            gc = 0.5 * (gxi + gzeta)
            gcd = 0.5 * omega * (gxi - gzeta)
            eye_z = np.eye(nw, nv)  # the ZMP knots of the axis block
            axes.append((c0, cd0, gc, gcd))
            zeta_end.append((zeta_c[-1], gzeta[-1]))
            ref0 = w[:, fixed_cols] @ footholds[fixed_cols, a]
            ref_p = w[:, free_cols]
            eq_rows.append(row_xi0)
            eq_rhs.append(rhs_xi0)
            eq_ids.append(("xi0", a))
            if at_end:
                r2 = np.zeros(2 * nv)
                r2[a * nv : a * nv + nw] = m_zeta[nw, 1:]
                r2[a * nv + nw - 1] -= 1.0
                eq_rows.append(r2)
                rest = -(powers[nw] * zeta0 + m_zeta[nw, 0] * z0)
                if disturbance is not None:
                    rest += m_zeta[nw, 1:] @ da[1:] + m_zeta[nw, 0] * da[0] - da[nw]
                eq_rhs.append(rest)
                eq_ids.append(("rest", a))
                if CENTERED_REST:
                    r3 = np.zeros(2 * nv)
                    r3[a * nv + nw - 1] = 1.0
                    r3[a * nv + nw : a * nv + nw + mf] = -ref_p[nw - 1]
                    eq_rows.append(r3)
                    eq_rhs.append(ref0[nw - 1])
                    eq_ids.append(("centre", a))
            else:
                r2 = np.zeros(2 * nv)
                r2[a * nv + nw - 1] = 1.0
                r2[a * nv + js_s] = -1.0
                eq_rows.append(r2)
                eq_rhs.append(z_plan[ke, a])
                eq_ids.append(("zend", a))
            # The cost of eq. (1) on the window's knots (as `planner._qp.build_qp`).
            jv = gcd
            rv = cd0 - (self._vref[k0 + 1 : ke + 1] if a == 0 else 0.0)
            jz = np.hstack([np.eye(nw), -ref_p, np.zeros((nw, ns))])
            rz = -ref0
            jm = k2g * (gc - eye_z)
            rm = k2g * c0
            hb = alpha[a] * jv.T @ jv + beta[a] * jz.T @ jz + gamma[a] * jm.T @ jm
            gb = alpha[a] * jv.T @ rv + beta[a] * jz.T @ rz + gamma[a] * jm.T @ rm
            du = (np.eye(nw) - np.eye(nw, k=-1)) / dt
            du0 = np.zeros(nw)
            du0[0] = -z0 / dt
            hb[:nw, :nw] += U_REGULARIZATION * du.T @ du
            gb[:nw] += U_REGULARIZATION * du.T @ du0
            d, d0 = self._steps(free, footholds[:, a])
            nominal = np.zeros(mf) if a == 0 else self._sign[free_cols] * wnom
            pb = slice(nw, nw + mf)
            hb[pb, pb] += STEP_REGULARIZATION * d.T @ d
            gb[pb] += STEP_REGULARIZATION * d.T @ (d0 - nominal)
            if n_tail:
                # The exact change of the tail's cost: its CoM moves by the stable mode's
                # change at k_e, ½ a^j Δζ (velocity −½ ω a^j Δζ), its ZMP is fixed, its
                # support boxes move with the free footholds.
                ze_c, ze_row = zeta_end[a]
                zeta_old = plan.com[ke, a] - plan.com_velocity[ke, a] / omega
                decay = np.exp(-omega * dt * np.arange(1, n_tail + 1))
                kt = np.arange(ke + 1, ke + n_tail + 1)
                ct, cdt, zt = plan.com[kt, a], plan.com_velocity[kt, a], z_plan[kt, a]
                # Δζ = ζ_end − (ζ_old + s) = jzeta @ x_a + (ze_c − ζ_old)
                jzeta = ze_row.copy()
                jzeta[js_s] -= 1.0
                dz0 = ze_c - zeta_old
                jv_t = np.outer(-0.5 * omega * decay, jzeta)
                rv_t = cdt - (self._vref[kt] if a == 0 else 0.0) - 0.5 * omega * decay * dz0
                jm_t = k2g * np.outer(0.5 * decay, jzeta)
                rm_t = k2g * (ct - zt + 0.5 * decay * dz0)
                hb += alpha[a] * jv_t.T @ jv_t + gamma[a] * jm_t.T @ jm_t
                gb += alpha[a] * jv_t.T @ rv_t + gamma[a] * jm_t.T @ rm_t
                # z + s − W (F + s·shift), W's rows summing to 1.
                jz_t = np.hstack(
                    [
                        np.zeros((n_tail, nw)),
                        -w_tail[:, free_cols],
                        (1.0 - w_tail @ shift)[:, None],
                    ]
                )
                rz_t = zt - w_tail[:, fixed_cols] @ footholds[fixed_cols, a]
                hb += beta[a] * jz_t.T @ jz_t
                gb += beta[a] * jz_t.T @ rz_t
            if tail_foot is not None:
                # The tail foothold's step regularization: its displacement from p_last.
                nominal_t = 0.0 if a == 0 else self._sign[tail_foot] * wnom
                js = np.zeros(nv)
                js[nw + mf - 1] = -1.0
                js[js_s] = 1.0
                rs = footholds[tail_foot, a] - nominal_t
                hb += STEP_REGULARIZATION * np.outer(js, js)
                gb += STEP_REGULARIZATION * js * rs
            if ns:
                # Eq. (1) hardly prices a translation of the whole remaining walk; keep it
                # well-posed (warm and cold solves otherwise drift apart along it).
                hb[js_s, js_s] += TAIL_SHIFT_REGULARIZATION
            h[sl, sl] = 2.0 * hb
            g[sl] = 2.0 * gb

        rows_c, lo, hi, in_ids, rows = [], [], [], [], {}
        start = 0
        for a in range(2):
            ref0 = w[:, fixed_cols] @ footholds[fixed_cols, a]
            row = np.zeros((nw, 2 * nv))
            row[:, a * nv : a * nv + nw] = np.eye(nw)
            row[:, a * nv + nw : a * nv + nw + mf] = -w[:, free_cols]
            rows_c.append(row)
            lo.append(-self._half[a] + ref0)
            hi.append(self._half[a] + ref0)
            in_ids += [("zmp", a, k) for k in range(k0 + 1, ke + 1)]
        n_tz = len(tail_zmp)
        if n_tz:
            # The tail's (fixed) ZMP stays inside its support boxes as the footholds move.
            kt = ke + 1 + np.asarray(tail_zmp)
            for a in range(2):
                row = np.zeros((n_tz, 2 * nv))
                row[:, a * nv + nw : a * nv + nw + mf] = w_tail[tail_zmp][:, free_cols]
                row[:, a * nv + js_s] = -(1.0 - w_tail[tail_zmp] @ shift)
                fixed_part = w_tail[tail_zmp][:, fixed_cols] @ footholds[fixed_cols, a]
                rows_c.append(row)
                lo.append(z_plan[kt, a] - fixed_part - self._half[a])
                hi.append(z_plan[kt, a] - fixed_part + self._half[a])
                in_ids += [("zmp", a, int(k)) for k in kt]
        rows["zmp"] = slice(start, start + 2 * nw + 2 * n_tz)
        start += 2 * nw + 2 * n_tz
        bound = pr.mu_max * math.cos(math.pi / FRICTION_SIDES)
        for dd in range(FRICTION_SIDES // 2):
            theta = math.pi / FRICTION_SIDES * (1 + 2 * dd)
            cs = (math.cos(theta), math.sin(theta))
            row = np.zeros((nw, 2 * nv))
            r0 = np.zeros(nw)
            for a in range(2):
                c0, _, gc, _ = axes[a]
                row[:, a * nv : (a + 1) * nv] = cs[a] * k2g * (gc - np.eye(nw, nv))
                r0 += cs[a] * k2g * c0
            rows_c.append(row)
            lo.append(-bound - r0)
            hi.append(bound - r0)
            in_ids += [("friction", dd, k) for k in range(k0 + 1, ke + 1)]
        rows["friction"] = slice(start, start + nw * FRICTION_SIDES // 2)
        start += nw * FRICTION_SIDES // 2
        n_reach = 0
        for a in range(2):
            d, d0 = self._steps(free, footholds[:, a])
            if mf:
                row = np.zeros((mf, 2 * nv))
                row[:, a * nv + nw : a * nv + nw + mf] = d
                lo_a, hi_a = self._step_box(a, free_cols, gait, wmin, wmax)
                rows_c.append(row)
                lo.append(lo_a - d0)
                hi.append(hi_a - d0)
                in_ids += [("reach", a, i) for i in free]
                n_reach += mf
            if tail_foot is not None:
                # The first tail foothold stays reachable from the last free one.
                row = np.zeros((1, 2 * nv))
                row[0, a * nv + nw + mf - 1] = -1.0
                row[0, a * nv + js_s] = 1.0
                lo_t, hi_t = self._step_box(a, np.array([tail_foot]), gait, wmin, wmax)
                rows_c.append(row)
                lo.append(lo_t - footholds[tail_foot, a])
                hi.append(hi_t - footholds[tail_foot, a])
                in_ids.append(("reach", a, tail_foot))
                n_reach += 1
        rows["reachability"] = slice(start, start + n_reach)
        x_ids = tuple(
            [("z", a, k) for k in range(k0 + 1, ke + 1)]
            + [("p", a, i) for i in free]
            + [("s", a)] * ns
            for a in range(2)
        )
        return WindowQP(
            H=h,
            g=g,
            A=np.array(eq_rows),
            b=np.array(eq_rhs),
            C=np.vstack(rows_c),
            l=np.concatenate(lo),
            u=np.concatenate(hi),
            key=key,
            k0=k0,
            nw=nw,
            free=free,
            tail_footholds=tuple(int(i) for i in tail_cols) if not at_end else (),
            x_ids=x_ids[0] + x_ids[1],
            eq_ids=tuple(eq_ids),
            in_ids=tuple(in_ids),
            rows=rows,
            axes=tuple(axes),
            zeta_end_of=tuple(zeta_end),
        )

    @staticmethod
    def _steps(free: tuple[int, ...], f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Displacements p_i − F[i−1] of the free footholds as ``D p + d0``."""
        mf = len(free)
        d = np.eye(mf)
        d0 = np.zeros(mf)
        for r, i in enumerate(free):
            if r > 0 and free[r - 1] == i - 1:
                d[r, r - 1] = -1.0
            else:
                d0[r] = -f[i - 1]
        return d, d0

    def _step_box(self, a, cols, gait, wmin, wmax) -> tuple[np.ndarray, np.ndarray]:
        if a == 0:
            return (
                np.full(len(cols), gait.step_length_min),
                np.full(len(cols), gait.step_length_max),
            )
        sgn = self._sign[cols]
        return np.where(sgn > 0, wmin, -wmax), np.where(sgn > 0, wmax, -wmin)

    # ---------------------------------------------------------------- solve
    def replan(
        self,
        k0: int,
        com: np.ndarray,
        com_velocity: np.ndarray,
        *,
        t: float | None = None,
        disturbance: np.ndarray | None = None,
    ) -> ReplanResult:
        """Re-plan from the measured CoM (x, y) [m] and velocity [m/s] at knot ``k0``.

        ``t`` is the time the references switch (default k0 dt): the previous reference
        is blended into the new plan from there. ``disturbance``: a known external force
        as a ZMP shift per knot (see `build`). Never raises on a failed solve: the
        result then carries the previous reference and ``solved`` False.
        """
        t_start = time.perf_counter()
        s = self.settings
        measured = (com, com_velocity)
        com, com_velocity, error = self.initial_state(k0, *measured)
        qp = self.build(k0, com, com_velocity, disturbance)
        t_solve = time.perf_counter()
        got = self._solve(qp, k0)
        new, iterations = got.new, got.iterations
        fraction = 1.0
        if not got.ok and s.fallback_steps and np.any(np.abs(error) > s.dcm_deadband):
            # Infeasible from the measured DCM: re-plan from the largest feasible fraction
            # of its error beyond the dead band (0 is the current plan's state, feasible).
            lo, hi, best, last_kept = 0.0, 1.0, None, False
            for _ in range(s.fallback_steps):
                mid = 0.5 * (lo + hi)
                c_f, cd_f, _ = self.initial_state(k0, *measured, fraction=mid)
                qp_f = self.build(k0, c_f, cd_f, disturbance)
                tried = self._solve(qp_f, k0)
                iterations += tried.iterations
                last_kept = tried.ok
                if tried.ok:
                    lo, best = mid, (qp_f, c_f, cd_f, tried)
                else:
                    hi = mid
            if best is not None:
                qp, com, com_velocity, got = best
                fraction = lo
                self.stats.fallbacks += 1
                if not last_kept:
                    # The solver's last solve was a later, infeasible bisection step of the
                    # same structure: solve the kept window again, so that its multipliers
                    # warm the next re-plan.
                    got = self._solve(qp, k0)
                    iterations += got.iterations
        ok, status, x, violation, solver = got.ok, got.status, got.x, got.violation, got.solver
        solve_ms = 1e3 * (time.perf_counter() - t_solve)
        res = solver.qp.results
        self.stats.replans += 1
        self.stats.iterations += iterations
        if ok:
            self._last = (qp, x, np.array(res.y), np.array(res.z))
            previous = self.reference
            self.plan = self._splice(qp, x, com, com_velocity)
            t0 = k0 * self.dt if t is None else float(t)
            self.reference = ReplannedPlan(self.plan, previous=previous, t0=t0, blend=s.blend)
        else:
            self.stats.failures += 1
            _log.debug("receding QP at knot %d: %s (violation %.3g)", k0, status, violation)
        total_ms = 1e3 * (time.perf_counter() - t_start)
        self.stats.solve_ms.append(solve_ms)
        self.stats.total_ms.append(total_ms)
        return ReplanResult(
            plan=self.reference,
            solved=ok,
            status=status,
            knot=k0,
            window=qp.nw,
            iterations=iterations,
            solve_ms=solve_ms,
            total_ms=total_ms,
            new_structure=new,
            max_violation=violation,
            dcm_error=error,
            fraction=fraction,
        )

    def _solve(self, qp: WindowQP, k0: int) -> _Solved:
        """Solve ``qp`` (warm, then cold if that fails)."""
        s = self.settings
        solver = self._solvers.get(qp.key)
        new = solver is None
        try:
            if new:
                solver = self._solvers[qp.key] = _Solver(qp, s)
                self.stats.structures += 1
            else:
                solver.qp.update(g=qp.g, b=qp.b, l=qp.l, u=qp.u, update_preconditioner=False)
            if s.warm_start:
                x0, y0, z0 = self._warm(qp)
                solver.qp.settings.initial_guess = solver.warm
                solver.qp.solve(x0, y0, z0)
            else:
                solver.qp.settings.initial_guess = solver.cold
                solver.qp.solve()
        except (RuntimeError, ValueError) as e:  # bindings raise these on bad input
            raise PlannerError(
                f"ProxSuite could not solve the receding QP at knot {k0}: {e}"
            ) from e
        ok, status, x, violation = self._check(solver, qp)
        iterations = int(solver.qp.results.info.iter)
        if not ok and s.warm_start:
            # A warm start can mislead ProxQP's infeasibility detection (seen once in
            # about 30 re-plans from noisy states, where the cold solve succeeds): retry cold.
            solver.qp.settings.initial_guess = solver.cold
            solver.qp.solve()
            ok, status, x, violation = self._check(solver, qp)
            iterations += int(solver.qp.results.info.iter)
            self.stats.cold_retries += 1
        return _Solved(ok, status, x, violation, iterations, new, solver)

    @staticmethod
    def _check(solver: _Solver, qp: WindowQP) -> tuple[bool, str, np.ndarray, float]:
        res = solver.qp.results
        status = str(res.info.status).rsplit(".", 1)[-1]
        x = np.array(res.x)
        ok = status == "PROXQP_SOLVED" and bool(np.all(np.isfinite(x)))
        violation = max(qp.violations(x).values()) if ok else math.inf
        return ok and violation <= FEASIBILITY_TOLERANCE, status, x, violation

    def initial_state(
        self, k0: int, com: np.ndarray, com_velocity: np.ndarray, *, fraction: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The window's initial CoM (x, y) and velocity from the measured ones: the plan's
        state at k0 with its DCM moved by ``fraction`` of the measured DCM error less the
        dead band, and the plan's stable mode; also returns the DCM error (x, y).
        [m, m/s, m]"""
        omega = self.problem.omega
        c_plan, cd_plan = self.plan.com[k0], self.plan.com_velocity[k0]
        xi_plan = c_plan + cd_plan / omega
        zeta = c_plan - cd_plan / omega
        measured = np.asarray(com, float)[:2] + np.asarray(com_velocity, float)[:2] / omega
        error = measured - xi_plan
        band = self.settings.dcm_deadband
        xi = xi_plan + fraction * np.sign(error) * np.maximum(np.abs(error) - band, 0.0)
        return 0.5 * (xi + zeta), 0.5 * omega * (xi - zeta), error

    def _warm(self, qp: WindowQP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Primal guess from the current plan (the previous solution, shifted); dual
        guesses from the previous solve's multipliers of the same knots and footholds."""
        plan = self.plan
        f = plan.footholds_xy
        x0 = np.array(
            [
                plan.zmp[i[2], i[1]] if i[0] == "z" else f[i[2], i[1]] if i[0] == "p" else 0.0
                for i in qp.x_ids
            ]
        )
        y0 = np.zeros(len(qp.eq_ids))
        z0 = np.zeros(len(qp.in_ids))
        if self._last is not None:
            last, _, y, z = self._last
            eq = dict(zip(last.eq_ids, y, strict=True))
            ineq = dict(zip(last.in_ids, z, strict=True))
            y0[:] = [eq.get(i, 0.0) for i in qp.eq_ids]
            z0[:] = [ineq.get(i, 0.0) for i in qp.in_ids]
        return x0, y0, z0

    def _splice(self, qp: WindowQP, x: np.ndarray, com, com_velocity) -> Plan:
        """The current plan with knots k0..k_e and the free footholds from the window,
        the tail's CoM moved to the new state at k_e (same DCM, same ZMP)."""
        plan, omega = self.plan, self.problem.omega
        k0, nw = qp.k0, qp.nw
        ke = k0 + nw
        mf = len(qp.free)
        nv = qp.n // 2
        c = np.array(plan.com)
        cd = np.array(plan.com_velocity)
        z = np.array(plan.zmp)
        f = np.array(plan.footholds_xy)
        c[k0] = np.asarray(com, float)[:2]
        cd[k0] = np.asarray(com_velocity, float)[:2]
        shifts = np.zeros(2)
        for a in range(2):
            xa = x[a * nv : (a + 1) * nv]
            za = xa[:nw]
            c0, cd0, gc, gcd = qp.axes[a]
            c[k0 + 1 : ke + 1, a] = c0 + gc @ xa
            cd[k0 + 1 : ke + 1, a] = cd0 + gcd @ xa
            z[k0 + 1 : ke + 1, a] = za
            f[list(qp.free), a] = xa[nw : nw + mf]
            if nv > nw + mf:  # the tail, translated by s
                s_a = xa[nw + mf]
                z[ke + 1 :, a] += s_a
                f[qp.tail_footholds, a] += s_a
                shifts[a] = s_a
        if ke < self.n:
            # The DCM from k_e on: the tail's, translated; the stable mode's change decays
            # as a^j.
            zeta_old = plan.com[ke:] - plan.com_velocity[ke:] / omega + shifts
            xi = plan.com[ke:] + plan.com_velocity[ke:] / omega + shifts
            zeta_new_ke = c[ke] - cd[ke] / omega
            decay = np.exp(-omega * self.dt * np.arange(self.n + 1 - ke))[:, None]
            zeta = zeta_old + decay * (zeta_new_ke - zeta_old[0])
            c[ke:] = 0.5 * (xi + zeta)
            cd[ke:] = 0.5 * omega * (xi - zeta)
        u = np.diff(z, axis=0) / self.dt
        return plan._replaced(com=c, com_velocity=cd, zmp=z, zmp_velocity=u, footholds=f)


def _knots(name: str, value: float, dt: float) -> int:
    k = round(value / dt)
    if k < 1 or abs(value / dt - k) > 1e-6 * max(1.0, k):
        raise PlannerError(
            f"{name}={value:g} s must be a positive whole multiple of the planner dt={dt:g} s"
        )
    return k


# -------------------------------------------------------------------- blending
def _blend_coefficients(duration: float) -> np.ndarray:
    """Polynomial coefficients (3, 6) of δ(τ) = Σ_i P[i] τ^i per initial datum
    (δ0, δ̇0, δ̈0) with δ(T) = δ̇(T) = δ̈(T) = 0 at T = ``duration``."""
    t = duration
    out = np.zeros((3, 6))
    # δ = a0 + a1 τ + a2 τ² + a3 τ³ + a4 τ⁴ + a5 τ⁵; a0..a2 from the initial data,
    # a3..a5 from the three end conditions.
    m = np.array(
        [
            [t**3, t**4, t**5],
            [3 * t**2, 4 * t**3, 5 * t**4],
            [6 * t, 12 * t**2, 20 * t**3],
        ]
    )
    for i, head in enumerate(([1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.5])):
        a0, a1, a2 = head
        rhs = -np.array([a0 + a1 * t + a2 * t**2, a1 + 2 * a2 * t, 2 * a2])
        out[i, :3] = head
        out[i, 3:] = np.linalg.solve(m, rhs)
    return out


def _blend_eval(coef: np.ndarray, data: np.ndarray, tau: float) -> np.ndarray:
    """(value, velocity, acceleration) rows of the blend at τ; ``data`` (3, d)."""
    p = tau ** np.arange(6)
    dp = np.array([0.0, 1.0, 2 * tau, 3 * tau**2, 4 * tau**3, 5 * tau**4])
    ddp = np.array([0.0, 0.0, 2.0, 6 * tau, 12 * tau**2, 20 * tau**3])
    basis = np.stack([coef @ p, coef @ dp, coef @ ddp])  # (3 derivatives, 3 data)
    return basis @ data


class ReplannedPlan:
    """A re-planned `Plan` whose references start where the previous ones were.

    ``sample(t)`` is the new plan's, plus, for ``t0 <= t < t0 + blend``, the previous
    reference's difference at t0 (CoM position, velocity, acceleration; each swinging
    foot's position, velocity and acceleration) carried along a quintic that vanishes
    with its first two derivatives at ``t0 + blend`` (a swing foot's at its landing, if
    sooner). So the references are continuous with their first two derivatives at t0.
    Everything else (footsteps, ``duration``, ``ground_height``, ``to_json``) is the new
    plan's (``plan``).
    """

    def __init__(
        self,
        plan: Plan,
        *,
        previous: ReplannedPlan | Plan | None = None,
        t0: float = 0.0,
        blend: float = 0.0,
    ) -> None:
        self.plan = plan
        self.t0 = float(t0)
        self.blend = float(blend)
        self._com: np.ndarray | None = None
        self._feet: dict[Side, tuple[float, np.ndarray, np.ndarray]] = {}
        if previous is None or blend <= 0.0:
            return
        old, new = previous.sample(self.t0), plan.sample(self.t0)
        self._com_coef = _blend_coefficients(self.blend)
        self._com = np.stack(
            [
                old.com_position - new.com_position,
                old.com_velocity - new.com_velocity,
                old.com_acceleration - new.com_acceleration,
            ]
        )
        for side in Side:
            if side in new.contacts:
                continue
            a, b = old.feet[side], new.feet[side]
            data = np.stack(
                [a.position - b.position, a.velocity - b.velocity, a.acceleration - b.acceleration]
            )
            if not np.any(data):
                continue
            land = plan.landing_time(side, self.t0)
            duration = min(self.blend, land - self.t0)
            if duration > 1e-6:
                self._feet[side] = (duration, _blend_coefficients(duration), data)

    # The attributes a tracking controller and the loop read.
    @property
    def ground_height(self) -> float:
        return self.plan.ground_height

    @property
    def duration(self) -> float:
        return self.plan.duration

    @property
    def com_height(self) -> float:
        return self.plan.com_height

    @property
    def footsteps(self):
        return self.plan.footsteps

    def sample(self, t: float) -> PlanSample:
        """The reference at ``t`` [s] (see the class doc)."""
        base = self.plan.sample(t)
        tau = base.t - self.t0
        if tau < 0.0 or (self._com is None and not self._feet):
            return base
        changes: dict = {}
        if self._com is not None and tau < self.blend:
            d = _blend_eval(self._com_coef, self._com, tau)
            changes.update(
                com_position=base.com_position + d[0],
                com_velocity=base.com_velocity + d[1],
                com_acceleration=base.com_acceleration + d[2],
            )
        feet = None
        for side, (duration, coef, data) in self._feet.items():
            if tau >= duration or side in base.contacts:
                continue
            d = _blend_eval(coef, data, tau)
            foot = base.feet[side]
            feet = dict(base.feet) if feet is None else feet
            feet[side] = FootState(
                position=foot.position + d[0],
                velocity=foot.velocity + d[1],
                acceleration=foot.acceleration + d[2],
            )
        if feet is not None:
            changes["feet"] = feet
        if not changes:
            return base
        if "com_acceleration" in changes:
            cdd = changes["com_acceleration"]
            changes["rcof"] = float(math.hypot(cdd[0], cdd[1]) / GRAVITY)
        return dataclasses.replace(base, **changes)
