"""Planner QP solve time: ProxSuite (dense ProxQP) against OSQP on the paper's 10 s walk."""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="g1", help="built-in robot (default: g1)")
    parser.add_argument("--velocity", type=float, default=1.0, help="v_des [m/s] (default 1)")
    parser.add_argument("--alpha", type=float, default=1.0, help="alpha, both axes (1)")
    parser.add_argument("--beta", type=float, default=70.0, help="beta, both axes (70)")
    parser.add_argument("--gamma", type=float, default=30.0, help="gamma, both axes (30)")
    parser.add_argument(
        "--repeat",
        type=int,
        default=21,
        help="solves per solver; medians are reported (default 21)",
    )


def _osqp(qp, *, eps: float):
    import qpsolvers
    import scipy.sparse as sp

    finite_lo = qp.l > -1e19
    g_mat = sp.vstack([sp.csc_matrix(qp.C), -sp.csc_matrix(qp.C[finite_lo])]).tocsc()
    h_vec = np.concatenate([qp.u, -qp.l[finite_lo]])
    p_mat, a_mat = sp.csc_matrix(qp.H), sp.csc_matrix(qp.A)

    def solve():
        with warnings.catch_warnings():
            # osqp 1.x announces API changes that qpsolvers does not pass through yet
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            return qpsolvers.solve_qp(
                p_mat,
                qp.g,
                G=g_mat,
                h=h_vec,
                A=a_mat,
                b=qp.b,
                solver="osqp",
                eps_abs=eps,
                eps_rel=0.0,
                max_iter=200_000,
                polishing=True,
                verbose=False,
            )

    return solve


def run(args: argparse.Namespace) -> dict:
    """Median wall time of one cold solve of the planner QP by each solver, same process.

    ``proxsuite_ms`` is ProxQP's init (matrices, preconditioner) plus solve, the work of a
    new plan; ``proxsuite_solve_ms`` the solve alone on an initialized QP (cold start);
    ``osqp_ms`` qpsolvers' OSQP call (setup plus solve) on the same matrices as CSC.
    """
    import proxsuite

    import planner
    import robots

    if args.repeat < 1:
        raise planner.PlannerError(f"--repeat must be >= 1, got {args.repeat}")
    robot = robots.load(args.robot)
    weights = planner.Weights.uniform(alpha=args.alpha, beta=args.beta, gamma=args.gamma)
    gait = planner.Gait(velocity=args.velocity)
    planner.build_problem(robot, gait, weights)  # warm-up: first-call imports
    t0 = time.perf_counter()
    problem = planner.build_problem(robot, gait, weights)
    build_ms = 1e3 * (time.perf_counter() - t0)
    qp = problem.qp
    eps = 1e-7

    dense = proxsuite.proxqp.dense
    cold = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS

    def proxqp():
        solver = dense.QP(qp.n, qp.n_eq, qp.n_in)
        solver.settings.eps_abs = eps
        solver.settings.eps_rel = 0.0
        solver.settings.initial_guess = cold
        solver.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
        solver.solve()
        return solver

    prox_times, solve_times, osqp_times = [], [], []
    osqp = _osqp(qp, eps=1e-6)
    solver = proxqp()  # warm-up (imports, allocation)
    x_osqp = osqp()
    for _ in range(args.repeat):
        t = time.perf_counter()
        solver = proxqp()
        prox_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        solver.solve()
        solve_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        x_osqp = osqp()
        osqp_times.append(time.perf_counter() - t)
    x_prox = np.array(solver.results.x)
    status = str(solver.results.info.status).rsplit(".", 1)[-1]
    if x_osqp is None:
        raise planner.PlannerError("OSQP found no solution of the planner QP")

    def objective(x):
        return float(0.5 * x @ qp.H @ x + qp.g @ x)

    prox_ms = 1e3 * statistics.median(prox_times)
    osqp_ms = 1e3 * statistics.median(osqp_times)
    return {
        "robot": robot.name,
        "duration_s": gait.duration,
        "dt_s": gait.dt,
        "steps": qp.steps,
        "variables": qp.n,
        "constraints": qp.n_eq + qp.n_in,
        "equalities": qp.n_eq,
        "inequalities": qp.n_in,
        "build_ms": build_ms,
        "proxsuite_ms": prox_ms,
        "proxsuite_solve_ms": 1e3 * statistics.median(solve_times),
        "proxsuite_iterations": int(solver.results.info.iter),
        "proxsuite_status": status,
        "osqp_ms": osqp_ms,
        "speedup_vs_osqp": osqp_ms / prox_ms,
        "max_solution_difference": float(np.abs(x_prox - x_osqp).max()),
        "objective_proxsuite": objective(x_prox),
        "objective_osqp": objective(x_osqp),
        "max_violation_proxsuite": max(qp.violations(x_prox).values()),
        "max_violation_osqp": max(qp.violations(x_osqp).values()),
        "repeat": args.repeat,
    }
