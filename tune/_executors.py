"""Where evaluations run: a spawn-context process pool, a Dask cluster, or any Executor.

`EvaluationPool` wraps a `concurrent.futures.Executor` and knows how to rebuild it when
a worker dies (a native crash breaks a whole `ProcessPoolExecutor`). `run_batch` runs a
batch of evaluations on it, retries the ones a dead worker took with it (each alone, so
a crash can only hit the point that caused it), and scores a point whose worker dies
twice as a fall with status ``worker-died``.

A broken process pool fails every evaluation in flight or queued at once, and nothing
says which of them crashed it: those deaths are reported with all the calls that went
down together (``suspects``), and the solo retries tell the culprit from the bystanders.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import enum
import logging
import multiprocessing
import time
from collections.abc import Callable, Sequence
from typing import Any

from ._errors import TuneError
from ._objective import EvalStatus, Evaluation, Objective, evaluate_safely

__all__ = ["EvaluationPool", "ExecutorKind", "PendingEvaluation", "run_batch"]

_log = logging.getLogger(__name__)

#: How many times a point is submitted before a dying worker scores it as a fall.
MAX_ATTEMPTS = 2


class ExecutorKind(enum.Enum):
    PROCESS = "process"
    DASK = "dask"
    USER = "user"


class EvaluationPool:
    """An executor for evaluations that can be rebuilt after a worker death.

    Args:
        workers: number of worker processes (process pool, local Dask cluster).
        dask: None for a process pool; ``"local"`` for a `distributed.LocalCluster`
            of ``workers`` single-threaded processes; else a scheduler address.
        executor: use this executor instead (not rebuilt; the caller owns it).
    """

    def __init__(
        self, *, workers: int = 1, dask: str | None = None, executor: cf.Executor | None = None
    ) -> None:
        if workers < 1:
            raise TuneError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self._client: Any = None
        self._cluster: Any = None
        if executor is not None:
            self.kind = ExecutorKind.USER
            self._executor = executor
        elif dask is not None:
            self.kind = ExecutorKind.DASK
            self._executor = self._start_dask(dask)
        else:
            self.kind = ExecutorKind.PROCESS
            self._executor = self._start_pool()

    def _start_pool(self) -> cf.Executor:
        return cf.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn")
        )

    def _start_dask(self, address: str) -> cf.Executor:
        try:
            from distributed import Client, LocalCluster
        except ImportError as e:  # pragma: no cover - dask[distributed] is a dependency
            raise TuneError(f"--dask needs dask.distributed: {e}") from e
        try:
            if address == "local":
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    host="127.0.0.1",
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(address, timeout=30)
        except Exception as e:
            # Not only OSError and TimeoutError: a peer that is not a Dask scheduler can
            # answer with bytes distributed reads as a frame length of exabytes
            # (MemoryError). Whatever the cause, the address is the user's to fix.
            self.close()
            raise TuneError(
                f"cannot connect to the Dask scheduler {address!r}: {type(e).__name__}: {e}"
            ) from e
        # pure=False: every call runs, even with the same arguments (a retried point).
        return self._client.get_executor(pure=False)

    @property
    def description(self) -> str:
        if self.kind is ExecutorKind.DASK:
            return f"dask {self._client.scheduler.address if self._client else '?'}"
        if self.kind is ExecutorKind.PROCESS:
            return f"process pool ({self.workers} workers, spawn)"
        return f"user executor {type(self._executor).__name__}"

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self._executor.submit(fn, *args)

    def rebuild(self) -> None:
        """A fresh process pool after a worker death (Dask restarts its own workers)."""
        if self.kind is not ExecutorKind.PROCESS:
            return
        try:
            self._executor.shutdown(wait=False, cancel_futures=True)
        except Exception as e:  # a broken pool may fail to shut down cleanly
            _log.debug("shutting down a broken pool: %s", e)
        self._executor = self._start_pool()

    def close(self) -> None:
        if self.kind is ExecutorKind.PROCESS:
            self._executor.shutdown(wait=True, cancel_futures=True)
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> EvaluationPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclasses.dataclass(frozen=True, kw_only=True)
class PendingEvaluation:
    """A point to evaluate: its call index, weights and seed."""

    call: int
    weights: dict[str, float]
    seed: int


def run_batch(
    pool: EvaluationPool,
    objective: Objective,
    items: Sequence[PendingEvaluation],
    *,
    on_finished: Callable[[PendingEvaluation, Evaluation, int], None],
    on_worker_death: Callable[[PendingEvaluation, int, str, tuple[int, ...]], None],
) -> None:
    """Evaluate ``items`` on ``pool``, calling ``on_finished(item, evaluation, attempts)``
    as each one finishes (in completion order).

    A future that fails (its worker process died: `BrokenProcessPool`, Dask's
    `KilledWorker`, ...) is reported through
    ``on_worker_death(item, attempt, message, suspects)`` and retried alone on a rebuilt
    pool; after `MAX_ATTEMPTS` the point is scored as a fall with status ``worker-died``.
    ``suspects`` are the calls that failed together with it (itself included, sorted):
    ``(item.call,)`` when the death is its own, several calls when a broken pool took
    them all and the one that crashed it is not known. The objective itself never raises
    (`evaluate_safely`).
    """
    attempts = {it.call: 1 for it in items}
    futures: dict[cf.Future, PendingEvaluation] = {}
    died: list[tuple[PendingEvaluation, str]] = []
    for it in items:
        try:
            futures[pool.submit(evaluate_safely, objective, it.weights, it.seed)] = it
        except Exception as e:  # an item submitted before broke the pool: lost with it
            died.append((it, _describe(e)))
    for fut in cf.as_completed(futures):
        it = futures[fut]
        try:
            evaluation = fut.result()
        except Exception as e:
            died.append((it, _describe(e)))
            continue
        on_finished(it, evaluation, attempts[it.call])
    if not died:
        return
    died.sort(key=lambda d: d[0].call)
    # A process pool breaks once and fails everything it held; Dask fails tasks one by one.
    broken_together = pool.kind is not ExecutorKind.DASK
    for it, message in died:
        suspects = tuple(d.call for d, _ in died) if broken_together else (it.call,)
        on_worker_death(it, attempts[it.call], message, suspects)
    pool.rebuild()
    for it, _ in died:
        while True:
            attempts[it.call] += 1
            t0 = time.perf_counter()
            fut = pool.submit(evaluate_safely, objective, it.weights, it.seed)
            try:
                evaluation = fut.result()
            except Exception as e:
                message = _describe(e)
                on_worker_death(it, attempts[it.call], message, (it.call,))
                pool.rebuild()
                if attempts[it.call] >= MAX_ATTEMPTS:
                    evaluation = Evaluation.failure(
                        EvalStatus.WORKER_DIED,
                        fall_cost=float(objective.fall_cost),
                        seed=it.seed,
                        wall_time=time.perf_counter() - t0,
                        message=f"worker died {attempts[it.call]} times: {message}",
                    )
                    on_finished(it, evaluation, attempts[it.call])
                    break
                continue
            on_finished(it, evaluation, attempts[it.call])
            break


def _describe(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
