"""`compare_simulators`: one plan and controller walked in several simulators, side by side.

Each simulator gets the same `planner.Plan` (solved once) and a fresh `wbc.MPC` with the
same settings, through the one closed loop (`tune.run_walk`); `sim.compare` then sets the
episodes side by side, and J is scored as the objective and ``walk`` score it
(`tune.score_walk`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from ._errors import TuneError
from ._scenario import Simulator

__all__ = ["SimulatorComparison", "SimulatorWalk", "compare_simulators", "parse_sims"]


def parse_sims(text: str) -> tuple[Simulator, ...]:
    """``--sims pybullet,mujoco``: two or more distinct simulators, in the order given.

    Raises:
        TuneError: an unknown name, a repeated one, or fewer than two (the message lists
            the valid names).
    """
    valid = ", ".join(s.value for s in Simulator)
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    sims = []
    for name in names:
        try:
            sims.append(Simulator(name.lower()))
        except ValueError:
            raise TuneError(f"bad --sims {text!r}: unknown simulator {name!r}; valid: "
                            f"{valid}") from None
    if len(set(sims)) != len(sims):
        raise TuneError(f"bad --sims {text!r}: a simulator named twice; valid: {valid}")
    if len(sims) < 2:
        raise TuneError(f"bad --sims {text!r}: name at least two simulators, comma-separated, "
                        f"of: {valid}")
    return tuple(sims)


class SimulatorWalk(NamedTuple):
    """One simulator's walk of the comparison."""

    simulator: Simulator
    walk: Any  # tune.WalkResult: plan, episode, controller (the MPC), replanning
    cost: Any  # tune.CostParts: J and its parts (`tune.score_walk`)


#: The table's rows: (quantity, how to read it off a walk); differences are added after.
_ROWS: tuple[str, ...] = (
    "fell / fall time [s]",
    "tracking J",
    "mean velocity [m/s]",
    "CoM difference RMS [m]",
    "CoM difference max [m]",
    "max foot slip [m]",
    "peak RCoF",
    "contact-force difference RMS [N]",
    "contact-force difference max [N]",
    "realtime factor",
)


@dataclasses.dataclass(frozen=True, kw_only=True)
class SimulatorComparison:
    """What `compare_simulators` returns.

    Attributes:
        plan: the one `planner.Plan` every simulator walked.
        gait: its `planner.Gait`.
        walks: one `SimulatorWalk` per simulator, in the order asked.
        comparison: the `sim.Comparison` of their episodes (the first is the reference of
            the CoM and contact-force differences).
    """

    plan: Any
    gait: Any
    walks: tuple[SimulatorWalk, ...]
    comparison: Any  # sim.Comparison

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(w.simulator.value for w in self.walks)

    def rows(self) -> list[dict[str, Any]]:
        """The side-by-side table: one dict per quantity, ``{"quantity": ..., sim: value}``;
        the reference simulator's difference rows are None (it is the reference)."""
        c = self.comparison
        values: dict[str, list[Any]] = {q: [] for q in _ROWS}
        for i, (w, m) in enumerate(zip(self.walks, c.metrics, strict=True)):
            d = c.differences[i - 1] if i else None
            values["fell / fall time [s]"].append(m.fall_time if m.fell else False)
            values["tracking J"].append(float(w.cost.cost))
            values["mean velocity [m/s]"].append(m.mean_velocity)
            values["CoM difference RMS [m]"].append(d.com_rms if d else None)
            values["CoM difference max [m]"].append(d.com_max if d else None)
            values["max foot slip [m]"].append(m.max_foot_slip)
            values["peak RCoF"].append(m.peak_rcof)
            values["contact-force difference RMS [N]"].append(d.contact_force_rms if d else None)
            values["contact-force difference max [N]"].append(d.contact_force_max if d else None)
            values["realtime factor"].append(m.realtime_factor)
        return [
            {"quantity": q, **dict(zip(self.labels, v, strict=True))} for q, v in values.items()
        ]

    def format_table(self) -> str:
        """`rows` as aligned text (differences are of each simulator from the first)."""

        def cell(quantity: str, value: Any) -> str:
            if value is None:
                return "(reference)" if "difference" in quantity else "-"
            if value is False:
                return "walked"
            if quantity.startswith("fell"):
                return f"fell at {value:.3f}"
            return f"{value:.4g}"

        rows = self.rows()
        table = [["quantity", *self.labels]]
        table += [[r["quantity"], *(cell(r["quantity"], r[s]) for s in self.labels)]
                  for r in rows]
        widths = [max(len(row[j]) for row in table) for j in range(len(table[0]))]
        return "\n".join(
            "  ".join(c.ljust(w) if j == 0 else c.rjust(w)
                      for j, (c, w) in enumerate(zip(row, widths, strict=True)))
            for row in table
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: ``sims``, ``rows``, each simulator's ``episodes`` summary (with J,
        ``realtime_factor`` and ``wall_per_sim_s``) and the ``differences``."""
        episodes = {}
        for w, m in zip(self.walks, self.comparison.metrics, strict=True):
            summary = w.walk.episode.summary()
            summary.update(
                tracking=w.cost.tracking, cost=w.cost.cost, penalty=w.cost.penalty,
                mean_velocity=m.mean_velocity, realtime_factor=m.realtime_factor,
                wall_per_sim_s=m.wall_per_sim_s, sim_s=w.walk.episode.sim_wall_s,
                mpc_failures=w.walk.controller.stats.failures,
            )
            episodes[w.simulator.value] = summary
        return {
            "sims": list(self.labels),
            "reference": self.labels[0],
            "rows": self.rows(),
            "episodes": episodes,
            "differences": [dataclasses.asdict(d) for d in self.comparison.differences],
        }


def compare_simulators(
    robot: Any,
    gait: Any,
    weights: Any,
    *,
    sims: Sequence[Simulator | str] = (Simulator.PYBULLET, Simulator.MUJOCO),
    duration: float,
    pushes: Sequence[Any] = (),
    friction: float = 1.0,
    mu_max: float = 0.4,
    seed: int = 0,
    settings: Any = None,
    replan: Any = None,
    progress: Callable[[Simulator, float, float], None] | None = None,
) -> SimulatorComparison:
    """Plan once, walk the plan under the MPC in each simulator, compare the episodes.

    Args:
        robot: a `robots.Robot`.
        gait, weights: the `planner.Gait` and `planner.Weights`.
        sims: two or more simulators; the first is the reference of the differences.
        duration: simulated time of each walk. [s]
        pushes, friction, mu_max, seed, settings, replan: as `walk` takes them (`sim.Push`
            items, ground μ, the planner's μ, the episode seed, `wbc.MPCSettings` or None,
            `planner.RecedingSettings` or None).
        progress: ``progress(simulator, t, duration)`` during each walk.

    Raises:
        planner.PlannerError: the weights give an infeasible plan.
        TuneError: fewer than two simulators, or one named twice.
        sim.SimError: a simulator that cannot load the robot.
    """
    import planner
    import sim

    from ._objective import score_walk, velocity_reference
    from ._walk import run_walk

    kinds = tuple(Simulator(s) if isinstance(s, str) else s for s in sims)
    if len(kinds) < 2 or len(set(kinds)) != len(kinds):
        raise TuneError(f"compare needs two or more distinct simulators, got "
                        f"{[k.value for k in kinds]}")
    plan = planner.plan(robot, gait, weights, mu_max=mu_max)
    walks = []
    for kind in kinds:
        tick = None if progress is None else (lambda t, d, k=kind: progress(k, t, d))
        walk = run_walk(
            robot, gait, weights, duration=duration, pushes=pushes, friction=friction,
            backend=kind, mu_max=mu_max, seed=seed, controller_settings=settings,
            progress=tick, replan=replan, plan=plan,
        )
        cost = score_walk(plan, walk.episode, velocity_reference(gait), duration=duration)
        walks.append(SimulatorWalk(kind, walk, cost))
    comparison = sim.compare({w.simulator.value: w.walk.episode for w in walks})
    return SimulatorComparison(plan=plan, gait=gait, walks=tuple(walks), comparison=comparison)


def save_compare_figures(
    result: SimulatorComparison, directory: str | Path, *, dpi: int = 120
) -> list[Path]:
    """Overlays of the simulators' walks: ``compare_com.png`` (CoM x, y against time, with
    the plan), ``compare_velocity.png`` (CoM velocity with v_des and the plan) and
    ``compare_contact_forces.png`` (each foot's normal force)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    directory = Path(directory)
    plan = result.plan
    t_plan = np.linspace(0.0, plan.duration, 4 * plan.gait.knots + 1)
    samples = [plan.sample(float(t)) for t in t_plan]
    com_plan = np.array([s.com_position[:2] for s in samples])
    vel_plan = np.array([s.com_velocity[:2] for s in samples])
    v_des = np.array([result.gait.velocity_reference(float(t)) for t in t_plan])
    sl = slice(None, None, 10)  # 10 ms: plenty for a figure
    files = []

    def finish(fig, name: str) -> None:
        fig.tight_layout()
        path = directory / name
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        files.append(path)

    def fall_marks(ax) -> None:
        for w in result.walks:
            if w.walk.episode.fell:
                ax.axvline(w.walk.episode.fall_time, ls=":", lw=1, color="0.4")

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for j, (ax, axis) in enumerate(zip(axes, "xy", strict=True)):
        ax.plot(t_plan, com_plan[:, j], "k--", lw=1, label="plan")
        for w in result.walks:
            ep = w.walk.episode
            ax.plot(ep.t[sl], ep.com[sl, j], lw=1.2, label=w.simulator.value)
        fall_marks(ax)
        ax.set_ylabel(f"CoM {axis} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title("CoM, one plan and controller in each simulator (dotted: a fall)")
    axes[-1].set_xlabel("t [s]")
    finish(fig, "compare_com.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for j, (ax, axis) in enumerate(zip(axes, "xy", strict=True)):
        if j == 0:
            ax.plot(t_plan, v_des, color="0.6", lw=1, label="v_des")
        ax.plot(t_plan, vel_plan[:, j], "k--", lw=1, label="plan")
        for w in result.walks:
            ep = w.walk.episode
            ax.plot(ep.t[sl], ep.com_vel[sl, j], lw=1, label=w.simulator.value)
        fall_marks(ax)
        ax.set_ylabel(f"CoM velocity {axis} [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    finish(fig, "compare_velocity.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for j, (ax, side) in enumerate(zip(axes, ("left", "right"), strict=True)):
        for w in result.walks:
            ep = w.walk.episode
            ax.plot(ep.t[sl], ep.foot_normal[sl, j], lw=1, label=w.simulator.value)
        fall_marks(ax)
        ax.set_ylabel(f"{side} foot normal force [N]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    finish(fig, "compare_contact_forces.png")
    return files

