"""Paper-style figures of a `Plan` (matplotlib, imported lazily).

Each function draws on a given axes (or a new figure) and accepts optional measured
data, so the closed-loop ``walk`` command can overlay what the robot did on the plan.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from robots import Side

from ._lipm import GRAVITY

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ._plan import Plan

_SIDE_COLOR = {Side.LEFT: "tab:blue", Side.RIGHT: "tab:red"}


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def _dense_samples(
    plan: Plan, per_knot: int = 5
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Times, CoM (T, 2), CoM velocity (T, 2) and ZMP (T, 2) between the knots too."""
    t = np.linspace(0.0, plan.duration, plan.gait.knots * per_knot + 1)
    samples = [plan.sample(ti) for ti in t]
    com = np.array([s.com_position[:2] for s in samples])
    vel = np.array([s.com_velocity[:2] for s in samples])
    zmp = np.array([s.zmp for s in samples])
    return t, com, vel, zmp


def plot_footsteps(
    plan: Plan,
    ax: Axes | None = None,
    *,
    measured_zmp: np.ndarray | None = None,
    measured_com: np.ndarray | None = None,
) -> Axes:
    """Top view: sole rectangles of every footstep, the planned ZMP and CoM paths.

    Args:
        plan: the plan.
        ax: axes to draw on (default: a new figure).
        measured_zmp: measured ZMP path to overlay, shape (T, 2). [m]
        measured_com: measured horizontal CoM path to overlay, shape (T, 2). [m]
    """
    from matplotlib.patches import Rectangle

    ax = _axes(ax, (10, 3.5))
    length, width = plan.sole_size
    for step in plan.footsteps:
        x, y = step.position[:2]
        ax.add_patch(
            Rectangle(
                (x - length / 2, y - width / 2),
                length,
                width,
                fill=False,
                edgecolor=_SIDE_COLOR[step.side],
                linewidth=1.2,
            )
        )
    _, com, _, zmp = _dense_samples(plan)
    ax.plot(zmp[:, 0], zmp[:, 1], color="tab:green", linewidth=1.0, label="planned ZMP")
    ax.plot(com[:, 0], com[:, 1], color="black", linewidth=1.0, linestyle="--", label="planned CoM")
    if measured_zmp is not None:
        m = np.asarray(measured_zmp)
        ax.plot(m[:, 0], m[:, 1], color="tab:orange", linewidth=0.8, label="measured ZMP")
    if measured_com is not None:
        m = np.asarray(measured_com)
        ax.plot(m[:, 0], m[:, 1], color="tab:purple", linewidth=0.8, label="measured CoM")
    ax.plot([], [], color=_SIDE_COLOR[Side.LEFT], label="left sole")
    ax.plot([], [], color=_SIDE_COLOR[Side.RIGHT], label="right sole")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Footsteps and ZMP")
    ax.legend(loc="upper left", fontsize="small", ncol=3)
    ax.grid(True, linewidth=0.3)
    return ax


def plot_com_velocity(
    plan: Plan,
    ax: Axes | None = None,
    *,
    measured_t: np.ndarray | None = None,
    measured_velocity: np.ndarray | None = None,
) -> Axes:
    """CoM velocity (x and y) against the reference, over time.

    Args:
        measured_t: times of the measured samples, shape (T,). [s]
        measured_velocity: measured horizontal CoM velocity, shape (T, 2). [m/s]
    """
    ax = _axes(ax, (8, 3.5))
    t, _, vel, _ = _dense_samples(plan)
    ref = np.array([plan.sample(ti).velocity_reference for ti in t])
    ax.plot(t, ref[:, 0], color="gray", linestyle="--", label="reference vx")
    ax.plot(t, vel[:, 0], color="tab:blue", label="planned vx")
    ax.plot(t, vel[:, 1], color="tab:red", linewidth=0.8, label="planned vy")
    if measured_t is not None and measured_velocity is not None:
        m = np.asarray(measured_velocity)
        ax.plot(measured_t, m[:, 0], color="tab:cyan", linewidth=0.8, label="measured vx")
        ax.plot(measured_t, m[:, 1], color="tab:pink", linewidth=0.8, label="measured vy")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("CoM velocity [m/s]")
    ax.set_title("CoM velocity")
    ax.legend(loc="upper left", fontsize="small", ncol=2)
    ax.grid(True, linewidth=0.3)
    return ax


def plot_rcof(
    plan: Plan,
    ax: Axes | None = None,
    *,
    measured_t: np.ndarray | None = None,
    measured_rcof: np.ndarray | None = None,
    friction: float | None = None,
) -> Axes:
    """Required coefficient of friction ‖c̈_xy‖/g against the planner's μ_max.

    Args:
        measured_t, measured_rcof: measured RCoF (tangential/normal force), shape (T,).
        friction: the simulated ground's friction coefficient, drawn as a line.
    """
    ax = _axes(ax, (8, 3.5))
    t, _, _, _ = _dense_samples(plan)
    acc = np.array([plan.sample(ti).com_acceleration[:2] for ti in t])
    ax.plot(t, np.linalg.norm(acc, axis=1) / GRAVITY, color="tab:blue", label="planned RCoF")
    ax.axhline(plan.mu_max, color="tab:red", linestyle="--", label=f"μ_max = {plan.mu_max:g}")
    if friction is not None:
        ax.axhline(friction, color="tab:orange", linestyle=":", label=f"ground μ = {friction:g}")
    if measured_t is not None and measured_rcof is not None:
        ax.plot(measured_t, measured_rcof, color="tab:cyan", linewidth=0.8, label="measured RCoF")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("RCoF")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Required coefficient of friction")
    ax.legend(loc="upper left", fontsize="small")
    ax.grid(True, linewidth=0.3)
    return ax


def plot_push_capacity(
    plan: Plan,
    capacities: list,
    ax: Axes | None = None,
    *,
    adapted: list | None = None,
    force: float | None = None,
) -> Axes:
    """The largest recoverable push (`planner.push_capacity`) against its start time.

    Args:
        capacities: `PushCapacity` with the plan's footholds, one per start.
        adapted: the same starts with the footholds adapted (drawn dashed).
        force: a push force to compare with, drawn as a line. [N]
    """
    ax = _axes(ax, (8, 3.5))
    starts = [c.start for c in capacities]
    # Single-support phases, coloured by the stance foot.
    lo, hi = min(starts), max(starts)
    grid = np.linspace(lo, hi, max(2, round((hi - lo) / 0.005) + 1))
    stance = [plan.sample(t).stance for t in grid]
    k = 0
    while k < len(grid):
        j = k
        while j + 1 < len(grid) and stance[j + 1] is stance[k]:
            j += 1
        if stance[k] is not None:
            ax.axvspan(grid[k], grid[j], color=_SIDE_COLOR[stance[k]], alpha=0.1, linewidth=0)
        k = j + 1
    d = capacities[0].direction
    ax.plot(starts, [c.force for c in capacities], "o-", color="tab:blue", markersize=3,
            label="plan's footholds")
    if adapted:
        ax.plot([c.start for c in adapted], [c.force for c in adapted], "s--",
                color="tab:green", markersize=3, label="footholds adapted")
    if force is not None:
        ax.axhline(force, color="tab:red", linestyle=":", label=f"{force:g} N")
    ax.set_xlabel("push start [s] (shaded: single support, blue left / red right stance)")
    ax.set_ylabel("largest force [N]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(
        f"LIPM push capacity, direction ({d[0]:+.2f}, {d[1]:+.2f}), "
        f"{capacities[0].duration:g} s pushes, {capacities[0].mass:.1f} kg"
    )
    ax.legend(loc="upper left", fontsize="small")
    ax.grid(True, linewidth=0.3)
    return ax


def save_figures(
    plan: Plan,
    directory,
    *,
    dpi: int = 120,
    measured: dict[str, dict] | None = None,
    fall_time: float | None = None,
) -> list:
    """Write footsteps.png, com_velocity.png and rcof.png into ``directory``; their paths.

    Args:
        measured: per plot, the measured data to draw over the plan: keyword arguments
            of `plot_footsteps`, `plot_com_velocity`, `plot_rcof` under the keys
            ``"footsteps"``, ``"com_velocity"``, ``"rcof"``.
        fall_time: if given, marked on the two time plots. [s]
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    directory = Path(directory)
    measured = measured or {}
    out = []
    for name, fn, size in (
        ("footsteps", plot_footsteps, (11, 3.8)),
        ("com_velocity", plot_com_velocity, (8, 3.8)),
        ("rcof", plot_rcof, (8, 3.8)),
    ):
        fig, ax = plt.subplots(figsize=size)
        if fall_time is not None and name != "footsteps":
            # Drawn first, so that the plot's own legend names it.
            ax.axvline(fall_time, color="black", linewidth=0.8, label=f"fall ({fall_time:.2f} s)")
        fn(plan, ax, **measured.get(name, {}))
        fig.tight_layout()
        path = directory / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        out.append(path)
    return out
