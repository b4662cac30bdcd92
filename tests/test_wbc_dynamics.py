"""Contact dynamics of the G1 stages: derivatives against finite differences on the manifold."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
import wbc
from robots import Side
from wbc import ContactSet, ContactStage, CostModel, DynamicsSettings, MultibodyDynamics

SIDES = {
    "double": (Side.LEFT, Side.RIGHT),
    "left": (Side.LEFT,),
    "right": (Side.RIGHT,),
    "none": (),
}


@pytest.fixture(scope="module")
def robot():
    return robots.load("g1")


@pytest.fixture(scope="module")
def dyn(robot):
    return MultibodyDynamics(robot, DynamicsSettings(baumgarte_kp=10.0, baumgarte_kd=50.0))


def _point(robot, dyn, seed):
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([robot.q_standing, np.zeros(robot.nv)])
    x = dyn.state.integrate(x0, 0.1 * rng.standard_normal(dyn.state.ndx))
    u = 5.0 * rng.standard_normal(dyn.nu)
    return x, u


def numeric_jacobian(stage, x, u, h=1e-6):
    """Central differences of f(x ⊕ dx, u + du) ⊖ f(x, u) in the tangent space at f(x, u)."""
    st = stage.state
    data = stage.create_data()
    stage.calc(data, x, u)
    f0 = data.xnext.copy()
    nz = st.ndx + stage.nu
    F = np.zeros((st.ndx, nz))
    for i in range(nz):
        out = []
        for s in (h, -h):
            xi, ui = x, u.copy()
            if i < st.ndx:
                e = np.zeros(st.ndx)
                e[i] = s
                xi = st.integrate(x, e)
            else:
                ui[i - st.ndx] += s
            stage.calc(data, xi, ui)
            out.append(st.difference(f0, data.xnext))
        F[:, i] = (out[0] - out[1]) / (2 * h)
    return F


@pytest.mark.parametrize("contact", list(SIDES))
def test_dynamics_derivatives_match_finite_differences(robot, dyn, contact):
    x, u = _point(robot, dyn, seed=len(contact))
    contacts = ContactSet.at(robot, robot.q_standing, SIDES[contact])
    stage = ContactStage(dyn, CostModel(), contacts, dt=0.01)
    data = stage.create_data()
    stage.calc_diff(data, x, u)
    F = numeric_jacobian(stage, x, u)
    scale = np.abs(F).max()
    assert np.abs(data.Fxu - F).max() < 1e-7 * max(scale, 1.0)
    # calc and calc_diff agree on the next state.
    d2 = stage.create_data()
    stage.calc(d2, x, u)
    np.testing.assert_allclose(d2.xnext, data.xnext, atol=1e-12)


def test_semi_implicit_euler_and_baumgarte(robot, dyn):
    x, u = _point(robot, dyn, seed=7)
    contacts = ContactSet.at(robot, robot.q_standing, SIDES["double"])
    stage = ContactStage(dyn, CostModel(), contacts, dt=0.01)
    data = stage.create_data()
    stage.calc(data, x, u)
    q, v = x[: robot.nq], x[robot.nq :]
    a = dyn.acceleration(q, v, u, contacts).copy()
    np.testing.assert_allclose(data.xnext[robot.nq :], v + 0.01 * a, atol=1e-12)
    np.testing.assert_allclose(
        data.xnext[: robot.nq], pin.integrate(robot.model, q, 0.01 * (v + 0.01 * a)), atol=1e-12
    )
    # Each sole's spatial acceleration obeys a = -Kd v - Kp e (here e from the placements).
    m, d = robot.model, robot.model.createData()
    pin.forwardKinematics(m, d, q, v, a)
    pin.updateFramePlacements(m, d)
    for foot in robot.feet:
        vel = pin.getFrameVelocity(m, d, foot.frame_id, pin.LOCAL).vector
        acc = pin.getFrameAcceleration(m, d, foot.frame_id, pin.LOCAL).vector
        err = pin.log6(contacts.placements[foot.side].actInv(d.oMf[foot.frame_id])).vector
        np.testing.assert_allclose(acc, -50.0 * vel - 10.0 * err, atol=1e-8)


@pytest.mark.parametrize("contact", ["double", "left"])
def test_quasi_static_torques_hold_the_pose(robot, contact):
    dyn = MultibodyDynamics(robot)
    contacts = ContactSet.at(robot, robot.q_standing, SIDES[contact])
    x = np.concatenate([robot.q_standing, np.zeros(robot.nv)])
    u = dyn.quasi_static(x, contacts)
    a = dyn.acceleration(robot.q_standing, np.zeros(robot.nv), u, contacts)
    assert np.abs(a).max() < 1e-8


def test_contact_set_changes_in_place(robot):
    dyn = MultibodyDynamics(robot)
    x, u = _point(robot, dyn, seed=3)
    stage = ContactStage(dyn, CostModel(), ContactSet.none(), dt=0.01)
    data = stage.create_data()
    fly = stage.calc(data, x, u), data.xnext.copy()
    stage.set_contacts(ContactSet.at(robot, robot.q_standing, SIDES["left"]))
    stage.calc(data, x, u)
    left = data.xnext.copy()
    fresh = ContactStage(dyn, CostModel(), ContactSet.at(robot, robot.q_standing, SIDES["left"]))
    fd = fresh.create_data()
    fresh.calc(fd, x, u)
    np.testing.assert_allclose(left, fd.xnext, atol=1e-12)
    assert np.abs(left - fly[1]).max() > 1e-3
    with pytest.raises(wbc.WBCError, match="ContactSet"):
        stage.set_contacts({"left": None})
    with pytest.raises(wbc.WBCError, match=r"robots\.Side"):
        ContactSet({"left": pin.SE3.Identity()})
    with pytest.raises(wbc.WBCError, match="baumgarte_kd"):
        DynamicsSettings(baumgarte_kd=-1.0)


def test_state_integrate_difference_jacobians(robot):
    st = wbc.MultibodyState(robot.model)
    rng = np.random.default_rng(0)
    x0 = st.integrate(
        np.concatenate([robot.q_standing, np.zeros(robot.nv)]), rng.standard_normal(st.ndx)
    )
    x1 = st.integrate(x0, 0.3 * rng.standard_normal(st.ndx))
    dx = st.difference(x0, x1)
    np.testing.assert_allclose(st.difference(x0, st.integrate(x0, dx)), dx, atol=1e-10)
    j0, j1 = st.jdifference(x0, x1)
    h = 1e-6
    for i in range(0, st.ndx, 7):
        e = np.zeros(st.ndx)
        e[i] = h
        n1 = (st.difference(x0, st.integrate(x1, e)) - st.difference(x0, st.integrate(x1, -e))) / (
            2 * h
        )
        n0 = (st.difference(st.integrate(x0, e), x1) - st.difference(st.integrate(x0, -e), x1)) / (
            2 * h
        )
        np.testing.assert_allclose(j1[:, i], n1, atol=1e-6)
        np.testing.assert_allclose(j0[:, i], n0, atol=1e-6)


@pytest.mark.parametrize("yaw", [0.0, 1.2])
@pytest.mark.parametrize("contact", ["none", "right", "double"])
def test_a_known_push_enters_the_predicted_dynamics(robot, contact, yaw):
    # A world-frame force f at the base: the linear momentum balance m c̈ = m g + Σ f_c + f
    # holds with it, for any base orientation; without contact the CoM's acceleration
    # changes by exactly f / m, in contact part of it goes
    # into the soles' reaction.
    dyn = MultibodyDynamics(robot, DynamicsSettings(baumgarte_kp=0.0, baumgarte_kd=50.0))
    x, u = _point(robot, dyn, 4)
    q, v = x[: dyn.nq].copy(), x[dyn.nq :]
    q[3:7] = pin.Quaternion(pin.utils.rpyToMatrix(0.1, -0.05, yaw)).coeffs()
    contacts = ContactSet.at(robot, q, SIDES[contact])
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, q)

    def com_acceleration_and_contact_force():
        a, *_, lam, _, _, _ = dyn.derivatives(q, v, u, contacts)
        total = np.zeros(3)
        for i, side in enumerate(contacts.sides):
            rot = data.oMf[robot.foot(side).frame_id].rotation
            total += rot @ np.asarray(lam)[6 * i : 6 * i + 3]
        pin.centerOfMass(model, data, q, np.zeros_like(v), np.array(a))  # J_com a
        return data.acom[0].copy(), total

    a0 = dyn.acceleration(q, v, u, contacts).copy()
    acc0, fc0 = com_acceleration_and_contact_force()
    force = np.array([8.0, -15.0, 0.0])
    dyn.external_force[:] = force
    acc1, fc1 = com_acceleration_and_contact_force()
    dyn.external_force[:] = 0.0
    assert np.array_equal(dyn.acceleration(q, v, u, contacts), a0)  # zero force: as before
    np.testing.assert_allclose(robot.mass * (acc1 - acc0), force + (fc1 - fc0), atol=1e-6)
    if contact == "none":
        np.testing.assert_allclose(acc1 - acc0, force / robot.mass, atol=1e-9)
