"""The figures of a reproduction's report, drawn from its runs (the paper's Figs. 3-8).

Every figure's title says the walking speed, and that it is a slower variant when it is
not the paper's 1.0 m/s.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ._optimize import OptimizeResult
from ._reproduce import (
    CASES,
    PAPER,
    S1_PAPER_PUSH_TIME,
    ReproduceSettings,
    SubRun,
    load_subrun,
    load_trace,
    record_at,
)

__all__ = ["FIGURES_DIR", "write_figures"]

FIGURES_DIR = "figures"


def _title(settings: ReproduceSettings, text: str) -> str:
    if settings.paper_speed:
        return f"{text} (v_des = {settings.velocity:g} m/s, as the paper)"
    return f"{text} (v_des = {settings.velocity:g} m/s: slower variant, paper 1.0 m/s)"


def _s1_traces(out: Path, runs: list[SubRun]) -> list[tuple[str, str, dict, Any]]:
    """(panel, label, trace, scenario) of the S1 cases as the paper shows them."""
    by_path = {r.path: r for r in runs}
    picks = [
        ("s1/nominal", "(a) no disturbance", [(0.0, 0.0)]),
        (f"s1/push-t{S1_PAPER_PUSH_TIME:.2f}", "(b) lateral 60 N push", [(0.0, 0.0), (70.0, 0.0)]),
        ("s1/slip", "(c) friction 0.15", [(70.0, 0.0), (70.0, 30.0)]),
    ]
    out_list = []
    for path, panel, weights in picks:
        if path not in by_path:
            continue
        res = load_subrun(out, by_path[path])
        for bg in weights:
            rec = record_at(res, *bg)
            tr = None if rec is None else load_trace(res.run_dir, rec)
            if tr is not None:
                label = f"β = {bg[0]:g}, γ = {bg[1]:g}"
                if rec.fell and rec.info.get("fall_time") is not None:
                    label += f" (fell at {rec.info['fall_time']:.2f} s)"
                out_list.append((panel, label, tr, res.scenario))
    return out_list


def _fig_s1_velocity(settings: ReproduceSettings, items: list) -> Any:
    import matplotlib.pyplot as plt

    panels = list(dict.fromkeys(p for p, *_ in items))
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.5, 2.5 * len(panels)), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for p, label, tr, scenario in items:
            if p != panel:
                continue
            ax.plot(tr["t"], tr["com_vel"][:, 0], label=label)
            for push in scenario.pushes:
                ax.axvspan(push.start, push.start + push.duration, color="tab:red", alpha=0.2)
        ref = max((tr for p, _, tr, _ in items if p == panel), key=lambda tr: len(tr["t"]))
        if "v_des" in ref:
            ax.plot(ref["t"], ref["v_des"][:, 0], "k--", lw=1, label="v_des")
        ax.set_title(panel, fontsize=9)
        ax.set_ylabel("CoM vx [m/s]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(_title(settings, "Scenario 1: CoM velocity (paper Fig. 3)"), fontsize=10)
    fig.tight_layout()
    return fig


def _fig_s1_footsteps(settings: ReproduceSettings, items: list) -> Any:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(len(items), 1, figsize=(8.0, 2.4 * len(items)), squeeze=False)
    for ax, (panel, label, tr, _) in zip(axes[:, 0], items, strict=True):
        length, width = tr.get("sole_size", np.array([0.17, 0.05]))
        for k, f in enumerate(tr.get("footsteps", np.zeros((0, 3)))):
            left = bool(tr["footstep_side"][k]) if "footstep_side" in tr else True
            ax.add_patch(
                Rectangle(
                    (f[0] - length / 2, f[1] - width / 2),
                    length,
                    width,
                    fill=False,
                    ec="tab:blue" if left else "tab:purple",
                )
            )
        zmp = tr.get("plan_zmp_knots", tr.get("plan_zmp"))
        com = tr.get("plan_com_knots", tr.get("plan_com"))
        if zmp is not None:
            ax.plot(zmp[:, 0], zmp[:, 1], "-", color="tab:red", lw=0.8, label="planned ZMP")
        if com is not None:
            ax.plot(com[:, 0], com[:, 1], "--", color="k", lw=0.8, label="planned CoM")
        ax.plot(tr["com"][:, 0], tr["com"][:, 1], "-", color="tab:green", lw=1.5, label="real CoM")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{panel}: {label}", fontsize=9)
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("x [m]")
    fig.suptitle(_title(settings, "Scenario 1: footsteps and ZMP (paper Fig. 5)"), fontsize=10)
    fig.tight_layout()
    return fig


def _fig_s1_rcof(settings: ReproduceSettings, items: list) -> Any:
    import matplotlib.pyplot as plt

    slip = [it for it in items if it[0].startswith("(c)")]
    if not slip:
        return None
    fig, axes = plt.subplots(len(slip), 1, figsize=(7.5, 2.5 * len(slip)), squeeze=False)
    for ax, (_, label, tr, scenario) in zip(axes[:, 0], slip, strict=True):
        if "plan_rcof_knots" in tr:
            ax.plot(tr["plan_times"], tr["plan_rcof_knots"], color="tab:blue", label="planned RCoF")
        elif "plan_rcof" in tr:
            ax.plot(tr["t"], tr["plan_rcof"], color="tab:blue", label="planned RCoF")
        if "rcof" in tr and tr["t"].size and tr["t"][-1] < scenario.duration - 1e-6:
            ax.axvline(tr["t"][-1], color="k", lw=0.8, label="fall")
        if "rcof" in tr:
            ax.plot(
                tr["t"], tr["rcof"], color="tab:orange", lw=0.8, alpha=0.8, label="measured RCoF"
            )
        ax.axhline(scenario.friction, color="tab:red", ls="--", label=f"μ = {scenario.friction:g}")
        ax.axhline(scenario.mu_max, color="0.4", ls=":", label=f"planner μ = {scenario.mu_max:g}")
        ax.set_ylim(0, max(0.6, scenario.mu_max * 1.3))
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("RCoF")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(_title(settings, "Scenario 1(c): RCoF against μ (paper Fig. 4)"), fontsize=10)
    fig.tight_layout()
    return fig


def _fig_s2_paths(settings: ReproduceSettings, results: dict[str, OptimizeResult]) -> Any:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(9.0, 8.0), squeeze=False)
    for ax, case in zip(axes.ravel(), CASES, strict=True):
        res = results.get(case)
        paper = PAPER["scenario2"][case]
        ax.plot(paper["beta"], paper["gamma"], "P", ms=12, color="tab:red", label="paper's optimum")
        if res is not None:
            w = np.array([[r.weights["beta"], r.weights["gamma"]] for r in res.history])
            fell = np.array([bool(r.fell) for r in res.history])
            ax.plot(w[:, 0], w[:, 1], "-", color="0.75", lw=0.8, zorder=1)
            sc = ax.scatter(w[:, 0], w[:, 1], c=np.arange(len(w)) + 1, cmap="viridis", zorder=2)
            ax.plot(w[fell, 0], w[fell, 1], "x", color="k", ms=5, label="fell", zorder=3)
            best = res.best_weights
            ax.plot(best["beta"], best["gamma"], "*", ms=16, color="tab:orange", label="best")
            fig.colorbar(sc, ax=ax, label="call")
        ax.set_xlim(-20, 1020)
        ax.set_ylim(-20, 1020)
        ax.set_xlabel("β")
        ax.set_ylabel("γ")
        ax.set_title(case, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(
        _title(settings, "Scenario 2: BO exploration from β = γ = 1000 (paper Fig. 6)"), fontsize=10
    )
    fig.tight_layout()
    return fig


def _fig_costs(
    settings: ReproduceSettings, results: dict[tuple[int, str], OptimizeResult], running_min: bool
) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    colors = dict(zip(CASES, ("tab:blue", "tab:orange", "tab:green", "tab:purple"), strict=True))
    values = []
    for (number, case), res in sorted(results.items()):
        y = res.best_so_far if running_min else res.costs
        values.extend(y)
        calls = np.arange(len(y)) + 1
        style = "-" if number == 2 else "--"
        label = f"S{number} {case} ({'two' if number == 2 else 'six'} weights)"
        if running_min:
            ax.step(calls, y, style, where="post", color=colors[case], label=label)
        else:
            ax.plot(calls, y, style + "o", ms=3, color=colors[case], label=label)
    if values and min(values) > 0 and max(values) / min(values) > 100:
        ax.set_yscale("log")
    ax.set_xlabel("call")
    ax.set_ylabel("min J so far" if running_min else "J(δ)")
    what = (
        "minimum cost against calls (paper Figs. 7b, 8)"
        if running_min
        else "cost per call (paper Fig. 7a)"
    )
    ax.set_title(_title(settings, f"Scenarios 2 and 3: {what}"), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    return fig


def write_figures(
    out: Path, settings: ReproduceSettings, runs: list[SubRun]
) -> list[tuple[str, str]]:
    """Draw every figure into ``out/figures``; returns (file, caption) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = out / FIGURES_DIR
    fig_dir.mkdir(exist_ok=True)
    written: list[tuple[str, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        if fig is None:
            return
        tmp = fig_dir / f".{name}"
        fig.savefig(tmp, dpi=100, bbox_inches="tight", format="png")
        plt.close(fig)
        os.replace(tmp, fig_dir / name)
        written.append((f"{FIGURES_DIR}/{name}", caption))

    items = _s1_traces(out, runs)
    if items:
        save(
            _fig_s1_velocity(settings, items),
            "s1_com_velocity.png",
            "Scenario 1: forward CoM velocity against v_des (push shaded).",
        )
        save(
            _fig_s1_footsteps(settings, items),
            "s1_footsteps.png",
            "Scenario 1: planned footsteps, planned ZMP and CoM, real CoM.",
        )
        save(
            _fig_s1_rcof(settings, items),
            "s1_rcof.png",
            "Scenario 1(c): planned and measured RCoF against the floor's μ.",
        )
    bo = {(r.number, r.case): load_subrun(out, r) for r in runs if r.number > 1}
    bo = {k: v for k, v in bo.items() if v is not None}
    s2 = {case: res for (n, case), res in bo.items() if n == 2}
    if s2:
        save(
            _fig_s2_paths(settings, s2),
            "s2_paths.png",
            "Scenario 2: the weights BO explored per case (x: the evaluation fell).",
        )
    if bo:
        save(
            _fig_costs(settings, bo, running_min=False),
            "bo_cost.png",
            "Scenarios 2 and 3: J per call.",
        )
        save(
            _fig_costs(settings, bo, running_min=True),
            "bo_min_cost.png",
            "Scenarios 2 and 3: the minimum cost against calls, two and six weights.",
        )
    return written
