"""Planner QP solve time: ProxSuite (dense ProxQP) against OSQP on the paper's 10 s walk,
and the receding re-plan (warm ProxSuite against its cold solve and OSQP) on 10 s and 80 s."""

from __future__ import annotations

import argparse
import math
import statistics
import time
import warnings

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="g1",
                        help="built-in robot (g1, talos) or a robot TOML file (default: g1)")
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
    parser.add_argument(
        "--long",
        type=float,
        default=80.0,
        help="duration of the long walk of the receding figures [s] (default 80)",
    )


def _require_osqp() -> None:
    """The OSQP comparison needs the ``bench`` extra.

    Raises:
        TuneError: qpsolvers or osqp missing (the message names the extra).
    """
    import importlib.util

    from .._errors import TuneError

    missing = [m for m in ("qpsolvers", "osqp") if importlib.util.find_spec(m) is None]
    if missing:
        raise TuneError(
            f"bench planner compares ProxSuite with OSQP, which needs {' and '.join(missing)}: "
            "install the bench extra, e.g. .venv/bin/pip install -e '.[bench]'"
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

    if args.repeat < 1:
        raise planner.PlannerError(f"--repeat must be >= 1, got {args.repeat}")
    _require_osqp()
    from ._args import parse_robot

    robot = parse_robot(args.robot)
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
    if not (math.isfinite(args.long) and args.long >= gait.duration):
        raise planner.PlannerError(
            f"--long must be a duration >= {gait.duration:g} s, got {args.long:g}"
        )
    short = _receding(robot, weights, 0.5, gait.duration)
    long = _receding(robot, weights, 0.5, args.long)
    receding = {
        "warm_ms": short["warm_ms"],
        "replans_per_s": short["replans_per_s"],
        "warm_ms_long": long["warm_ms"],
        "replans_per_s_long": long["replans_per_s"],
        "receding": {f"{short['duration_s']:g}s": short, f"{long['duration_s']:g}s": long},
    }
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
        **receding,
    }


#: Perturbation of the measured CoM state at each benchmarked re-plan (seeded): the
#: re-solve then has work to do (an undisturbed re-plan starts at its optimum).
_NOISE_POSITION = 0.005  # [m]
_NOISE_VELOCITY = 0.02  # [m/s]


def _receding(robot, weights, velocity: float, duration: float, *, seed: int = 0) -> dict:
    """Re-plan at every knot of a ``duration`` walk from perturbed states; time the warm
    re-solve, the cold solve of the same window QP (fresh ProxSuite solver) and OSQP."""
    import os

    import proxsuite

    import planner

    from ._args import default_walk_window

    t_start, t_stop = default_walk_window(duration)
    gait = planner.Gait(velocity=velocity, duration=duration, t_start_walk=t_start,
                        t_stop_walk=t_stop)
    t0 = time.perf_counter()
    problem = planner.build_problem(robot, gait, weights)
    x, info = planner.solve_proxqp(problem.qp)
    offline_ms = 1e3 * (time.perf_counter() - t0)
    plan = planner._planner.plan_from_solution(problem, x)
    settings = planner.RecedingSettings(dcm_deadband=0.0)
    receding = planner.RecedingPlanner(problem, plan, settings)
    rng = np.random.default_rng(seed)
    warm, total, cold, osqp, iters, diffs, sizes = [], [], [], [], [], [], []
    failures = 0
    knots = [k for k in range(gait.knots) if receding.is_replan_knot(k)]
    for i, k in enumerate(knots):
        c = receding.plan.com[k] + rng.normal(0.0, _NOISE_POSITION, 2)
        cd = receding.plan.com_velocity[k] + rng.normal(0.0, _NOISE_VELOCITY, 2)
        if i % 5 == 0:  # the same window QP, solved cold and by OSQP
            qp = receding.build(k, *receding.initial_state(k, c, cd)[:2])
            sizes.append(qp.n)
            t = time.perf_counter()
            solver = proxsuite.proxqp.dense.QP(qp.n, qp.A.shape[0], qp.C.shape[0])
            solver.settings.eps_abs = settings.eps_abs
            solver.settings.eps_rel = 0.0
            solver.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
            solver.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u)
            solver.solve()
            cold.append(time.perf_counter() - t)
            solve = _osqp(qp, eps=1e-6)
            t = time.perf_counter()
            x_osqp = solve()
            osqp.append(time.perf_counter() - t)
        result = receding.replan(k, c, cd)
        if not result.solved:
            failures += 1
            continue
        warm.append(result.solve_ms)
        total.append(result.total_ms)
        iters.append(result.iterations)
        if i % 5 == 0 and x_osqp is not None:
            x_cold = np.array(solver.results.x)
            diffs.append(float(np.abs(x_cold - x_osqp).max()))
    warm_ms = statistics.median(warm)
    cold_ms = 1e3 * statistics.median(cold)
    osqp_ms = 1e3 * statistics.median(osqp)
    return {
        "duration_s": duration,
        "knots": gait.knots,
        "offline_variables": problem.qp.n,
        "offline_cold_ms": offline_ms,
        "offline_status": info.status,
        "window_s": settings.window,
        "window_variables_median": float(np.median(sizes)),
        "replans": len(knots),
        "replan_failures": failures,
        "structures": receding.stats.structures,
        "warm_ms": warm_ms,
        "warm_iterations_median": float(np.median(iters)),
        "replan_total_ms": statistics.median(total),
        "replans_per_s": 1e3 / statistics.median(total),
        "cold_window_ms": cold_ms,
        "osqp_window_ms": osqp_ms,
        "warm_speedup_vs_cold": cold_ms / warm_ms,
        "warm_speedup_vs_osqp": osqp_ms / warm_ms,
        "max_solution_difference_osqp": max(diffs) if diffs else math.nan,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }
