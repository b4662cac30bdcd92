"""`robustwalk reproduce`: the paper's scenarios as run directories, the report against the
published results, and a reproduction killed with SIGKILL that resumes losing nothing.

The end-to-end runs are real closed loops (G1, PyBullet, the MPC) at the paper's
v_des = 1.0 m/s, with episodes shortened where a test says so.
"""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

import tune
from tune import cli
from tune._reproduce import (
    PAPER,
    QUICK_CALLS,
    S1_PUSH_TIMES,
    ReproduceSettings,
    plan_runs,
)
from tune._reproduce_report import settle_call

ROBUSTWALK = [sys.executable, "-m", "tune.cli"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


# ------------------------------------------------------------------ fast, no runs ---
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--scenarios", "1,4"], ["'4'", "1, 2, 3"]),
        (["--sim", "gazebo"], ["'gazebo'", "pybullet", "mujoco"]),
        (["--robot", "atlas"], ["'atlas'", "g1", "talos"]),
        (["--velocity", "-1"], ["-1", "> 0"]),
        (["--calls", "0"], ["0", ">= 1"]),
        (["--workers", "zero"], ["'zero'"]),
    ],
)
def test_bad_options_exit_2_naming_the_value_and_the_choices(tmp_path, capsys, args, words):
    out = tmp_path / "repro"
    with pytest.raises(SystemExit) as e:
        cli.main(["reproduce", "--out", str(out), *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err
    assert not out.exists()


def test_an_existing_directory_needs_resume_and_resume_needs_a_reproduction(tmp_path, capsys):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x.txt").write_text("mine")
    assert cli.main(["reproduce", "--quick", "--out", str(busy)]) == 2
    err = capsys.readouterr().err
    assert "exists and is not empty" in err and "--resume" in err
    assert sorted(p.name for p in busy.iterdir()) == ["x.txt"]  # nothing written

    assert cli.main(["reproduce", "--quick", "--resume", "--out", str(busy)]) == 2
    assert "not a reproduction directory" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["x.txt"]


def test_the_paper_values_are_the_published_ones():
    # Section IV of the paper, as printed.
    assert PAPER["robot"] == {"mass": 41.0, "height": 1.37, "dof": 27}
    assert PAPER["velocity"] == 1.0
    assert PAPER["scenario2"] == {
        "nominal": {"beta": 0.0, "gamma": 0.0, "calls": 39},
        "push": {"beta": 149.63, "gamma": 96.94, "calls": 21},
        "slip": {"beta": 0.0, "gamma": 120.05, "calls": 75},
        "push-slip": {"beta": 77.23, "gamma": 426.83, "calls": 25},
    }
    s1 = PAPER["scenario1"]
    assert s1["a"]["outcomes"] == {(0.0, 0.0): "walked"}
    assert s1["b"]["outcomes"] == {(0.0, 0.0): "fell", (70.0, 0.0): "walked"}
    assert s1["c"]["outcomes"] == {(70.0, 0.0): "fell", (70.0, 30.0): "walked"}
    assert PAPER["settled_within"] == 20
    assert PAPER["scenario3"]["nominal"] == "equal"


def test_the_sub_runs_follow_the_paper_and_leave_the_presets_alone():
    full = plan_runs(ReproduceSettings())
    bo = {r.path: r for r in full if r.number > 1}
    assert {p: r.calls for p, r in bo.items() if p.startswith("s2/")} == {
        "s2/nominal": 39,
        "s2/push": 21,
        "s2/slip": 75,
        "s2/push-slip": 25,
    }
    assert bo["s3/slip"].calls == 75
    assert bo["s3/push"].scenario.weights.tuned == (
        "alpha_x",
        "alpha_y",
        "beta_x",
        "beta_y",
        "gamma_x",
        "gamma_y",
    )
    assert bo["s2/push"].scenario.weights.start_point() == {"beta": 1000.0, "gamma": 1000.0}
    pushes = [r for r in full if r.case.startswith("push-t")]
    assert [r.scenario.pushes[0].start for r in pushes] == list(S1_PUSH_TIMES)
    assert all(r.scenario.pushes[0].force == (0.0, 60.0, 0.0) for r in pushes)
    slip = next(r for r in full if r.path == "s1/slip")
    assert (slip.scenario.friction, slip.scenario.mu_max) == (0.15, 0.4)
    assert all(r.scenario.gait.velocity == 1.0 for r in full)  # the paper's speed
    assert tune.PRESETS["s2-push"].gait.velocity == 1.0  # the presets' own speed

    quick = plan_runs(ReproduceSettings(quick=True, velocity=0.5, duration=4.0))
    assert all(r.calls <= QUICK_CALLS for r in quick if r.number > 1)
    assert all(r.scenario.gait.velocity == 0.5 for r in quick)
    assert all(r.scenario.duration == 4.0 for r in quick)
    # A push after the shortened episode is dropped, one before it kept.
    s2push = next(r for r in quick if r.path == "s2/push").scenario
    assert [p.start for p in s2push.pushes] == [3.1]


def test_settle_call_is_where_the_running_minimum_comes_within_one_percent():
    # Total improvement 90: settled once within 0.9 of the final 10.
    assert settle_call([100.0, 60.0, 20.0, 12.0, 10.5, 10.0]) == 5
    assert settle_call([100.0, 60.0, 20.0, 10.8, 10.5, 10.0]) == 4
    assert settle_call([100.0, 10.0, 10.0, 9.995]) == 2
    assert settle_call([3.0, 3.0]) == 1
    assert settle_call([]) == 0


def test_fixed_points_are_an_ordinary_run_that_tune_will_not_resume(tmp_path):
    spec = tune.ObjectiveSpec(kind="quadratic", minimum={"beta": 150.0, "gamma": 97.0})
    scenario = tune.PRESETS["s1-nominal"].replace(name="quad-points", objective=spec)
    points = [
        {"beta": 0.0, "gamma": 0.0},
        {"beta": 150.0, "gamma": 97.0},
        {"beta": 1000.0, "gamma": 1000.0},
    ]
    run = tmp_path / "points"
    result = tune.evaluate_points(scenario, points, out=run, workers=2)
    assert [r.weights for r in result.history] == points
    assert [r.call for r in result.history] == [0, 1, 2]
    assert result.history[0].cost == pytest.approx(0.15**2 + 0.097**2, rel=1e-12)
    assert result.best_weights == points[1] and result.best_cost == pytest.approx(0, abs=1e-15)
    seeds = [r.seed for r in result.history]
    assert seeds == [tune.evaluation_seed(scenario.seed, c) for c in range(3)]

    again = tune.evaluate_points(None, None, out=run, resume=True)
    assert [(r.weights, r.cost, r.wall_time) for r in again.history] == [
        (r.weights, r.cost, r.wall_time) for r in result.history
    ]  # nothing re-run
    with pytest.raises(tune.TuneError, match="fixed weights"):
        tune.optimize(None, out=run, resume=True)
    with pytest.raises(tune.TuneError, match="started with the points"):
        tune.evaluate_points(scenario, points[:2], out=run, resume=True)
    assert tune.load_run(run).best_call == 1

    bad = tmp_path / "bad"
    with pytest.raises(tune.TuneError, match=r"points\[0\]\.beta: -1 is outside \[0, 1000\]"):
        tune.evaluate_points(scenario, [{"beta": -1.0, "gamma": 0.0}], out=bad)
    with pytest.raises(tune.TuneError, match="not the tuned weights"):
        tune.evaluate_points(scenario, [{"beta": 1.0}], out=bad)
    assert not bad.exists()


# ----------------------------------------------------------------- closed loops ---
def _finished(out: Path) -> dict[tuple[str, int], tuple[float, str]]:
    """(run, call) -> (cost, weights JSON) of every committed evaluation under ``out``."""
    rows = {}
    for db in sorted(out.glob("s*/*/run.sqlite")):
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
        try:
            for call, cost, weights in con.execute(
                "SELECT call, cost, weights FROM evaluations WHERE status != 'pending'"
            ):
                rows[(str(db.parent.relative_to(out)), call)] = (cost, weights)
        except sqlite3.OperationalError:  # created but empty yet
            pass
        finally:
            con.close()
    return rows


def _kill_after(args: list[str], out: Path, n: int, log: Path, timeout: float = 600) -> dict:
    """Start ``robustwalk reproduce``, SIGKILL its process group once ``n`` evaluations are
    committed; returns what was committed then."""
    with log.open("w") as f:
        proc = subprocess.Popen(
            [*ROBUSTWALK, "reproduce", *args, "--out", str(out)],
            stdout=f,
            stderr=subprocess.STDOUT,
            env=ENV,
            start_new_session=True,
        )
    t0 = time.monotonic()
    try:
        while len(_finished(out)) < n:
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() - t0 < timeout
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return _finished(out)


def _check_report(out: Path, summary: dict, cases: dict[str, int]) -> None:
    report = Path(summary["report"])
    assert report == out / "REPORT.md" and report.is_file()
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(summary["figures"]) >= 2
    assert 'src="figures/' not in page  # self-contained
    md = report.read_text()
    for key, n in cases.items():
        assert len(summary[key]) == n, key
        for row in summary[key]:
            assert isinstance(row["agrees"], bool)
            assert row["value"] and row["paper"]
            assert f"| {row['case']} |" in md
    assert summary["wall_s"] > 0


def test_a_killed_reproduction_resumes_losing_nothing(tmp_path):
    """Scenario 2 at the paper's speed, one call per case, episodes of 2.1 s (the walk
    starts at 2.0 s): SIGKILL after 2 committed evaluations, then --resume."""
    out = tmp_path / "repro"
    args = ["--scenarios", "2", "--calls", "1", "--duration", "2.1", "--workers", "1"]
    before = _kill_after(args, out, 2, tmp_path / "killed.log")
    assert 2 <= len(before) < 4
    assert not (out / "REPORT.md").exists()

    # Resuming with other settings is refused, and changes nothing.
    bad = subprocess.run(
        [
            *ROBUSTWALK,
            "reproduce",
            "--scenarios",
            "2",
            "--calls",
            "3",
            "--duration",
            "2.1",
            "--resume",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert bad.returncode == 2 and "calls 1 (now 3)" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert _finished(out) == before

    done = subprocess.run(
        [*ROBUSTWALK, "reproduce", *args, "--resume", "--json", "--out", str(out)],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)  # one JSON object, nothing else on stdout
    after = _finished(out)
    assert len(after) == 4
    assert {k: after[k] for k in before} == before  # nothing lost, nothing re-run
    assert "left ~" in done.stderr  # progress with a time-left estimate

    _check_report(out, summary, {"scenario1": 0, "scenario2": 12, "scenario3": 0})
    manifest = json.loads((out / "reproduce.json").read_text())
    assert len(manifest["sessions"]) == 2
    # agrees follows from the measured runs.
    for row in summary["scenario2"]:
        result = tune.load_run(out / row["run"])
        best = result.best_record()
        paper = PAPER["scenario2"][row["case"]]
        if row["quantity"] == "optimal (β, γ)":
            close = all(abs(best.weights[k] - paper[k]) <= 100 for k in ("beta", "gamma"))
            assert row["agrees"] == (close and not best.fell)
            assert row["measured"]["best_weights"] == result.best_weights
        elif row["quantity"] == "best J":
            assert row["agrees"] == (not best.fell)
            assert row["measured"]["best_cost"] == pytest.approx(result.best_cost, rel=1e-12)
        assert row["published"] is not None
    # The sub-runs are ordinary tune runs: `report` reads them.
    assert cli.main(["report", str(out / "s2" / "push"), "--no-replay", "--json"]) == 0


@pytest.mark.slow
def test_a_quick_reproduction_of_all_three_scenarios_end_to_end(tmp_path):
    """A --quick run of all three scenarios (three push times), shortened to one call per
    BO case and 2.1 s episodes, killed with SIGKILL once and resumed. (The documented
    --quick run, 10 s episodes with up to 6 calls per case, takes well over an hour on
    the paper-speed MPC: 17 min 52 s for scenario 1 alone.)"""
    out = tmp_path / "quick"
    args = ["--quick", "--calls", "1", "--duration", "2.1", "--workers", "1"]
    before = _kill_after(args, out, 6, tmp_path / "killed.log", timeout=1800)
    done = subprocess.run(
        [*ROBUSTWALK, "reproduce", *args, "--resume", "--json", "--out", str(out)],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=3600,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    after = _finished(out)
    assert {k: after[k] for k in before} == before
    assert len(after) == 3 + 3 * 2 + 2 + 8 * 1
    _check_report(out, summary, {"scenario1": 11, "scenario2": 12, "scenario3": 4})
    rows = {(r["case"], r["weights"], r["quantity"]): r for r in summary["scenario1"]}
    # The S1 outcome rows agree exactly when the measured outcome is the paper's (and, for
    # a fall, the disturbance caused it); a push the shortened episodes dropped is never
    # credited, whatever the robot did.
    for (_case, _weights, quantity), row in rows.items():
        if quantity != "outcome":
            continue
        m = row["measured"]
        walked = m["status"] == "ok" and not m["fell"]
        if "dropped" in row["condition"]:
            assert not row["agrees"] and "no push" in row["why"]
        elif row["paper"] == "walked":
            assert row["agrees"] == walked
        else:
            assert not row["agrees"] or m["fell"]
    assert summary["conditions"]["robot"]["dof"] == 29
    assert summary["conditions"]["velocity"] == 1.0
