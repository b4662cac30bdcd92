"""`wbc.default_weights` scales from the robot's own mass and height, with G1's as constants."""

import types

import pytest

import robots
import wbc
from wbc import _mpc


def test_reference_constants_are_g1s_to_the_bit():
    g1 = robots.load("g1")
    assert _mpc._REFERENCE_MASS == g1.mass
    assert _mpc._REFERENCE_COM_HEIGHT == g1.com_height
    assert wbc.default_weights(g1) == wbc.MPC_WEIGHTS  # G1's weights unchanged, exactly


def test_no_robot_is_loaded_to_size_the_weights(monkeypatch):
    talos = robots.load("talos")

    def no_load(*args, **kwargs):
        raise AssertionError(f"default_weights loaded a robot: {args}")

    monkeypatch.setattr(robots, "load", no_load)
    monkeypatch.setattr(robots._builtin, "_load_cached", no_load)
    w = wbc.default_weights(talos)
    # The closed form with G1's constants: 90.3 kg, 0.877 m against 33.3 kg, 0.679 m.
    weight = talos.mass / 33.34114202
    moment = weight * talos.com_height / 0.6792725320628171
    assert w.torque == pytest.approx(wbc.MPC_WEIGHTS.torque / moment**2, rel=1e-15)
    assert w.wrench == pytest.approx(wbc.MPC_WEIGHTS.wrench / weight**2, rel=1e-15)
    assert w.wrench < wbc.MPC_WEIGHTS.wrench / 7  # 2.7 times heavier
    # Anything with a mass and a CoM height will do: twice G1's mass, same height.
    double = types.SimpleNamespace(mass=2 * 33.34114202, com_height=0.6792725320628171)
    w2 = wbc.default_weights(double)
    assert w2.wrench == pytest.approx(wbc.MPC_WEIGHTS.wrench / 4, rel=1e-15)
    assert w2.torque == pytest.approx(wbc.MPC_WEIGHTS.torque / 4, rel=1e-15)
    assert w2.com == wbc.MPC_WEIGHTS.com
