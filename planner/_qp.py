"""Eq. (1) as one dense QP over the whole walk, and its ProxSuite solve.

Decision variables, ordered per axis ``[z_x (N), p_x (M), z_y (N), p_y (M)]``: the ZMP
at the knots 1..N, linear in between (equivalent to the CoM jerk of the LIPM: both
parametrize the same trajectories; with the ZMP piecewise linear the knot constraints
hold between the knots too, see `planner._lipm`), and the M footstep positions. The
knot states are condensed (Herdt et al. 2010 style) through the stable/unstable mode
split of `planner._lipm.condense`, so the matrices stay well conditioned over a 10 s
walk.

ProxSuite form::

    min ½ xᵀ H x + gᵀ x   s.t.  A x = b,  l <= C x <= u
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping

import numpy as np

from ._errors import PlannerError
from ._lipm import GRAVITY, condense
from ._schedule import Schedule

_log = logging.getLogger(__name__)

#: Constraint families, in the order they are stacked in C (then ``boundary`` in A:
#: the measured initial DCM and the terminal rest condition).
FAMILIES: tuple[str, ...] = ("zmp", "friction", "reachability", "boundary")
#: Sides of the polyhedral friction cone (an octagon inscribed in the circle μ_max).
FRICTION_SIDES = 8
#: Regularization of the ZMP velocity: keeps H positive definite when β = γ = 0. [1/(m/s)²]
U_REGULARIZATION = 1e-6
#: Pull of each step towards the nominal (in-place, ``step_width`` apart) step. [1/m²]
STEP_REGULARIZATION = 1e-4
#: End the walk at rest with the CoM (= ZMP) over the centre of the final double
#: support, not anywhere in it: a robot stopped with its ZMP on the toe edge is one
#: disturbance away from tipping over (β = 0 plans otherwise end exactly there).
CENTERED_REST = True
#: Largest constraint violation accepted in a returned solution (m, or RCoF units).
FEASIBILITY_TOLERANCE = 1e-5


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PlannerQP:
    """The QP of eq. (1) for one walk, inspectable and solver-agnostic.

    Attributes:
        H: Hessian, shape (n, n). g: linear cost, shape (n,).
        A, b: equalities (initial DCM, terminal rest), shapes (n_eq, n), (n_eq,).
        C, l, u: inequalities, shapes (n_in, n), (n_in,), (n_in,).
        rows: the rows of each constraint family (``terminal`` indexes A, others C).
        knots: N, the number of intervals. steps: M, the number of footstep variables.
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    rows: Mapping[str, slice]
    knots: int
    steps: int

    @property
    def n(self) -> int:
        return self.H.shape[0]

    @property
    def n_eq(self) -> int:
        return self.A.shape[0]

    @property
    def n_in(self) -> int:
        return self.C.shape[0]

    def axis_slice(self, axis: int) -> slice:
        m = self.knots + self.steps
        return slice(axis * m, (axis + 1) * m)

    def violations(self, x: np.ndarray) -> dict[str, float]:
        """Largest violation of each constraint family at ``x`` (0 when satisfied)."""
        cx = self.C @ x
        out = {}
        for name in FAMILIES:
            r = self.rows[name]
            if name == "boundary":
                v = np.abs(self.A[r] @ x - self.b[r])
            else:
                v = np.maximum(self.l[r] - cx[r], cx[r] - self.u[r])
            out[name] = float(max(0.0, v.max(initial=0.0)))
        return out

    def without(self, family: str) -> PlannerQP:
        """The same QP with one constraint family dropped (for diagnosing infeasibility)."""
        r = self.rows[family]
        if family == "boundary":
            keep = np.ones(self.n_eq, bool)
            keep[r] = False
            return dataclasses.replace(
                self, A=self.A[keep], b=self.b[keep], rows=_shift(self.rows, family)
            )
        keep = np.ones(self.n_in, bool)
        keep[r] = False
        return dataclasses.replace(
            self, C=self.C[keep], l=self.l[keep], u=self.u[keep], rows=_shift(self.rows, family)
        )


def _shift(rows: Mapping[str, slice], dropped: str) -> dict[str, slice]:
    out = {}
    width = rows[dropped].stop - rows[dropped].start
    for name, r in rows.items():
        if name == dropped:
            out[name] = slice(r.start, r.start)
        elif name != "boundary" and dropped != "boundary" and r.start >= rows[dropped].stop:
            out[name] = slice(r.start - width, r.stop - width)
        else:
            out[name] = r
    return out


@dataclasses.dataclass(frozen=True, kw_only=True)
class AxisData:
    """Per-axis affine maps from the axis ZMP variables z_1..z_N to knot quantities k = 1..N.

    E.g. ``c_k = c0[k-1] + gc[k-1] @ z``; ``z_ref_k = ref0[k-1] + ref_p[k-1] @ p``.
    """

    c0: np.ndarray  # (N,) constant part of c_k
    cd0: np.ndarray  # (N,)
    z0: np.ndarray  # (N,)
    gc: np.ndarray  # (N, N) d c_k / d z
    gcd: np.ndarray
    gz: np.ndarray
    ref0: np.ndarray  # (N,) constant part of z_ref (fixed initial footholds)
    ref_p: np.ndarray  # (N, M) d z_ref / d p


def foothold_weights(schedule: Schedule, n: int) -> np.ndarray:
    """W with z_ref_k = Σ_i W[k-1, i] F[i] for knots k = 1..n, shape (n, M + 2).

    Knot k takes the phase of the interval that starts there (the last phase for k = n);
    ramps are continuous across phase switches, so at a switch both phases agree, except
    at the end of the initial double support, where the stance sole of the first step
    (not the hull of both initial soles) applies.
    """
    w = np.zeros((n, schedule.footholds))
    for ph in schedule.phases:
        last = ph.k_end if ph.k_end == n else ph.k_end - 1
        for k in range(max(ph.k_start, 1), last + 1):
            lam = ph.lam(k)
            w[k - 1, ph.a] += 1.0 - lam
            w[k - 1, ph.b] += lam
    return w


def build_qp(
    *,
    omega: float,
    dt: float,
    schedule: Schedule,
    n: int,
    initial_state: np.ndarray,
    initial_footholds: np.ndarray,
    velocity_reference: np.ndarray,
    alpha: tuple[float, float],
    beta: tuple[float, float],
    gamma: tuple[float, float],
    mu_max: float,
    zmp_half_extents: np.ndarray,
    step_length: tuple[float, float],
    step_width: tuple[float, float, float],
) -> tuple[PlannerQP, list[AxisData]]:
    """Assemble the QP.

    Args:
        omega: LIPM frequency. [1/s]
        dt: knot spacing. [s]
        schedule: contact schedule (M steps).
        n: N, number of intervals.
        initial_state: (c, ċ, z) per axis, shape (2, 3). [m, m/s, m]
        initial_footholds: F[0] and F[1] (xy), shape (2, 2). [m]
        velocity_reference: ċ_ref at knots 1..N, shape (N, 2). [m/s]
        alpha, beta, gamma: per-axis weights.
        mu_max: friction-cone limit of the planner.
        zmp_half_extents: half size of the ZMP box (sole minus margin), shape (2,). [m]
        step_length: (min, max) forward displacement from the stance foot. [m]
        step_width: (min, nominal, max) lateral distance between the feet. [m]
    """
    m = schedule.steps
    nv = n + m
    powers, m_zeta, m_xi = condense(omega, dt, n)
    w = foothold_weights(schedule, n)
    k2g = omega * omega / GRAVITY
    axes = []
    eq_rows, eq_rhs = [], []
    for a in range(2):
        c_init, cd_init, z_init = initial_state[a]
        zeta0 = c_init - cd_init / omega
        xi0 = c_init + cd_init / omega
        # knots k = 1..N; columns = the ZMP variables z_1..z_N
        zeta_c = powers[1:] * zeta0 + m_zeta[1:, 0] * z_init
        xi_c = m_xi[1:, 0] * z_init
        gzeta, gxi = m_zeta[1:, 1:], m_xi[1:, 1:]
        axes.append(
            AxisData(
                c0=0.5 * (xi_c + zeta_c),
                cd0=0.5 * omega * (xi_c - zeta_c),
                z0=np.zeros(n),
                gc=0.5 * (gxi + gzeta),
                gcd=0.5 * omega * (gxi - gzeta),
                gz=np.eye(n),
                ref0=w[:, :2] @ initial_footholds[:, a],
                ref_p=w[:, 2:],
            )
        )
        # Initial DCM: the backward-integrated ξ_0 must be the measured one.
        r1 = np.zeros(2 * nv)
        r1[a * nv : a * nv + n] = m_xi[0, 1:]
        eq_rows.append(r1)
        eq_rhs.append(xi0 - m_xi[0, 0] * z_init)
        # Terminal rest: ζ_N = z_N (with ξ_N = z_N: c_N = z_N, ċ_N = 0).
        r2 = np.zeros(2 * nv)
        r2[a * nv : a * nv + n] = m_zeta[n, 1:]
        r2[a * nv + n - 1] -= 1.0
        eq_rows.append(r2)
        eq_rhs.append(-(powers[n] * zeta0 + m_zeta[n, 0] * z_init))
        if CENTERED_REST:
            # z_N at the centre of the final support box (the final two footholds' midpoint).
            r3 = np.zeros(2 * nv)
            r3[a * nv + n - 1] = 1.0
            r3[a * nv + n : (a + 1) * nv] = -axes[a].ref_p[n - 1]
            eq_rows.append(r3)
            eq_rhs.append(axes[a].ref0[n - 1])

    # Nominal footstep: in place, step_width from the stance foot, outward.
    lateral_sign = np.array([1.0 if side.value == "left" else -1.0 for side in schedule.sides])
    h = np.zeros((2 * nv, 2 * nv))
    g = np.zeros(2 * nv)
    jmu = []
    for a, ax in enumerate(axes):
        sl = slice(a * nv, (a + 1) * nv)
        jv = np.hstack([ax.gcd, np.zeros((n, m))])
        rv = ax.cd0 - velocity_reference[:, a]
        jz = np.hstack([ax.gz, -ax.ref_p])
        rz = ax.z0 - ax.ref0
        jm = k2g * np.hstack([ax.gc - ax.gz, np.zeros((n, m))])
        rm = k2g * (ax.c0 - ax.z0)
        jmu.append((jm, rm))
        hb = alpha[a] * jv.T @ jv + beta[a] * jz.T @ jz + gamma[a] * jm.T @ jm
        gb = alpha[a] * jv.T @ rv + beta[a] * jz.T @ rz + gamma[a] * jm.T @ rm
        # ZMP velocity u_k = (z_{k+1} − z_k) / dt, with z_0 fixed.
        du = (np.eye(n) - np.eye(n, k=-1)) / dt
        du0 = np.zeros(n)
        du0[0] = -initial_state[a, 2] / dt
        hb[:n, :n] += U_REGULARIZATION * du.T @ du
        gb[:n] += U_REGULARIZATION * du.T @ du0
        # Step regularization on d_j = p_j - F[j] towards the nominal displacement.
        d, d0 = _step_difference(m, initial_footholds[1, a])
        nominal = np.zeros(m) if a == 0 else lateral_sign[2:] * step_width[1]
        hb[n:, n:] += STEP_REGULARIZATION * d.T @ d
        gb[n:] += STEP_REGULARIZATION * d.T @ (d0 - nominal)
        h[sl, sl] = 2.0 * hb
        g[sl] = 2.0 * gb

    rows_c, lo, hi, rows = [], [], [], {}
    start = 0
    # ZMP inside the (moving) support box; in the initial double support the box is the
    # bounding box of both fixed soles and the facets of their hull are added below.
    k_hull = schedule.phases[0].k_end - 1  # knots 1..k_hull use the hull
    span = np.abs(initial_footholds[0] - initial_footholds[1])
    for a, ax in enumerate(axes):
        row = np.zeros((n, 2 * nv))
        row[:, a * nv : a * nv + n] = ax.gz
        row[:, a * nv + n : (a + 1) * nv] = -ax.ref_p
        rz = ax.z0 - ax.ref0
        half = np.full(n, zmp_half_extents[a])
        half[:k_hull] += 0.5 * span[a]
        rows_c.append(row)
        lo.append(-half - rz)
        hi.append(half - rz)
    normals, offsets = _support_hull(initial_footholds, zmp_half_extents)
    for normal, offset in zip(normals, offsets, strict=True):
        row = np.zeros((k_hull, 2 * nv))
        for a in range(2):
            row[:, a * nv : a * nv + k_hull] = normal[a] * np.eye(k_hull)
        rows_c.append(row)
        lo.append(np.full(k_hull, -1e20))
        hi.append(np.full(k_hull, offset))
    n_zmp = 2 * n + k_hull * len(offsets)
    rows["zmp"] = slice(start, start + n_zmp)
    start += n_zmp
    # Polyhedral friction cone: the octagon inscribed in |μ| <= μ_max, vertices on the axes.
    bound = mu_max * math.cos(math.pi / FRICTION_SIDES)
    for d in range(FRICTION_SIDES // 2):
        theta = math.pi / FRICTION_SIDES * (1 + 2 * d)
        cs = (math.cos(theta), math.sin(theta))
        row = np.zeros((n, 2 * nv))
        r0 = np.zeros(n)
        for a in range(2):
            jm, rm = jmu[a]
            row[:, a * nv : (a + 1) * nv] = cs[a] * jm
            r0 += cs[a] * rm
        rows_c.append(row)
        lo.append(-bound - r0)
        hi.append(bound - r0)
    rows["friction"] = slice(start, start + n * FRICTION_SIDES // 2)
    start += n * FRICTION_SIDES // 2
    # Reachable box of each step relative to its stance foot; lateral bounds keep the
    # landing foot on its own side (no leg crossing).
    for a in range(2):
        d, d0 = _step_difference(m, initial_footholds[1, a])
        row = np.zeros((m, 2 * nv))
        row[:, a * nv + n : (a + 1) * nv] = d
        if a == 0:
            lo_a = np.full(m, step_length[0])
            hi_a = np.full(m, step_length[1])
        else:
            sgn = lateral_sign[2:]
            lo_a = np.where(sgn > 0, step_width[0], -step_width[2])
            hi_a = np.where(sgn > 0, step_width[2], -step_width[0])
        rows_c.append(row)
        lo.append(lo_a - d0)
        hi.append(hi_a - d0)
    rows["reachability"] = slice(start, start + 2 * m)
    rows["boundary"] = slice(0, len(eq_rows))
    qp = PlannerQP(
        H=h,
        g=g,
        A=np.array(eq_rows),
        b=np.array(eq_rhs),
        C=np.vstack(rows_c),
        l=np.concatenate(lo),
        u=np.concatenate(hi),
        rows=rows,
        knots=n,
        steps=m,
    )
    return qp, axes


def _support_hull(feet: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Facets ``normal · z <= offset`` of the hull of two sole boxes (half extents ``half``)."""
    from scipy.spatial import ConvexHull

    corners = np.array(
        [f + half * np.array([sx, sy]) for f in feet for sx in (-1, 1) for sy in (-1, 1)]
    )
    eq = ConvexHull(corners).equations  # normal · p + c <= 0 inside
    return eq[:, :2], -eq[:, 2]


def _step_difference(m: int, stance0: float) -> tuple[np.ndarray, np.ndarray]:
    """p_j − F[j] = D p + d0 for j = 1..M, with F[1] = ``stance0`` fixed."""
    d = np.eye(m)
    d[np.arange(1, m), np.arange(m - 1)] = -1.0
    d0 = np.zeros(m)
    if m:
        d0[0] = -stance0
    return d, d0


@dataclasses.dataclass(frozen=True, kw_only=True)
class SolveInfo:
    """How the QP solve went."""

    status: str
    iterations: int
    solve_time_ms: float  # ProxSuite's own timing (setup excluded) [ms]
    setup_time_ms: float  # [ms]
    objective: float
    violations: Mapping[str, float]

    @property
    def feasible(self) -> bool:
        return max(self.violations.values(), default=0.0) <= FEASIBILITY_TOLERANCE


def solve_proxqp(
    qp: PlannerQP, *, eps_abs: float = 1e-7, max_iter: int = 100, max_iter_in: int = 50
) -> tuple[np.ndarray, SolveInfo]:
    """Solve with ProxSuite's dense ProxQP (cold start); never raises on a bad status.

    Feasible walks converge in 5-15 outer iterations; the caps bound the time spent on
    an infeasible request (ProxQP's inner iterations are otherwise unbounded in practice).
    """
    import proxsuite

    try:
        solver = proxsuite.proxqp.dense.QP(qp.n, qp.n_eq, qp.n_in)
        solver.settings.eps_abs = eps_abs
        solver.settings.eps_rel = 0.0
        solver.settings.max_iter = max_iter
        solver.settings.max_iter_in = max_iter_in
        solver.settings.compute_timings = True
        solver.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        solver.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
        solver.solve()
    except (RuntimeError, ValueError) as e:  # bindings raise these on bad input
        raise PlannerError(f"ProxSuite could not solve the walking QP: {e}") from e
    res = solver.results
    x = np.array(res.x)
    status = str(res.info.status).rsplit(".", 1)[-1]
    info = SolveInfo(
        status=status,
        iterations=int(res.info.iter),
        solve_time_ms=float(res.info.solve_time) * 1e-3,
        setup_time_ms=float(res.info.setup_time) * 1e-3,
        objective=float(0.5 * x @ qp.H @ x + qp.g @ x) if np.all(np.isfinite(x)) else math.nan,
        violations=qp.violations(x)
        if np.all(np.isfinite(x))
        else dict.fromkeys(FAMILIES, math.inf),
    )
    _log.debug("ProxQP: %s in %d iterations, %.3f ms", status, info.iterations, info.solve_time_ms)
    return x, info
