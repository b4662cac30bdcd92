"""`reproduce`: the paper's three scenarios (section IV) as run directories.

A reproduction directory holds one ordinary run directory per sub-run (SQLite, episode
traces, resumable) and a manifest ``reproduce.json`` (the settings, the sessions' wall
times)::

    DIR/reproduce.json
    DIR/s1/nominal          fixed weights (α = 1): β = γ = 0, and β = 70 with γ = 0, 30
    DIR/s1/push-t4.90 ...   a lateral 60 N push at each push time: β = 0 and β = 70
    DIR/s1/slip             μ = 0.15 (planner 0.4): β = 70 with γ = 0 and γ = 30
    DIR/s2/<case>           BO of (β, γ) from β = γ = 1000, cases nominal, push, slip, push-slip
    DIR/s3/<case>           BO of the six per-axis weights, the same four cases

Scenario 1's runs evaluate fixed points (`evaluate_points`), scenarios 2 and 3 are
`optimize` runs of the paper's presets. Every sub-run runs at the paper's v_des = 1.0 m/s
unless a slower ``velocity`` is asked for (on the robot's paper-speed setup, see
`tune._presets`). One `EvaluationPool` serves all sub-runs. The comparison with the
paper's published results is `tune._reproduce_report`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import sim

from ._errors import TuneError
from ._executors import EvaluationPool
from ._optimize import (
    OptimizeResult,
    Progress,
    check_runnable,
    evaluate_points,
    load_run,
    optimize,
)
from ._presets import PRESETS, with_robot
from ._scenario import Scenario, Simulator
from ._store import DB_NAME, Record, RunStore

__all__ = [
    "PAPER",
    "PAPER_VELOCITY",
    "ReproduceProgress",
    "ReproduceResult",
    "ReproduceSettings",
    "SubRun",
    "plan_runs",
    "reproduce",
]

_log = logging.getLogger(__name__)

MANIFEST = "reproduce.json"
_FORMAT = 1
#: The paper's walking speed (section IV). [m/s]
PAPER_VELOCITY = 1.0
#: BO cases of scenarios 2 and 3, in the paper's order.
CASES: tuple[str, ...] = ("nominal", "push", "slip", "push-slip")
SCENARIO_NUMBERS: tuple[int, ...] = (1, 2, 3)
#: Scenario 1(b): the lateral push. [N], [s]
S1_PUSH_FORCE = (0.0, 60.0, 0.0)
S1_PUSH_DURATION = 0.2
#: The paper's push time, and the ten push times of the count over the gait phase
#: (the same as the push counts of docs/DESIGN.md). [s]
S1_PAPER_PUSH_TIME = 4.9
S1_PUSH_TIMES: tuple[float, ...] = tuple(round(4.5 + 0.1 * k, 2) for k in range(10))
S1_PUSH_TIMES_QUICK: tuple[float, ...] = (4.7, 4.9, 5.1)
#: BO calls per case with ``quick``.
QUICK_CALLS = 6

#: The paper's published numbers (section IV; its robot: 27 DoF, 1.37 m, 41 kg).
PAPER: dict[str, Any] = {
    "robot": {"mass": 41.0, "height": 1.37, "dof": 27},
    "velocity": PAPER_VELOCITY,
    "scenario1": {
        # case: the weights (α = 1) and whether the robot walked the 10 s.
        "a": {"condition": "no disturbance", "outcomes": {(0.0, 0.0): "walked"}},
        "b": {
            "condition": "lateral 60 N push at 4.9-5.1 s",
            "outcomes": {(0.0, 0.0): "fell", (70.0, 0.0): "walked"},
        },
        "c": {
            "condition": "friction 0.15 (planner 0.4)",
            "outcomes": {(70.0, 0.0): "fell", (70.0, 30.0): "walked"},
            "max_rcof_gamma0": 0.3,  # "the maximum RCoF is around 0.3" (Fig. 4)
        },
    },
    "scenario2": {
        "nominal": {"beta": 0.0, "gamma": 0.0, "calls": 39},
        "push": {"beta": 149.63, "gamma": 96.94, "calls": 21},
        "slip": {"beta": 0.0, "gamma": 120.05, "calls": 75},
        "push-slip": {"beta": 77.23, "gamma": 426.83, "calls": 25},
    },
    # "after a few iterations (less than 20 calls), the cost has already settled"
    "settled_within": 20,
    # Six weights reach a lower J than two, "apart from the nominal case where both
    # converged to the same cost" (Fig. 8).
    "scenario3": {
        "nominal": "equal",
        "push": "lower",
        "slip": "lower",
        "push-slip": "lower",
    },
}

#: The S1 weight sets (β, γ), α = 1, and the undisturbed control of each.
S1_WEIGHTS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (70.0, 0.0), (70.0, 30.0))


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReproduceSettings:
    """What a reproduction runs (everything that defines its results).

    Attributes:
        robot: a `robots.load` name or robot TOML file (absolute: a resume compares it).
        simulator: the simulator of every episode.
        scenarios: which of the paper's scenarios 1, 2, 3 to run.
        quick: few calls (at most `QUICK_CALLS` per BO case, three push times): a first
            look in minutes.
        velocity: v_des of every walk; the paper's 1.0 m/s unless a slower variant is
            asked for (labelled as such in the report). [m/s]
        duration: shorten every episode to this (pushes starting later are dropped);
            None = the paper's 10 s. [s]
        calls: BO calls per case instead of the paper's budgets (or `QUICK_CALLS`).
        seed: the seed of every sub-run.
    """

    robot: str = "g1"
    simulator: Simulator = Simulator.PYBULLET
    scenarios: tuple[int, ...] = SCENARIO_NUMBERS
    quick: bool = False
    velocity: float = PAPER_VELOCITY  # [m/s]
    duration: float | None = None  # [s]
    calls: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        import robots

        if not isinstance(self.robot, str):
            raise TuneError(f"robot must be a name or a robot TOML file, got {self.robot!r}")
        try:
            robots.resolve_name(self.robot)
        except robots.RobotError as e:
            raise TuneError(str(e)) from None
        if not isinstance(self.simulator, Simulator):
            try:
                object.__setattr__(self, "simulator", Simulator(self.simulator))
            except ValueError:
                valid = ", ".join(s.value for s in Simulator)
                raise TuneError(f"unknown simulator {self.simulator!r}; valid: {valid}") from None
        numbers = tuple(sorted(set(self.scenarios)))
        bad = [n for n in numbers if n not in SCENARIO_NUMBERS]
        if bad or not numbers:
            raise TuneError(
                f"unknown scenarios {list(self.scenarios)!r}; valid: 1, 2, 3 (one or more)"
            )
        object.__setattr__(self, "scenarios", numbers)
        if isinstance(self.velocity, bool) or not isinstance(self.velocity, int | float):
            raise TuneError(f"velocity: expected a number, got {self.velocity!r}")
        if not (math.isfinite(self.velocity) and self.velocity > 0):
            raise TuneError(f"velocity must be > 0 m/s, got {self.velocity:g}")
        object.__setattr__(self, "velocity", float(self.velocity))
        if self.duration is not None:
            if not (math.isfinite(self.duration) and self.duration > 0):
                raise TuneError(f"duration must be > 0 s, got {self.duration:g}")
            object.__setattr__(self, "duration", float(self.duration))
        if self.calls is not None and (isinstance(self.calls, bool) or self.calls < 1):
            raise TuneError(f"calls must be >= 1, got {self.calls}")
        if self.seed < 0:
            raise TuneError(f"seed must be >= 0, got {self.seed}")

    @property
    def paper_speed(self) -> bool:
        """True when the walks run at the paper's v_des."""
        return abs(self.velocity - PAPER_VELOCITY) < 1e-12

    @property
    def push_times(self) -> tuple[float, ...]:
        """Push times of the scenario 1(b) count. [s]"""
        return S1_PUSH_TIMES_QUICK if self.quick else S1_PUSH_TIMES

    def bo_calls(self, case: str) -> int:
        """BO calls of scenario 2 / 3 ``case``: the paper's budget unless overridden."""
        if self.calls is not None:
            return self.calls
        paper = int(PAPER["scenario2"][case]["calls"])
        return min(QUICK_CALLS, paper) if self.quick else paper

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["simulator"] = self.simulator.value
        d["scenarios"] = list(self.scenarios)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReproduceSettings:
        d = dict(d)
        d["scenarios"] = tuple(d["scenarios"])
        return cls(**d)


@dataclasses.dataclass(frozen=True, kw_only=True)
class SubRun:
    """One run directory of a reproduction.

    Attributes:
        number: the paper's scenario (1, 2, 3).
        case: ``nominal``, ``push``, ``slip``, ``push-slip`` (S2, S3), or the S1 case
            ``nominal``, ``push-t4.90``, ``slip``.
        path: the run directory, relative to the reproduction's.
        scenario: the closed loop (and, for S2 / S3, the weight space tuned).
        points: the fixed weights of an S1 run; None for a BO run.
        calls: evaluations of the run.
    """

    number: int
    case: str
    path: str
    scenario: Scenario
    points: tuple[dict[str, float], ...] | None
    calls: int


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReproduceProgress:
    """What a progress callback gets after each finished evaluation.

    Attributes:
        run: the sub-run's path; run_done / run_total: its evaluations.
        done / total: evaluations of the whole reproduction.
        elapsed_s: wall time of this session. [s]
        eta_s: estimated wall time left (None before the first evaluation). [s]
        last: the evaluation's `Progress`.
    """

    run: str
    run_done: int
    run_total: int
    done: int
    total: int
    elapsed_s: float  # [s]
    eta_s: float | None  # [s]
    last: Progress


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReproduceResult:
    """A finished reproduction: its sub-runs' results and the wall time of all sessions."""

    out: Path
    settings: ReproduceSettings
    runs: dict[str, OptimizeResult]
    wall_s: float  # [s]


def _adapt(preset: Scenario, settings: ReproduceSettings, name: str, **changes: Any) -> Scenario:
    """A preset at the reproduction's robot, simulator, speed, duration and seed."""
    preset = with_robot(preset, settings.robot)
    gait = dataclasses.replace(preset.gait, velocity=settings.velocity)
    scenario = preset.replace(
        name=name,
        backend=settings.simulator,
        gait=gait,
        seed=settings.seed,
        **changes,
    )
    if settings.duration is not None and settings.duration < scenario.duration:
        pushes = tuple(p for p in scenario.pushes if p.start < settings.duration)
        scenario = scenario.replace(duration=settings.duration, pushes=pushes)
    return scenario


def _point(beta: float, gamma: float) -> dict[str, float]:
    return {"beta": float(beta), "gamma": float(gamma)}


def plan_runs(settings: ReproduceSettings) -> tuple[SubRun, ...]:
    """Every sub-run of the reproduction, in the order they run."""
    runs: list[SubRun] = []
    if 1 in settings.scenarios:
        nominal = _adapt(PRESETS["s1-nominal"], settings, "s1-nominal")
        runs.append(
            SubRun(
                number=1,
                case="nominal",
                path="s1/nominal",
                scenario=nominal,
                points=tuple(_point(b, g) for b, g in S1_WEIGHTS),
                calls=len(S1_WEIGHTS),
            )
        )
        for t in settings.push_times:
            push = sim.Push(force=S1_PUSH_FORCE, start=t, duration=S1_PUSH_DURATION)
            case = f"push-t{t:.2f}"
            scenario = _adapt(PRESETS["s1-push"], settings, f"s1-{case}", pushes=(push,))
            points = (_point(0, 0), _point(70, 0))
            runs.append(
                SubRun(
                    number=1,
                    case=case,
                    path=f"s1/{case}",
                    scenario=scenario,
                    points=points,
                    calls=len(points),
                )
            )
        slip = _adapt(PRESETS["s1-slip"], settings, "s1-slip")
        points = (_point(70, 0), _point(70, 30))
        runs.append(
            SubRun(number=1, case="slip", path="s1/slip", scenario=slip, points=points, calls=2)
        )
    for number in (2, 3):
        if number not in settings.scenarios:
            continue
        for case in CASES:
            calls = settings.bo_calls(case)
            scenario = _adapt(PRESETS[f"s{number}-{case}"], settings, f"s{number}-{case}")
            scenario = scenario.replace(calls=calls)
            runs.append(
                SubRun(
                    number=number,
                    case=case,
                    path=f"s{number}/{case}",
                    scenario=scenario,
                    points=None,
                    calls=calls,
                )
            )
    return tuple(runs)


def read_manifest(out: str | Path) -> dict[str, Any]:
    """The manifest of a reproduction directory.

    Raises:
        TuneError: no manifest there, or it is not one.
    """
    path = Path(out) / MANIFEST
    if not path.is_file():
        raise TuneError(f"{out} is not a reproduction directory (no {MANIFEST})")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise TuneError(f"{path}: cannot read: {e}") from None
    if not isinstance(data, dict) or "settings" not in data:
        raise TuneError(f"{path} is not a reproduction manifest")
    return data


def _write_manifest(out: Path, data: dict[str, Any]) -> None:
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, out / MANIFEST)


def _finished(run_dir: Path) -> int:
    """Finished evaluations in a run directory (0 if it has no database)."""
    db = run_dir / DB_NAME
    if not db.is_file():
        return 0
    with RunStore(db, create=False) as store:
        return sum(r.finished for r in store.records())


def _stored_walls(run_dir: Path) -> list[float]:
    db = run_dir / DB_NAME
    if not db.is_file():
        return []
    with RunStore(db, create=False) as store:
        return [r.wall_time for r in store.records() if r.wall_time is not None]


def prepare(
    settings: ReproduceSettings, out: str | Path, *, resume: bool
) -> tuple[Path, dict[str, Any], tuple[SubRun, ...]]:
    """Check everything a reproduction needs before anything is written.

    Returns:
        (the directory, its manifest, its sub-runs).

    Raises:
        TuneError: a bad directory (exists without ``resume``, is not a reproduction
            with it, or was started with other settings) or a scenario that cannot run.
    """
    out = Path(out)
    runs = plan_runs(settings)
    for run in runs:
        check_runnable(run.scenario)
    if resume:
        manifest = read_manifest(out)
        stored = manifest["settings"]
        mine = settings.to_dict()
        diff = [k for k in mine if stored.get(k) != mine[k]]
        if diff:
            what = ", ".join(f"{k} {stored.get(k)!r} (now {mine[k]!r})" for k in diff)
            raise TuneError(
                f"{out} was started with other settings: {what}; resume it with the same "
                "options, or choose another --out"
            )
        return out, manifest, runs
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TuneError(
            f"output directory {out} exists and is not empty; pass --resume to continue it, "
            "or choose another --out"
        )
    from robots import __version__

    manifest = {
        "format": _FORMAT,
        "version": __version__,
        "settings": settings.to_dict(),
        "created": time.time(),
        "sessions": [],
    }
    return out, manifest, runs


def reproduce(
    settings: ReproduceSettings,
    *,
    out: str | Path,
    resume: bool = False,
    workers: int = 1,
    dask: str | None = None,
    callback: Callable[[ReproduceProgress], None] | None = None,
) -> ReproduceResult:
    """Run (or continue) every sub-run of the reproduction in ``out``.

    Sub-runs run one after the other, each with ``workers`` evaluations in parallel on one
    shared pool; a finished sub-run is not touched again, an unfinished one resumes. The
    report is written separately (`tune._reproduce_report.write_reproduction_report`).

    Args:
        settings: what to run.
        out: the reproduction directory (must not exist or be empty unless ``resume``).
        resume: continue the reproduction in ``out`` (same settings).
        workers: parallel evaluations.
        dask: a Dask scheduler address, or ``"local"``.
        callback: called with a `ReproduceProgress` after each finished evaluation.

    Raises:
        TuneError: see `prepare`; nothing is written then.
    """
    if workers < 1:
        raise TuneError(f"workers must be >= 1, got {workers}")
    out, manifest, runs = prepare(settings, out, resume=resume)
    t0 = time.perf_counter()
    total = sum(r.calls for r in runs)
    done = sum(min(_finished(out / r.path), r.calls) for r in runs)
    walls = [w for r in runs for w in _stored_walls(out / r.path)]
    session_done = 0
    results: dict[str, OptimizeResult] = {}
    session = {
        "started": time.time(),
        "wall_s": 0.0,
        "workers": workers,
        "dask": dask,
        "code": code_version(),
    }

    def save_session() -> None:
        session["wall_s"] = time.perf_counter() - t0
        _write_manifest(out, manifest)

    # The pool first: a Dask scheduler that cannot be reached leaves nothing written.
    with EvaluationPool(workers=workers, dask=dask) as pool:
        out.mkdir(parents=True, exist_ok=True)
        manifest["sessions"].append(session)
        _write_manifest(out, manifest)
        try:
            for run in runs:
                run_dir = out / run.path
                n_done = _finished(run_dir)
                base_done = done

                def progress(
                    p: Progress, run: SubRun = run, base: int = base_done, before: int = n_done
                ) -> None:
                    nonlocal done, session_done
                    done = base + min(p.done, run.calls) - min(before, run.calls)
                    session_done += 1
                    if p.last.wall_time is not None:
                        walls.append(float(p.last.wall_time))
                    elapsed = time.perf_counter() - t0
                    eta = _eta(total - done, elapsed, session_done, walls, workers)
                    save_session()
                    if callback is not None:
                        callback(
                            ReproduceProgress(
                                run=run.path,
                                run_done=min(p.done, run.calls),
                                run_total=run.calls,
                                done=done,
                                total=total,
                                elapsed_s=elapsed,
                                eta_s=eta,
                                last=p,
                            )
                        )

                has_db = (run_dir / DB_NAME).is_file()
                if run.points is not None:
                    results[run.path] = evaluate_points(
                        run.scenario,
                        run.points,
                        out=run_dir,
                        workers=workers,
                        resume=has_db,
                        pool=pool,
                        callback=progress,
                    )
                else:
                    results[run.path] = _bo_run(
                        run, run_dir, has_db, n_done, workers, pool, progress
                    )
        finally:
            save_session()
    wall = sum(float(s.get("wall_s", 0.0)) for s in manifest["sessions"])
    return ReproduceResult(out=out, settings=settings, runs=results, wall_s=wall)


def _bo_run(
    run: SubRun,
    run_dir: Path,
    has_db: bool,
    n_done: int,
    workers: int,
    pool: EvaluationPool,
    progress: Callable[[Progress], None],
) -> OptimizeResult:
    if has_db and n_done >= run.calls:
        from ._optimize import load_run

        return load_run(run_dir)  # finished: no need to replay its optimizer
    return optimize(
        run.scenario,
        out=run_dir,
        calls=run.calls,
        workers=workers,
        resume=has_db,
        pool=pool,
        callback=progress,
    )


def code_version() -> str:
    """The package version and, in a git checkout, its commit (``, modified`` if dirty)."""
    from robots import __version__

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        return f"{__version__} (git {commit}{', modified' if dirty else ''})"
    except (OSError, subprocess.SubprocessError):
        return __version__


def _eta(
    remaining: int, elapsed: float, session_done: int, walls: list[float], workers: int
) -> float | None:
    """Wall time left: this session's pace, or before it has one the stored evaluations'
    median wall time shared by the workers. [s]"""
    if remaining <= 0:
        return 0.0
    if session_done >= 2:
        return remaining * elapsed / session_done
    if walls:
        return remaining * float(np.median(walls)) / workers
    return None


def load_subrun(out: Path, run: SubRun) -> OptimizeResult | None:
    """The result of a sub-run of the reproduction in ``out``; None before it has one."""
    if not (out / run.path / DB_NAME).is_file():
        return None
    try:
        return load_run(out / run.path)
    except TuneError:  # no finished evaluation yet
        return None


def load_trace(run_dir: Path, record: Record) -> dict[str, np.ndarray] | None:
    """The saved episode trace of an evaluation of a run, if it has one."""
    if not record.episode or not (run_dir / record.episode).is_file():
        return None
    with np.load(run_dir / record.episode, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def record_at(result: OptimizeResult | None, beta: float, gamma: float) -> Record | None:
    """The evaluation of a run at (β, γ), if it has one."""
    if result is None:
        return None
    for r in result.history:
        if (
            abs(r.weights.get("beta", -1) - beta) < 1e-9
            and abs(r.weights.get("gamma", -1) - gamma) < 1e-9
        ):
            return r
    return None
