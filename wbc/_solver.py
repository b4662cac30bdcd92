"""Control-limited iLQG (Tassa, Erez, Todorov 2012; Tassa, Mansard, Todorov 2014).

Problem: minimize ``sum_t l_t(x_t, u_t) + l_N(x_N)`` subject to
``x_{t+1} = f_t(x_t, u_t)``, ``x_0`` given and ``u_lower_t <= u_t <= u_upper_t``.

Each iteration linearizes the stages along the nominal trajectory, runs the backward
pass (Riccati recursion on the tangent space; at knots where the unconstrained
Newton step would leave the box, the box QP on ``Q_uu`` by projected Newton gives
the feed-forward term, and the gains act on the free subspace only), then a forward
pass ``u = ū + α k + K (x ⊖ x̄)`` (clamped to the box) with a backtracking line search
on the expected decrease. The regularization ``μ`` added to ``Q_uu`` rises by a
factor on a failed factorization or a rejected step and falls on a full step.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from collections.abc import Sequence

import numpy as np
from scipy.linalg import lapack

from . import _kernels
from ._boxqp import box_qp
from ._errors import WBCError
from ._stage import StageData, StageModel

__all__ = ["Problem", "Result", "SolverSettings", "Status", "WarmStart", "shift", "solve"]


class Status(enum.Enum):
    """Why `solve` stopped."""

    CONVERGED = "converged"  #: expected decrease below tolerance
    MAX_ITERATIONS = "max_iterations"  #: iteration budget used up
    TIME_LIMIT = "time_limit"  #: time budget used up
    NO_DESCENT = "no_descent"  #: regularization hit its maximum without an accepted step


@dataclasses.dataclass(frozen=True, kw_only=True)
class SolverSettings:
    """Settings of `solve` (variants by `dataclasses.replace`).

    Attributes:
        max_iterations: iterations (backward + forward pass) at most.
        max_time: wall-time budget; checked before each iteration. [s]
        tolerance: stop when the expected decrease of a full step is below this. [cost]
        reg_init: initial regularization μ added to Q_uu.
        reg_min, reg_max: bounds of μ; exceeding reg_max ends with NO_DESCENT.
        reg_factor: factor by which μ rises on failure and falls on a full step.
        line_search: step lengths α tried in order.
        accept_ratio: accept a step when actual / expected decrease exceeds this.
        box_qp_iterations: iteration cap of the per-knot box QP.
        refresh_gains: when the iteration budget ends right after an accepted step,
            linearize once more so that the returned gains belong to the returned
            trajectory. False saves one linearization and backward pass (the MPC
            choice, as in Crocoddyl): the gains then come from the previous nominal.
        multiple_shooting: a warm start's states are kept as shooting nodes (with gaps
            between ``f(x_t, u_t)`` and ``x_{t+1}``, and between ``x0`` and the first
            node) instead of being replaced by a rollout from ``x0``: the backward pass
            accounts for the gaps and a step of length α closes a fraction α of them
            (FDDP, Mastalli et al. 2020). A warm start that no longer fits the measured
            state is then improved instead of rolled out into divergence.
        accept_increase: with gaps, a step whose model predicts a cost increase (closing
            gaps costs) is accepted while the actual increase stays below this factor
            times the predicted one.
    """

    max_iterations: int = 100
    max_time: float = float("inf")  # [s]
    tolerance: float = 1e-9
    reg_init: float = 1e-9
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_factor: float = 10.0
    line_search: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.0078125)
    accept_ratio: float = 1e-4
    box_qp_iterations: int = 100
    refresh_gains: bool = True
    multiple_shooting: bool = False
    accept_increase: float = 2.0

    def __post_init__(self) -> None:
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 0:
            raise WBCError(
                f"max_iterations must be a non-negative integer, got {self.max_iterations!r}"
            )
        if not self.max_time > 0:
            raise WBCError(f"max_time must be positive, got {self.max_time!r} s")
        if not self.tolerance >= 0:
            raise WBCError(f"tolerance must be >= 0, got {self.tolerance!r}")
        if not (0 <= self.reg_min <= self.reg_init <= self.reg_max):
            raise WBCError(
                "need 0 <= reg_min <= reg_init <= reg_max, got "
                f"{self.reg_min!r}, {self.reg_init!r}, {self.reg_max!r}"
            )
        if not self.reg_factor > 1:
            raise WBCError(f"reg_factor must be > 1, got {self.reg_factor!r}")
        if not self.line_search or any(not 0 < a <= 1 for a in self.line_search):
            raise WBCError(f"line_search steps must lie in (0, 1], got {self.line_search!r}")
        if not self.accept_increase >= 1:
            raise WBCError(f"accept_increase must be >= 1, got {self.accept_increase!r}")


class Problem:
    """A shooting problem: initial state, running stages, terminal stage.

    The stage data are created once here; a problem is re-solved many times (MPC)
    after changing ``x0`` in place (`set_x0`) and the stages' references.

    Args:
        x0: initial state, (nx,).
        running: the ``horizon`` running stages (all with the same ``ndx`` and ``nu``).
        terminal: the terminal stage (called with ``u=None``).
    """

    def __init__(self, x0: np.ndarray, running: Sequence[StageModel], terminal: StageModel) -> None:
        if not running:
            raise WBCError("a problem needs at least one running stage")
        self.running = list(running)
        self.terminal = terminal
        self.state = running[0].state
        self.nx, self.ndx, self.nu = running[0].nx, running[0].ndx, running[0].nu
        for i, m in enumerate([*self.running, terminal]):
            if (m.nx, m.ndx) != (self.nx, self.ndx) or (m is not terminal and m.nu != self.nu):
                raise WBCError(
                    f"stage {i} has (nx, ndx, nu) = ({m.nx}, {m.ndx}, {m.nu}); "
                    f"stage 0 has ({self.nx}, {self.ndx}, {self.nu})"
                )
        self.horizon = len(self.running)
        self.x0 = np.zeros(self.nx)
        self.set_x0(x0)
        self.datas: list[StageData] = [m.create_data() for m in self.running]
        self.terminal_data: StageData = terminal.create_data()
        self._ws: _Workspace | None = None

    def set_x0(self, x0: np.ndarray) -> None:
        """Set the initial state in place, (nx,)."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.nx,):
            raise WBCError(f"x0 must have shape ({self.nx},), got {x0.shape}")
        self.x0[:] = x0

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Control bounds of every knot, (horizon, nu) each (±inf where unbounded)."""
        lo = np.full((self.horizon, self.nu), -np.inf)
        hi = np.full((self.horizon, self.nu), np.inf)
        for t, m in enumerate(self.running):
            if m.u_lower is not None:
                lo[t] = m.u_lower
            if m.u_upper is not None:
                hi[t] = m.u_upper
        return lo, hi

    def calc(self, xs: np.ndarray, us: np.ndarray) -> float:
        """Total cost of ``xs`` (horizon+1, nx), ``us`` (horizon, nu), without rolling out."""
        total = 0.0
        for m, d, x, u in zip(self.running, self.datas, xs, us, strict=False):
            total += m.calc(d, x, u)
        return total + self.terminal.calc(self.terminal_data, xs[self.horizon], None)

    def calc_diff(self, xs: np.ndarray, us: np.ndarray) -> None:
        """Linearize every stage at the given trajectory (writes the stage data)."""
        for m, d, x, u in zip(self.running, self.datas, xs, us, strict=False):
            m.calc_diff(d, x, u)
        self.terminal.calc_diff(self.terminal_data, xs[self.horizon], None)

    def rollout(self, us: np.ndarray, xs_out: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Simulate the controls from ``x0`` (controls clamped to the box); return (xs, cost)."""
        xs = np.empty((self.horizon + 1, self.nx)) if xs_out is None else xs_out
        lo, hi = self.bounds()
        xs[0] = self.x0
        total = 0.0
        for t, (m, d) in enumerate(zip(self.running, self.datas, strict=True)):
            total += m.calc(d, xs[t], np.clip(us[t], lo[t], hi[t]))
            xs[t + 1] = d.xnext
        total += self.terminal.calc(self.terminal_data, xs[-1], None)
        return xs, total

    def workspace(self) -> _Workspace:
        if self._ws is None:
            self._ws = _Workspace(self)
        return self._ws


class _Workspace:
    """Solver buffers of one problem, allocated once."""

    def __init__(self, p: Problem) -> None:
        N, nx, ndx, nu = p.horizon, p.nx, p.ndx, p.nu
        nz = ndx + nu
        self.xs = np.zeros((N + 1, nx))
        self.us = np.zeros((N, nu))
        self.xs_try = np.zeros((N + 1, nx))
        self.us_try = np.zeros((N, nu))
        self.k = np.zeros((N, nu))
        self.K = np.zeros((N, nu, ndx))
        self.Vx = np.zeros(ndx)
        self.Vxx = np.zeros((ndx, ndx))
        self.VF = np.zeros((ndx, nz))
        self.Qz = np.zeros(nz)
        self.Qzz = np.zeros((nz, nz))
        self.QuuK = np.zeros((nu, ndx))
        self.L = np.zeros((nu, nu))  # Cholesky factor of Q_uu + mu I
        self.tmp_x = np.zeros((ndx, ndx))
        self.dx = np.zeros(ndx)
        self.gaps = np.zeros((N + 1, ndx))  # gaps[t]: f(x_{t-1}, u_{t-1}) ⊖ x_t; gaps[0]: x0 ⊖ x_0
        self.Dx = np.zeros((N + 1, ndx))  # full-step deviations of the LQ model
        self.eye_u = np.eye(nu)
        self.lo, self.hi = p.bounds()
        self.bounded = np.isfinite(self.lo).any(axis=1) | np.isfinite(self.hi).any(axis=1)


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Result:
    """What `solve` returns (arrays are copies, safe to keep).

    Attributes:
        xs: state trajectory, (horizon + 1, nx).
        us: controls, (horizon, nu), within the bounds.
        k: feed-forward terms of the last backward pass, (horizon, nu).
        K: feedback gains on the tangent space, (horizon, nu, ndx); zero rows on clamped controls.
        cost: total cost of (xs, us).
        iterations: iterations done.
        status: why the solver stopped.
        expected_decrease: expected decrease of a full step at the last backward pass.
        regularization: μ at the end.
        costs: cost after each iteration (first entry: the initial rollout).
        solve_time: wall time. [s]
        u_lower, u_upper: control bounds per knot, (horizon, nu).
        gap: largest gap left between the shooting nodes (multiple shooting; 0 when the
            trajectory is a rollout of its controls from ``x0``).
        evaluated: the problem's stage data still hold the evaluation of ``(xs, us)``
            (nothing was evaluated after it): a caller may read the knots' residuals
            there instead of evaluating them again, until the problem is used again.
    """

    xs: np.ndarray
    us: np.ndarray
    k: np.ndarray
    K: np.ndarray
    cost: float
    iterations: int
    status: Status
    expected_decrease: float
    regularization: float
    costs: tuple[float, ...]
    solve_time: float  # [s]
    u_lower: np.ndarray
    u_upper: np.ndarray
    state: object = dataclasses.field(repr=False)
    gap: float = 0.0
    evaluated: bool = False

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def horizon(self) -> int:
        return self.us.shape[0]

    def control(self, t: int, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The feedback policy at knot ``t``: ``u = us[t] + K[t] (x ⊖ xs[t])``, clamped, (nu,)."""
        if not 0 <= t < self.horizon:
            raise WBCError(f"knot index {t} outside 0..{self.horizon - 1}")
        dx = self.state.difference(self.xs[t], x)
        u = np.add(self.us[t], self.K[t] @ dx, out=out)
        return np.clip(u, self.u_lower[t], self.u_upper[t], out=u)


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class WarmStart:
    """Initial guess for `solve`: a nominal trajectory and the gains to roll it out with."""

    xs: np.ndarray  # (horizon + 1, nx)
    us: np.ndarray  # (horizon, nu)
    K: np.ndarray | None = None  # (horizon, nu, ndx)


def shift(result: Result, steps: int = 1) -> WarmStart:
    """The solution advanced by ``steps`` knots, the last knot repeated (MPC warm start)."""
    n = result.horizon
    if not 0 <= steps <= n:
        raise WBCError(f"shift steps must be in 0..{n}, got {steps}")
    idx_u = np.minimum(np.arange(n) + steps, n - 1)
    idx_x = np.minimum(np.arange(n + 1) + steps, n)
    return WarmStart(xs=result.xs[idx_x], us=result.us[idx_u], K=result.K[idx_u])


def solve(
    problem: Problem,
    xs_init: np.ndarray | None = None,
    us_init: np.ndarray | None = None,
    settings: SolverSettings | None = None,
    *,
    gains: np.ndarray | None = None,
) -> Result:
    """Minimize the problem's cost by control-limited iLQG.

    Args:
        problem: the shooting problem (its ``x0`` is the initial state).
        xs_init: nominal states (horizon + 1, nx), used only together with ``gains``.
        us_init: initial controls (horizon, nu); zeros (clamped) if None.
        settings: solver settings (defaults if None).
        gains: feedback gains (horizon, nu, ndx): the initial rollout is then
            ``u = us_init + gains (x ⊖ xs_init)``, which keeps a shifted MPC warm start
            close to its trajectory when ``x0`` moved. Without them it is open loop.

    Returns:
        A `Result`; a non-converged solve is a result with its status, not an error.

    Raises:
        WBCError: wrong shapes.
    """
    s = settings or SolverSettings()
    t_start = time.perf_counter()
    p = problem
    ws = p.workspace()
    N, nu = p.horizon, p.nu
    ws.lo, ws.hi = p.bounds()
    ws.bounded = np.isfinite(ws.lo).any(axis=1) | np.isfinite(ws.hi).any(axis=1)

    if isinstance(xs_init, WarmStart):
        xs_init, us_init, gains = xs_init.xs, xs_init.us, xs_init.K
    us0 = np.zeros((N, nu)) if us_init is None else np.asarray(us_init, dtype=float)
    if us0.shape != (N, nu):
        raise WBCError(f"us_init must have shape ({N}, {nu}), got {us0.shape}")
    shooting = s.multiple_shooting and xs_init is not None
    gaps = None  # the gaps between the nodes, while there are any (multiple shooting)
    if shooting:
        xs_init = np.asarray(xs_init, dtype=float)
        if xs_init.shape != (N + 1, p.nx):
            raise WBCError(f"xs_init must be ({N + 1}, {p.nx}), got {xs_init.shape}")
        ws.xs[:] = xs_init
        np.clip(us0, ws.lo, ws.hi, out=ws.us)
        ws.k[:] = 0.0
        ws.K[:] = 0.0
        cost = _evaluate_nodes(p, ws, linearize=s.max_iterations > 0)
        gaps = ws.gaps
        linearized = s.max_iterations > 0 and np.isfinite(cost)
    elif gains is not None:
        if xs_init is None:
            raise WBCError("gains given without xs_init: the feedback needs its nominal states")
        xs_init = np.asarray(xs_init, dtype=float)
        gains = np.asarray(gains, dtype=float)
        if xs_init.shape != (N + 1, p.nx) or gains.shape != (N, nu, p.ndx):
            raise WBCError(
                f"xs_init must be ({N + 1}, {p.nx}) and gains ({N}, {nu}, {p.ndx}), "
                f"got {xs_init.shape} and {gains.shape}"
            )
        ws.k[:] = 0.0
        ws.K[:] = gains
        ws.us[:] = us0
        ws.xs[:] = xs_init
        # The stages are linearized as the rollout reaches them (calc_diff also gives
        # the next state and the cost): the first iteration needs no second pass.
        cost = _forward(p, ws, 0.0, linearize=s.max_iterations > 0)
        ws.xs[:], ws.us[:] = ws.xs_try, ws.us_try
        linearized = s.max_iterations > 0 and np.isfinite(cost)
    else:
        np.clip(us0, ws.lo, ws.hi, out=ws.us)
        _, cost = p.rollout(ws.us, ws.xs)
        linearized = False

    mu = s.reg_init
    # The stage data hold the evaluation of (ws.xs, ws.us) (a diverged one stopped early).
    current = bool(np.isfinite(cost))
    costs = [cost]
    status = Status.MAX_ITERATIONS
    expected = np.inf
    iterations = 0
    need_linearization = not linearized
    gains_stale = False  # an accepted step since the last backward pass
    if not np.isfinite(cost):
        # The initial rollout diverged: there is no trajectory to linearize about.
        status = Status.NO_DESCENT
        need_linearization = False
    while iterations < s.max_iterations and np.isfinite(cost):
        if time.perf_counter() - t_start > s.max_time:
            status = Status.TIME_LIMIT
            break
        iterations += 1
        if need_linearization:
            p.calc_diff(ws.xs, ws.us)
            current = True
            if gaps is not None:
                _update_gaps(p, ws)
            need_linearization = False
        gains_stale = False
        # Backward pass, raising μ until every Q_uu factorizes.
        while True:
            dv = _backward(p, ws, mu, s, gaps)
            if dv is not None:
                break
            mu = max(mu * s.reg_factor, s.reg_min if s.reg_min > 0 else 1e-9)
            if mu > s.reg_max:
                break
        if dv is None:
            status = Status.NO_DESCENT
            break
        d1, d2 = dv if gaps is None else _model_change(p, ws, gaps)
        expected = -(d1 + d2)
        if gaps is None and expected < s.tolerance:
            status = Status.CONVERGED
            costs.append(cost)
            break
        accepted = False
        # When the trajectory will be linearized again (another iteration, or the final
        # gain refresh), the first trial (the full step, nearly always accepted) is
        # linearized as it is rolled out; if it is rejected, the old linearization has
        # been overwritten and is redone before the next backward pass.
        fuse = iterations < s.max_iterations or s.refresh_gains
        current = False
        for i, alpha in enumerate(s.line_search):
            linearized = fuse and i == 0
            new_cost = _forward(p, ws, alpha, linearize=linearized, gaps=gaps)
            exp_a = -(alpha * d1 + alpha * alpha * d2)
            if not np.isfinite(new_cost):
                continue
            if exp_a >= 0 or gaps is None:
                ok = cost - new_cost >= s.accept_ratio * exp_a
            else:  # closing the gaps is predicted to cost: accept a bounded increase
                ok = cost - new_cost >= s.accept_increase * exp_a
            if ok:
                accepted = True
                break
        if accepted:
            ws.xs, ws.xs_try = ws.xs_try, ws.xs
            ws.us, ws.us_try = ws.us_try, ws.us
            cost = new_cost
            current = True
            if gaps is not None:
                if alpha == 1.0:
                    gaps = None  # a full step is a rollout from x0: no gaps left
                    ws.gaps[:] = 0.0
                else:  # the stage data hold the accepted trial's next states
                    _update_gaps(p, ws)
            need_linearization = not linearized
            gains_stale = True
            if alpha >= 0.5:
                mu = max(mu / s.reg_factor, s.reg_min)
        else:
            need_linearization = fuse
            mu = max(mu * s.reg_factor, s.reg_min if s.reg_min > 0 else 1e-9)
            if mu > s.reg_max:
                status = Status.NO_DESCENT
                costs.append(cost)
                break
        costs.append(cost)
    # The gains must belong to the returned trajectory: if it moved since the last
    # backward pass (budget ran out after an accepted step), refresh them.
    if gains_stale and s.refresh_gains:
        if need_linearization:
            p.calc_diff(ws.xs, ws.us)
            current = True
            if gaps is not None:
                _update_gaps(p, ws)
        dv = _backward(p, ws, mu, s, gaps)
        if dv is not None:
            d1, d2 = dv if gaps is None else _model_change(p, ws, gaps)
            expected = -(d1 + d2)
    return Result(
        xs=ws.xs.copy(),
        us=ws.us.copy(),
        k=ws.k.copy(),
        K=ws.K.copy(),
        cost=float(cost),
        iterations=iterations,
        status=status,
        expected_decrease=float(expected),
        regularization=float(mu),
        costs=tuple(costs),
        solve_time=time.perf_counter() - t_start,
        u_lower=ws.lo.copy(),
        u_upper=ws.hi.copy(),
        state=p.state,
        gap=0.0 if gaps is None else float(np.abs(gaps).max()),
        evaluated=current,
    )


def _backward(
    p: Problem, ws: _Workspace, mu: float, s: SolverSettings, gaps: np.ndarray | None = None
) -> tuple[float, float] | None:
    """Riccati recursion; fills ws.k, ws.K. Returns (Σ k^T Q_u, Σ ½ k^T Q_uu k), None on failure.

    With ``gaps`` (multiple shooting), the value function of node t + 1 is taken at the
    end of the gap: ``V_x + V_xx f̄_{t+1}``.
    """
    ndx = p.ndx
    td = p.terminal_data
    Vx, Vxx = ws.Vx, ws.Vxx
    Vx[:] = td.Lx
    Vxx[:] = td.Lxx
    d1 = d2 = 0.0
    Qz, Qzz, VF, QuuK, L = ws.Qz, ws.Qzz, ws.VF, ws.QuuK, ws.L
    Qu, Qux, Quu = Qz[ndx:], Qzz[ndx:, :ndx], Qzz[ndx:, ndx:]
    for t in range(p.horizon - 1, -1, -1):
        d = p.datas[t]
        k, K, u = ws.k[t], ws.K[t], ws.us[t]
        if gaps is not None:
            Vx += Vxx @ gaps[t + 1]
        # Q, the Cholesky factor of Q_uu + mu I, the Newton step and, when it stays
        # inside the bounds, the gains and the value update: one compiled call.
        status, a, b = _kernels.riccati_knot(
            d.Fxu, d.Lz, d.Lzz, Vx, Vxx, mu, ndx, u, ws.lo[t], ws.hi[t], ws.bounded[t],
            Qz, Qzz, VF, L, k, K, QuuK, ws.tmp_x,
        )
        if status < 0:
            return None
        if status > 0:  # the Newton step leaves the bounds: box QP on Q_uu + mu I
            quu_reg = Quu + mu * ws.eye_u
            res = box_qp(
                quu_reg, Qu, ws.lo[t] - u, ws.hi[t] - u, k, max_iterations=s.box_qp_iterations
            )
            if not res.ok:
                return None
            k[:] = res.x
            K[:] = 0.0
            if res.chol is not None:
                f = res.free
                Kf, _ = lapack.dpotrs(res.chol, Qux[f], lower=1)
                K[f] = -Kf
            a, b = _kernels.value_update(Qz, Qzz, ndx, k, K, Vx, Vxx, QuuK, ws.tmp_x)
        d1 += a
        d2 += b
    return d1, d2


def _forward(
    p: Problem, ws: _Workspace, alpha: float, linearize: bool = False, gaps=None
) -> float:
    # A rejected trial may diverge (overflow, NaN): it is detected and discarded.
    with np.errstate(all="ignore"):
        return _forward_unguarded(p, ws, alpha, linearize, gaps)


def _evaluate_nodes(p: Problem, ws: _Workspace, linearize: bool) -> float:
    """Evaluate (and linearize) every stage at the nodes ws.xs, ws.us; fill ws.gaps."""
    with np.errstate(all="ignore"):
        if linearize:
            p.calc_diff(ws.xs, ws.us)
            total = sum(d.cost for d in p.datas) + p.terminal_data.cost
        else:
            total = p.calc(ws.xs, ws.us)
    _update_gaps(p, ws)
    return total if np.isfinite(total) else np.inf


def _update_gaps(p: Problem, ws: _Workspace) -> None:
    """``gaps[t+1] = f(x_t, u_t) ⊖ x_{t+1}`` from the stage data, ``gaps[0] = x0 ⊖ x_0``."""
    diff = p.state.difference
    diff(ws.xs[0], p.x0, out=ws.gaps[0])
    for t, d in enumerate(p.datas):
        diff(ws.xs[t + 1], d.xnext, out=ws.gaps[t + 1])


def _model_change(p: Problem, ws: _Workspace, gaps: np.ndarray) -> tuple[float, float]:
    """The LQ model's cost change of the full step, as (linear, quadratic) parts.

    The step of length α changes the cost by ``α G + α² H`` by the model (every input
    of the linearized rollout, feed-forward and gaps, scales with α); returns (G, H)
    with H the half curvature, so that the expected decrease is ``-(α G + α² H)``.
    """
    ndx = p.ndx
    Dx = ws.Dx
    Dx[0] = gaps[0]
    G = H = 0.0
    dz = ws.Qz  # scratch: the backward pass that filled it is done
    for t, d in enumerate(p.datas):
        dz[:ndx] = Dx[t]
        np.matmul(ws.K[t], Dx[t], out=dz[ndx:])
        dz[ndx:] += ws.k[t]
        G += float(d.Lz @ dz)
        H += 0.5 * float(dz @ (d.Lzz @ dz))
        np.matmul(d.Fxu, dz, out=Dx[t + 1])
        Dx[t + 1] += gaps[t + 1]
    td = p.terminal_data
    G += float(td.Lx @ Dx[-1])
    H += 0.5 * float(Dx[-1] @ (td.Lxx @ Dx[-1]))
    return G, H


def _forward_unguarded(
    p: Problem, ws: _Workspace, alpha: float, linearize: bool, gaps=None
) -> float:
    """Roll out ``u = ū + α k + K (x ⊖ x̄)`` (clamped) into ws.xs_try, ws.us_try; return cost.

    With ``linearize`` every stage is evaluated by ``calc_diff`` (same next state and
    cost, plus the derivatives), so the stage data hold the linearization of the new
    trajectory.
    """
    xs, us, xt, ut = ws.xs, ws.us, ws.xs_try, ws.us_try
    dx = ws.dx
    diff = p.state.difference
    xt[0] = p.x0
    total = 0.0
    for t, (m, d) in enumerate(zip(p.running, p.datas, strict=True)):
        diff(xs[t], xt[t], out=dx)
        u = ut[t]
        np.matmul(ws.K[t], dx, out=u)
        u += us[t]
        if alpha:
            u += alpha * ws.k[t]
        if ws.bounded[t]:  # np.clip, without its Python wrapper (same numbers)
            np.maximum(u, ws.lo[t], out=u)
            np.minimum(u, ws.hi[t], out=u)
        if linearize:
            m.calc_diff(d, xt[t], u)
            total += d.cost
        else:
            total += m.calc(d, xt[t], u)
        if not np.isfinite(total):
            return np.inf
        if gaps is not None and alpha < 1.0:  # keep a fraction 1 - α of the gap
            p.state.integrate(d.xnext, (alpha - 1.0) * gaps[t + 1], out=xt[t + 1])
        else:
            xt[t + 1] = d.xnext
    if linearize:
        p.terminal.calc_diff(p.terminal_data, xt[p.horizon], None)
        return total + p.terminal_data.cost
    return total + p.terminal.calc(p.terminal_data, xt[p.horizon], None)
