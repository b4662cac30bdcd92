"""`optimize`: Bayesian optimization of a scenario's planner weights, as a run directory.

The loop (paper Algorithm 1, in batches of K = workers points):

1. batch 0 is the start point δ₀ (plus K − 1 proposals); later batches are K proposals
   of the optimizer (constant liar);
2. the batch is recorded as pending in the run's database, then evaluated in parallel;
3. each finished evaluation is committed (and its episode trace saved) as it arrives;
4. once the whole batch is in, the optimizer is told, in proposal order.

Evaluation ``call`` runs with seed `evaluation_seed`(run seed, call). So the same seed
gives the same history whatever executor runs it, and a resumed run replays the
optimizer on its stored batches (asking and telling in the same order) and carries on
exactly where the killed one was, re-running only what had not finished.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._bo import make_optimizer
from ._episodes import run_evaluations
from ._errors import TuneError
from ._executors import EvaluationPool, PendingEvaluation
from ._objective import Evaluation, Objective, evaluation_seed, make_objective, scenario_robot
from ._scenario import ObjectiveKind, Scenario, scenario_from_dict
from ._store import DB_NAME, Record, RunStore, remove_partial_database

__all__ = ["OptimizeResult", "Progress", "evaluate_points", "load_run", "optimize"]

_log = logging.getLogger(__name__)

EPISODES_DIR = "episodes"
_FORMAT = 1
#: ``kind`` in a run's meta: a Bayesian optimization (the default, also when absent) or
#: the evaluation of fixed points (`evaluate_points`).
BO_RUN = "bo"
POINTS_RUN = "points"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Progress:
    """What a progress callback gets after each finished evaluation."""

    done: int
    total: int
    best_cost: float
    last: Record


@dataclasses.dataclass(frozen=True, kw_only=True)
class OptimizeResult:
    """A tuning run's outcome.

    Attributes:
        run_dir: the run directory; None for a run of `optimize` without ``out`` (its
            temporary directory is gone).
        scenario: the scenario tuned.
        seed: the run seed.
        best_weights: the tuned weights of the cheapest evaluation {name: value}.
        best_cost: its J.
        best_call: its call index.
        history: every finished evaluation, by call index.
        timings: wall times of this session (0 for a run only loaded): ``run_s``,
            ``optimizer_s`` (ask + tell, replay included), ``evaluations_s`` (sum of the
            evaluations' own wall times). [s]
    """

    run_dir: Path | None
    scenario: Scenario
    seed: int
    best_weights: dict[str, float]
    best_cost: float
    best_call: int
    history: tuple[Record, ...]
    timings: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def costs(self) -> np.ndarray:
        """J per call, shape (n,)."""
        return np.array([r.cost for r in self.history], dtype=float)

    @property
    def best_so_far(self) -> np.ndarray:
        """Running minimum of J per call, shape (n,)."""
        return np.minimum.accumulate(self.costs) if self.history else np.zeros(0)

    @property
    def best_planner_weights(self) -> Any:
        """The best point's `planner.Weights` (α, β, γ per axis; fixed weights filled in)."""
        return self.scenario.weights.to_planner(self.best_weights)

    def start_record(self) -> Record | None:
        return next((r for r in self.history if r.call == 0), None)

    def best_record(self) -> Record:
        return next(r for r in self.history if r.call == self.best_call)

    @property
    def falls(self) -> tuple[int, int]:
        """(episodes that fell, episodes run) over the whole run."""
        outcomes = [f for r in self.history for f in episode_falls(r)]
        return sum(outcomes), len(outcomes)


def optimize(
    scenario: Scenario | None = None,
    *,
    out: str | Path | None = None,
    calls: int | None = None,
    initial_points: int | None = None,
    workers: int = 1,
    seed: int | None = None,
    resume: bool = False,
    dask: str | None = None,
    executor: cf.Executor | None = None,
    pool: EvaluationPool | None = None,
    objective: Objective | None = None,
    callback: Callable[[Progress], None] | None = None,
) -> OptimizeResult:
    """Tune the scenario's weights by Bayesian optimization; every evaluation is kept in ``out``.

    Args:
        scenario: what to tune; with ``resume`` it may be None (taken from the run) and must
            otherwise equal the run's.
        out: the run directory; must not exist (or be empty) unless ``resume``. None: a
            temporary directory, deleted when the run ends (the result keeps every
            evaluation; its ``run_dir`` is None).
        calls: total number of evaluations, the start point included (default
            ``scenario.calls``). A resumed run may raise it.
        initial_points: evaluations before the GP model is used (default
            ``scenario.initial_points``; a resumed run keeps its own).
        workers: evaluations run in parallel (the optimizer's batch size).
        seed: run seed (default ``scenario.seed``; a resumed run keeps its own).
        resume: continue the run in ``out``.
        dask: a Dask scheduler address, or ``"local"`` for a local cluster of ``workers``.
        executor: run evaluations on this `concurrent.futures.Executor` instead.
        pool: run evaluations on this `EvaluationPool` (shared by several runs; the caller
            owns and closes it); ``workers`` is still the batch size.
        objective: score points with this (default: `make_objective(scenario)`).
        callback: called with a `Progress` after each finished evaluation.

    Returns:
        The best weights and cost and the full history.

    Raises:
        TuneError: a bad run directory or option (nothing is written then).
    """
    if workers < 1:
        raise TuneError(f"workers must be >= 1, got {workers}")
    if calls is not None and calls < 1:
        raise TuneError(f"calls must be >= 1, got {calls}")
    if initial_points is not None and initial_points < 1:
        raise TuneError(f"initial_points must be >= 1, got {initial_points}")
    if out is None and resume:
        raise TuneError("resume needs the run directory (out)")
    temporary = out is None
    run_dir = Path(tempfile.mkdtemp(prefix="robustwalk-tune-")) if temporary else Path(out)
    with contextlib.ExitStack() as stack:
        if temporary:  # the result keeps the history; the directory goes with the run
            stack.callback(shutil.rmtree, run_dir, ignore_errors=True)
        pools: list[EvaluationPool] = []

        def start() -> None:
            # The pool before the run's database: a Dask scheduler that cannot be reached
            # leaves nothing written.
            pools.append(
                stack.enter_context(
                    _pool_context(pool, workers=workers, dask=dask, executor=executor)
                )
            )

        store, scenario, run_seed, n_initial = _open_run(
            run_dir, scenario, resume=resume, seed=seed, initial_points=initial_points,
            start=start,
        )
        result = _optimize(
            store, pools[0], scenario, run_dir, run_seed=run_seed, n_initial=n_initial,
            calls=calls, workers=workers, objective=objective, callback=callback,
        )
    return dataclasses.replace(result, run_dir=None) if temporary else result


def _optimize(
    store: RunStore,
    pool: EvaluationPool,
    scenario: Scenario,
    run_dir: Path,
    *,
    run_seed: int,
    n_initial: int,
    calls: int | None,
    workers: int,
    objective: Objective | None,
    callback: Callable[[Progress], None] | None,
) -> OptimizeResult:
    """`optimize` on an open run and a started pool."""
    t_run = time.perf_counter()
    try:
        if store.meta().get("kind", BO_RUN) != BO_RUN:
            raise TuneError(
                f"{run_dir} holds evaluations of fixed weights (a scenario 1 run of "
                "`robustwalk reproduce`), not a Bayesian optimization: continue it with "
                "`robustwalk reproduce --resume`"
            )
        total = calls if calls is not None else scenario.calls
        store.set_meta({"calls": max(total, store.meta().get("calls", 0))})
        if objective is None:
            objective = make_objective(scenario, seed=run_seed, run_dir=run_dir)
        _log.info("tuning %s in %s on %s", scenario.name, run_dir, pool.description)
        bo_seconds, eval_seconds = _loop(
            store,
            pool,
            objective,
            scenario,
            run_dir,
            seed=run_seed,
            initial_points=n_initial,
            total=total,
            workers=workers,
            callback=callback,
        )
        result = _result(run_dir, store, scenario, run_seed)
        timings = {
            "run_s": time.perf_counter() - t_run,
            "optimizer_s": bo_seconds,
            "evaluations_s": eval_seconds,
        }
        return dataclasses.replace(result, timings=timings)
    finally:
        store.close()


def _open_run(
    run_dir: Path,
    scenario: Scenario | None,
    *,
    resume: bool,
    seed: int | None,
    initial_points: int | None,
    start: Callable[[], None] = lambda: None,
) -> tuple[RunStore, Scenario, int, int]:
    """The run's store, scenario, seed and initial points, once everything is checked.

    ``start`` is called when the run can start (its scenario runs, its directory is
    right) and before a new run's database is written: what it raises leaves nothing.
    """
    db = run_dir / DB_NAME
    if resume:
        if not db.is_file():
            raise TuneError(f"cannot resume {run_dir}: no {DB_NAME} there (not a run directory)")
        store = RunStore(db, create=False)
        try:
            meta = store.meta()
            stored = scenario_from_dict(meta["scenario"], source=f"{run_dir}/{DB_NAME}")
            if scenario is not None and scenario.to_dict() != stored.to_dict():
                raise TuneError(
                    f"{run_dir} was started with scenario {stored.name!r} and other settings; "
                    "resume it with the same scenario, or start a new run with another --out"
                )
            check_runnable(stored)
            start()
        except BaseException:
            store.close()
            raise
        run_seed = int(meta["seed"])
        if seed is not None and seed != run_seed:
            _log.warning("resuming with the run's seed %d, not %d", run_seed, seed)
        n_initial = int(meta["initial_points"])
        return store, stored, run_seed, n_initial
    if scenario is None:
        raise TuneError("optimize needs a scenario (or resume=True with an existing run)")
    if run_dir.is_dir():
        # A run killed while creating its database leaves only that: start afresh.
        remove_partial_database(run_dir / DB_NAME)
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise TuneError(
            f"run directory {run_dir} exists and is not empty; pass --resume to continue "
            "it, or choose another --out"
        )
    check_runnable(scenario)
    run_seed = scenario.seed if seed is None else int(seed)
    if run_seed < 0:
        raise TuneError(f"seed must be >= 0, got {run_seed}")
    n_initial = scenario.initial_points if initial_points is None else int(initial_points)
    start()
    run_dir.mkdir(parents=True, exist_ok=True)
    from robots import __version__

    store = RunStore(
        db,
        create=True,
        meta={
            "format": _FORMAT,
            "version": __version__,
            "scenario": scenario.to_dict(),
            "seed": run_seed,
            "initial_points": n_initial,
            "created": time.time(),
        },
    )
    return store, scenario, run_seed, n_initial


def check_runnable(scenario: Scenario) -> None:
    """Fail early, before a run directory exists, if the scenario cannot be evaluated."""
    if scenario.objective.kind is not ObjectiveKind.WALK:
        return
    scenario.make_gait()
    scenario_robot(scenario)


def _loop(
    store: RunStore,
    pool: EvaluationPool,
    objective: Objective,
    scenario: Scenario,
    run_dir: Path,
    *,
    seed: int,
    initial_points: int,
    total: int,
    workers: int,
    callback: Callable[[Progress], None] | None,
) -> tuple[float, float]:
    """The BO loop; returns (optimizer seconds, evaluation seconds) of this session."""
    bo = make_optimizer(
        scenario.weights, initial_points=initial_points, seed=seed, safe=scenario.safe
    )
    by_batch: dict[int, list[Record]] = {}
    for r in store.records():
        by_batch.setdefault(r.batch, []).append(r)
    done = {r.call: r for rs in by_batch.values() for r in rs if r.finished}
    best = min((r.cost for r in done.values()), default=float("inf"))
    next_call, batch = 0, 0
    eval_seconds = 0.0
    while next_call < total or batch in by_batch:
        stored = by_batch.get(batch)
        n = len(stored) if stored else min(workers, total - next_call)
        if batch == 0:
            points = [scenario.weights.start_point(), *bo.ask(n - 1)]
        else:
            points = bo.ask(n)
        calls = list(range(next_call, next_call + n))
        if stored:
            stored = sorted(stored, key=lambda r: r.call)
            if [r.call for r in stored] != calls:
                raise TuneError(f"{store.path}: batch {batch} has calls {[r.call for r in stored]}")
            for r, p in zip(stored, points, strict=True):
                if any(abs(r.weights[k] - p[k]) > 1e-6 * (1 + abs(p[k])) for k in p):
                    _log.warning(
                        "call %d: replayed proposal %s differs from the stored %s; "
                        "using the stored one",
                        r.call,
                        p,
                        r.weights,
                    )
            points = [dict(r.weights) for r in stored]
        else:
            store.propose(
                batch,
                [(c, p, evaluation_seed(seed, c)) for c, p in zip(calls, points, strict=True)],
            )
        todo = [
            PendingEvaluation(call=c, weights=p, seed=evaluation_seed(seed, c))
            for c, p in zip(calls, points, strict=True)
            if c not in done
        ]
        if todo:

            def finished(record: Record, ev: Evaluation) -> None:
                nonlocal best, eval_seconds
                eval_seconds += ev.wall_time
                done[record.call] = record
                best = min(best, ev.cost)
                if callback is not None:
                    callback(
                        Progress(
                            done=len(done), total=max(total, len(done)), best_cost=best, last=record
                        )
                    )

            _evaluate(
                store,
                pool,
                objective,
                run_dir,
                todo,
                on_record=finished,
                scenario=scenario,
                run_seed=seed,
            )
        bo.tell(points, [done[c].cost for c in calls], [episode_falls(done[c]) for c in calls])
        next_call += n
        batch += 1
    return bo.seconds, eval_seconds


def _evaluate(
    store: RunStore,
    pool: EvaluationPool,
    objective: Objective,
    run_dir: Path,
    todo: list[PendingEvaluation],
    *,
    on_record: Callable[[Record, Evaluation], None],
    scenario: Scenario,
    run_seed: int,
) -> None:
    """Evaluate ``todo`` on ``pool``: each finished evaluation's trace is saved and its row
    committed before ``on_record(record, evaluation)`` is called; worker deaths are logged
    as events of the run. A scenario with K episodes (`tune._episodes`) runs each point's
    K episodes on the pool and commits their aggregate."""

    def finished(it: PendingEvaluation, ev: Evaluation, attempts: int) -> None:
        episode = _save_trace(run_dir, it.call, ev)
        store.finish(it.call, ev, attempts=attempts, episode=episode)
        record = next(r for r in store.records() if r.call == it.call)
        on_record(record, ev)

    def died(it: PendingEvaluation, attempt: int, message: str, suspects: tuple[int, ...]) -> None:
        if len(suspects) == 1:
            kind = "worker-died"
        else:  # one crash took them all; the solo retries tell which
            kind = "pool-broken"
            message = f"{pool_break(suspects)}: {message}"
        _log.warning("call %d: %s (attempt %d): %s", it.call, kind, attempt, message)
        store.log_event(it.call, attempt, kind, message)

    run_evaluations(
        pool,
        objective,
        todo,
        scenario,
        run_seed=run_seed,
        on_finished=finished,
        on_worker_death=died,
    )


def episode_falls(record: Record) -> list[bool]:
    """The fall of each episode of a finished evaluation (one for a single-episode call)."""
    episodes = (record.info or {}).get("episodes")
    if episodes:
        return [bool(e["fell"]) for e in episodes]
    return [bool(record.fell)]


def _pool_context(
    pool: EvaluationPool | None,
    *,
    workers: int,
    dask: str | None,
    executor: cf.Executor | None,
) -> contextlib.AbstractContextManager[EvaluationPool]:
    """The caller's pool (left open), or a new one closed on exit."""
    if pool is not None:
        return contextlib.nullcontext(pool)
    return EvaluationPool(workers=workers, dask=dask, executor=executor)


def evaluate_points(
    scenario: Scenario | None,
    points: Sequence[Mapping[str, float]] | None,
    *,
    out: str | Path,
    workers: int = 1,
    resume: bool = False,
    dask: str | None = None,
    pool: EvaluationPool | None = None,
    callback: Callable[[Progress], None] | None = None,
) -> OptimizeResult:
    """Evaluate fixed weight points of a scenario as a run directory (no optimizer).

    The run directory is the one `optimize` writes (``run.sqlite`` with every finished
    evaluation committed as it arrives, episode traces, `load_run` and `write_report`
    read it), marked ``kind = "points"``: call ``i`` is ``points[i]`` with seed
    `evaluation_seed`(run seed, i). A resumed run evaluates only what had not finished.

    Args:
        scenario: the closed loop; with ``resume`` it may be None and must otherwise equal
            the run's.
        points: the tuned weights of each call {name: value}; with ``resume`` None means
            the stored ones, otherwise they must equal them.
        out: the run directory (must not exist or be empty unless ``resume``).
        workers: evaluations run in parallel.
        resume: continue the run in ``out``.
        dask: a Dask scheduler address, or ``"local"``.
        pool: a shared `EvaluationPool` (the caller closes it).
        callback: called with a `Progress` after each finished evaluation.

    Raises:
        TuneError: bad points (a name that is not tuned, a value out of bounds), a bad run
            directory, or points that differ from the stored ones on resume.
    """
    if workers < 1:
        raise TuneError(f"workers must be >= 1, got {workers}")
    run_dir = Path(out)
    if scenario is not None and points is not None:
        points = [_check_point(scenario, p, i) for i, p in enumerate(points)]
        if not points:
            raise TuneError("evaluate_points needs at least one point")
    elif not resume:
        raise TuneError("evaluate_points needs a scenario and points (or resume=True)")
    with contextlib.ExitStack() as stack:
        pools: list[EvaluationPool] = []

        def start() -> None:  # the pool first: an unreachable scheduler writes nothing
            pools.append(
                stack.enter_context(_pool_context(pool, workers=workers, dask=dask, executor=None))
            )

        store, scenario, run_seed, _ = _open_run(
            run_dir, scenario, resume=resume, seed=None, initial_points=1, start=start
        )
        return _evaluate_points(
            store, pools[0], scenario, run_dir, points, run_seed=run_seed, resume=resume,
            callback=callback,
        )


def _evaluate_points(
    store: RunStore,
    pool: EvaluationPool,
    scenario: Scenario,
    run_dir: Path,
    points: Sequence[Mapping[str, float]] | None,
    *,
    run_seed: int,
    resume: bool,
    callback: Callable[[Progress], None] | None,
) -> OptimizeResult:
    """`evaluate_points` on an open run and a started pool."""
    t_run = time.perf_counter()
    try:
        meta = store.meta()
        if resume:
            if meta.get("kind") != POINTS_RUN:
                raise TuneError(
                    f"{run_dir} is a Bayesian-optimization run, not one of fixed points: "
                    "continue it with `robustwalk tune --resume`"
                )
            stored = [dict(p) for p in meta["points"]]
            if points is not None and [dict(p) for p in points] != stored:
                raise TuneError(
                    f"{run_dir} was started with the points {stored}, not {list(points)}"
                )
            points = stored
        else:
            store.set_meta({"kind": POINTS_RUN, "points": list(points), "calls": len(points)})
            store.propose(
                0,
                [(c, p, evaluation_seed(run_seed, c)) for c, p in enumerate(points)],
            )
        done = {r.call for r in store.records() if r.finished}
        todo = [
            PendingEvaluation(call=c, weights=dict(p), seed=evaluation_seed(run_seed, c))
            for c, p in enumerate(points)
            if c not in done
        ]
        best = min((r.cost for r in store.records() if r.finished), default=float("inf"))
        eval_seconds = 0.0
        if todo:
            objective = make_objective(scenario, seed=run_seed, run_dir=run_dir)

            def finished(record: Record, ev: Evaluation) -> None:
                nonlocal best, eval_seconds
                eval_seconds += ev.wall_time
                done.add(record.call)
                best = min(best, ev.cost)
                if callback is not None:
                    callback(
                        Progress(done=len(done), total=len(points), best_cost=best, last=record)
                    )

            _log.info("evaluating %d points of %s in %s", len(todo), scenario.name, run_dir)
            _evaluate(
                store,
                pool,
                objective,
                run_dir,
                todo,
                on_record=finished,
                scenario=scenario,
                run_seed=run_seed,
            )
        result = _result(run_dir, store, scenario, run_seed)
        timings = {
            "run_s": time.perf_counter() - t_run,
            "optimizer_s": 0.0,
            "evaluations_s": eval_seconds,
        }
        return dataclasses.replace(result, timings=timings)
    finally:
        store.close()


def _check_point(scenario: Scenario, point: Mapping[str, float], index: int) -> dict[str, float]:
    space = scenario.weights
    if set(point) != set(space.tuned):
        raise TuneError(
            f"points[{index}]: names {sorted(point)} are not the tuned weights "
            f"{list(space.tuned)} of scenario {scenario.name!r}"
        )
    out = {}
    for name in space.tuned:
        value = point[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TuneError(f"points[{index}].{name}: expected a number, got {value!r}")
        lo, hi = space.bounds[name]
        if not lo <= value <= hi:
            raise TuneError(f"points[{index}].{name}: {value:g} is outside [{lo:g}, {hi:g}]")
        if name in space.integer and not float(value).is_integer():
            raise TuneError(f"points[{index}].{name}: expected an integer, got {value:g}")
        out[name] = float(value)
    return out


def pool_break(calls) -> str:
    """The prefix naming one pool break in its ``pool-broken`` events (one per call it
    took): the same for all of them, whatever each future's exception said."""
    return f"the pool broke under calls {', '.join(map(str, calls))}"


def pool_break_of(message: str) -> str:
    """The `pool_break` prefix of a ``pool-broken`` event's message (which break it was)."""
    return message.split(": ", 1)[0]


def _save_trace(run_dir: Path, call: int, evaluation: Evaluation) -> str | None:
    """Write the evaluation's trace atomically (before its row is committed)."""
    if not evaluation.trace:
        return None
    rel = f"{EPISODES_DIR}/{call:04d}.npz"
    path = run_dir / rel
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in evaluation.trace.items()})
    os.replace(tmp, path)
    return rel


def _result(run_dir: Path, store: RunStore, scenario: Scenario, seed: int) -> OptimizeResult:
    history = tuple(r for r in store.records() if r.finished)
    if not history:
        raise TuneError(f"{run_dir}: no finished evaluation")
    best = min(history, key=lambda r: (r.cost, r.call))
    return OptimizeResult(
        run_dir=run_dir,
        scenario=scenario,
        seed=seed,
        best_weights=dict(best.weights),
        best_cost=float(best.cost),
        best_call=best.call,
        history=history,
    )


def load_run(run_dir: str | Path) -> OptimizeResult:
    """The `OptimizeResult` of a run directory (finished or not), read from its database."""
    run_dir = Path(run_dir)
    db = run_dir / DB_NAME
    if not db.is_file():
        raise TuneError(f"{run_dir} is not a run directory (no {DB_NAME})")
    with RunStore(db, create=False) as store:
        meta = store.meta()
        if "scenario" not in meta:
            raise TuneError(f"{db} has no scenario: the run never started")
        scenario = scenario_from_dict(meta["scenario"], source=str(db))
        return _result(run_dir, store, scenario, int(meta["seed"]))


def run_info(run_dir: str | Path) -> dict[str, Any]:
    """The stored meta data and worker-death events of a run."""
    with RunStore(Path(run_dir) / DB_NAME, create=False) as store:
        return {"meta": store.meta(), "events": store.events()}
