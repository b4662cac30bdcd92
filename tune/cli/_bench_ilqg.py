"""iLQG on the G1 reference problem of `wbc._reference.reference_problem` (40 knots ×
10 ms, both soles in rigid 6D contact, the CoM 5 cm forward; the problem Crocoddyl's
BoxFDDP was measured on).

Figures: iterations to convergence, final cost, median time per iteration, per warm
one-iteration re-solve (previous solution shifted by one knot, x0 = its second state),
and per linearization (calc + calc_diff over the horizon). Compare with the reference
script run back to back on the same machine (OMP_NUM_THREADS=1).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=5, help="solves to take the median of")


def run(args: argparse.Namespace) -> dict:
    import pinocchio as pin

    import robots
    import wbc
    from wbc._reference import reference_problem

    repeats = int(args.repeats)
    if repeats < 1:
        raise wbc.WBCError(f"--repeats must be >= 1, got {repeats}")
    ref = reference_problem(robots.load("g1"))
    p = ref.problem
    xs0, us0 = ref.xs_init, ref.us_init

    lin, lin_diff = [], []
    for _ in range(30):
        t = time.perf_counter()
        p.calc(xs0, us0)
        p.calc_diff(xs0, us0)
        lin.append(time.perf_counter() - t)
        t = time.perf_counter()
        p.calc_diff(xs0, us0)
        lin_diff.append(time.perf_counter() - t)

    settings = wbc.SolverSettings(max_iterations=100, tolerance=1e-9)
    runs = []
    for _ in range(repeats):
        res = wbc.solve(p, xs0, us0, settings)
        runs.append((res.solve_time, res))
    seconds, res = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    # Iterations with a forward pass (the last one only finds the expected decrease ~ 0).
    steps = res.iterations - (1 if res.converged else 0)

    warm_settings = dataclasses.replace(settings, max_iterations=1, refresh_gains=False)
    warm, warm_refresh = [], []
    p.set_x0(res.xs[1])
    start = wbc.shift(res)
    for _ in range(max(10, 2 * repeats)):
        t = time.perf_counter()
        wbc.solve(p, start, settings=warm_settings)
        warm.append(time.perf_counter() - t)
        t = time.perf_counter()
        wbc.solve(p, start, settings=dataclasses.replace(warm_settings, refresh_gains=True))
        warm_refresh.append(time.perf_counter() - t)
    p.set_x0(xs0[0])
    bounded = bool(np.all(res.us >= res.u_lower) and np.all(res.us <= res.u_upper))
    return {
        "solver": "wbc.solve (control-limited iLQG, NumPy with Numba-compiled kernels)",
        "pinocchio": pin.__version__,
        "knots": p.horizon,
        "iterations": res.iterations,
        "steps": steps,
        "converged": res.converged,
        "status": res.status.value,
        "cost": res.cost,
        "within_bounds": bounded,
        "solve_ms": 1e3 * seconds,
        "ms_per_iteration": 1e3 * seconds / max(res.iterations, 1),
        "ms_per_step": 1e3 * seconds / max(steps, 1),
        "warm_ms": 1e3 * float(np.median(warm)),
        "warm_refresh_ms": 1e3 * float(np.median(warm_refresh)),
        "linearization_ms": 1e3 * float(np.median(lin)),
        "calc_diff_ms": 1e3 * float(np.median(lin_diff)),
    }
