"""iLQG core on problems with known answers: LQR, box-constrained least squares, pendulum."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import wbc
from wbc import Problem, SolverSettings, Status, solve
from wbc._stage import LQStage

EXACT = SolverSettings(reg_init=0.0, reg_min=0.0, max_iterations=1)


def _random_lq(rng, n=4, m=2, horizon=12):
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    c = 0.05 * rng.standard_normal(n)
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.1, 1.0, m))
    q = rng.standard_normal(n)
    QN = 10 * np.eye(n)
    running = [LQStage(A=A, B=B, c=c, Q=Q, R=R, q=q) for _ in range(horizon)]
    terminal = LQStage(Q=QN)
    x0 = rng.standard_normal(n)
    return Problem(x0, running, terminal), (A, B, c, Q, R, q, QN)


def _lqr(A, B, c, Q, R, q, QN, horizon, x0):
    """Closed-form finite-horizon LQR with affine terms: u_t = k_t + K_t x_t."""
    S, s = QN.copy(), np.zeros(len(x0))
    Ks, ks = [], []
    for _ in range(horizon):
        H = R + B.T @ S @ B
        G = B.T @ S @ A
        g = B.T @ (S @ c + s)
        K = -np.linalg.solve(H, G)
        k = -np.linalg.solve(H, g)
        s = q + A.T @ (S @ c + s) + K.T @ (H @ k + g) + G.T @ k
        S = Q + A.T @ S @ A + K.T @ H @ K + K.T @ G + G.T @ K
        Ks.append(K)
        ks.append(k)
    Ks, ks = Ks[::-1], ks[::-1]
    xs, us = [x0], []
    for t in range(horizon):
        us.append(ks[t] + Ks[t] @ xs[-1])
        xs.append(A @ xs[-1] + B @ us[-1] + c)
    return np.array(xs), np.array(us), np.array(Ks)


def test_one_iteration_equals_lqr():
    rng = np.random.default_rng(0)
    problem, mats = _random_lq(rng)
    xs, us, Ks = _lqr(*mats, problem.horizon, problem.x0)
    res = solve(problem, us_init=rng.standard_normal((problem.horizon, problem.nu)), settings=EXACT)
    assert res.iterations == 1
    np.testing.assert_allclose(res.us, us, atol=1e-10)
    np.testing.assert_allclose(res.xs, xs, atol=1e-10)
    np.testing.assert_allclose(res.K, Ks, atol=1e-10)
    # A second iteration finds nothing left to gain.
    res2 = solve(problem, us_init=res.us, settings=dataclasses.replace(EXACT, max_iterations=5))
    assert res2.converged and res2.expected_decrease < 1e-9
    assert res2.cost == pytest.approx(res.cost, abs=1e-12)


def test_policy_and_shift():
    rng = np.random.default_rng(1)
    problem, _ = _random_lq(rng)
    res = solve(problem, settings=SolverSettings())
    # On the nominal trajectory the policy returns the nominal control.
    np.testing.assert_allclose(res.control(3, res.xs[3]), res.us[3], atol=1e-12)
    dx = 1e-3 * rng.standard_normal(problem.nx)
    np.testing.assert_allclose(
        res.control(3, res.xs[3] + dx), res.us[3] + res.K[3] @ dx, atol=1e-12
    )
    warm = wbc.shift(res)
    np.testing.assert_array_equal(warm.us[:-1], res.us[1:])
    np.testing.assert_array_equal(warm.us[-1], res.us[-1])
    np.testing.assert_array_equal(warm.xs[:-1], res.xs[1:])
    # Warm start from the shifted solution, x0 = the solution's second state.
    problem.set_x0(res.xs[1])
    res2 = solve(problem, warm, settings=SolverSettings(max_iterations=1))
    assert res2.iterations == 1 and res2.cost <= res2.costs[0] + 1e-12
    with pytest.raises(wbc.WBCError, match="knot index"):
        res.control(problem.horizon, res.xs[0])


def _least_squares_problem(rng, horizon=8, n=3, m=3, bound=0.3):
    """Linear dynamics, quadratic cost: the optimum over all u is a bounded least squares."""
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    target = np.array([2.0, -1.5, 1.0])[:n]
    r = 0.05
    Q = np.eye(n)
    lo, hi = -bound * np.ones(m), bound * np.ones(m)
    running = [
        LQStage(A=A, B=B, Q=Q, q=-target, R=r * np.eye(m), u_lower=lo, u_upper=hi)
        for _ in range(horizon)
    ]
    terminal = LQStage(Q=10 * Q, q=-10 * target)
    x0 = np.zeros(n)
    problem = Problem(x0, running, terminal)
    # Stack x_t = Phi_t u + x_t^0 (x0 = 0) and write the cost as ||M u - b||^2 / 2 + const.
    rows, rhs = [], []
    Phi = np.zeros((n, m * horizon))
    for t in range(horizon):
        if t > 0:
            rows.append(Phi.copy())
            rhs.append(target)
        e = np.zeros((m, m * horizon))
        e[:, t * m : (t + 1) * m] = np.eye(m)
        rows.append(np.sqrt(r) * e)
        rhs.append(np.zeros(m))
        Phi = A @ Phi + B @ e
    rows.append(np.sqrt(10) * Phi)
    rhs.append(np.sqrt(10) * target)
    M, b = np.vstack(rows), np.concatenate(rhs)
    ref = lsq_linear(
        M, b, bounds=(np.tile(lo, horizon), np.tile(hi, horizon)), tol=1e-14, method="bvls"
    )
    return problem, ref.x.reshape(horizon, m), (lo, hi)


def test_box_constrained_optimum_and_clamped_set():
    rng = np.random.default_rng(2)
    problem, u_ref, (lo, hi) = _least_squares_problem(rng)
    res = solve(problem, settings=SolverSettings(max_iterations=50, tolerance=1e-12))
    assert res.converged
    assert np.all(res.us >= lo - 1e-15) and np.all(res.us <= hi + 1e-15)
    np.testing.assert_allclose(res.us, u_ref, atol=1e-6)
    at_bound_ref = (np.abs(u_ref - lo) < 1e-8) | (np.abs(u_ref - hi) < 1e-8)
    assert at_bound_ref.any() and not at_bound_ref.all()  # the toy really is constrained
    at_bound = (res.us <= lo + 1e-9) | (res.us >= hi - 1e-9)
    np.testing.assert_array_equal(at_bound, at_bound_ref)
    # Gains vanish on clamped controls (the free subspace is where feedback acts) ...
    clamped_rows = res.K[at_bound]
    assert np.abs(clamped_rows).max() < 1e-12
    # ... and every control the policy returns stays in the box.
    for t in range(problem.horizon):
        u = res.control(t, res.xs[t] + rng.standard_normal(problem.nx))
        assert np.all(u >= lo) and np.all(u <= hi)


def test_box_qp_matches_bounded_least_squares():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = 6
        L = rng.standard_normal((n + 2, n))
        b = 3 * rng.standard_normal(n + 2)
        lo, hi = -np.ones(n), np.ones(n)
        res = wbc.box_qp(L.T @ L, -L.T @ b, lo, hi)
        ref = lsq_linear(L, b, bounds=(lo, hi), tol=1e-14, method="bvls")
        assert res.ok
        np.testing.assert_allclose(res.x, ref.x, atol=1e-7)
        np.testing.assert_array_equal(res.free, (ref.x > lo + 1e-9) & (ref.x < hi - 1e-9))


class Pendulum(wbc.StageModel):
    """theta'' = (u - m g l sin(theta) - b theta') / (m l^2), semi-implicit Euler."""

    def __init__(self, dt, u_max, terminal=False):
        self.state = wbc.VectorState(2)
        self.nu = 1
        self.dt, self.terminal = dt, terminal
        self.u_lower, self.u_upper = np.array([-u_max]), np.array([u_max])
        self.mgl, self.ml2, self.b = 1.0 * 9.81 * 1.0, 1.0, 0.1

    def _cost(self, x, u):
        e = np.array([x[0] - np.pi, x[1]])
        if self.terminal:
            return 0.5 * 100.0 * e @ e, 100.0 * e, 100.0 * np.eye(2)
        w = np.array([0.1, 0.01])
        return (
            (0.5 * (w * e) @ e + 0.5 * 0.01 * u @ u) * self.dt,
            w * e * self.dt,
            np.diag(w) * self.dt,
        )

    def calc(self, data, x, u):
        if not self.terminal:
            acc = (u[0] - self.mgl * np.sin(x[0]) - self.b * x[1]) / self.ml2
            v = x[1] + self.dt * acc
            data.xnext[:] = (x[0] + self.dt * v, v)
        data.cost = self._cost(x, u)[0]
        return data.cost

    def calc_diff(self, data, x, u):
        self.calc(data, x, u)
        _, g, H = self._cost(x, u)
        data.Lx[:] = g
        data.Lxx[:] = H
        if self.terminal:
            return
        data.Lu[:] = 0.01 * u * self.dt
        data.Luu[:] = 0.01 * self.dt
        dt = self.dt
        dv = np.array(
            [-self.mgl * np.cos(x[0]) / self.ml2 * dt, 1 - self.b / self.ml2 * dt, dt / self.ml2]
        )
        data.Fxu[1] = dv
        data.Fxu[0] = dt * dv
        data.Fxu[0, 0] += 1.0


def test_pendulum_swing_up_with_limited_torque():
    dt, horizon, u_max = 0.02, 200, 4.0  # 4 N m < m g l = 9.81 N m: it must pump
    running = [Pendulum(dt, u_max) for _ in range(horizon)]
    problem = Problem(np.zeros(2), running, Pendulum(dt, u_max, terminal=True))
    res = solve(
        problem,
        us_init=np.full((horizon, 1), 0.1),
        settings=SolverSettings(max_iterations=300, tolerance=1e-8),
    )
    assert res.converged, res.status
    assert np.all(np.abs(res.us) <= u_max)
    assert np.abs(res.us).max() == pytest.approx(u_max)  # the limit is used
    assert abs(res.xs[-1, 0] - np.pi) < 0.05 and abs(res.xs[-1, 1]) < 0.2
    assert all(b <= a + 1e-12 for a, b in zip(res.costs, res.costs[1:], strict=False))


def test_settings_and_shapes_are_validated():
    with pytest.raises(wbc.WBCError, match="max_iterations"):
        SolverSettings(max_iterations=-1)
    with pytest.raises(wbc.WBCError, match="reg_factor"):
        SolverSettings(reg_factor=1.0)
    problem, _ = _random_lq(np.random.default_rng(4))
    with pytest.raises(wbc.WBCError, match="us_init"):
        solve(problem, us_init=np.zeros((3, 3)))
    with pytest.raises(wbc.WBCError, match="x0"):
        problem.set_x0(np.zeros(2))
    res = solve(problem, settings=SolverSettings(max_iterations=0))
    assert res.status is Status.MAX_ITERATIONS and res.iterations == 0


def test_multiple_shooting_closes_the_gaps_of_an_infeasible_warm_start():
    # Nodes that are no trajectory at all (random states, random controls, and a first
    # node away from x0): on linear dynamics one exact multiple-shooting iteration lands
    # on the LQR solution, gaps closed, as single shooting does from any controls.
    rng = np.random.default_rng(4)
    problem, mats = _random_lq(rng)
    xs, us, _ = _lqr(*mats, problem.horizon, problem.x0)
    nodes = rng.standard_normal((problem.horizon + 1, problem.nx))
    controls = rng.standard_normal((problem.horizon, problem.nu))
    shooting = dataclasses.replace(EXACT, multiple_shooting=True)
    res = solve(problem, nodes, controls, settings=shooting)
    assert res.iterations == 1 and res.gap == 0.0
    np.testing.assert_allclose(res.us, us, atol=1e-9)
    np.testing.assert_allclose(res.xs, xs, atol=1e-9)
    # Without the option the states are ignored (no gains given): the same optimum.
    single = solve(problem, nodes, controls, settings=EXACT)
    np.testing.assert_allclose(single.us, us, atol=1e-9)


def test_multiple_shooting_swings_the_pendulum_up_from_a_straight_line_guess():
    # A guess that is no motion of the pendulum (the angle going straight from 0 to pi
    # at rest torque): multiple shooting starts from it, gaps and all, and converges to
    # a swing-up within the torque limit with every gap closed.
    dt, horizon, u_max = 0.02, 200, 4.0
    running = [Pendulum(dt, u_max) for _ in range(horizon)]
    problem = Problem(np.zeros(2), running, Pendulum(dt, u_max, terminal=True))
    nodes = np.zeros((horizon + 1, 2))
    nodes[:, 0] = np.linspace(0.0, np.pi, horizon + 1)
    settings = SolverSettings(max_iterations=300, tolerance=1e-8, multiple_shooting=True)
    res = solve(problem, nodes, np.zeros((horizon, 1)), settings=settings)
    assert res.converged, res.status
    assert res.gap == 0.0
    assert np.all(np.abs(res.us) <= u_max)
    assert abs(res.xs[-1, 0] - np.pi) < 0.05 and abs(res.xs[-1, 1]) < 0.2
    # The trajectory is a rollout of its controls from x0.
    xs, _ = problem.rollout(res.us)
    np.testing.assert_allclose(xs, res.xs, atol=1e-9)
