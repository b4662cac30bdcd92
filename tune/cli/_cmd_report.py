"""``robustwalk report DIR``: the figures, summary and HTML replay of a tuning run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._args import format_weights


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="write and summarize the report of a tuning run",
        description="Write DIR/report (PNG figures, summary.json, replay.html) and print a "
        "summary of the run.",
    )
    p.add_argument("dir", metavar="DIR", type=Path, help="a run directory of `robustwalk tune`")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-replay", action="store_true", help="skip the meshcat HTML replay")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._report import write_report

    summary = write_report(args.dir, replay=not args.no_replay)
    if args.json:
        print(json.dumps(summary, default=float))
        return 0
    print(format_summary(summary))
    return 0


def format_summary(summary: dict) -> str:
    weights = format_weights(summary["best_weights"])
    lines = [
        f"run          {summary['run_dir']} ({summary['scenario']}, seed {summary['seed']})",
        f"evaluations  {summary['evaluations']} ({summary['falls']} fell or failed, "
        f"{summary['worker_deaths']} worker deaths)",
        f"best cost    {summary['best_cost']:.6g} at call {summary['best_call'] + 1} "
        f"(counted from 1; best_call {summary['best_call']} in summary.json)"
        + (" (fell)" if summary["best_fell"] else ""),
        f"best weights {weights}",
    ]
    if summary.get("start_cost") is not None:
        lines.append(f"start cost   {summary['start_cost']:.6g}")
    if summary.get("replay_error"):
        lines.append(f"no replay    {summary['replay_error']}")
    lines.append("files        " + ", ".join(summary["files"]))
    return "\n".join(lines)
