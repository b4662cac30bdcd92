"""The real objective end to end: plan → controller → PyBullet episode → J, a run, its
report and the meshcat replay rendered by headless Chromium."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import tune
import tune.cli
from tune import EvalStatus

SHORT = """
name = "pd-short"
description = "1.5 s of the standing PD baseline under a lateral push"
duration = 1.5
controller = "{controller}"
calls = 3
initial_points = 2

[gait]
velocity = 0.3
t_start_walk = 0.5
t_stop_walk = 1.5
duration = 2.0

[[pushes]]
force = [0.0, 40.0, 0.0]
start = 0.5
duration = 0.2

[weights]
tuned = ["beta", "gamma"]
fixed = {{ alpha = 1 }}
"""


def _short(tmp_path, controller="pd"):
    path = tmp_path / "short.toml"
    path.write_text(SHORT.format(controller=controller))
    return path


def test_walk_objective_scores_episodes_and_failures(tmp_path, monkeypatch):
    s = tune.load_scenario(_short(tmp_path))
    obj = tune.WalkObjective(s)
    start = s.weights.start_point()
    ev = obj(start, 5)
    assert ev.status is EvalStatus.OK and not ev.fell
    # Standing still while v_des = 0.3 m/s for 1 s: the tracking part is about 0.3² · 1 s.
    assert ev.tracking == pytest.approx(0.09, abs=0.03)
    assert ev.penalty == 0.0 and ev.cost == ev.tracking
    assert ev.info["duration"] == pytest.approx(1.5)
    assert ev.trace["q"].shape[1] == 36 and ev.trace["t"][-1] == pytest.approx(1.5, abs=0.03)
    assert np.all(np.abs(ev.trace["com"][:, 2] - 0.68) < 0.05)
    assert len(ev.trace["footsteps"]) >= 2
    # An infeasible plan and an episode past its time budget are scored falls, not exceptions.
    import planner

    def infeasible(*args, **kwargs):
        # The planner's own infeasibility diagnosis takes minutes; its error is what counts.
        raise planner.PlannerError("infeasible walking request (test)")

    with monkeypatch.context() as m:
        m.setattr(planner, "plan", infeasible)
        bad = tune.WalkObjective(s)(start, 5)
    assert bad.status is EvalStatus.PLAN_INFEASIBLE and bad.fell and "test" in bad.message
    assert bad.cost == obj.fall_cost > 100 * ev.cost
    slow = tune.WalkObjective(s.replace(timeout=1e-3))(start, 5)
    assert slow.status is EvalStatus.TIMEOUT and slow.cost == obj.fall_cost


def test_an_unknown_robot_fails_before_writing_and_a_rerun_starts(tmp_path, capsys):
    # A failed start used to leave DIR/run.sqlite: the rerun after fixing the file then
    # said "exists and is not empty; pass --resume".
    path = tmp_path / "short.toml"
    path.write_text(SHORT.format(controller="pd").replace('duration = 1.5\n',
                                                          'duration = 1.5\nrobot = "h1"\n', 1))
    run = tmp_path / "run"
    with pytest.raises(tune.TuneError, match=r"robot: unknown robot 'h1'; known robots: g1"):
        tune.optimize(tune.load_scenario(path), out=run)
    assert not run.exists()
    assert tune.cli.main(["tune", str(path), "--out", str(run), "--no-report"]) == 2
    err = capsys.readouterr().err
    assert "'h1'" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not run.exists()
    # Fixed, the same command starts the run in the same directory.
    path.write_text(SHORT.format(controller="pd"))
    s = tune.load_scenario(path).replace(calls=1)
    assert len(tune.optimize(s, out=run).history) == 1


@pytest.mark.parametrize(
    "error",
    [
        OSError("Timed out trying to connect to tcp://1.2.3.4:1 after 30 s"),
        # What `--dask 1.2.3.4:1` met on a network whose proxy answers: a raw traceback.
        MemoryError("Unable to allocate 3.07 EiB for an array with shape (3543824036068086856,)"),
    ],
)
def test_an_unreachable_dask_scheduler_fails_before_writing(tmp_path, capsys, monkeypatch, error):
    import distributed

    def refused(address, **kwargs):
        raise error

    monkeypatch.setattr(distributed, "Client", refused)
    run = tmp_path / "run"
    args = ["tune", str(_short(tmp_path)), "--out", str(run), "--dask", "1.2.3.4:1"]
    assert tune.cli.main(args) == 2
    err = capsys.readouterr().err
    assert "cannot connect to the Dask scheduler '1.2.3.4:1'" in err and "Traceback" not in err
    assert not run.exists()


def summary_footsteps(run):
    """The planned footsteps of the run's best episode trace."""
    best = json.loads((run / "report" / "summary.json").read_text())["best_call"]
    with np.load(run / "episodes" / f"{best:04d}.npz") as z:
        return z["footsteps"]


def _render(html, png, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium); .ci/run installs it")
    out = subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--virtual-time-budget=8000",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={tmp_path / 'chromium'}",
            "--window-size=800,600",
            f"--screenshot={png}",
            html.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert png.is_file(), out.stderr[-2000:]


def test_short_real_scenario_runs_end_to_end_and_writes_its_report(tmp_path):
    from PIL import Image

    run = tmp_path / "run"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "tune.cli",
            "tune",
            str(_short(tmp_path)),
            "--workers",
            "2",
            "--out",
            str(run),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads((run / "report" / "summary.json").read_text())
    assert summary["evaluations"] == 3 and summary["statuses"] == {"ok": 3}
    assert "replay_error" not in summary
    for name in ("cost.png", "best_so_far.png", "weights.png", "com_velocity.png", "footsteps.png"):
        assert (run / "report" / name).stat().st_size > 5000, name
    assert sorted(p.name for p in (run / "episodes").iterdir()) == [
        "0000.npz",
        "0001.npz",
        "0002.npz",
    ]
    html = run / "report" / "replay.html"
    text = html.read_text()
    assert "<html" in text[:2000].lower() and "animation" in text
    assert "http://" not in text.split("<script", 1)[0]  # self-contained: no fetched assets
    # The scene holds the planned footsteps and the CoM path, and sets its camera.
    import base64
    import re

    commands = [
        base64.b64decode(b)
        for b in re.findall(r'"data:application/octet-binary;base64,([^"]+)"', text)
    ]
    steps = len(summary_footsteps(run))
    assert sum(b"/plan/footsteps/" in c for c in commands) == 2 * steps > 0  # object, pose
    assert any(b"/plan/com" in c for c in commands)
    assert any(b"/Cameras/default/rotated/<object>" in c for c in commands)
    png = tmp_path / "replay.png"
    _render(html, png, tmp_path)
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.std() > 10  # not a blank page
    # The robot is grey/white on meshcat's blue background: count low-saturation pixels
    # in the middle of the view against those at its left edge (grid lines only).
    grey = (img.max(axis=2) - img.min(axis=2) < 25) & (img.max(axis=2) > 90)
    h, w = grey.shape
    middle = grey[h // 5 : 4 * h // 5, 2 * w // 5 : 3 * w // 5].mean()
    edge = grey[h // 5 : 4 * h // 5, : w // 5].mean()
    assert middle > 0.02 and middle > 3 * edge, (middle, edge)


@pytest.mark.slow
def test_mpc_push_scenario_end_to_end(tmp_path):
    # The first push of s2-push (forward 50 N + sideways 75 N at 3.1 s), 4 s of walk.
    s = tune.PRESETS["s2-push"]
    s = s.replace(duration=4.0, pushes=s.pushes[:1])
    result = tune.optimize(s, out=tmp_path / "run", calls=2, initial_points=2, workers=2)
    assert len(result.history) == 2
    assert all(r.status is EvalStatus.OK for r in result.history)
    # The episodes ran (to the end or to a fall) and J accounts for the whole 4 s.
    for r in result.history:
        assert r.info["duration"] > 1.0
        assert r.cost >= r.tracking > 0.0
        assert r.fell == (r.penalty > 0)
    summary = tune.write_report(tmp_path / "run", replay=False)
    assert "report/com_velocity.png" in summary["files"]
    assert "report/footsteps.png" in summary["files"]
