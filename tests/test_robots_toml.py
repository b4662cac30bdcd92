"""A robot described by a TOML file: loads like a built-in one, and works everywhere one does."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robots
import tune
import wbc
from robots import RobotError
from tune import cli

EXAMPLE = robots.EXAMPLES_DIR / "talos.toml"


def _same_robot(a, b):
    assert a.name == b.name
    assert a.mass == b.mass and a.com_height == b.com_height
    assert a.joint_names == b.joint_names and a.nq == b.nq
    np.testing.assert_array_equal(a.q_standing, b.q_standing)
    np.testing.assert_array_equal(a.effort_limit, b.effort_limit)
    assert a.torso_frame == b.torso_frame and a.base_frame == b.base_frame
    for fa, fb in zip(a.feet, b.feet, strict=True):
        assert (fa.side, fa.frame, fa.parent_link, fa.length, fa.width, fa.joint_id) == (
            fb.side, fb.frame, fb.parent_link, fb.length, fb.width, fb.joint_id
        )
        np.testing.assert_array_equal(fa.placement_in_joint.homogeneous,
                                      fb.placement_in_joint.homogeneous)


def test_the_shipped_talos_file_is_the_builtin_talos():
    assert EXAMPLE.is_file()  # shipped inside the robots package
    robot = robots.load(EXAMPLE)
    talos = robots.load("talos")
    assert robot is not talos
    _same_robot(robot, talos)
    # Its locked joints are the ones the MPC locks on the built-in Talos by default.
    assert robot.mpc_locked_joints == wbc.default_locked_joints(talos)
    assert talos.mpc_locked_joints is None
    # Cached per file, whichever way the path is written.
    assert robots.load(str(EXAMPLE)) is robot
    assert robots.resolve_name(EXAMPLE) == str(EXAMPLE.resolve())
    assert robots.resolve_name("TALOS") == "talos"


def test_a_file_with_relative_urdf_and_a_joint_table_is_the_builtin_g1(tmp_path):
    g1 = robots.load("g1")
    (tmp_path / "sub").mkdir()
    urdf = os.path.relpath(g1.urdf_path, tmp_path / "sub")
    angles = {f"{s}_{j}": a for s in ("left", "right") for j, a in (
        ("hip_pitch_joint", -0.3), ("knee_joint", 0.6), ("ankle_pitch_joint", -0.3),
        ("elbow_joint", 0.3))}
    angles |= {"left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2}
    sole = "offset = [0.035, 0.0, -0.035]\nlength = 0.17\nwidth = 0.05\n"
    path = tmp_path / "sub" / "g1.toml"
    path.write_text(
        f'name = "g1"\nurdf = "{urdf}"\ntorso_frame = "torso_link"\n'
        f'[standing]\n' + "".join(f"{k} = {v}\n" for k, v in angles.items())
        + f'[left_sole]\nframe = "left_ankle_roll_link"\n{sole}'
        + f'[right_sole]\nframe = "right_ankle_roll_link"\n{sole}'
    )
    robot = robots.load(path)
    _same_robot(robot, g1)
    assert robot.mpc_locked_joints is None
    assert wbc.default_weights(robot) == wbc.MPC_WEIGHTS


_GOOD = EXAMPLE.read_text()


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: 'colour = "red"\n' + t, r"colour: unknown field; valid fields: name, urdf"),
        (lambda t: t.replace('torso_frame = "torso_2_link"\n', ""),
         r"torso_frame: missing \(required: urdf, torso_frame, left_sole, right_sole\)"),
        (lambda t: t.replace("length = 0.20  # [m], along the foot", "length = -0.2"),
         r"left_sole.length: must be > 0 m, got -0.2"),
        (lambda t: t.replace("width = 0.11  # [m]", 'width = "wide"'),
         r"left_sole.width: expected a finite number, got 'wide'"),
        (lambda t: t.replace('frame = "right_sole_link"', 'frame = "right_sole_lnk"'),
         r"right sole parent: frame 'right_sole_lnk' does not exist.*close matches: "
         r"right_sole_link"),
        (lambda t: t.replace('"head_2_joint",', '"neck_joint",'),
         r"locked_joints: 'neck_joint' not actuated joints of talos_reduced.urdf; valid: "
         r"leg_left_1_joint"),
        (lambda t: t.replace("talos_reduced.urdf", "talos_nope.urdf"),
         r"urdf: package://.*talos_nope.urdf is in none of the package directories"),
        (lambda t: t.replace('standing = "half_sitting"', 'standing = "crouch"'),
         r"SRDF talos.srdf has no configuration 'crouch'; it has: half_sitting"),
        (lambda t: t.replace("[left_sole]", "[left_sole]\nheel = 1"),
         r"left_sole.heel: unknown field; valid fields: frame, offset, length, width"),
        (lambda t: t.replace('name = "talos"', "name = ["), r"not valid TOML"),
    ],
)
def test_a_bad_file_names_the_file_the_field_and_the_valid_choices(tmp_path, edit, match):
    path = tmp_path / "bad.toml"
    path.write_text(edit(_GOOD))
    with pytest.raises(RobotError, match=match) as info:
        robots.load(path)
    assert str(path) in str(info.value)


def test_missing_file_and_unknown_name():
    with pytest.raises(RobotError, match=r"robot file not found: .*nowhere.toml"):
        robots.load("nowhere.toml")
    with pytest.raises(RobotError, match=r"unknown robot 'h1'; known robots: g1, talos, or a "
                       r"robot TOML file"):
        robots.load("h1")


def _cli(*args, capsys):
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as e:  # argparse's own errors
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_bad_robot_file_exits_2_naming_file_and_field(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(_GOOD.replace("length = 0.20  # [m], along the foot", "length = 0"))
    out = ["--out", tmp_path / "x"]
    for command in (["walk", *out], ["plan", *out], ["bench", "sim"],
                    ["evaluate", "--scenario", "s2-nominal", "--episodes", "1"]):
        code, _, err = _cli(*command, "--robot", bad, capsys=capsys)
        assert code == 2, command
        assert f"{bad}: left_sole.length: must be > 0 m" in err, err
        assert "Traceback" not in err
    code, _, err = _cli("tune", "s2-nominal", "--robot", tmp_path / "nope.toml", "--out",
                        tmp_path / "x", capsys=capsys)
    assert code == 2 and "bad --robot" in err and "robot file not found" in err
    code, _, err = _cli("reproduce", "--robot", "h1", "--out", tmp_path / "x", capsys=capsys)
    assert code == 2 and "valid: g1, talos, or a robot TOML file" in err
    assert not (tmp_path / "x").exists()


def test_cli_plans_and_walks_the_toml_talos(tmp_path, capsys):
    code, out, _ = _cli("plan", "--robot", EXAMPLE, "--velocity", 0.3, "--duration", 4,
                        "--out", tmp_path / "plan", "--json", capsys=capsys)
    assert code == 0
    summary = json.loads(out)
    builtin = json.loads((_cli("plan", "--robot", "talos", "--velocity", 0.3, "--duration", 4,
                               "--out", tmp_path / "plan2", "--json", capsys=capsys))[1])
    assert summary["robot"] == "talos" and summary["steps"] == builtin["steps"]
    # The same QP (to rounding: the README's "Reproducibility of walk evaluations").
    assert summary["peak_rcof"] == pytest.approx(builtin["peak_rcof"], rel=1e-9)
    code, out, err = _cli("walk", "--robot", EXAMPLE, "--duration", 2, "--beta", 70, "--gamma",
                          30, "--no-figures", "--out", tmp_path / "walk", "--json",
                          capsys=capsys)
    assert code == 0, err
    walk = json.loads(out)
    assert walk["robot"] == "talos" and not walk["fell"] and walk["duration"] == 2.0
    assert walk["final_com_height"] == pytest.approx(robots.load("talos").com_height, abs=0.02)


def test_a_scenario_names_a_robot_file_relative_to_itself(tmp_path, capsys):
    d = tmp_path / "scenarios"
    (d / "robots").mkdir(parents=True)
    (d / "robots" / "my_talos.toml").write_text(_GOOD)
    scenario_file = d / "stand.toml"
    scenario_file.write_text(
        'name = "stand"\nrobot = "robots/my_talos.toml"\nduration = 0.3\ncontroller = "pd"\n'
    )
    scenario = tune.load_scenario(scenario_file)
    assert scenario.robot == str((d / "robots" / "my_talos.toml").resolve())
    # Written back and read again (from anywhere) it is the same scenario.
    again = tmp_path / "again.toml"
    again.write_text(tune.scenario_to_toml(scenario))
    assert tune.load_scenario(again) == scenario
    # evaluate runs it (the robot loaded from the file, by path, in the episode).
    code, out, err = _cli("evaluate", "--scenario", scenario_file, "--episodes", 1, "--beta", 0,
                          "--gamma", 0, "--json", capsys=capsys)
    assert code == 0, err
    assert json.loads(out)["robot"] == scenario.robot
    # A missing robot file fails at load, naming the scenario and the field.
    scenario_file.write_text('name = "s"\nrobot = "robots/nope.toml"\nduration = 1.0\n')
    with pytest.raises(tune.TuneError, match=r"stand.toml: robot: robot file not found"):
        tune.load_scenario(scenario_file)


def test_transfer_reproduce_and_replay_take_a_robot_file(tmp_path):
    from tune._evaluate import resolve_target
    from tune._reproduce import ReproduceSettings

    scenario = tune.PRESETS["s2-nominal"]
    assert resolve_target(scenario, str(EXAMPLE)).robot == str(EXAMPLE.resolve())
    assert ReproduceSettings(robot=str(EXAMPLE)).robot == str(EXAMPLE)
    with pytest.raises(tune.TuneError, match="robot file not found"):
        ReproduceSettings(robot=str(tmp_path / "nope.toml"))
    robot = robots.load(EXAMPLE)
    trace = {"t": np.array([0.0, 0.1]), "q": np.stack([robot.q_standing] * 2)}
    html = tune.write_replay_html(str(EXAMPLE), trace, tmp_path / "replay.html")
    text = html.read_text()
    assert "animation" in text and html.stat().st_size > 1e6  # Talos's meshes inside


def test_the_example_ships_with_the_installed_package(tmp_path):
    # From another directory, by the package's own path (what an installed copy finds).
    code = "import robots; print(robots.load(robots.EXAMPLES_DIR / 'talos.toml').nq)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, check=True)
    assert out.stdout.strip() == "39"
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert 'robots = ["examples/*.toml"]' in pyproject


def test_the_files_locked_joints_reach_the_mpc_of_every_walk(tmp_path):
    import dataclasses

    import planner
    from tune._scenario import ControllerKind
    from tune._walk import _controller, robot_mpc_settings

    path = tmp_path / "talos_head.toml"
    start = _GOOD.index("locked_joints = [")
    end = _GOOD.index("]", start) + 1
    path.write_text(_GOOD[:start] + 'locked_joints = ["head_1_joint", "head_2_joint"]'
                    + _GOOD[end:])
    robot = robots.load(path)
    settings = wbc.MPCSettings()
    assert robot_mpc_settings(robot, settings).locked_joints == ("head_1_joint", "head_2_joint")
    explicit = dataclasses.replace(settings, locked_joints=("head_1_joint",))
    assert robot_mpc_settings(robot, explicit) is explicit  # the settings' own choice wins
    assert robot_mpc_settings(robots.load("talos"), settings) is settings  # built-in: as given
    gait = planner.Gait(velocity=0.0, duration=2.0, t_start_walk=0.0, t_stop_walk=0.0)
    plan = planner.plan(robot, gait, planner.Weights.uniform(alpha=1.0, beta=0.0, gamma=0.0))
    mpc = _controller(ControllerKind.MPC, robot, plan, {})
    assert mpc.robot.locked_joints == ("head_1_joint", "head_2_joint")
    assert mpc.robot.nu == robot.nu - 2
