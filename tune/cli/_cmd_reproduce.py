"""``robustwalk reproduce``: the paper's scenarios 1-3 end to end, and a report against it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._args import positive_int, seed_int


def _scenarios(text: str) -> tuple[int, ...]:
    parts = [p.strip() for p in text.split(",")]
    out = []
    for p in parts:
        if p not in ("1", "2", "3"):
            raise argparse.ArgumentTypeError(
                f"unknown scenario {p!r} in {text!r}; valid: 1, 2, 3 (comma-separated)"
            )
        out.append(int(p))
    return tuple(sorted(set(out)))


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    from .._scenario import Simulator

    p = subparsers.add_parser(
        "reproduce",
        help="run the paper's scenarios 1-3 and compare with its published results",
        description="Run the paper's scenario 1 (fixed weights), 2 (BO of beta, gamma) and 3 "
        "(six per-axis weights) as tune run directories under DIR, then write DIR/REPORT.md "
        "and a self-contained DIR/report.html with this project's numbers next to the "
        "paper's. Walks run at the paper's v_des = 1.0 m/s unless --velocity asks for a "
        "slower variant. A killed reproduction continues with --resume.",
    )
    from ._args import ROBOT_HELP, robot_type

    p.add_argument("--robot", type=robot_type, default="g1", help=ROBOT_HELP + " (default: g1)")
    p.add_argument(
        "--sim",
        default=Simulator.PYBULLET.value,
        choices=[s.value for s in Simulator],
        help="the simulator (default pybullet)",
    )
    p.add_argument(
        "--scenarios",
        type=_scenarios,
        default=(1, 2, 3),
        metavar="LIST",
        help="which scenarios, comma-separated (default 1,2,3)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="few calls (<= 6 per BO case, 3 push times): a first look in minutes",
    )
    p.add_argument("--out", type=Path, required=True, help="the reproduction directory")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="parallel evaluations (default 1)"
    )
    p.add_argument(
        "--dask",
        metavar="ADDR",
        help="run evaluations on a Dask scheduler at ADDR, or 'local' for a local cluster",
    )
    p.add_argument("--resume", action="store_true", help="continue the reproduction in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--velocity",
        type=_positive_float,
        default=None,
        metavar="V",
        help="v_des of every walk [m/s] (default: the paper's 1.0; another value is "
        "labelled a variant in every table and figure)",
    )
    p.add_argument(
        "--calls",
        type=positive_int,
        help="BO calls per case instead of the paper's budgets (39, 21, 75, 25)",
    )
    p.add_argument(
        "--duration",
        type=_positive_float,
        metavar="S",
        help="shorten every episode to S seconds (pushes after it are dropped; labelled "
        "in the report). For tests and first looks.",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="seed of every sub-run (default 0)")
    p.set_defaults(func=run)


class _Progress:
    """Progress on stderr: a tqdm bar on a terminal, one line per evaluation otherwise."""

    def __init__(self) -> None:
        self.bar = None
        self.tty = sys.stderr.isatty()

    def __call__(self, p) -> None:
        eta = "?" if p.eta_s is None else _clock(p.eta_s)
        last = p.last.last
        outcome = "fell" if last.fell else "walked"
        if self.tty:
            from tqdm import tqdm

            if self.bar is None:
                self.bar = tqdm(
                    total=p.total,
                    initial=p.done - 1,
                    unit="eval",
                    file=sys.stderr,
                    desc="reproduce",
                )
            self.bar.update(p.done - self.bar.n)
            self.bar.set_postfix_str(f"{p.run} {p.run_done}/{p.run_total}, left ~{eta}")
        else:
            print(
                f"reproduce: {p.done}/{p.total} ({p.run} {p.run_done}/{p.run_total}: "
                f"J = {last.cost:.4g}, {outcome}) elapsed {_clock(p.elapsed_s)}, "
                f"left ~{eta}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def run(args: argparse.Namespace) -> int:
    from .._reproduce import PAPER_VELOCITY, ReproduceSettings, reproduce
    from .._reproduce_report import dumps, write_reproduction_report

    settings = ReproduceSettings(
        robot=args.robot,  # canonical (robot_type): a resume compares it
        simulator=args.sim,
        scenarios=args.scenarios,
        quick=args.quick,
        velocity=PAPER_VELOCITY if args.velocity is None else args.velocity,
        duration=args.duration,
        calls=args.calls,
        seed=args.seed,
    )
    progress = _Progress()
    try:
        result = reproduce(
            settings,
            out=args.out,
            resume=args.resume,
            workers=args.workers,
            dask=args.dask,
            callback=progress,
        )
    finally:
        progress.close()
    summary = write_reproduction_report(result.out)
    if args.json:
        print(dumps(summary))
        return 0
    for key, heading in (
        ("scenario1", "Scenario 1"),
        ("scenario2", "Scenario 2"),
        ("scenario3", "Scenario 3"),
    ):
        rows = summary[key]
        if not rows:
            continue
        print(heading)
        for r in rows:
            mark = "agrees" if r["agrees"] else "differs"
            print(
                f"  {r['case']:9s} {r['weights'][:28]:28s} {r['quantity'][:30]:30s} "
                f"{r['value']}  | paper: {r['paper']}  [{mark}]"
            )
    rows = [r for k in ("scenario1", "scenario2", "scenario3") for r in summary[k]]
    print(
        f"{sum(r['agrees'] for r in rows)} of {len(rows)} rows agree with the paper; "
        f"wall time {_clock(summary['wall_s'])}"
    )
    print(f"report: {summary['report']} and {summary['html']}")
    return 0
