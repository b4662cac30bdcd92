"""Loading the built-in humanoids and every error path of `robots`."""

import re
import shutil

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots import RobotError, Side, SoleSpec


@pytest.mark.parametrize(
    ("name", "nq", "mass", "com_height"),
    [("g1", 36, 33.3, 0.68), ("talos", 39, 90.3, 0.88)],
)
def test_builtin_robot_stands_on_both_soles(name, nq, mass, com_height):
    robot = robots.load(name)
    assert robot.nq == nq
    assert robot.nu == robot.nv - 6 == len(robot.joint_names) == robot.effort_limit.size
    assert robot.mass == pytest.approx(mass, abs=0.1)
    assert robot.com_height == pytest.approx(com_height, abs=0.01)
    placements = robot.sole_placements(robot.q_standing)
    for side in Side:
        sole = placements[side]
        assert abs(sole.translation[2]) < 1e-9
        np.testing.assert_allclose(sole.rotation[:, 2], [0, 0, 1], atol=5e-3)  # Talos: 0.1 deg
    assert placements[Side.LEFT].translation[1] > placements[Side.RIGHT].translation[1]
    # CoM above the support polygon, between the feet.
    com = robot.com(robot.q_standing)
    assert abs(com[0]) < robot.foot("left").length / 2
    assert abs(com[1]) < placements[Side.LEFT].translation[1]
    assert np.all(robot.effort_limit > 0)
    assert robot.model.existFrame(robot.torso_frame)


def test_g1_is_default_and_bends_knees():
    robot = robots.load()
    assert robot.name == "g1"
    knee = robot.model.joints[robot.model.getJointId("left_knee_joint")].idx_q
    assert robot.q_standing[knee] == pytest.approx(0.6)
    foot = robot.foot("left")
    assert (foot.length, foot.width) == (0.17, 0.05)
    assert foot.parent_link == "left_ankle_roll_link"


def test_robot_is_immutable():
    robot = robots.load("g1")
    with pytest.raises(ValueError):
        robot.q_standing[0] = 1.0
    with pytest.raises(AttributeError):
        robot.mass = 1.0


def test_unknown_robot_lists_known_ones():
    with pytest.raises(RobotError, match=r"unknown robot 'atlas'.*g1, talos"):
        robots.load("atlas")


def _g1_args():
    g1 = robots.load("g1")
    sole = dict(offset=(0.035, 0.0, -0.035), length=0.17, width=0.05)
    return g1, dict(
        package_dirs=[robots.share_dir()],
        left_sole=SoleSpec(parent_frame="left_ankle_roll_link", **sole),
        right_sole=SoleSpec(parent_frame="right_ankle_roll_link", **sole),
        torso_frame="torso_link",
        standing={"left_knee_joint": 0.4, "right_knee_joint": 0.4,
                  "left_hip_pitch_joint": -0.2, "right_hip_pitch_joint": -0.2,
                  "left_ankle_pitch_joint": -0.2, "right_ankle_pitch_joint": -0.2},
    )


def test_from_urdf_loads_any_humanoid():
    g1, kwargs = _g1_args()
    robot = robots.from_urdf(g1.urdf_path, name="mine", **kwargs)
    assert robot.name == "mine"
    assert robot.com_height > g1.com_height  # straighter knees stand taller


def test_missing_urdf():
    _, kwargs = _g1_args()
    with pytest.raises(RobotError, match=re.escape("URDF not found: /nonexistent.urdf")):
        robots.from_urdf("/nonexistent.urdf", **kwargs)


def test_missing_mesh_directory(tmp_path):
    g1, kwargs = _g1_args()
    with pytest.raises(RobotError, match="package directory not found"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "package_dirs": [tmp_path / "nope"]})
    with pytest.raises(RobotError, match=r"mesh package://.*does not resolve"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "package_dirs": [tmp_path]})
    # A URDF copied away from its relative meshes.
    urdf = tmp_path / "g1.urdf"
    shutil.copy(g1.urdf_path, urdf)
    text = urdf.read_text().replace("package://example-robot-data/robots/g1_description/", "../")
    urdf.write_text(text)
    with pytest.raises(RobotError, match=r"mesh \.\./meshes/.* not found"):
        robots.from_urdf(urdf, **kwargs)


def test_unknown_frames_suggest_close_matches():
    g1, kwargs = _g1_args()
    bad = SoleSpec(parent_frame="left_ankle_rol_link", length=0.17, width=0.05)
    with pytest.raises(
        RobotError, match=r"'left_ankle_rol_link' does not exist.*left_ankle_roll_link"
    ):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "left_sole": bad})
    with pytest.raises(RobotError, match=r"'torso' does not exist.*torso_link"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "torso_frame": "torso"})
    with pytest.raises(RobotError, match=r"joint 'left_knee' does not exist.*left_knee_joint"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "standing": {"left_knee": 0.3}})


def test_standing_pose_must_put_both_soles_on_ground():
    g1, kwargs = _g1_args()
    with pytest.raises(RobotError, match="both soles on the ground"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "standing": {
            "left_knee_joint": 0.8, "left_hip_pitch_joint": -0.4, "left_ankle_pitch_joint": -0.4}})
    with pytest.raises(RobotError, match="from flat"):
        robots.from_urdf(g1.urdf_path, **{**kwargs, "standing": {"left_ankle_pitch_joint": 0.3,
                                                                  "right_ankle_pitch_joint": 0.3}})


def test_bad_sole_and_srdf():
    with pytest.raises(RobotError, match="must be positive"):
        SoleSpec(parent_frame="x", length=0.0, width=0.05)
    talos = robots.load("talos")
    srdf = robots.share_dir() / "example-robot-data/robots/talos_data/srdf/talos.srdf"
    sole = SoleSpec(parent_frame="left_sole_link", length=0.2, width=0.1)
    sole_r = SoleSpec(parent_frame="right_sole_link", length=0.2, width=0.1)
    common = dict(package_dirs=[robots.share_dir()], left_sole=sole, right_sole=sole_r,
                  torso_frame="torso_2_link")
    with pytest.raises(RobotError, match=r"no configuration 'crouch'.*half_sitting"):
        robots.from_urdf(talos.urdf_path, standing="crouch", srdf_path=srdf, **common)
    with pytest.raises(RobotError, match="give srdf_path"):
        robots.from_urdf(talos.urdf_path, standing="half_sitting", **common)


def test_sole_frame_matches_reference_placement():
    robot = robots.load("g1")
    data = robot.create_data()
    pin.framesForwardKinematics(robot.model, data, robot.q_standing)
    ankle = data.oMf[robot.model.getFrameId("left_ankle_roll_link")]
    sole = data.oMf[robot.foot(Side.LEFT).frame_id]
    np.testing.assert_allclose(ankle.actInv(sole.translation), [0.035, 0, -0.035], atol=1e-12)
