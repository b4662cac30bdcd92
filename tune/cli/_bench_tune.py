"""Tuning run wall time with 1 and 2 workers, and the optimizer's overhead per call.

Runs the same tuning run (default: 20 calls of ``s2-push``, same seed) once on a
process pool of 1 worker and once of 2, in temporary run directories, and reports the
wall times, the speed-up, the median episode (evaluation) time and the time the
optimizer itself spends per call (GP fit + acquisition, ``ask`` + ``tell``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="s2-push", help="preset or TOML (default s2-push)")
    parser.add_argument("--calls", type=int, default=20, help="calls per run (default 20)")
    parser.add_argument("--initial-points", type=int, default=None, help="default: the scenario's")
    parser.add_argument(
        "--duration", type=float, default=None, help="shorter episodes [s] (default: scenario's)"
    )
    parser.add_argument(
        "--objective",
        choices=("walk", "quadratic"),
        default="walk",
        help="'quadratic': the cheap known function instead of the walk (overhead only)",
    )
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> dict:
    from .._errors import TuneError
    from .._optimize import optimize
    from .._presets import load_scenario
    from .._scenario import ObjectiveSpec

    if args.calls < 2:
        raise TuneError(f"--calls must be >= 2, got {args.calls}")
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        if args.duration <= 0:
            raise TuneError(f"--duration must be > 0, got {args.duration}")
        scenario = scenario.replace(
            duration=args.duration,
            pushes=tuple(p for p in scenario.pushes if p.start < args.duration),
        )
    if args.objective == "quadratic":
        scenario = scenario.replace(objective=ObjectiveSpec(kind="quadratic"))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    root = Path(tempfile.mkdtemp(prefix="robustwalk-bench-tune-"))
    out: dict = {
        "scenario": scenario.name,
        "objective": args.objective,
        "calls": args.calls,
        "episode_duration_s": scenario.duration,
        "cpu_count": os.cpu_count(),
    }
    try:
        results = {}
        for workers in (1, 2):
            results[workers] = optimize(
                scenario,
                out=root / f"w{workers}",
                calls=args.calls,
                initial_points=args.initial_points,
                workers=workers,
                seed=args.seed,
            )
        one, two = results[1], results[2]
        walls = np.array([r.wall_time for res in (one, two) for r in res.history])
        out.update(
            {
                "wall_1_worker_s": one.timings["run_s"],
                "wall_2_workers_s": two.timings["run_s"],
                "speedup_2_vs_1": one.timings["run_s"] / two.timings["run_s"],
                "median_evaluation_s": float(np.median(walls)),
                "optimizer_per_call_1_worker_s": one.timings["optimizer_s"] / args.calls,
                "optimizer_per_call_2_workers_s": two.timings["optimizer_s"] / args.calls,
                "optimizer_share_1_worker": one.timings["optimizer_s"] / one.timings["run_s"],
                "optimizer_per_call_vs_evaluation": (one.timings["optimizer_s"] / args.calls)
                / max(float(np.median(walls)), 1e-9),
                "best_cost_1_worker": one.best_cost,
                "best_cost_2_workers": two.best_cost,
                "falls_1_worker": sum(bool(r.fell) for r in one.history),
                "falls_2_workers": sum(bool(r.fell) for r in two.history),
            }
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return out
