"""optimize() through its real code path (process pool, Dask, SQLite, resume) on a cheap
known objective, and the `tune` / `report` commands around it."""

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

import tune
from tune import EvalStatus, TuneError

MINIMUM = {"beta": 150.0, "gamma": 97.0}


def _quadratic(**objective) -> tune.Scenario:
    spec = tune.ObjectiveSpec(kind="quadratic", minimum=MINIMUM, **objective)
    return tune.PRESETS["s2-push"].replace(name="quad", objective=spec, seed=3)


def _history(result):
    return [(r.call, r.weights, r.cost, r.status) for r in result.history]


def test_optimizer_finds_the_known_minimum(tmp_path):
    result = tune.optimize(
        _quadratic(), out=tmp_path / "run", calls=24, initial_points=6, workers=2
    )
    assert len(result.history) == 24
    assert result.history[0].weights == {"beta": 1000.0, "gamma": 1000.0}  # the paper's start
    assert result.history[0].cost == pytest.approx((850 / 1000) ** 2 + (903 / 1000) ** 2)
    # Within 5 % of each range of the minimum (cost 0.005), from a start at cost 1.54.
    assert result.best_cost < 5e-3
    for name, value in MINIMUM.items():
        assert abs(result.best_weights[name] - value) < 50.0
    assert result.best_so_far[-1] == result.best_cost
    assert all(r.status is EvalStatus.OK and r.attempts == 1 for r in result.history)
    again = tune.load_run(tmp_path / "run")
    assert _history(again) == _history(result)


def test_process_pool_and_dask_local_cluster_give_the_same_history(tmp_path):
    pytest.importorskip("distributed")
    kw = dict(calls=10, initial_points=4, workers=2)
    pool = tune.optimize(_quadratic(), out=tmp_path / "pool", **kw)
    dask = tune.optimize(_quadratic(), out=tmp_path / "dask", dask="local", **kw)
    assert _history(pool) == _history(dask)
    assert [r.seed for r in pool.history] == [r.seed for r in dask.history]
    assert len({r.seed for r in pool.history}) == 10


def _deaths(run_dir) -> list[tuple[int, int, str]]:
    events = tune._optimize.run_info(run_dir)["events"]
    return [(e["call"], e["attempt"], e["kind"]) for e in events]


def test_a_dying_worker_is_recorded_retried_then_scored_as_a_fall(tmp_path):
    # Call 2 kills its worker once (the retry succeeds); call 3 kills it every time.
    s1 = _quadratic(crash_calls=[2], crash_once=True)
    once = tune.optimize(s1, out=tmp_path / "once", calls=6, initial_points=3, workers=2)
    s2 = _quadratic(crash_calls=[3])
    always = tune.optimize(s2, out=tmp_path / "always", calls=6, initial_points=3, workers=2)
    clean = tune.optimize(
        _quadratic(), out=tmp_path / "clean", calls=6, initial_points=3, workers=2
    )
    assert len(once.history) == len(always.history) == 6

    r2 = once.history[2]
    assert r2.status is EvalStatus.OK and r2.attempts == 2
    assert _history(once) == _history(clean)  # the retry changed nothing
    # Call 3 may still be running on the other worker when call 2 breaks the pool: then
    # both are lost together and neither can be blamed until each is retried alone.
    assert _deaths(tmp_path / "once") in (
        [(2, 1, "worker-died")],
        [(2, 1, "pool-broken"), (3, 1, "pool-broken")],
    )
    assert tune.report_summary(once)["worker_deaths"] == 1

    r3 = always.history[3]
    assert r3.status is EvalStatus.WORKER_DIED and r3.fell and r3.attempts == 2
    fall_cost = tune.make_objective(s2).fall_cost
    assert r3.cost == fall_cost
    assert [c for c, _, _ in _deaths(tmp_path / "always")].count(3) == 2
    assert _deaths(tmp_path / "always")[-1] == (3, 2, "worker-died")  # alone: its own
    assert tune.report_summary(always)["worker_deaths"] == 2
    assert all(r.status is EvalStatus.OK for r in always.history if r.call != 3)


def test_a_broken_pool_blames_no_bystander():
    # One worker: call 3 is queued behind call 2 when call 2 crashes, so the pool fails
    # both at once. Both are retried alone; only the one that crashes again is scored.
    from tune._executors import EvaluationPool, PendingEvaluation, run_batch

    objective = tune.make_objective(_quadratic(crash_calls=[2]), seed=3)
    items = [
        PendingEvaluation(call=c, weights=dict(MINIMUM), seed=tune.evaluation_seed(3, c))
        for c in (1, 2, 3)
    ]
    deaths, results = [], {}
    with EvaluationPool(workers=1) as pool:
        run_batch(
            pool,
            objective,
            items,
            on_finished=lambda it, ev, n: results.__setitem__(it.call, (ev.status, n)),
            on_worker_death=lambda it, n, msg, suspects: deaths.append((it.call, n, suspects)),
        )
    assert deaths == [(2, 1, (2, 3)), (3, 1, (2, 3)), (2, 2, (2,))]
    assert results == {
        1: (EvalStatus.OK, 1),
        2: (EvalStatus.WORKER_DIED, 2),  # died again alone: its own crash
        3: (EvalStatus.OK, 2),  # a bystander: its solo retry is its result
    }


def _cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "tune.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )


def _write_toml(path, calls: int, sleep: float) -> None:
    s = _quadratic(sleep=sleep).replace(calls=calls, initial_points=4)
    path.write_text(tune.scenario_to_toml(s))


def _finished(db) -> dict[int, tuple]:
    if not db.exists():
        return {}
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        rows = c.execute(
            "SELECT call, weights, cost FROM evaluations WHERE status != 'pending'"
        ).fetchall()
    return {r[0]: (json.loads(r[1]), r[2]) for r in rows}


def test_kill_9_then_resume_loses_no_finished_evaluation(tmp_path):
    toml = tmp_path / "quad.toml"
    _write_toml(toml, calls=14, sleep=0.3)
    run = tmp_path / "run"
    db = run / "run.sqlite"
    rng = random.Random(11)
    before: dict[int, tuple] = {}
    for kill_after in (3, 8):  # kill twice, at random moments after some commits
        cmd = [sys.executable, "-m", "tune.cli", "tune", toml, "--workers", 2, "--out", run]
        if db.exists():
            cmd.append("--resume")
        proc = subprocess.Popen(
            list(map(str, cmd)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if db.exists() and len(_finished(db)) >= kill_after:
                break
            time.sleep(0.02)
        time.sleep(rng.uniform(0.0, 0.4))
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its pool workers
        proc.wait()
        assert proc.returncode == -signal.SIGKILL
        now = _finished(db)
        assert len(now) >= kill_after
        for call, row in before.items():
            assert now[call] == row  # nothing committed was lost or changed
        before = now
        assert len(before) < 14
    out = _cli("tune", toml, "--workers", 2, "--out", run, "--resume", "--no-replay")
    assert out.returncode == 0, out.stderr
    final = _finished(db)
    assert sorted(final) == list(range(14))
    for call, row in before.items():
        assert final[call] == row
    # The resumed run is the run that was never killed.
    reference = tune.optimize(tune.load_scenario(toml), out=tmp_path / "ref", workers=2)
    assert [final[r.call] for r in reference.history] == [
        (r.weights, r.cost) for r in reference.history
    ]


def test_cli_tune_report_and_its_errors(tmp_path):
    toml = tmp_path / "quad.toml"
    _write_toml(toml, calls=5, sleep=0.0)
    run = tmp_path / "run"
    out = _cli("tune", toml, "--calls", 5, "--workers", 1, "--out", run)
    assert out.returncode == 0, out.stderr
    assert "best cost" in out.stdout
    # Piped (not a terminal): a line per finished evaluation, not a silent bar.
    progress = [line for line in out.stderr.splitlines() if ": call " in line]
    assert len(progress) == 5, out.stderr
    assert "(5/5 done)" in progress[-1] and "best " in progress[-1]
    for name in ("cost.png", "best_so_far.png", "weights.png", "summary.json"):
        assert (run / "report" / name).stat().st_size > 1000 or name == "summary.json"
    rep = _cli("report", run, "--json")
    assert rep.returncode == 0, rep.stderr
    summary = json.loads(rep.stdout)
    assert summary["evaluations"] == 5
    assert summary["best_cost"] == min(summary["costs"])
    assert set(summary["best_weights"]) == {"beta", "gamma"}

    # Refuses to overwrite a run, and writes nothing then.
    mtime = (run / "run.sqlite").stat().st_mtime_ns
    again = _cli("tune", toml, "--out", run)
    assert again.returncode == 2
    assert "exists and is not empty; pass --resume" in again.stderr
    assert "Traceback" not in again.stderr
    assert (run / "run.sqlite").stat().st_mtime_ns == mtime
    # Resuming with another scenario, or a directory that is no run.
    other = _cli("tune", "s2-slip", "--out", run, "--resume")
    assert other.returncode == 2 and "was started with scenario 'quad'" in other.stderr
    missing = _cli("tune", toml, "--out", tmp_path / "nothing", "--resume")
    assert missing.returncode == 2 and "no run.sqlite there" in missing.stderr
    assert not (tmp_path / "nothing").exists()
    bad = _cli("tune", toml, "--out", tmp_path / "x", "--calls", 0)
    assert bad.returncode == 2 and "--calls: must be >= 1, got 0" in bad.stderr
    norun = _cli("report", tmp_path)
    assert norun.returncode == 2 and "not a run directory" in norun.stderr
    # Resume with more calls continues the same run.
    more = _cli("tune", toml, "--calls", 7, "--out", run, "--resume", "--no-report")
    assert more.returncode == 0, more.stderr
    assert tune.load_run(run).history[-1].call == 6


def test_library_errors():
    with pytest.raises(TuneError, match="workers must be >= 1"):
        tune.optimize(_quadratic(), workers=0)
    with pytest.raises(TuneError, match="needs a scenario"):
        tune.optimize(None)


def test_optimize_without_out_leaves_nothing_and_returns_planner_weights(tmp_path, monkeypatch):
    import tempfile

    import planner

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = tune.optimize(_quadratic(), calls=3, initial_points=2)
    assert list(tmp_path.iterdir()) == []  # the temporary run directory is gone
    assert result.run_dir is None and len(result.history) == 3
    weights = result.best_planner_weights
    assert isinstance(weights, planner.Weights)
    assert weights.beta == (result.best_weights["beta"],) * 2 and weights.alpha == (1.0, 1.0)
    with pytest.raises(TuneError, match="resume needs the run directory"):
        tune.optimize(_quadratic(), resume=True)


def test_a_run_killed_while_creating_its_database_starts_afresh(tmp_path):
    # Killed inside the creating transaction, SQLite leaves its journal next to the
    # temporary database; the run directory then held a file and a rerun said "exists
    # and is not empty" (seen once in about twenty runs of the kill-9 reproduction test).
    run = tmp_path / "run"
    run.mkdir()
    for sidecar in ("", "-journal"):
        (run / f"run.sqlite.creating{sidecar}").write_bytes(b"partial")
    result = tune.optimize(_quadratic(), out=run, calls=2, initial_points=2, workers=1)
    assert len(result.history) == 2
    assert (run / "run.sqlite").is_file()
    assert not [p.name for p in run.iterdir() if ".creating" in p.name]
