"""Scenarios: presets, TOML round trip, and a clear error for every bad file."""

import dataclasses
import pickle
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import planner
import robots
import sim
import tune
from tune import TuneError

PRESET_NAMES = [
    "s1-nominal",
    "s1-push",
    "s1-noise",
    "s1-slip",
    "s2-nominal",
    "s2-push",
    "s2-slip",
    "s2-push-slip",
    "s3-nominal",
    "s3-push",
    "s3-slip",
    "s3-push-slip",
    "s2-nominal-wbc",
    "s2-random",
    "s2-random-heldout",
]


def test_presets_are_the_papers_cases():
    assert list(tune.PRESETS) == PRESET_NAMES
    push = tune.load_scenario("s2-push")
    assert [p.force for p in push.pushes] == [(50.0, 75.0, 0.0), (-75.0, -65.0, 0.0)]
    assert [p.start for p in push.pushes] == [3.1, 6.1]
    assert all(p.duration == 0.2 for p in push.pushes)
    assert push.friction == 1.0 and push.mu_max == 0.4
    assert push.weights.tuned == ("beta", "gamma")
    assert push.weights.start == {"beta": 1000.0, "gamma": 1000.0}
    assert push.weights.bounds == {"beta": (0.0, 1000.0), "gamma": (0.0, 1000.0)}
    assert push.weights.fixed == {"alpha": 1.0}
    assert tune.PRESETS["s2-slip"].friction == 0.1
    both = tune.PRESETS["s2-push-slip"]
    assert both.friction == 0.15 and both.pushes == push.pushes
    s1 = tune.PRESETS["s1-push"]
    assert s1.pushes[0].force == (0.0, 60.0, 0.0) and s1.pushes[0].start == 4.9
    assert tune.PRESETS["s1-slip"].friction == 0.15
    # s1-nominal's walk under sensor noise only, drawn per episode (the walk's margin).
    noisy = tune.PRESETS["s1-noise"]
    assert noisy.random.sensor_noise.q == 1e-5 and noisy.random.sensor_noise.v == 1e-4
    assert noisy.random.pushes is None and noisy.random.friction is None
    assert noisy.episodes == 8 and noisy.pushes == () and noisy.friction == 1.0
    assert noisy.gait == tune.PRESETS["s1-nominal"].gait
    # On a slippery floor the MPC's contact model takes the floor's μ (the planner does not).
    slip = tune.PRESETS["s1-slip"].controller_settings.weight_overrides
    assert slip["friction"] == slip["torsion_friction"] == 0.15
    assert tune.PRESETS["s2-slip"].controller_settings.weight_overrides["friction"] == 0.1
    assert "friction" not in tune.PRESETS["s2-push"].controller_settings.weight_overrides
    s3 = tune.PRESETS["s3-push-slip"]
    assert len(s3.weights.tuned) == 6
    assert s3.weights.bounds["alpha_x"] == (1.0, 100.0)
    assert s3.weights.bounds["gamma_y"] == (0.0, 1000.0)
    assert s3.weights.start["alpha_y"] == 1.0 and s3.weights.start["beta_x"] == 1000.0
    assert s3.friction == 0.15 and s3.pushes == push.pushes


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_every_preset_makes_a_planner_gait_and_weights(name):
    s = tune.PRESETS[name]
    # Process pools and Dask pickle the scenario (its MPC settings' weight overrides too).
    assert pickle.loads(pickle.dumps(s)) == s
    gait = s.make_gait()
    # The paper's 1.0 m/s on G1's paper-speed setup, the disturbance distributions too.
    assert gait.velocity == 1.0 and gait.duration >= s.duration
    setup = tune.paper_speed("g1")
    assert s.robot == setup.robot and gait.step_duration == 0.35
    cs = s.controller_settings
    assert (cs.horizon, cs.hold_tail, cs.locked_kp) == (0.6, True, 500)
    # (A preset tuning the iterations leaves them to each point.)
    assert cs.iterations == (1 if "mpc.iterations" in s.weights.tuned else 2)
    w = s.weights.to_planner(s.weights.start_point())
    assert w.alpha[0] >= 1.0


def test_per_axis_weights_map_to_planner_pairs():
    space = tune.PRESETS["s3-push"].weights
    point = dict(zip(space.tuned, [2.0, 3.0, 10.0, 20.0, 30.0, 40.0], strict=True))
    w = space.to_planner(point)
    assert w.alpha == (2.0, 3.0) and w.beta == (10.0, 20.0) and w.gamma == (30.0, 40.0)
    two = tune.PRESETS["s2-push"].weights.to_planner({"beta": 5.0, "gamma": 7.0})
    assert two.alpha == (1.0, 1.0) and two.beta == (5.0, 5.0) and two.gamma == (7.0, 7.0)
    with pytest.raises(TuneError, match="outside its bounds"):
        tune.PRESETS["s2-push"].weights.per_axis({"beta": 1001.0, "gamma": 0.0})


@pytest.mark.parametrize("name", ["s2-push-slip", "s3-slip"])
def test_toml_round_trip(tmp_path, name):
    s = tune.PRESETS[name]
    path = tmp_path / "s.toml"
    path.write_text(tune.scenario_to_toml(s))
    assert tune.load_scenario(path) == s


GOOD = """
name = "mine"
duration = 2.0
[[pushes]]
force = [0.0, 10.0, 0.0]
start = 0.5
duration = 0.2
[[pushes]]
force = [0.0, 10.0, 0.0]
start = 1.0
duration = 0.2
[weights]
tuned = ["beta", "gamma"]
bounds = { beta = [0, 1000], gamma = [0, 1000] }
start = { beta = 1000, gamma = 1000 }
fixed = { alpha = 1 }
"""


def _bad(good: str, old: str, new: str) -> str:
    assert old in good
    return good.replace(old, new, 1)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("duration = 2.0", "duraton = 2.0", r"duraton: unknown key \(did you mean 'duration'\?\)"),
        ("duration = 2.0", 'duration = "two"', r"duration: expected a number, got 'two'"),
        ("duration = 2.0", "duration = -2.0", r"duration: must be > 0, got -2"),
        (
            "start = 1.0\nduration = 0.2",
            "start = 1.0\nduration = -0.2",
            r"pushes\[1\]\.duration: must be > 0, got -0.2",
        ),
        ("force = [0.0, 10.0, 0.0]", "force = [0.0, 10.0]", r"pushes\[0\]\.force: expected 3"),
        ("start = 0.5", "start = 0.5\nlnk = 'x'", r"pushes\[0\]\.lnk: unknown key"),
        ("start = 0.5", "start = 5.0", r"pushes\[0\]\.start: 5 s is not within the episode"),
        (
            "start = { beta = 1000",
            "start = { beta = 2000",
            r"weights\.start\.beta: start 2000 is outside the bounds \[0, 1000\]",
        ),
        (
            "beta = [0, 1000]",
            "beta = [10, 5]",
            r"weights\.bounds\.beta: high must exceed low, got \[10, 5\]",
        ),
        ('tuned = ["beta", "gamma"]', 'tuned = ["beta", "gama"]', r"weights\.tuned\[1\]: unknown"),
        ("fixed = { alpha = 1 }", "fixed = { alpha = 1, beta = 2 }", r"weights\.fixed\.beta: is"),
        ("fixed = { alpha = 1 }", "fixed = { beta_x = 1 }", r"weights: .beta. is given both"),
        ('name = "mine"', 'name = "mine"\nbackend = "gazebo"', r"backend: unknown value 'gazebo'"),
        ('name = "mine"', 'name = "mine"\nseed = 1.5', r"seed: expected an integer, got 1.5"),
        (
            "fixed = { alpha = 1 }",
            'fixed = {}\n[objective]\nkind = "x"',
            r"objective\.kind: unknown",
        ),
        ('name = "mine"', "", r"name: missing"),
        ("duration = 2.0", "duration = [", r"not valid TOML"),
    ],
)
def test_bad_scenario_files_name_the_field(tmp_path, old, new, message):
    path = tmp_path / "bad.toml"
    path.write_text(_bad(GOOD, old, new))
    with pytest.raises(TuneError, match=message) as info:
        tune.load_scenario(path)
    assert str(path) in str(info.value)


def test_good_file_and_gait_errors(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    s = tune.load_scenario(path)
    assert s.name == "mine" and len(s.pushes) == 2 and s.weights.start["beta"] == 1000.0
    # A gait table becomes a planner.Gait when the scenario is made: a bad one fails there.
    assert isinstance(s.gait, planner.Gait) and s.make_gait() is s.gait
    with pytest.raises(TuneError, match=r"gait\.velocty: unknown key \(did you mean 'velocity'"):
        s.replace(gait={"velocty": 1.0})
    with pytest.raises(TuneError, match=r"gait: .*t_stop_walk"):
        s.replace(gait={"t_stop_walk": 20.0})
    with pytest.raises(TuneError, match=r"gait\.first_swing: unknown side 'up'; valid: 'left'"):
        s.replace(gait={"first_swing": "up"})
    assert s.replace(gait={"first_swing": "left"}).gait.first_swing.value == "left"
    bad = GOOD.replace("[weights]", "[gait]\nt_stop_walk = 20.0\n\n[weights]", 1)
    assert "[gait]" in bad
    path.write_text(bad)
    with pytest.raises(TuneError, match=r"good\.toml: gait: .*t_stop_walk"):
        tune.load_scenario(path)


def test_unknown_preset_lists_the_presets():
    with pytest.raises(TuneError, match=r"unknown scenario 's2-psh' \(did you mean 's2-push'\?\)"):
        tune.load_scenario("s2-psh")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tune.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_scenarios_lists_every_preset_and_prints_toml(tmp_path):
    out = _cli("scenarios")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == PRESET_NAMES
    assert all(len(line.split(None, 1)[1]) > 10 for line in lines)
    toml = _cli("scenarios", "--toml", "s3-push")
    assert toml.returncode == 0
    (tmp_path / "s.toml").write_text(toml.stdout)
    assert tune.load_scenario(tmp_path / "s.toml") == tune.PRESETS["s3-push"]
    bad = _cli("tune", "nope", "--out", str(tmp_path / "r"))
    assert bad.returncode == 2
    assert "unknown scenario 'nope'" in bad.stderr and "s2-push" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ("iterations = 0", "controller_settings: MPC iterations must be an integer >= 1"),
        ("iteratons = 2",
         "controller_settings.iteratons: unknown key (did you mean 'iterations'?)"),
        ("weights = { wrnch = 2.0 }", "controller_settings.weights.wrnch: unknown key"),
    ],
)
def test_a_bad_controller_setting_fails_at_load_and_writes_nothing(tmp_path, settings, message):
    # Before, the objective caught the error in every evaluation and scored it as a fall:
    # the run exited 0 with "best cost 581.273" on garbage.
    toml = tmp_path / "bad.toml"
    toml.write_text(
        f'name = "bad"\nduration = 1.0\ncalls = 1\n[controller_settings]\n{settings}\n'
    )
    with pytest.raises(tune.TuneError, match=re.escape(message)):
        tune.load_scenario(toml)
    out = _cli("tune", str(toml), "--out", str(tmp_path / "run"))
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run").exists()


def test_a_whole_body_weights_table_overrides_the_robot_defaults(tmp_path):
    import wbc
    from tune._walk import _controller

    toml = tmp_path / "w.toml"
    toml.write_text(
        'name = "w"\nduration = 1.0\ncalls = 1\n[controller_settings]\niterations = 2\n'
        "[controller_settings.weights]\nwrench = 2.5\n"
    )
    scenario = tune.load_scenario(toml)
    robot = robots.load("g1")
    plan = planner.plan(robot, planner.Gait(velocity=0.0, duration=1.9, t_start_walk=0.0,
                                            t_stop_walk=0.0, initial_double_support=1.0),
                        planner.Weights.uniform(1.0))
    mpc = _controller(scenario.controller, robot, plan, scenario.controller_settings)
    assert mpc.settings.iterations == 2
    assert mpc.weights.wrench == 2.5
    assert mpc.weights.torque == wbc.default_weights(robot).torque


def test_the_documented_example_loads_with_every_key(tmp_path):
    doc = (Path(__file__).resolve().parent.parent / "docs" / "scenario.md").read_text()
    block = doc.split("<!-- scenario-example -->", 1)[1]
    text = re.search(r"```toml\n(.*?)```", block, flags=re.S).group(1)
    path = tmp_path / "example.toml"
    path.write_text(text)
    s = tune.load_scenario(path)
    data = tomllib.loads(text)
    # Every key of the file reached the scenario (none is silently a default).
    assert set(data) - {"lambda"} <= {f.name for f in dataclasses.fields(s)} | {"lambda"}
    assert (s.name, s.robot, s.duration, s.friction, s.backend) == (
        "my-push", "g1", 4.0, 0.8, sim.BackendKind.PYBULLET
    )
    assert (s.lambda_, s.fall_threshold, s.episodes, s.safe, s.objective.aggregate) == (
        1000.0, 0.1, 2, 0.3, "cvar:0.5"
    )
    assert s.pushes == (sim.Push(force=(0.0, 20.0, 0.0), start=2.0, duration=0.2,
                                 link="torso_link"),)
    gait = s.make_gait()
    assert (gait.velocity, gait.t_start_walk, gait.first_swing.value) == (0.4, 1.0, "right")
    assert dict(s.controller_settings.weight_overrides) == {"joint_limits": 0.0}
    assert s.random.pushes.force == (10.0, 30.0) and s.random.sensor_noise.v == 0.01
    assert s.weights.tuned == ("beta", "gamma") and s.weights.fixed == {"alpha": 1.0}
    # And the table of keys names every top-level key a scenario file takes.
    table = doc.split("## The keys", 1)[1]
    for key in data:
        assert f"`{key}`" in table or f"`[{key}]`" in table or f"`[[{key}]]`" in table, key


def test_plan_and_walk_default_to_the_same_speed():
    import tune.cli

    parser = tune.cli.build_parser()
    plan = parser.parse_args(["plan", "--out", "x"])
    walk = parser.parse_args(["walk"])
    bench = parser.parse_args(["bench", "mpc"])
    assert plan.velocity == walk.velocity == bench.velocity == 0.5


def test_controller_settings_are_the_mpcs_own_type_and_write_back_what_was_set(tmp_path):
    import wbc

    toml = tmp_path / "c.toml"
    toml.write_text(
        'name = "c"\nduration = 1.0\ncalls = 1\n[controller_settings]\niterations = 3\n'
        "multiple_shooting = true\nhorizon = 0.8\n[controller_settings.weights]\n"
        "wrench = 1.0\njoint_limits = 1e4\n"
    )
    s = tune.load_scenario(toml)
    cs = s.controller_settings
    assert isinstance(cs, wbc.MPCSettings)
    assert (cs.iterations, cs.multiple_shooting, cs.horizon) == (3, True, 0.8)
    assert dict(cs.weight_overrides) == {"wrench": 1.0, "joint_limits": 1e4}
    table = s.to_dict()["controller_settings"]
    assert table == {"horizon": 0.8, "iterations": 3, "multiple_shooting": True,
                     "weights": {"wrench": 1.0, "joint_limits": 1e4}}
    again = tmp_path / "again.toml"
    again.write_text(tune.scenario_to_toml(s))
    assert tune.load_scenario(again).controller_settings == cs
    # The presets write the paper-speed MPC's table; the defaults an empty one; the PD
    # controller holds none.
    assert tune.PRESETS["s2-nominal"].to_dict()["controller_settings"] == tune.G1_PAPER_SPEED_MPC
    assert tune.PRESETS["s2-random"].to_dict()["controller_settings"] == tune.G1_PAPER_SPEED_MPC
    assert tune.Scenario(name="d", duration=1.0).to_dict()["controller_settings"] == {}
    assert tune.Scenario(name="pd", duration=1.0, controller="pd").controller_settings is None
    # A Python caller may give the type itself.
    given = wbc.MPCSettings(iterations=2)
    typed = tune.Scenario(name="t", duration=1.0, controller_settings=given)
    assert typed.controller_settings is given


def test_mpc_weight_overrides_name_a_bad_field_and_the_valid_ones():
    import wbc

    with pytest.raises(wbc.WBCError, match=r"unknown whole-body weight 'wrnch'; valid: .*wrench"):
        wbc.MPCSettings(weight_overrides={"wrnch": 1.0})
    with pytest.raises(wbc.WBCError, match="wrench must be finite and >= 0"):
        wbc.MPCSettings(weight_overrides={"wrench": -1.0})
