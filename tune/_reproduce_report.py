"""The report of a reproduction: this project's numbers next to the paper's published ones.

`reproduction_tables` reads a reproduction directory (`tune._reproduce`) and builds one
row per compared quantity, each with this project's value, the paper's, ``agrees`` (a
bool computed from the measured outcome by the rule written in `AGREEMENT_RULES`) and,
where known, why they differ in one line. `write_reproduction_report` draws the paper's
figures from the runs and writes ``REPORT.md`` and a self-contained ``report.html``
(figures embedded as base64) into the directory.
"""

from __future__ import annotations

import base64
import html
import itertools
import json
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._optimize import OptimizeResult
from ._reproduce import (
    PAPER,
    PAPER_VELOCITY,
    S1_PAPER_PUSH_TIME,
    S1_PUSH_FORCE,
    ReproduceSettings,
    SubRun,
    code_version,
    load_subrun,
    load_trace,
    plan_runs,
    read_manifest,
    record_at,
)
from ._store import Record

__all__ = ["AGREEMENT_RULES", "reproduction_tables", "settle_call", "write_reproduction_report"]

_log = logging.getLogger(__name__)

REPORT_MD = "REPORT.md"
REPORT_HTML = "report.html"
#: A BO optimum agrees with the paper's when each weight is within this of it. [-]
WEIGHT_TOLERANCE = 100.0  # 10 % of the range [0, 1000]
#: Mean forward CoM velocity within this fraction of v_des counts as tracking it.
VELOCITY_TOLERANCE = 0.10
#: "Settled": the running minimum is within this fraction of the total improvement.
SETTLE_FRACTION = 0.01
#: Scenario 3 "the same cost" (nominal case): within this fraction of J with two weights.
SAME_COST = 0.10

AGREEMENT_RULES: tuple[str, ...] = (
    "S1 outcome: the paper's 'walked' agrees with a walk of the whole episode; its 'fell' "
    "agrees with a fall the disturbance caused: after the push starts (1b), or on the "
    "slippery floor while the same weights walk on μ = 1 (1c).",
    f"S1 velocity tracking: the walk did not fall and its mean forward CoM velocity from "
    f"1 s after the walk's start to its stop is within {VELOCITY_TOLERANCE:.0%} of v_des "
    "(1a); below v_des by more than that for γ = 30 (1c, 'at the cost of velocity tracking').",
    "S1 counts over push times: more than half of them end as the paper's single run did "
    "(falls caused by the push for β = 0, walks for β = 70); and β = 70 survives more of "
    "them than β = 0.",
    "S1 planned RCoF (1c): γ = 0 peaks within 0.1 of the paper's 0.3, and γ = 30 lower.",
    f"S2 optimum: the best evaluation walked and each weight is within "
    f"{WEIGHT_TOLERANCE:g} (10 % of the range) of the paper's.",
    "S2 best J: the best evaluation is a walk (no fall penalty), as each of the paper's.",
    f"S2 calls until settled: the first call whose running minimum is within "
    f"{SETTLE_FRACTION:.0%} of the run's total improvement comes before the paper's "
    f"'less than {PAPER['settled_within']} calls', and that best is a walk.",
    f"S3: the best evaluation with six weights walked and its J is lower than with two "
    f"(push, slip, push-slip) or within {SAME_COST:.0%} of it (nominal).",
)


# --------------------------------------------------------------------------- facts ---
def settle_call(best_so_far: Sequence[float]) -> int:
    """The call (counted from 1) from which the running minimum of J is within
    `SETTLE_FRACTION` of its total improvement (1 if it never improved)."""
    best = np.asarray(best_so_far, dtype=float)
    if best.size == 0:
        return 0
    gain = best[0] - best[-1]
    if gain <= 0:
        return 1
    return int(np.argmax(best <= best[-1] + SETTLE_FRACTION * gain)) + 1


def _facts(result: OptimizeResult | None, record: Record | None) -> dict[str, Any] | None:
    """One S1 evaluation in numbers: fell, fall time, mean walking velocity, plan facts."""
    if result is None or record is None:
        return None
    s = result.scenario
    gait = s.make_gait()
    fall_time = record.info.get("fall_time")
    facts: dict[str, Any] = {
        "fell": bool(record.fell),
        "fall_time": None if fall_time is None else float(fall_time),
        "status": record.status.value if record.status else "pending",
        "cost": record.cost,
        "duration": s.duration,
        "mean_vx": None,
        "plan_max_rcof": record.info.get("plan", {}).get("max_rcof"),
        "plan_velocity": record.info.get("plan", {}).get("walk_velocity"),
        "trace": load_trace(result.run_dir, record),
    }
    tr = facts["trace"]
    if tr is not None and not record.fell and len(tr["t"]):
        t0, t1 = gait.t_start_walk + 1.0, min(gait.t_stop_walk, s.duration)
        window = (tr["t"] >= t0) & (tr["t"] <= t1)
        if window.any():
            facts["mean_vx"] = float(np.mean(tr["com_vel"][window, 0]))
    return facts


def _outcome(f: dict[str, Any] | None) -> str:
    if f is None:
        return "not run"
    if f["status"] != "ok":
        return f"failed ({f['status']})"
    if f["fell"]:
        return f"fell at {f['fall_time']:.2f} s" if f["fall_time"] is not None else "fell"
    return f"walked the {f['duration']:g} s"


def _wlabel(beta: float, gamma: float) -> str:
    return f"α = 1, β = {beta:g}, γ = {gamma:g}"


def _row(
    *,
    case: str,
    condition: str,
    weights: str,
    quantity: str,
    value: str,
    paper: str,
    agrees: bool,
    why: str = "",
    measured: dict[str, Any] | None = None,
    published: Any = None,
    run: str | Sequence[str] = "",
) -> dict[str, Any]:
    return {
        "case": case,
        "condition": condition,
        "weights": weights,
        "quantity": quantity,
        "value": value,
        "paper": paper,
        "agrees": bool(agrees),
        "why": why,
        "measured": {k: v for k, v in (measured or {}).items() if k != "trace"},
        "published": published,
        "run": run,
    }


# ------------------------------------------------------------------------ tables ---
def _speed_note(settings: ReproduceSettings) -> str:
    return "" if settings.paper_speed else f" [v_des = {settings.velocity:g} m/s variant]"


def _unable(settings: ReproduceSettings, robot: str, control: dict[str, Any] | None) -> str:
    if control is None or not control["fell"] or control["fall_time"] is None:
        return ""
    issue = " (issue 14)" if settings.velocity > 0.5 else ""
    return (
        f"the same weights fall undisturbed too, at {control['fall_time']:.2f} s: the "
        f"closed loop does not walk {robot} with them at v_des = {settings.velocity:g} "
        f"m/s{issue}"
    )


def _scenario1(
    out: Path, settings: ReproduceSettings, runs: list[SubRun], robot: Any
) -> list[dict[str, Any]]:
    by_path = {r.path: r for r in runs if r.number == 1}
    rows: list[dict[str, Any]] = []
    nominal = load_subrun(out, by_path["s1/nominal"]) if "s1/nominal" in by_path else None
    control = {bg: _facts(nominal, record_at(nominal, *bg)) for bg in ((0, 0), (70, 0), (70, 30))}
    v = settings.velocity
    name = robot.name.upper() if robot.name == "g1" else robot.name
    sp = _speed_note(settings)

    # (a) nominal
    f = control[(0, 0)]
    cond_a = f"{PAPER['scenario1']['a']['condition']}{sp}"
    rows.append(
        _row(
            case="1a",
            condition=cond_a,
            weights=_wlabel(0, 0),
            quantity="outcome",
            value=_outcome(f),
            paper="walked",
            agrees=f is not None and f["status"] == "ok" and not f["fell"],
            why=(
                f"falls undisturbed: the closed loop does not walk {name} with these "
                f"weights at v_des = {v:g} m/s" + (" (issue 14)" if v > 0.5 else "")
                if f is not None and f["fell"]
                else ""
            ),
            measured=f,
            published="walked",
            run="s1/nominal",
        )
    )
    mv = None if f is None else f["mean_vx"]
    ok = mv is not None and abs(mv - v) <= VELOCITY_TOLERANCE * v
    rows.append(
        _row(
            case="1a",
            condition=cond_a,
            weights=_wlabel(0, 0),
            quantity="velocity tracking",
            value=(
                f"mean vx {mv:.3f} m/s (v_des {v:g}; plan {f['plan_velocity']:.3f})"
                if mv is not None and f.get("plan_velocity") is not None
                else (f"mean vx {mv:.3f} m/s" if mv is not None else _outcome(f))
            ),
            paper=f"tracks v_des = {PAPER_VELOCITY:g} m/s well (Fig. 3a)",
            agrees=ok,
            why=""
            if ok
            else (
                "no walk to measure"
                if mv is None
                else f"off v_des by more than {VELOCITY_TOLERANCE:.0%}"
            ),
            measured=f,
            published={"v_des": PAPER_VELOCITY},
            run="s1/nominal",
        )
    )

    # (b) pushes
    push_runs = [r for r in runs if r.number == 1 and r.case.startswith("push-t")]
    kg_ratio = (S1_PUSH_FORCE[1] / robot.mass) / (S1_PUSH_FORCE[1] / PAPER["robot"]["mass"])
    force_note = (
        f"60 N × 0.2 s is {60 * 0.2 / robot.mass:.2f} m/s on the {robot.mass:.0f} kg "
        f"{name}, {kg_ratio:.2f}× the paper's push per kilogram"
    )
    counts: dict[tuple[float, float], dict[str, int]] = {}
    for bg, paper_outcome in ((0.0, 0.0), "fell"), ((70.0, 0.0), "walked"):
        counts[bg] = {"walked": 0, "fell_after_push": 0, "fell_before_push": 0, "n": 0}
        for run in push_runs:
            res = load_subrun(out, run)
            fr = _facts(res, record_at(res, *bg))
            if fr is None or not run.scenario.pushes:  # dropped from a shortened episode
                continue
            t_push = run.scenario.pushes[0].start if run.scenario.pushes else math.inf
            c = counts[bg]
            c["n"] += 1
            if fr["status"] == "ok" and not fr["fell"]:
                c["walked"] += 1
            elif fr["fall_time"] is not None and fr["fall_time"] >= t_push:
                c["fell_after_push"] += 1
            else:
                c["fell_before_push"] += 1
        paper_run = next(
            (r for r in push_runs if r.case == f"push-t{S1_PAPER_PUSH_TIME:.2f}"), None
        )
        res = load_subrun(out, paper_run) if paper_run else None
        fr = _facts(res, record_at(res, *bg))
        pushed = bool(paper_run and paper_run.scenario.pushes)
        cond_b = PAPER["scenario1"]["b"]["condition"] + sp
        if paper_run is not None and not pushed:
            cond_b += f" (dropped: episodes shortened to {paper_run.scenario.duration:g} s)"
        if paper_outcome == "fell":
            agrees = (
                fr is not None
                and fr["fell"]
                and pushed
                and fr["fall_time"] is not None
                and fr["fall_time"] >= S1_PAPER_PUSH_TIME
            )
        else:
            agrees = fr is not None and pushed and fr["status"] == "ok" and not fr["fell"]
        why = ""
        if fr is not None and not pushed and not fr["fell"]:
            why = "no push within the shortened episode"
        elif fr is not None and not agrees:
            if fr["fell"] and (fr["fall_time"] or 0) < S1_PAPER_PUSH_TIME:
                why = f"fell at {fr['fall_time']:.2f} s, before the push at 4.9 s"
                extra = _unable(settings, name, control.get(bg))
                why = f"{why}; {extra}" if extra else why
            elif fr["fell"]:
                late = fr["fall_time"] - S1_PAPER_PUSH_TIME
                why = f"fell {late:.2f} s after the push; {force_note}"
            else:
                why = f"survived the push; {force_note}"
        rows.append(
            _row(
                case="1b",
                condition=cond_b,
                weights=_wlabel(*bg),
                quantity="outcome",
                value=_outcome(fr),
                paper=paper_outcome,
                agrees=agrees,
                why=why,
                measured=fr,
                published=paper_outcome,
                run=paper_run.path if paper_run else "",
            )
        )
    times = list(settings.push_times)
    span = f"{min(times):g}-{max(times):g} s"
    if not any(r.scenario.pushes for r in push_runs):
        span += " (dropped: episodes shortened)"
    for bg, paper_outcome in ((0.0, 0.0), "fell"), ((70.0, 0.0), "walked"):
        c = counts[bg]
        n = c["n"]
        if paper_outcome == "fell":
            agrees = n > 0 and c["fell_after_push"] > n / 2
        else:
            agrees = n > 0 and c["walked"] > n / 2
        why = ""
        if not agrees and c["fell_before_push"]:
            why = f"{c['fell_before_push']} of {n} fell before their push"
            extra = _unable(settings, name, control.get(bg))
            why = f"{why}; {extra}" if extra else why
        elif not agrees:
            why = force_note if n else "no push within the shortened episodes"
        rows.append(
            _row(
                case="1b",
                condition=f"the push at {len(times)} times, {span}{sp}",
                weights=_wlabel(*bg),
                quantity="walks, counted over push times",
                value=(
                    f"{c['walked']} of {n} walked ({c['fell_after_push']} fell after the "
                    f"push, {c['fell_before_push']} before it)"
                ),
                paper=f"{paper_outcome} (one run, push at 4.9 s)",
                agrees=agrees,
                why=why,
                measured=c,
                published=paper_outcome,
                run=[r.path for r in push_runs],
            )
        )
    k0, k70 = counts[(0.0, 0.0)]["walked"], counts[(70.0, 0.0)]["walked"]
    n_b = counts[(70.0, 0.0)]["n"]
    rows.append(
        _row(
            case="1b",
            condition=f"the push at {len(times)} times{sp}",
            weights="β = 70 against β = 0",
            quantity="the ZMP margin saves the robot",
            value=f"β = 70 walked {k70} of {n_b}, β = 0 {k0} of {counts[(0.0, 0.0)]['n']}",
            paper="β = 70 walks where β = 0 falls",
            agrees=n_b > 0 and k70 > k0,
            why=(
                "no push within the shortened episodes"
                if n_b == 0
                else ""
                if k70 > k0
                else f"no separation: β = 70 walked {k70}, β = 0 {k0}"
            ),
            measured={"beta70": k70, "beta0": k0},
            published=True,
            run=[r.path for r in push_runs],
        )
    )

    # (c) friction
    slip = load_subrun(out, by_path["s1/slip"]) if "s1/slip" in by_path else None
    cond_c = PAPER["scenario1"]["c"]["condition"] + sp
    fc = {bg: _facts(slip, record_at(slip, *bg)) for bg in ((70.0, 0.0), (70.0, 30.0))}
    for bg, paper_outcome in ((70.0, 0.0), "fell"), ((70.0, 30.0), "walked"):
        fr, ctl = fc[bg], control.get(bg)
        if paper_outcome == "fell":
            agrees = (
                fr is not None
                and fr["fell"]
                and ctl is not None
                and ctl["status"] == "ok"
                and not ctl["fell"]
            )
        else:
            agrees = fr is not None and fr["status"] == "ok" and not fr["fell"]
        why = ""
        if fr is not None and not agrees:
            why = _unable(settings, name, ctl) if fr["fell"] else "did not slip"
        rows.append(
            _row(
                case="1c",
                condition=cond_c,
                weights=_wlabel(*bg),
                quantity="outcome",
                value=_outcome(fr),
                paper=paper_outcome,
                agrees=agrees,
                why=why,
                measured=fr,
                published=paper_outcome,
                run="s1/slip",
            )
        )
    fr = fc[(70.0, 30.0)]
    mv = None if fr is None else fr["mean_vx"]
    rows.append(
        _row(
            case="1c",
            condition=cond_c,
            weights=_wlabel(70, 30),
            quantity="velocity tracking",
            value=f"mean vx {mv:.3f} m/s (v_des {v:g})" if mv is not None else _outcome(fr),
            paper="walks slower than v_des (shorter steps)",
            agrees=mv is not None and mv < (1 - VELOCITY_TOLERANCE) * v,
            why="" if mv is not None else "no walk to measure",
            measured=fr,
            published="slower",
            run="s1/slip",
        )
    )
    r0 = None if fc[(70.0, 0.0)] is None else fc[(70.0, 0.0)]["plan_max_rcof"]
    r30 = None if fr is None else fr["plan_max_rcof"]
    paper_r = PAPER["scenario1"]["c"]["max_rcof_gamma0"]
    ok = r0 is not None and r30 is not None and abs(r0 - paper_r) <= 0.1 and r30 < r0
    why = ""
    if r0 is not None and r30 is not None and not ok:
        why = (
            f"at v_des = {v:g} m/s on {name} the γ = 0 plan needs {r0:.2f}"
            if abs(r0 - paper_r) > 0.1
            else "γ = 30 does not lower the peak"
        )
    rows.append(
        _row(
            case="1c",
            condition=cond_c,
            weights="β = 70, γ = 0 against γ = 30",
            quantity="planned peak RCoF",
            value=(
                f"γ = 0: {r0:.3f}, γ = 30: {r30:.3f}"
                if r0 is not None and r30 is not None
                else "not run"
            ),
            paper=f"γ = 0: ≈ {paper_r:g} (> μ = 0.15), γ = 30 lower (Fig. 4)",
            agrees=ok,
            why=why,
            measured={"gamma0": r0, "gamma30": r30},
            published={"gamma0": paper_r},
            run="s1/slip",
        )
    )
    return rows


def _bo_facts(result: OptimizeResult | None) -> dict[str, Any] | None:
    if result is None:
        return None
    history = result.history
    best = result.best_record()
    falls = [r for r in history if r.fell]
    fall_times = [r.info.get("fall_time") for r in falls if r.info.get("fall_time") is not None]
    return {
        "calls": len(history),
        "best_weights": dict(result.best_weights),
        "best_cost": float(result.best_cost),
        "best_call": int(result.best_call) + 1,
        "best_fell": bool(best.fell),
        "best_fall_time": best.info.get("fall_time"),
        "falls": len(falls),
        "latest_fall": max(fall_times) if fall_times else None,
        "settled_call": settle_call(result.best_so_far),
        "t_start_walk": float(result.scenario.make_gait().t_start_walk),
        "best_so_far": result.best_so_far.tolist(),
        "costs": result.costs.tolist(),
    }


def _all_fell(
    b: dict[str, Any],
    settings: ReproduceSettings,
    name: str,
    nominal: dict[str, Any] | None = None,
) -> str:
    """Why, when every evaluation of a BO run fell; ``nominal`` is the same scenario's
    undisturbed run (it tells a disturbance that fells every plan from a walk that
    fails anyway)."""
    if b["falls"] < b["calls"]:
        return ""
    latest = f" (the latest at {b['latest_fall']:.2f} s)" if b["latest_fall"] else ""
    text = f"all {b['calls']} evaluations fell{latest}: J ranks how long the robot stays up"
    if b["latest_fall"] is not None and b["latest_fall"] <= b["t_start_walk"]:
        text += (
            ", and every fall came while stepping in place, before the walk at "
            f"{b['t_start_walk']:g} s"
        )
    walks = None if nominal is None else nominal["calls"] - nominal["falls"]
    if walks:
        return (
            f"{text}; undisturbed, {walks} of {nominal['calls']} plans walk: the "
            f"disturbance fells every plan tried at v_des = {settings.velocity:g} m/s"
        )
    issue = " (issue 14)" if settings.velocity > 0.5 else ""
    return (
        f"{text}; the closed loop does not walk {name} at v_des = {settings.velocity:g} m/s{issue}"
    )


def _case_condition(case: str) -> str:
    return {
        "nominal": "no disturbance",
        "push": "pushes 50/75 N at 3.1 s, 65/75 N at 6.1 s",
        "slip": "friction 0.1 (planner 0.4)",
        "push-slip": "the pushes on friction 0.15",
    }[case]


def _scenario2(
    out: Path, settings: ReproduceSettings, runs: list[SubRun], name: str
) -> list[dict[str, Any]]:
    rows = []
    sp = _speed_note(settings)
    nominal_run = next((r for r in runs if r.number == 2 and r.case == "nominal"), None)
    nominal = None if nominal_run is None else _bo_facts(load_subrun(out, nominal_run))
    for run in (r for r in runs if r.number == 2):
        case, paper = run.case, PAPER["scenario2"][run.case]
        b = _bo_facts(load_subrun(out, run))
        cond = _case_condition(case) + sp
        if b is None:
            for q, p in (("optimal (β, γ)", ""), ("best J", ""), ("calls until settled", "")):
                rows.append(
                    _row(
                        case=case,
                        condition=cond,
                        weights="BO of β, γ",
                        quantity=q,
                        value="not run",
                        paper=p or "-",
                        agrees=False,
                        why="not run yet: continue with --resume",
                        run=run.path,
                    )
                )
            continue
        bw = b["best_weights"]
        dbeta, dgamma = bw["beta"] - paper["beta"], bw["gamma"] - paper["gamma"]
        close = abs(dbeta) <= WEIGHT_TOLERANCE and abs(dgamma) <= WEIGHT_TOLERANCE
        fell_note = _all_fell(b, settings, name, nominal)
        why = fell_note
        if not why and b["best_fell"]:
            why = "the best evaluation fell"
        if not why and not close:
            why = f"a walk, but Δβ = {dbeta:+.0f}, Δγ = {dgamma:+.0f} from the paper's optimum"
        rows.append(
            _row(
                case=case,
                condition=cond,
                weights="BO of β, γ (α = 1)",
                quantity="optimal (β, γ)",
                value=f"({bw['beta']:.2f}, {bw['gamma']:.2f}) at call {b['best_call']} of "
                f"{b['calls']}" + (" (fell)" if b["best_fell"] else ""),
                paper=f"({paper['beta']:g}, {paper['gamma']:g})",
                agrees=close and not b["best_fell"],
                why=why,
                measured={k: b[k] for k in ("best_weights", "best_call", "calls", "best_fell")},
                published={"beta": paper["beta"], "gamma": paper["gamma"]},
                run=run.path,
            )
        )
        rows.append(
            _row(
                case=case,
                condition=cond,
                weights="BO of β, γ (α = 1)",
                quantity="best J",
                value=f"{b['best_cost']:.4g}"
                + (
                    f" (fell at {b['best_fall_time']:.2f} s)"
                    if b["best_fell"] and b["best_fall_time"] is not None
                    else ""
                ),
                paper="a walk (no fall penalty; Fig. 7)",
                agrees=not b["best_fell"],
                why=fell_note or ("the best evaluation fell" if b["best_fell"] else ""),
                measured={
                    "best_cost": b["best_cost"],
                    "best_fell": b["best_fell"],
                    "falls": b["falls"],
                    "calls": b["calls"],
                },
                published="walk",
                run=run.path,
            )
        )
        within = PAPER["settled_within"]
        settled_ok = b["settled_call"] < within and not b["best_fell"]
        why = ""
        if not settled_ok:
            why = fell_note or (
                "the best evaluation fell"
                if b["best_fell"]
                else f"settled at call {b['settled_call']}, not before {within}"
            )
        rows.append(
            _row(
                case=case,
                condition=cond,
                weights="BO of β, γ (α = 1)",
                quantity="calls until settled",
                value=f"{b['settled_call']} (best at {b['best_call']}, {b['calls']} calls run)",
                paper=f"optimum after {paper['calls']} calls; settled in < {within}",
                agrees=settled_ok,
                why=why,
                measured={
                    "settled_call": b["settled_call"],
                    "best_call": b["best_call"],
                    "calls": b["calls"],
                },
                published={"calls": paper["calls"], "settled_within": within},
                run=run.path,
            )
        )
    return rows


def _scenario3(
    out: Path, settings: ReproduceSettings, runs: list[SubRun], name: str
) -> list[dict[str, Any]]:
    rows = []
    sp = _speed_note(settings)
    two_runs = {
        r.case: r for r in plan_runs(ReproduceSettings(**{**settings.to_dict(), "scenarios": (2,)}))
    }
    nominal_run = next((r for r in runs if r.number == 3 and r.case == "nominal"), None)
    nominal = None if nominal_run is None else _bo_facts(load_subrun(out, nominal_run))
    for run in (r for r in runs if r.number == 3):
        case = run.case
        six = _bo_facts(load_subrun(out, run))
        two = _bo_facts(load_subrun(out, two_runs[case]))
        paper = PAPER["scenario3"][case]
        paper_text = (
            "six weights reach the same J as two"
            if paper == "equal"
            else "six weights reach a lower J than two"
        ) + " (Fig. 8)"
        cond = _case_condition(case) + sp
        if six is None or two is None:
            rows.append(
                _row(
                    case=case,
                    condition=cond,
                    weights="six per-axis weights",
                    quantity="best J, six against two weights",
                    value=(
                        "not run" if six is None else f"six: {six['best_cost']:.4g}; two: not run"
                    ),
                    paper=paper_text,
                    agrees=False,
                    why="scenario 2 not run: nothing to compare"
                    if six is not None
                    else "not run yet: continue with --resume",
                    run=run.path,
                )
            )
            continue
        j6, j2 = six["best_cost"], two["best_cost"]
        if paper == "equal":
            rel = abs(j6 - j2) <= SAME_COST * abs(j2)
        else:
            rel = j6 < j2
        agrees = rel and not six["best_fell"]
        why = ""
        if not agrees:
            why = _all_fell(six, settings, name, nominal) or (
                "the best evaluation fell" if six["best_fell"] else f"J six / two = {j6 / j2:.3f}"
            )
        w6 = ", ".join(f"{k} = {v:.3g}" for k, v in six["best_weights"].items())
        rows.append(
            _row(
                case=case,
                condition=cond,
                weights="six per-axis weights",
                quantity="best J, six against two weights",
                value=f"six: {j6:.4g}, two: {j2:.4g} (six at {w6})"
                + (" (fell)" if six["best_fell"] else ""),
                paper=paper_text,
                agrees=agrees,
                why=why,
                measured={
                    "six": {k: six[k] for k in ("best_cost", "best_weights", "best_fell", "calls")},
                    "two": {k: two[k] for k in ("best_cost", "best_weights", "best_fell", "calls")},
                },
                published=paper,
                run=[run.path, two_runs[case].path],
            )
        )
    return rows


def _robot_height(robot: Any) -> float | None:
    """Top of the visual meshes' bounding boxes in the standing pose, above the soles. [m]"""
    try:
        import pinocchio as pin

        model, data, q = robot.model, robot.model.createData(), robot.q_standing
        geom = pin.buildGeomFromUrdf(
            model,
            str(robot.urdf_path),
            pin.GeometryType.VISUAL,
            package_dirs=[str(p) for p in robot.package_dirs],
        )
        gdata = pin.GeometryData(geom)
        pin.updateGeometryPlacements(model, data, geom, gdata, q)
        top = -math.inf
        for i, obj in enumerate(geom.geometryObjects):
            g = obj.geometry
            g.computeLocalAABB()
            lo, hi = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
            for corner in itertools.product(*zip(lo, hi, strict=True)):
                top = max(top, float(gdata.oMg[i].act(np.asarray(corner))[2]))
        return top if math.isfinite(top) else None
    except Exception as e:  # a missing mesh costs one number of the report, nothing more
        _log.info("robot height unknown: %s", e)
        return None


def _conditions(
    out: Path, manifest: dict[str, Any], settings: ReproduceSettings, runs: list[SubRun], robot: Any
) -> dict[str, Any]:
    wall = sum(float(s.get("wall_s", 0.0)) for s in manifest.get("sessions", []))
    height = _robot_height(robot)
    durations = sorted({r.scenario.duration for r in runs})
    return {
        "robot": {
            "name": robot.name,
            "mass": float(robot.mass),
            "height": height,
            "dof": int(robot.nu),
        },
        "paper_robot": PAPER["robot"],
        "simulator": settings.simulator.value,
        "velocity": settings.velocity,
        "paper_velocity": PAPER_VELOCITY,
        "slower_variant": not settings.paper_speed,
        "quick": settings.quick,
        "episode_s": durations,
        "seed": settings.seed,
        "push_times": list(settings.push_times) if 1 in settings.scenarios else [],
        "calls": {f"s{r.number}/{r.case}": r.calls for r in runs if r.number > 1},
        "code_version": "; ".join(
            dict.fromkeys(str(x.get("code", "not recorded")) for x in manifest.get("sessions", []))
        )
        or "not recorded",
        "report_code_version": code_version(),
        "reproduce_version": manifest.get("version"),
        "sessions": len(manifest.get("sessions", [])),
        "wall_s": wall,
        "evaluations": sum(_n_finished(out, r) for r in runs),
        "evaluations_planned": sum(r.calls for r in runs),
    }


def _n_finished(out: Path, run: SubRun) -> int:
    res = load_subrun(out, run)
    return 0 if res is None else len(res.history)


def reproduction_tables(out: str | Path) -> dict[str, Any]:
    """Every comparison row of the reproduction in ``out`` (finished or not).

    Returns:
        ``scenario1``, ``scenario2``, ``scenario3``: lists of rows (``case``,
        ``condition``, ``weights``, ``quantity``, ``value``, ``paper``, ``agrees``,
        ``why``, ``measured``, ``published``, ``run``), and ``conditions``.
    """
    import robots

    out = Path(out)
    manifest = read_manifest(out)
    settings = ReproduceSettings.from_dict(manifest["settings"])
    runs = list(plan_runs(settings))
    robot = robots.load(settings.robot)
    name = robot.name.upper() if robot.name == "g1" else robot.name
    tables: dict[str, Any] = {"scenario1": [], "scenario2": [], "scenario3": []}
    if 1 in settings.scenarios:
        tables["scenario1"] = _scenario1(out, settings, runs, robot)
    if 2 in settings.scenarios:
        tables["scenario2"] = _scenario2(out, settings, runs, name)
    if 3 in settings.scenarios:
        tables["scenario3"] = _scenario3(out, settings, runs, name)
    tables["conditions"] = _conditions(out, manifest, settings, runs, robot)
    return tables


# ------------------------------------------------------------------------ writing ---
_COLUMNS = ("case", "condition", "weights", "quantity", "value", "paper", "agrees", "why")
_HEADERS = (
    "case",
    "condition",
    "weights",
    "quantity",
    "this project",
    "paper",
    "agrees",
    "why (where known)",
)


def _md_cell(value: Any) -> str:
    if isinstance(value, bool):
        return "**yes**" if value else "no"
    return str(value).replace("|", "\\|").replace("\n", " ")


def _md_table(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["| " + " | ".join(_HEADERS) + " |", "|" + "---|" * len(_HEADERS)]
    for r in rows:
        lines.append("| " + " | ".join(_md_cell(r[c]) for c in _COLUMNS) + " |")
    return lines


def _fmt_wall(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min {s:02d} s" if h else f"{m} min {s:02d} s"


def _condition_lines(c: dict[str, Any]) -> list[tuple[str, str]]:
    r, p = c["robot"], c["paper_robot"]
    height = f"{r['height']:.2f} m" if r["height"] is not None else "unknown"
    speed = f"{c['velocity']:g} m/s"
    if c["slower_variant"]:
        speed += f" (a slower variant; the paper walks at {c['paper_velocity']:g} m/s)"
    else:
        speed += " (the paper's)"
    return [
        (
            "robot",
            f"{r['name']}: {r['mass']:.1f} kg, {height} tall (standing pose), "
            f"{r['dof']} actuated DoF; the paper's: {p['mass']:g} kg, {p['height']:g} m, "
            f"{p['dof']} DoF",
        ),
        ("simulator", c["simulator"]),
        ("v_des", speed),
        (
            "episodes",
            ", ".join(f"{d:g} s" for d in c["episode_s"])
            + ("" if c["episode_s"] == [10.0] else " (shortened: pushes after the end dropped)"),
        ),
        ("mode", "quick (few calls: a first look)" if c["quick"] else "full (the paper's budgets)"),
        ("BO calls per case", ", ".join(f"{k} {v}" for k, v in c["calls"].items()) or "-"),
        (
            "S1 push times",
            ", ".join(f"{t:g}" for t in c["push_times"]) + " s" if c["push_times"] else "-",
        ),
        ("seed", str(c["seed"])),
        ("evaluations", f"{c['evaluations']} of {c['evaluations_planned']}"),
        ("code version", f"runs {c['code_version']}; report {c['report_code_version']}"),
        ("wall time", f"{_fmt_wall(c['wall_s'])} over {c['sessions']} session(s)"),
    ]


_SECTIONS = (
    ("scenario1", "Scenario 1: fixed weights"),
    ("scenario2", "Scenario 2: BO of β, γ"),
    ("scenario3", "Scenario 3: six per-axis weights"),
)


def _markdown(tables: dict[str, Any], figures: list[tuple[str, str]], title: str) -> str:
    c = tables["conditions"]
    lines = [f"# {title}", ""]
    rows = [r for key, _ in _SECTIONS for r in tables[key]]
    agree = sum(r["agrees"] for r in rows)
    lines += [f"{agree} of {len(rows)} compared quantities agree with the paper.", ""]
    lines += ["## Conditions", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {_md_cell(v)} |" for k, v in _condition_lines(c)]
    for key, heading in _SECTIONS:
        if not tables[key]:
            continue
        lines += ["", f"## {heading}", "", *_md_table(tables[key])]
    lines += ["", "## How `agrees` is decided", ""] + [f"- {rule}" for rule in AGREEMENT_RULES]
    if figures:
        lines += ["", "## Figures", ""]
        for path, caption in figures:
            lines += [f"![{caption}]({path})", "", f"*{caption}*", ""]
    lines += [
        "",
        "Every sub-run is a `robustwalk tune` run directory (`run.sqlite`); "
        "`robustwalk report DIR/s2/push` draws its own figures and replay.",
        "",
    ]
    return "\n".join(lines)


_CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #eee; }
td.yes { background: #d8f0d8; font-weight: bold; }
td.no { background: #f6dada; }
img { max-width: 100%; }
figcaption { font-style: italic; margin-bottom: 2em; }
"""


def _html(tables: dict[str, Any], figures: list[tuple[str, str]], out: Path, title: str) -> str:
    e = html.escape
    rows = [r for key, _ in _SECTIONS for r in tables[key]]
    agree = sum(r["agrees"] for r in rows)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f"<p>{agree} of {len(rows)} compared quantities agree with the paper.</p>",
        "<h2>Conditions</h2><table>",
    ]
    parts += [
        f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>"
        for k, v in _condition_lines(tables["conditions"])
    ]
    parts.append("</table>")
    for key, heading in _SECTIONS:
        if not tables[key]:
            continue
        parts.append(f"<h2>{e(heading)}</h2><table><tr>")
        parts += [f"<th>{e(h)}</th>" for h in _HEADERS]
        parts.append("</tr>")
        for r in tables[key]:
            cells = []
            for col in _COLUMNS:
                if col == "agrees":
                    cls = "yes" if r[col] else "no"
                    cells.append(f'<td class="{cls}">{"yes" if r[col] else "no"}</td>')
                else:
                    cells.append(f"<td>{e(str(r[col]))}</td>")
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</table>")
    parts.append("<h2>How <code>agrees</code> is decided</h2><ul>")
    parts += [f"<li>{e(rule)}</li>" for rule in AGREEMENT_RULES]
    parts.append("</ul>")
    if figures:
        parts.append("<h2>Figures</h2>")
        for path, caption in figures:
            data = base64.b64encode((out / path).read_bytes()).decode("ascii")
            parts.append(
                f'<figure><img alt="{e(caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{e(caption)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_reproduction_report(out: str | Path) -> dict[str, Any]:
    """Write ``REPORT.md``, ``report.html`` and ``figures/`` of the reproduction in ``out``.

    Returns:
        ``scenario1``, ``scenario2``, ``scenario3`` (the rows of `reproduction_tables`),
        ``conditions``, ``report`` (the Markdown file), ``html``, ``figures`` and
        ``wall_s`` (the reproduction's wall time over all its sessions). [s]
    """
    out = Path(out)
    t0 = time.perf_counter()
    tables = reproduction_tables(out)
    settings = ReproduceSettings.from_dict(read_manifest(out)["settings"])
    runs = list(plan_runs(settings))
    from ._reproduce_figures import write_figures

    figures = write_figures(out, settings, runs)
    title = f"robustwalk reproduction of Yeganegi et al. on {tables['conditions']['robot']['name']}"
    title += f" ({settings.simulator.value}, v_des = {settings.velocity:g} m/s"
    title += ", slower variant)" if not settings.paper_speed else ")"
    _atomic_write(out / REPORT_MD, _markdown(tables, figures, title))
    _atomic_write(out / REPORT_HTML, _html(tables, figures, out, title))
    _log.info("reproduction report written in %.1f s", time.perf_counter() - t0)
    return {
        "scenario1": tables["scenario1"],
        "scenario2": tables["scenario2"],
        "scenario3": tables["scenario3"],
        "conditions": tables["conditions"],
        "report": str(out / REPORT_MD),
        "html": str(out / REPORT_HTML),
        "figures": [str(out / p) for p, _ in figures],
        "wall_s": tables["conditions"]["wall_s"],
    }


def dumps(summary: dict[str, Any]) -> str:
    """The summary as one JSON object (NumPy scalars as numbers)."""

    def default(v: Any) -> Any:
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, np.ndarray):
            return v.tolist()
        return str(v)

    return json.dumps(summary, default=default)
