"""Evaluations of K episodes: spread over the workers, aggregated with a risk measure.

A scenario with ``episodes = K > 1`` or a ``[random]`` table evaluates each weight
vector on K episodes; episode k runs with the seed `episode_seed`(run seed, k) whatever
the call, so every weight vector of a run meets the same K disturbances (common random
numbers). The K episodes of all the points of a batch go to the pool at once, so they
spread over the workers (or the Dask cluster); when the last episode of a point is in,
its `Evaluation` is the aggregate (`tune._risk.Aggregate`) and its ``info`` keeps every
episode's J and outcome (``info["episodes"]``, rows of `episode_row`).

A scenario with neither (the paper's presets) evaluates one episode per call, with the
call's own seed, exactly as before.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ._disturbance import episode_seed
from ._executors import EvaluationPool, PendingEvaluation, run_batch
from ._objective import EvalStatus, Evaluation, Objective
from ._risk import Aggregate
from ._scenario import Scenario

__all__ = [
    "aggregate_episodes",
    "episode_row",
    "episode_seeds",
    "episodes_of",
    "rows_summary",
    "run_evaluations",
]


def episodes_of(scenario: Scenario) -> int:
    """K of an evaluation; 0 means the single-episode mode of the paper's presets."""
    if scenario.episodes == 1 and scenario.random is None:
        return 0
    return scenario.episodes


def episode_row(k: int, ev: Evaluation) -> dict[str, Any]:
    """One episode of an evaluation as a JSON-able row."""
    info = ev.info or {}
    row: dict[str, Any] = {
        "k": int(k),
        "seed": int(ev.seed),
        "cost": float(ev.cost),
        "tracking": float(ev.tracking),
        "penalty": float(ev.penalty),
        "fell": bool(ev.fell),
        "status": ev.status.value,
        "fall_time": info.get("fall_time"),
        "fall_reason": info.get("fall_reason"),
        "min_base_height": info.get("min_base_height"),
        "wall_time": float(ev.wall_time),
    }
    if ev.message:
        row["message"] = ev.message
    if "disturbance" in info:
        row["disturbance"] = info["disturbance"]
    return row


def aggregate_episodes(
    episodes: Sequence[Evaluation], aggregate: Aggregate | str, *, seed: int
) -> Evaluation:
    """The evaluation of K episodes (in k order): J = the aggregate of their J.

    ``tracking`` is the mean tracking, ``penalty`` = J − tracking (>= 0 for every
    aggregate), ``fell`` is True if any episode fell, ``status`` is OK unless no episode
    ran to the end, the trace is episode 0's (the same draw for every call of a run).
    """
    agg = Aggregate.parse(aggregate)
    if not episodes:
        raise ValueError("aggregate of no episode")
    costs = [e.cost for e in episodes]
    cost = agg(costs)
    tracking = sum(e.tracking for e in episodes) / len(episodes)
    falls = sum(bool(e.fell) for e in episodes)
    ran = [e for e in episodes if e.status is EvalStatus.OK]
    status = EvalStatus.OK if ran else episodes[0].status
    messages = [f"episode {k}: {e.message}" for k, e in enumerate(episodes) if e.message]
    return Evaluation(
        cost=cost,
        tracking=tracking,
        penalty=max(cost - tracking, 0.0),
        fell=falls > 0,
        status=status,
        wall_time=sum(e.wall_time for e in episodes),
        seed=seed,
        message="; ".join(messages)[:2000],
        info={
            "aggregate": str(agg),
            "falls": falls,
            "success_rate": 1.0 - falls / len(episodes),
            "episodes": [episode_row(k, e) for k, e in enumerate(episodes)],
        },
        trace=episodes[0].trace,
    )


def run_evaluations(
    pool: EvaluationPool,
    objective: Objective,
    items: Sequence[PendingEvaluation],
    scenario: Scenario,
    *,
    run_seed: int,
    on_finished: Callable[[PendingEvaluation, Evaluation, int], None],
    on_worker_death: Callable[[PendingEvaluation, int, str, tuple[int, ...]], None],
) -> None:
    """`run_batch` for the scenario's evaluations: one episode each, or K aggregated.

    Worker deaths are reported for the point (``on_worker_death``) with the message
    naming the episode; an episode whose worker dies twice is a ``worker-died`` fall,
    counted in the aggregate like any other episode.
    """
    k_episodes = episodes_of(scenario)
    if k_episodes == 0:
        run_batch(pool, objective, items, on_finished=on_finished, on_worker_death=on_worker_death)
        return
    by_call = {it.call: it for it in items}
    # One task per (point, episode); its task id encodes both.
    tasks = [
        PendingEvaluation(call=it.call * k_episodes + k, weights=it.weights, seed=seed_k)
        for it in items
        for k, seed_k in enumerate(episode_seeds(run_seed, k_episodes))
    ]
    got: dict[int, dict[int, tuple[Evaluation, int]]] = {it.call: {} for it in items}

    def finished(task: PendingEvaluation, ev: Evaluation, attempts: int) -> None:
        call, k = divmod(task.call, k_episodes)
        got[call][k] = (ev, attempts)
        if len(got[call]) == k_episodes:
            evs = [got[call][j][0] for j in range(k_episodes)]
            it = by_call[call]
            on_finished(
                it,
                aggregate_episodes(evs, scenario.objective.aggregate, seed=it.seed),
                max(a for _, a in got[call].values()),
            )

    def died(task: PendingEvaluation, attempt: int, message: str, suspects: tuple[int, ...]):
        call, k = divmod(task.call, k_episodes)
        calls = tuple(sorted({s // k_episodes for s in suspects}))
        on_worker_death(by_call[call], attempt, f"episode {k}: {message}", calls)

    run_batch(pool, objective, tasks, on_finished=finished, on_worker_death=died)


def episode_seeds(run_seed: int, k_episodes: int) -> list[int]:
    """The K episode seeds of every evaluation of a run (common random numbers)."""
    return [episode_seed(run_seed, k) for k in range(k_episodes)]


def rows_summary(rows: Sequence[Mapping[str, Any]], cvar_level: float = 0.2) -> dict[str, Any]:
    """Success rate (95 % Wilson interval), mean and CVaR of J of episode rows."""
    from ._risk import cvar, wilson_interval

    n = len(rows)
    successes = sum(not r["fell"] for r in rows)
    lo, hi = wilson_interval(successes, n)
    costs = [float(r["cost"]) for r in rows]
    return {
        "episodes_run": n,
        "successes": successes,
        "success_rate": successes / n if n else 0.0,
        "ci_low": lo,
        "ci_high": hi,
        "mean_cost": sum(costs) / n if n else float("nan"),
        "cvar_level": cvar_level,
        "cvar_cost": cvar(costs, cvar_level) if n else float("nan"),
    }

