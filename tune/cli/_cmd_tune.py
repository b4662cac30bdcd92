"""``robustwalk tune SCENARIO``: a Bayesian-optimization run of the scenario's weights
(the planner's, and the whole-body MPC's ones it names)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ._args import format_weights, positive_int, seed_int


def _objective(text: str) -> str:
    from .._errors import TuneError
    from .._risk import Aggregate

    try:
        return str(Aggregate.parse(text))
    except TuneError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a probability in (0, 1), got {text!r}"
        ) from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"a fall probability is in (0, 1), got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "tune",
        help="tune the weights of a scenario by Bayesian optimization",
        description="Tune the weights of SCENARIO (planner α, β, γ and any whole-body MPC "
        "weights wbc.* / settings mpc.* it names; a preset name, see `robustwalk "
        "scenarios`, or a TOML file). Every finished evaluation is committed to "
        "DIR/run.sqlite; a killed run continues with --resume.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a preset name or a scenario TOML file")
    p.add_argument("--calls", type=positive_int, help="evaluations in all (default: scenario's)")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="parallel evaluations (default 1)"
    )
    p.add_argument("--out", type=Path, required=True, help="the run directory")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument(
        "--dask",
        metavar="ADDR",
        help="run evaluations on a Dask scheduler at ADDR, or 'local' for a local cluster",
    )
    p.add_argument(
        "--initial-points",
        type=positive_int,
        help="evaluations before the GP model is used (default: scenario's)",
    )
    p.add_argument("--seed", type=seed_int, help="run seed (default: scenario's)")
    p.add_argument(
        "--objective",
        type=_objective,
        metavar="AGG",
        help="aggregate of an evaluation's episodes: mean, cvar:A (0 < A <= 1), worst "
        "(default: scenario's)",
    )
    p.add_argument(
        "--episodes", type=positive_int, metavar="K", help="episodes per evaluation"
    )
    p.add_argument(
        "--safe",
        type=_probability,
        metavar="P",
        help="safe exploration: propose only points whose modelled fall probability is < P",
    )
    from ._args import ROBOT_HELP

    p.add_argument("--robot", help=ROBOT_HELP + " (default: the scenario's)")
    p.add_argument("--no-report", action="store_true", help="do not write the report")
    p.add_argument("--no-replay", action="store_true", help="report without the HTML replay")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .._optimize import load_run, optimize
    from .._presets import load_scenario

    scenario = load_scenario(args.scenario)
    overrides = {}
    if args.objective is not None:
        overrides["objective"] = dataclasses.replace(scenario.objective, aggregate=args.objective)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    if args.safe is not None:
        overrides["safe"] = args.safe
    if overrides:
        scenario = scenario.replace(**overrides)
    if args.robot is not None:
        from .._presets import with_robot
        from ._args import robot_argument

        scenario = with_robot(scenario, robot_argument(args.robot))
    bar = None
    lines = not sys.stderr.isatty()  # piped to a log: one line per evaluation

    def progress(p) -> None:
        nonlocal bar
        if lines:
            last = p.last
            weights = format_weights(last.weights)
            outcome = "fell" if last.fell else "walked"
            print(
                f"{scenario.name}: call {last.call + 1} ({p.done}/{p.total} done) "
                f"cost {last.cost:.4g}, {outcome}, {last.wall_time:.1f} s ({weights}); "
                f"best {p.best_cost:.4g}",
                file=sys.stderr,
                flush=True,
            )
            return
        if bar is None:
            bar = tqdm(
                total=p.total,
                initial=p.done - 1,
                unit="call",
                disable=None,
                file=sys.stderr,
                desc=scenario.name,
            )
        bar.total = max(bar.total, p.total)
        bar.update(1)
        bar.set_postfix(best=f"{p.best_cost:.4g}", last=f"{p.last.cost:.4g}")

    try:
        result = optimize(
            scenario,
            out=args.out,
            calls=args.calls,
            initial_points=args.initial_points,
            workers=args.workers,
            seed=args.seed,
            resume=args.resume,
            dask=args.dask,
            callback=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    if result is None:  # pragma: no cover
        result = load_run(args.out)
    weights = format_weights(result.best_weights)
    # Calls are counted from 1 here and in the figures (run.sqlite's `call` is from 0).
    print(
        f"best cost {result.best_cost:.6g} at call {result.best_call + 1} of "
        f"{len(result.history)} ({weights})"
    )
    print(f"{len(result.history)} evaluations in {result.run_dir}")
    fell, episodes = result.falls
    safe_p = result.scenario.safe
    safe = "" if safe_p is None else f", safe exploration P < {safe_p:g}"
    print(f"falls during tuning: {fell} of {episodes} episodes{safe}")
    if not args.no_report:
        from .._report import write_report
        from ._cmd_report import format_summary

        summary = write_report(result.run_dir, replay=not args.no_replay)
        print(format_summary(summary).splitlines()[-1])
    return 0
