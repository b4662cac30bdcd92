"""Weight spaces that name the whole-body MPC's weights (``wbc.*``) and settings (``mpc.*``)
next to the planner's: name validation, the optimizer's dimensions, the store and resume,
the report, and the MPC of an evaluation getting the proposed values."""

import concurrent.futures as cf
import dataclasses
import json
import sqlite3
import subprocess
import sys

import pytest

import tune
from tune import TuneError
from tune import _controller_space as ctl

JOINT_TOML = """
name = "joint"
duration = 10.0
[gait]
velocity = 0.5
[weights]
tuned = ["beta", "gamma", "wbc.com", "mpc.iterations"]
bounds = {{ "wbc.com" = [100.0, 10000.0], "mpc.iterations" = [1, 3] }}
fixed = {{ alpha = 1.0{fixed} }}
log = ["wbc.com"]
"""


def _joint_toml(tmp_path, text=None, name="joint.toml"):
    path = tmp_path / name
    path.write_text(text if text is not None else JOINT_TOML.format(fixed=""))
    return path


def _quadratic_joint(**changes) -> tune.Scenario:
    spec = tune.ObjectiveSpec(
        kind="quadratic",
        minimum={"beta": 100.0, "gamma": 300.0, "wbc.com": 3000.0, "mpc.iterations": 2.0},
    )
    space = tune.WeightSpace(
        tuned=("beta", "gamma", "wbc.com", "wbc.torque", "mpc.iterations"),
        bounds={"wbc.com": (1e2, 1e4), "wbc.torque": (1e-3, 1e-1), "mpc.iterations": (1, 3)},
        fixed={"alpha": 1.0, "wbc.wrench": 2.0},
        log=("wbc.com", "wbc.torque"),
    )
    return tune.Scenario(
        name="quad-joint", duration=10.0, weights=space, objective=spec, seed=5, **changes
    )


# -- names ------------------------------------------------------------------------------


def test_valid_names_are_the_numeric_fields_of_the_wbc_dataclasses():
    import wbc

    body = {f"wbc.{f.name}" for f in dataclasses.fields(wbc.WholeBodyWeights)}
    assert set(ctl.valid_names("wbc")) == body  # every whole-body weight is a number
    mpc = set(ctl.valid_names("mpc"))
    assert {"mpc.iterations", "mpc.horizon", "mpc.regularization"} <= mpc
    # Not numbers: bools, strings, the weights themselves, tuples, nested settings.
    for name in ("multiple_shooting", "contact_constraints", "weights", "locked_joints"):
        assert f"mpc.{name}" not in mpc
    assert ctl.field_kind("mpc.iterations") is int
    assert ctl.field_kind("wbc.torque") is float


def test_a_field_added_to_the_whole_body_weights_is_a_valid_name(monkeypatch):
    import wbc

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Extended(wbc.WholeBodyWeights):
        capture_point: float = 0.0

    assert "wbc.capture_point" not in ctl.valid_names("wbc")
    monkeypatch.setattr(wbc, "WholeBodyWeights", Extended)
    monkeypatch.setattr(wbc, "MPC_WEIGHTS", Extended(wrench=1.0, torque=1e-2))
    space = tune.WeightSpace(tuned=("wbc.capture_point",), bounds={"wbc.capture_point": (0, 5)})
    assert space.start == {"wbc.capture_point": 0.0}


def test_bad_names_fail_at_scenario_load_with_the_field_path_and_the_choices(tmp_path):
    bad = JOINT_TOML.format(fixed="").replace('"wbc.com", "mpc', '"wbc.comm", "mpc')
    with pytest.raises(TuneError) as e:
        tune.load_scenario(_joint_toml(tmp_path, bad))
    msg = str(e.value)
    assert "joint.toml: weights.tuned[2]: unknown whole-body weight 'wbc.comm'" in msg
    assert "(did you mean 'wbc.com'?)" in msg
    assert "valid: wbc.com, " in msg and "wbc.wrench" in msg and "wbc.torque" in msg

    bad = JOINT_TOML.format(fixed="").replace("mpc.iterations", "mpc.iteration")
    with pytest.raises(
        TuneError,
        match=r"weights\.tuned\[3\]: unknown MPC setting "
        r"'mpc\.iteration' \(did you mean 'mpc\.iterations'\?\).*valid: "
        r"mpc\.horizon",
    ):
        tune.load_scenario(_joint_toml(tmp_path, bad))
    bad = JOINT_TOML.format(fixed=', "mpc.multiple_shooting" = 1')
    with pytest.raises(
        TuneError,
        match=r"weights\.fixed\.mpc\.multiple_shooting: unknown MPC "
        r"setting .*not a numeric field of wbc\.MPCSettings",
    ):
        tune.load_scenario(_joint_toml(tmp_path, bad))
    with pytest.raises(
        TuneError,
        match=r"weights\.tuned\[0\]: unknown weight 'wbx\.com'; "
        r"valid: alpha, beta, .*wbc\.<field>.*mpc\.<field>",
    ):
        tune.WeightSpace(tuned=("wbx.com",))


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (dict(tuned=("wbc.com",)), r"weights\.bounds\.wbc\.com: missing: .*give \[low, high\]"),
        (
            dict(tuned=("mpc.iterations",), bounds={"mpc.iterations": (1, 2.5)}),
            r"weights\.bounds\.mpc\.iterations: mpc\.iterations is an integer; got \[1, 2\.5\]",
        ),
        (
            dict(tuned=("mpc.iterations",), bounds={"mpc.iterations": (0, 3)}),
            r"weights\.bounds\.mpc\.iterations\[0\]: the MPC rejects mpc\.iterations = 0: "
            r"MPC iterations must be an integer >= 1",
        ),
        (
            dict(tuned=("wbc.com_smoothing",), bounds={"wbc.com_smoothing": (0, 1)}),
            r"weights\.bounds\.wbc\.com_smoothing\[0\]: the MPC rejects .*must be positive",
        ),
        (
            dict(tuned=("wbc.torque",), bounds={"wbc.torque": (0, 1)}, log=("wbc.torque",)),
            r"weights\.bounds\.wbc\.torque: a log-scale weight needs low > 0, got 0",
        ),
        (dict(tuned=("beta",), log=("gamma",)), r"weights\.log\[0\]: 'gamma' is not a tuned"),
        (
            dict(tuned=("beta",), fixed={"mpc.iterations": 1.5}),
            r"weights\.fixed\.mpc\.iterations: mpc\.iterations is an integer; got 1\.5",
        ),
    ],
)
def test_bad_bounds_and_scales_name_the_field(space, message):
    with pytest.raises(TuneError, match=message):
        tune.WeightSpace(**space)


def test_controller_names_need_the_mpc_and_one_role():
    space = _quadratic_joint().weights
    with pytest.raises(TuneError, match=r"weights: wbc\.com, .* need controller = 'mpc'"):
        tune.Scenario(name="x", duration=1.0, weights=space, controller="pd")
    with pytest.raises(
        TuneError, match=r"controller_settings\.iterations: also set by the weight space"
    ):
        tune.Scenario(name="x", duration=1.0, weights=space, controller_settings={"iterations": 2})


def test_cli_tune_with_a_bad_name_exits_2_and_writes_nothing(tmp_path):
    bad = JOINT_TOML.format(fixed="").replace('"wbc.com", "mpc', '"wbc.trque", "mpc')
    path = _joint_toml(tmp_path, bad)
    out = subprocess.run(
        [sys.executable, "-m", "tune.cli", "tune", str(path), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert "weights.tuned[2]: unknown whole-body weight 'wbc.trque'" in out.stderr
    assert "did you mean 'wbc.torque'" in out.stderr and "valid: wbc.com" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "r").exists()


# -- scenarios and presets --------------------------------------------------------------


def test_the_joint_preset_tunes_planner_and_whole_body_weights():
    s = tune.load_scenario("s2-nominal-wbc")
    plain = tune.PRESETS["s2-nominal"]
    assert s.weights.tuned[:2] == ("beta", "gamma") and s.weights.fixed == {"alpha": 1.0}
    assert {"wbc.com", "wbc.wrench", "wbc.torque", "mpc.iterations"} <= set(s.weights.tuned)
    assert s.weights.integer == ("mpc.iterations",)
    assert set(s.weights.log) == {"wbc.com", "wbc.wrench", "wbc.torque"}
    # Same walk as the planner-only preset; its start point is that preset's start with the
    # MPC's defaults (G1's MPC_WEIGHTS, the paper-speed MPC's five iterations), so call 0
    # is the same evaluation.
    assert (s.gait, s.duration, s.pushes, s.friction) == (
        plain.gait,
        plain.duration,
        plain.pushes,
        plain.friction,
    )
    assert s.weights.start_point() == {
        "beta": 1000.0,
        "gamma": 1000.0,
        "wbc.com": 1000.0,
        "wbc.wrench": 1.0,
        "wbc.torque": 0.01,
        "mpc.iterations": 2,
    }
    assert s.controller_settings == dataclasses.replace(plain.controller_settings, iterations=1)


def test_joint_scenarios_round_trip_through_toml_and_dotted_keys_read_back(tmp_path):
    s = tune.PRESETS["s2-nominal-wbc"]
    text = tune.scenario_to_toml(s)
    assert '"wbc.com" = [100.0, 10000.0]' in text and 'log = ["wbc.com", ' in text
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert tune.load_scenario(path) == s
    # Unquoted, TOML reads wbc.com as a nested table: the same scenario.
    text = JOINT_TOML.format(fixed="")
    quoted = _joint_toml(tmp_path, text, "quoted.toml")
    unquoted = _joint_toml(tmp_path, text.replace('"wbc.com" =', "wbc.com ="), "unquoted.toml")
    assert "wbc.com = [" in unquoted.read_text()
    a = tune.load_scenario(unquoted).weights
    assert a.bounds["wbc.com"] == (100.0, 10000.0)
    assert a == tune.load_scenario(quoted).weights
    # Planner-only scenarios write exactly what they wrote before (no `log` key).
    assert "log" not in tune.PRESETS["s2-push"].to_dict()["weights"]


def test_a_point_applies_to_the_mpc_settings_over_the_robots_default_weights():
    import robots
    import wbc

    s = tune.PRESETS["s2-nominal-wbc"]
    point = {**s.weights.start_point(), "wbc.com": 2500.0, "wbc.torque": 0.03}
    point["mpc.iterations"] = 4.0000000001  # a float from the store rounds to the integer
    objective = tune.WalkObjective(s)
    settings = objective.controller_settings(point)
    assert isinstance(settings, wbc.MPCSettings)
    assert settings.iterations == 4 and isinstance(settings.iterations, int)
    robot = robots.load(s.robot)  # G1 crouched; the preset's own overrides stay
    base = dataclasses.replace(
        wbc.default_weights(robot), **tune.G1_PAPER_SPEED_MPC["weights"]
    )
    assert settings.resolve_weights(robot) == dataclasses.replace(
        base, com=2500.0, wrench=1.0, torque=0.03
    )
    # Talos: the untuned weights are Talos' own defaults (rescaled), the tuned ones as given.
    talos = robots.load("talos")
    weights = ctl.apply(None, {"wbc.com": 2500.0}).resolve_weights(talos)
    assert weights == dataclasses.replace(wbc.default_weights(talos), com=2500.0)
    assert weights.torque == pytest.approx(wbc.default_weights(talos).torque, rel=1e-12)
    # Planner-only scenarios hand their controller settings through untouched.
    plain = tune.PRESETS["s2-nominal"]
    assert tune.WalkObjective(plain).controller_settings({}) is plain.controller_settings


# -- optimizer, store, resume, report ---------------------------------------------------


def test_bo_dimensions_keep_integers_integer_and_log_weights_in_bounds():
    space = _quadratic_joint().weights
    bo = tune.BayesianOptimizer(space, initial_points=8, seed=1)
    points = bo.ask(8)
    for p in points:
        assert isinstance(p["mpc.iterations"], int) and 1 <= p["mpc.iterations"] <= 3
        assert 1e2 <= p["wbc.com"] <= 1e4 and 1e-3 <= p["wbc.torque"] <= 1e-1
    # Log-uniform: of 8 draws over two decades, some fall below the linear midpoint's tenth.
    assert sum(p["wbc.torque"] < 1e-2 for p in points) >= 2


def test_joint_space_round_trips_through_the_store_resume_and_report(tmp_path):
    s = _quadratic_joint()
    kw = dict(initial_points=4, workers=1)
    straight = tune.optimize(s, out=tmp_path / "straight", calls=10, **kw)
    tune.optimize(s, out=tmp_path / "resumed", calls=6, **kw)
    resumed = tune.optimize(s, out=tmp_path / "resumed", calls=10, resume=True, **kw)
    history = [(r.call, r.weights, r.cost) for r in straight.history]
    assert [(r.call, r.weights, r.cost) for r in resumed.history] == history
    assert straight.history[0].weights == s.weights.start_point()
    for r in straight.history:
        assert set(r.weights) == set(s.weights.tuned)
        assert float(r.weights["mpc.iterations"]).is_integer()
    # The quadratic's minimum is reached in the joint space (cost 0 there; start 1.2).
    assert straight.best_cost < 0.25 < straight.history[0].cost
    loaded = tune.load_run(tmp_path / "straight")
    assert loaded.scenario == s and loaded.best_weights == straight.best_weights
    summary = tune.write_report(tmp_path / "straight", replay=False)
    assert summary["best_weights"] == straight.best_weights
    assert (tmp_path / "straight" / "report" / "weights.png").stat().st_size > 1000
    with pytest.raises(TuneError, match="was started with scenario 'quad-joint'"):
        tune.optimize(
            s.replace(weights=dataclasses.replace(s.weights, log=("wbc.com",))),
            out=tmp_path / "straight",
            resume=True,
        )


def test_the_mpc_of_an_evaluation_gets_the_proposed_whole_body_weights(tmp_path, monkeypatch):
    """A short walk BO run in this process: the MPC each evaluation built carries the
    point stored for it, and the stored run records the whole weights."""
    import robots
    import wbc

    real, built = wbc.MPC, []

    def recording_mpc(robot, plan, settings=None):
        mpc = real(robot, plan, settings)
        built.append({"weights": mpc.weights, "iterations": mpc.settings.iterations})
        return mpc

    monkeypatch.setattr(wbc, "MPC", recording_mpc)
    s = tune.PRESETS["s2-nominal-wbc"].replace(
        name="joint-short",
        gait={"velocity": 0.0, "duration": 2.0, "t_start_walk": 0.0, "t_stop_walk": 0.0},
        duration=0.4,
    )
    with cf.ThreadPoolExecutor(max_workers=1) as pool:
        result = tune.optimize(s, out=tmp_path / "run", calls=3, initial_points=3, executor=pool)
    assert len(built) == 3 and len(result.history) == 3
    base = dataclasses.replace(
        wbc.default_weights(robots.load(s.robot)), **tune.G1_PAPER_SPEED_MPC["weights"]
    )
    for record, mpc in zip(result.history, built, strict=True):
        w = record.weights  # as read back from run.sqlite
        assert record.status is tune.EvalStatus.OK, record.message
        assert mpc["weights"] == dataclasses.replace(
            base, com=w["wbc.com"], wrench=w["wbc.wrench"], torque=w["wbc.torque"]
        )
        assert mpc["iterations"] == w["mpc.iterations"]
        assert record.info["wbc_weights"] == dataclasses.asdict(mpc["weights"])
    proposals = [r.weights for r in result.history[1:]]
    assert all(p["wbc.com"] != 1000.0 for p in proposals)  # not the default: a proposal
    # What the database holds, read back raw.
    with sqlite3.connect(tmp_path / "run" / "run.sqlite") as db:
        row = db.execute("SELECT weights FROM evaluations WHERE call = 1").fetchone()
    stored = json.loads(row[0])
    assert stored == result.history[1].weights
    assert stored["wbc.com"] == built[1]["weights"].com


def test_fixed_points_of_a_joint_space_are_checked_and_stored(tmp_path):
    s = _quadratic_joint()
    point = {**s.weights.start_point(), "wbc.com": 3000.0, "mpc.iterations": 2}
    with pytest.raises(TuneError, match=r"points\[0\]\.mpc\.iterations: expected an integer"):
        tune.evaluate_points(s, [{**point, "mpc.iterations": 2.5}], out=tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    result = tune.evaluate_points(s, [point], out=tmp_path / "run")
    assert result.history[0].weights["wbc.com"] == 3000.0
    assert result.history[0].weights["mpc.iterations"] == 2
