"""Evaluate weights on N episodes of a scenario, and transfer a run's weights elsewhere.

`evaluate_weights` runs N episodes of one weight vector (episode k with seed
`episode_seed`(seed, k), the draws a tuning run with that seed meets) on a process pool
or Dask, and summarizes them: success rate with its 95 % Wilson interval, mean and CVaR
of J, one row per episode. `transfer` evaluates a run's best and start weights on
targets: a held-out disturbance set (another seed or another scenario), the other
simulator, another robot.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import difflib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ._disturbance import episode_seed
from ._episodes import episode_row, rows_summary
from ._errors import TuneError
from ._executors import EvaluationPool, PendingEvaluation, run_batch
from ._objective import make_objective
from ._risk import Aggregate, AggregateKind
from ._scenario import Scenario, Simulator

__all__ = ["WeightsEvaluation", "evaluate_weights", "resolve_target", "transfer"]

#: CVaR level reported when the scenario's objective is not a CVaR.
DEFAULT_CVAR = 0.2


@dataclasses.dataclass(frozen=True, kw_only=True)
class WeightsEvaluation:
    """N episodes of one weight vector on one target.

    Attributes:
        label: which weights (``"given"``, ``"best"``, ``"start"``).
        target: what they ran on (the scenario name, ``mujoco``, ``talos``, ``seed:1``).
        scenario: the scenario's name; backend, robot: where it ran.
        seed: the seed of the episode draws.
        weights: the tuned weights {name: value}.
        rows: one row per episode (`tune._episodes.episode_row`), in k order.
        success_rate, ci_low, ci_high: the share of episodes that did not fall and its
            95 % Wilson interval.
        mean_cost, cvar_cost: mean and CVaR (at ``cvar_level``) of J over the episodes.
    """

    label: str
    target: str
    scenario: str
    backend: str
    robot: str
    seed: int
    weights: dict[str, float]
    rows: tuple[dict[str, Any], ...]
    success_rate: float
    ci_low: float
    ci_high: float
    mean_cost: float
    cvar_cost: float
    cvar_level: float

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["episodes"] = list(d.pop("rows"))
        d["n_episodes"] = len(self.rows)
        d["falls"] = sum(bool(r["fell"]) for r in self.rows)
        return d


def _cvar_level(scenario: Scenario, cvar_level: float | None) -> float:
    if cvar_level is not None:
        return float(cvar_level)
    agg = Aggregate.parse(scenario.objective.aggregate)
    return agg.level if agg.kind is AggregateKind.CVAR else DEFAULT_CVAR


def _summarize(
    job: Mapping[str, Any], rows: list[dict[str, Any]], cvar_level: float
) -> WeightsEvaluation:
    s: Scenario = job["scenario"]
    summary = rows_summary(rows, cvar_level)
    return WeightsEvaluation(
        label=job["label"],
        target=job["target"],
        scenario=s.name,
        backend=s.backend.value,
        robot=s.robot,
        seed=job["seed"],
        weights=dict(job["weights"]),
        rows=tuple(rows),
        success_rate=summary["success_rate"],
        ci_low=summary["ci_low"],
        ci_high=summary["ci_high"],
        mean_cost=summary["mean_cost"],
        cvar_cost=summary["cvar_cost"],
        cvar_level=cvar_level,
    )


def evaluate_jobs(
    jobs: Sequence[Mapping[str, Any]],
    *,
    episodes: int,
    workers: int = 1,
    dask: str | None = None,
    executor: cf.Executor | None = None,
    cvar_level: float | None = None,
    callback=None,
) -> list[WeightsEvaluation]:
    """Evaluate each job ({scenario, weights, label, target, seed}) on ``episodes`` episodes.

    The episodes of all jobs on one scenario go to the pool together; ``callback()`` is
    called after each finished episode.
    """
    if episodes < 1:
        raise TuneError(f"episodes must be >= 1, got {episodes}")
    for job in jobs:
        job["scenario"].weights.per_axis(job["weights"])  # bounds checked before anything runs
        job["scenario"].make_gait()
    results: list[WeightsEvaluation | None] = [None] * len(jobs)
    rows: dict[int, dict[int, dict[str, Any]]] = {i: {} for i in range(len(jobs))}
    # Jobs sharing a scenario share one objective and one batch.
    groups: dict[int, list[int]] = {}
    keys: list[Scenario] = []
    for i, job in enumerate(jobs):
        for g, sc in enumerate(keys):
            if sc is job["scenario"] or sc.to_dict() == job["scenario"].to_dict():
                groups[g].append(i)
                break
        else:
            keys.append(job["scenario"])
            groups[len(keys) - 1] = [i]
    with EvaluationPool(workers=workers, dask=dask, executor=executor) as pool:
        for g, members in groups.items():
            objective = make_objective(keys[g])
            tasks = [
                PendingEvaluation(
                    call=i * episodes + k,
                    weights=dict(jobs[i]["weights"]),
                    seed=episode_seed(jobs[i]["seed"], k),
                )
                for i in members
                for k in range(episodes)
            ]

            def finished(task: PendingEvaluation, ev, attempts: int) -> None:
                i, k = divmod(task.call, episodes)
                rows[i][k] = episode_row(k, ev)
                if callback is not None:
                    callback()

            def died(task, attempt, message, suspects) -> None:
                pass  # retried by run_batch; a second death is a scored worker-died fall

            run_batch(pool, objective, tasks, on_finished=finished, on_worker_death=died)
    for i, job in enumerate(jobs):
        ordered = [rows[i][k] for k in range(episodes)]
        results[i] = _summarize(job, ordered, _cvar_level(job["scenario"], cvar_level))
    return [r for r in results if r is not None]


def evaluate_weights(
    scenario: Scenario,
    weights: Mapping[str, float],
    *,
    episodes: int,
    seed: int | None = None,
    workers: int = 1,
    dask: str | None = None,
    executor: cf.Executor | None = None,
    cvar_level: float | None = None,
    label: str = "given",
    callback=None,
) -> WeightsEvaluation:
    """N episodes of ``weights`` ({tuned name: value}) on ``scenario``; see the module.

    Args:
        seed: seed of the episode draws (default: the scenario's).
        cvar_level: the CVaR level reported (default: the scenario's ``cvar:A``, else 0.2).

    Raises:
        TuneError: weights outside the scenario's space, bad gait, bad option.
    """
    job = {
        "scenario": scenario,
        "weights": dict(weights),
        "label": label,
        "target": scenario.name,
        "seed": scenario.seed if seed is None else int(seed),
    }
    return evaluate_jobs(
        [job],
        episodes=episodes,
        workers=workers,
        dask=dask,
        executor=executor,
        cvar_level=cvar_level,
        callback=callback,
    )[0]


def resolve_target(scenario: Scenario, text: str) -> Scenario:
    """The scenario a run's weights are transferred to.

    ``text`` is a simulator (``pybullet``, ``mujoco``: the run's scenario there), a
    built-in robot (``g1``, ``talos``) or a robot TOML file (one with a ``urdf``),
    ``seed:N`` (the run's scenario with other draws), or a preset / scenario file (its
    disturbances, simulator and robot, with the run's weight space).

    Raises:
        TuneError: none of these (the message lists the valid forms).
    """
    import robots

    if text in {s.value for s in Simulator}:
        return scenario.replace(backend=Simulator(text))
    from ._presets import with_robot

    if text in robots.ROBOTS:
        return with_robot(scenario, text)
    if text.lower().endswith(".toml") and robots.looks_like_robot_toml(text):
        return with_robot(scenario, robots.resolve_name(text))
    if text.startswith("seed:"):
        try:
            seed = int(text[5:])
        except ValueError:
            seed = -1
        if seed < 0:
            raise TuneError(f"bad --to {text!r}: seed:N needs an integer N >= 0")
        return scenario.replace(seed=seed)
    from ._presets import PRESETS, load_scenario

    if text not in PRESETS and not Path(text).is_file():
        valid = [s.value for s in Simulator] + list(robots.ROBOTS) + ["seed:N"] + list(PRESETS)
        close = difflib.get_close_matches(text, valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise TuneError(
            f"unknown --to {text!r}{hint}; valid: a simulator "
            f"({', '.join(s.value for s in Simulator)}), "
            f"a robot ({', '.join(robots.ROBOTS)}, or a robot TOML file), seed:N, a preset "
            f"({', '.join(PRESETS)}) or a scenario TOML file"
        )
    return load_scenario(text).replace(weights=scenario.weights)


def default_targets(scenario: Scenario, seed: int) -> list[str]:
    """Held-out draws (the next seed), the other simulator, the other robot."""
    other_sim = "mujoco" if scenario.backend is Simulator.PYBULLET else "pybullet"
    other_robot = "talos" if scenario.robot != "talos" else "g1"
    return [f"seed:{seed + 1}", other_sim, other_robot]


def transfer(
    run_dir: str | Path,
    targets: Sequence[str] = (),
    *,
    episodes: int,
    workers: int = 1,
    dask: str | None = None,
    executor: cf.Executor | None = None,
    cvar_level: float | None = None,
    callback=None,
) -> list[WeightsEvaluation]:
    """A run's best and start weights on each target (`resolve_target`); a row per
    (weights, target), best first. No targets: `default_targets`.

    Raises:
        TuneError: not a run directory, a bad target (before anything runs).
    """
    from ._optimize import load_run

    run = load_run(run_dir)
    # Simulator and robot targets meet the run's own draws (a run may override the seed).
    base = run.scenario.replace(seed=run.seed)
    targets = list(targets) or default_targets(base, run.seed)
    resolved = [(t, resolve_target(base, t)) for t in targets]
    start = run.scenario.weights.start_point()
    jobs = []
    for label, weights in (("best", run.best_weights), ("start", start)):
        for text, sc in resolved:
            jobs.append(
                {
                    "scenario": sc,
                    "weights": weights,
                    "label": label,
                    "target": text,
                    "seed": sc.seed,
                }
            )
    return evaluate_jobs(
        jobs,
        episodes=episodes,
        workers=workers,
        dask=dask,
        executor=executor,
        cvar_level=cvar_level,
        callback=callback,
    )
