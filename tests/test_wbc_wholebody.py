"""The paper's whole-body cost on a contact schedule: double support, left stance, double."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import robots
import wbc
from robots import Side


@pytest.fixture(scope="module")
def robot():
    return robots.load("g1")


def test_whole_body_stage_derivatives_single_stance(robot):
    """Every paper term (and the wrench penalty, active) in one stage, against FD."""
    dyn = wbc.MultibodyDynamics(robot)
    weights = wbc.WholeBodyWeights(wrench=1.0, state=0.1, control=1e-3, friction=0.05)
    stage = wbc.ContactStage(
        dyn,
        wbc.whole_body_costs(dyn, weights),
        wbc.ContactSet.at(robot, robot.q_standing, [Side.LEFT]),
        dt=0.01,
    )
    rng = np.random.default_rng(5)
    st = dyn.state
    x = st.integrate(
        np.concatenate([robot.q_standing, np.zeros(robot.nv)]), 0.05 * rng.standard_normal(st.ndx)
    )
    u = dyn.quasi_static(x, stage.contacts) + rng.standard_normal(dyn.nu)
    data = stage.create_data()
    stage.calc_diff(data, x, u)
    kin = data.dynamics.kinematics  # the knot's own
    assert kin.contact_sides == (Side.LEFT,)
    assert data.costs.values[stage.costs.terms.index(stage.costs["left_wrench"])] > 0
    d2 = stage.create_data()
    h = 1e-6
    nz = st.ndx + dyn.nu
    g = np.zeros(nz)
    for i in range(nz):
        if i < st.ndx:
            e = np.zeros(st.ndx)
            e[i] = h
            cp, cm = stage.calc(d2, st.integrate(x, e), u), stage.calc(d2, st.integrate(x, -e), u)
        else:
            du = np.zeros(dyn.nu)
            du[i - st.ndx] = h
            cp, cm = stage.calc(d2, x, u + du), stage.calc(d2, x, u - du)
        g[i] = (cp - cm) / (2 * h)
    np.testing.assert_allclose(data.Lz, g, atol=1e-5 * max(1.0, np.abs(g).max()))
    assert np.linalg.eigvalsh(data.Lzz).min() > -1e-8


def test_contact_schedule_swing_foot_tracking(robot):
    dyn = wbc.MultibodyDynamics(robot)
    horizon = 20
    both = wbc.ContactSet.at(robot, robot.q_standing, [Side.LEFT, Side.RIGHT])
    left = wbc.ContactSet.at(robot, robot.q_standing, [Side.LEFT])
    schedule = [both if t < 4 or t >= 16 else left for t in range(horizon)]
    weights = wbc.WholeBodyWeights()
    running = [
        wbc.ContactStage(dyn, wbc.whole_body_costs(dyn, weights), c, dt=0.01) for c in schedule
    ]
    terminal = wbc.ContactStage(
        dyn, wbc.whole_body_costs(dyn, weights, terminal=True), both, terminal=True
    )
    x0 = np.concatenate([robot.q_standing, np.zeros(robot.nv)])
    problem = wbc.Problem(x0, running, terminal)
    right0 = robot.sole_placements(robot.q_standing)[Side.RIGHT].translation
    com0 = robot.com(robot.q_standing)
    for t, stage in enumerate([*running, terminal]):
        lift = 0.03 * np.sin(np.pi * (t - 4) / 12) if 4 <= t < 16 else 0.0
        wbc.set_references(
            stage.costs,
            com=np.add(com0, [0.0, 0.02, 0.0]),
            foot_positions={Side.RIGHT: np.add(right0, [0.0, 0.0, lift])},
        )
    us0 = np.array([dyn.quasi_static(x0, c) for c in schedule])
    res = wbc.solve(problem, us_init=us0, settings=wbc.SolverSettings(max_iterations=15))
    assert res.cost < 0.4 * res.costs[0]
    assert np.all(res.us >= res.u_lower) and np.all(res.us <= res.u_upper)
    kin = dyn.kinematics.data
    import pinocchio as pin

    pin.framesForwardKinematics(robot.model, kin, res.xs[10, : robot.nq])
    z_swing = kin.oMf[robot.feet[1].frame_id].translation[2]
    assert 0.015 < z_swing < 0.045  # reference at knot 10: 0.03 * sin(pi/2) = 3 cm
    # Changing the schedule or a weight in place needs no rebuild.
    running[5].set_contacts(both)
    running[0].costs["torque"].weight = 0.0
    res2 = wbc.solve(problem, wbc.shift(res), settings=wbc.SolverSettings(max_iterations=1))
    assert np.isfinite(res2.cost) and res2.iterations == 1


def test_weights_are_validated():
    with pytest.raises(wbc.WBCError, match="com_velocity"):
        wbc.WholeBodyWeights(com_velocity=-1.0)
    with pytest.raises(wbc.WBCError, match="friction"):
        wbc.WholeBodyWeights(friction=0.0)
    w = dataclasses.replace(wbc.WholeBodyWeights(), com=5.0)
    assert w.com == 5.0


def _random_state(robot, seed):
    """The dynamics and a random state 0.3 away from standing, its (q, v), a zero control."""
    dyn = wbc.MultibodyDynamics(robot)
    rng = np.random.default_rng(seed)
    st = dyn.state
    x = st.integrate(
        np.concatenate([robot.q_standing, np.zeros(robot.nv)]), 0.3 * rng.standard_normal(st.ndx)
    )
    return dyn, x, x[: robot.nq], x[robot.nq :], np.zeros(dyn.nu)


def _term_value(robot, dyn, weights, sides, x, u, name):
    """The value of cost term ``name`` at (x, u) in a stage standing on ``sides``."""
    contacts = wbc.ContactSet.at(robot, robot.q_standing, sides)
    stage = wbc.ContactStage(dyn, wbc.whole_body_costs(dyn, weights), contacts, dt=0.01)
    data = stage.create_data()
    stage.calc(data, x, u)
    return data.costs.values[stage.costs.terms.index(stage.costs[name])]


def test_the_vertical_foot_velocity_weight_prices_the_z_component_alone(robot):
    # foot_vertical_velocity is added on v_z only: 0.5 (w + w_z) v_z² + 0.5 w (v_x² + v_y²)
    # for each foot's sole-frame linear velocity (world-aligned), and without it the term
    # is the plain quadratic of before.
    import pinocchio as pin

    dyn, x, q, v, u = _random_state(robot, 4)
    data_pin = robot.model.createData()
    pin.forwardKinematics(robot.model, data_pin, q, v)
    pin.updateFramePlacements(robot.model, data_pin)
    foot = robot.foot(Side.LEFT)
    vel = pin.getFrameVelocity(robot.model, data_pin, foot.frame_id,
                               pin.LOCAL_WORLD_ALIGNED).linear
    assert abs(vel[2]) > 0.05 and abs(vel[0]) > 0.05  # both parts matter
    for w, wz in ((10.0, 90.0), (0.0, 30.0), (10.0, 0.0)):
        weights = wbc.WholeBodyWeights(foot_velocity=w, foot_vertical_velocity=wz)
        value = _term_value(robot, dyn, weights, [Side.RIGHT], x, u, "left_foot_velocity")
        expected = 0.5 * ((w + wz) * vel[2] ** 2 + w * (vel[0] ** 2 + vel[1] ** 2))
        np.testing.assert_allclose(value, expected, rtol=1e-9)


def test_the_roll_weight_of_the_angular_momentum_prices_its_world_x_component_alone(robot):
    # angular_momentum_x is added on L_x only: 0.5 (w + w_x) L_x² + 0.5 w (L_y² + L_z²).
    import pinocchio as pin

    dyn, x, q, v, u = _random_state(robot, 3)
    L = pin.computeCentroidalMomentum(robot.model, robot.model.createData(), q, v).angular
    assert abs(L[0]) > 0.1 and abs(L[1]) > 0.1  # both parts matter
    for w, wx in ((2.0, 3.0), (0.0, 3.0), (2.0, 0.0)):
        weights = wbc.WholeBodyWeights(angular_momentum=w, angular_momentum_x=wx)
        value = _term_value(robot, dyn, weights, [Side.LEFT, Side.RIGHT], x, u,
                            "angular_momentum")
        expected = 0.5 * ((w + wx) * L[0] ** 2 + w * (L[1] ** 2 + L[2] ** 2))
        np.testing.assert_allclose(value, expected, rtol=1e-9)
