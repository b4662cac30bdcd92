"""Cost terms: activations and every residual's Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

import robots
import wbc
from robots import Side
from wbc import (
    ContactSet,
    ContactStage,
    CostModel,
    CostTerm,
    MultibodyDynamics,
    Quadratic,
    SmoothAbs,
)


@pytest.mark.parametrize(
    "activation",
    [
        Quadratic(),
        Quadratic(np.array([1.0, 2.0, 0.5])),
        SmoothAbs(0.1),
        SmoothAbs(0.3, np.array([1.0, 3.0, 0.2])),
    ],
    ids=["quad", "wquad", "sabs", "wsabs"],
)
def test_activation_gradient_and_hessian(activation):
    rng = np.random.default_rng(0)
    r = rng.standard_normal(3)
    J = np.eye(3)
    h = 1e-6
    g = np.zeros(3)
    H = np.zeros((3, 3))
    value = activation.derivatives(r, J, g, H, 1.0)
    assert value == pytest.approx(activation.value(r), abs=1e-14)
    gn = np.array(
        [(activation.value(r + h * e) - activation.value(r - h * e)) / (2 * h) for e in np.eye(3)]
    )
    np.testing.assert_allclose(g, gn, atol=1e-8)
    # For these activations the Gauss-Newton Hessian in r is the exact Hessian.
    Hn = np.zeros((3, 3))
    for i, e in enumerate(np.eye(3)):
        gp, gm = np.zeros(3), np.zeros(3)
        activation.derivatives(r + h * e, J, gp, np.zeros((3, 3)), 1.0)
        activation.derivatives(r - h * e, J, gm, np.zeros((3, 3)), 1.0)
        Hn[:, i] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(H, Hn, atol=1e-6)
    assert np.linalg.eigvalsh(H).min() > 0


def test_augmented_lagrangian_derivatives_with_multipliers():
    from wbc._activations import AugmentedLagrangian, Barrier

    a = AugmentedLagrangian(4)
    a.shift[:] = [0.0, 0.3, 2.0, 0.0]
    r = np.array([0.5, -0.1, -1.0, -0.2])  # active, active by its multiplier, both, inactive
    h = 1e-6
    g, H = np.zeros(4), np.zeros((4, 4))
    value = a.derivatives(r, np.eye(4), g, H, 1.0)
    assert value == pytest.approx(a.value(r), abs=1e-14)
    gn = np.array([(a.value(r + h * e) - a.value(r - h * e)) / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(g, gn, atol=1e-8)
    np.testing.assert_allclose(g, [0.5, 0.2, 1.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(np.diag(H), [1.0, 1.0, 1.0, 0.0], atol=1e-14)
    # With zero multipliers it is the penalty `Barrier` up to the constant.
    a.reset()
    assert a.value(r) == pytest.approx(Barrier().value(r), abs=1e-14)
    # The multiplier step keeps them in [0, cap].
    a.update(np.array([1.0, -1.0, 5.0, 0.5]), cap=3.0)
    np.testing.assert_allclose(a.shift, [1.0, 0.0, 3.0, 0.5])


def test_augmented_lagrangian_meets_the_constraint_where_the_penalty_does_not():
    """min 0.5 (x - 2)² s.t. x <= 1 with penalty ρ = 1: the penalty's minimizer is 1.5;
    the augmented Lagrangian's, after multiplier steps, is 1 (its multiplier 1 = λ*)."""
    from wbc._activations import AugmentedLagrangian, Barrier

    def newton(activation, x=0.0):
        for _ in range(20):  # piecewise quadratic: exact in a few steps
            g, H = np.zeros(1), np.zeros((1, 1))
            activation.derivatives(np.array([x - 1.0]), np.eye(1), g, H, 1.0)
            x -= ((x - 2.0) + g[0]) / (1.0 + H[0, 0])
        return x

    assert newton(Barrier()) == pytest.approx(1.5, abs=1e-12)
    al = AugmentedLagrangian(1)
    for _ in range(40):
        x = newton(al)
        al.update(np.array([x - 1.0]))
    assert x == pytest.approx(1.0, abs=1e-9)
    assert al.shift[0] == pytest.approx(1.0, abs=1e-9)


def test_smooth_abs_is_linear_far_away():
    a = SmoothAbs(0.01)
    assert a.value(np.array([10.0])) == pytest.approx(10.0 - 0.01, rel=1e-6)
    assert a.value(np.array([0.001])) == pytest.approx(0.5 * 0.001**2 / 0.01, rel=1e-2)
    with pytest.raises(wbc.WBCError, match="positive"):
        SmoothAbs(0.0)


@pytest.fixture(scope="module")
def setup():
    robot = robots.load("g1")
    dyn = MultibodyDynamics(robot)
    rng = np.random.default_rng(1)
    st = dyn.state
    x = st.integrate(
        np.concatenate([robot.q_standing, np.zeros(robot.nv)]), 0.2 * rng.standard_normal(st.ndx)
    )
    x[robot.nq :] = rng.standard_normal(robot.nv)
    u = rng.standard_normal(dyn.nu)
    return robot, dyn, x, u, rng


def _residuals(robot, dyn, rng):
    m = robot.model
    torso, pelvis = m.getFrameId(robot.torso_frame), m.getFrameId(robot.base_frame)
    lf, rf = (f.frame_id for f in robot.feet)
    st = dyn.state
    return {
        "state": wbc.StateResidual(st, st.integrate(st.zero(), rng.standard_normal(st.ndx))),
        "control": wbc.ControlResidual(dyn.nu, rng.standard_normal(dyn.nu)),
        "joint_velocity": wbc.JointVelocityResidual(robot.nv),
        "com": wbc.CoMPositionResidual(rng.standard_normal(3)),
        "com_velocity": wbc.CoMVelocityResidual(rng.standard_normal(3)),
        "dcm": wbc.DCMResidual(3.8, rng.standard_normal(2)),
        "foot_position": wbc.FramePositionResidual(lf, rng.standard_normal(3)),
        "torso_height": wbc.FramePositionResidual(torso, [0.9], axes=(2,)),
        "foot_velocity": wbc.FrameVelocityResidual(rf, rng.standard_normal(3)),
        "pelvis_angular_velocity": wbc.FrameVelocityResidual(pelvis, None, (3, 4, 5)),
        "torso_vertical_velocity": wbc.FrameVelocityResidual(torso, None, (2,)),
        "foot_yaw_rate": wbc.FrameVelocityResidual(lf, None, (5,)),
        "pelvis_torso_alignment": wbc.RelativeOrientationResidual(pelvis, torso),
        "pelvis_foot_alignment": wbc.RelativeOrientationResidual(pelvis, rf),
        "torso_vertical": wbc.FrameVerticalResidual(torso),
        "foot_vertical": wbc.FrameVerticalResidual(lf),
        "joint_limits": wbc.JointLimitResidual(m, 0.02),
        "angular_momentum": wbc.CentroidalAngularMomentumResidual(m, rng.standard_normal(3)),
    }


def test_every_residual_jacobian_matches_finite_differences(setup):
    robot, dyn, x, u, rng = setup
    st, nv, nu = dyn.state, robot.nv, dyn.nu
    kin = dyn.kinematics
    need_all = wbc.Need.VELOCITY | wbc.Need.FRAMES | wbc.Need.COM | wbc.Need.VELOCITY_DERIVATIVES

    def residual(res, xx, uu):
        kin.compute(xx[: robot.nq], xx[robot.nq :], need_all, False)
        r = np.zeros(res.nr)
        res.calc(kin, xx, uu, r)
        return r

    h = 1e-6
    for name, res in _residuals(robot, dyn, rng).items():
        sp = res.span(nv, nu)
        J = np.zeros((res.nr, sp.stop - sp.start))
        res.init_jacobian(J)
        kin.compute(x[: robot.nq], x[robot.nq :], res.need, True)
        res.calc(kin, x, u, np.zeros(res.nr))
        res.jacobian(kin, x, u, J)
        Jn = np.zeros((res.nr, 2 * nv + nu))
        for i in range(2 * nv + nu):
            if i < 2 * nv:
                e = np.zeros(st.ndx)
                e[i] = h
                rp, rm = residual(res, st.integrate(x, e), u), residual(res, st.integrate(x, -e), u)
            else:
                du = np.zeros(nu)
                du[i - 2 * nv] = h
                rp, rm = residual(res, x, u + du), residual(res, x, u - du)
            Jn[:, i] = (rp - rm) / (2 * h)
        outside = np.delete(Jn, np.arange(sp.start, sp.stop), axis=1)
        assert np.abs(outside).max(initial=0.0) < 1e-7, (
            f"{name}: depends on columns outside its span"
        )
        np.testing.assert_allclose(J, Jn[:, sp], atol=1e-6, err_msg=name)


def test_stage_cost_gradient_and_hessian(setup):
    """The stage's gradient is the FD of its cost; its Hessian is the Gauss-Newton one."""
    robot, dyn, x, u, rng = setup
    terms = [
        CostTerm(
            n,
            r,
            float(rng.uniform(0.5, 2.0)),
            SmoothAbs(0.1) if n in ("com", "foot_position") else Quadratic(),
        )
        for n, r in _residuals(robot, dyn, rng).items()
    ]
    stage = ContactStage(dyn, CostModel(terms), ContactSet.none(), dt=0.01)
    data = stage.create_data()
    stage.calc_diff(data, x, u)
    d2 = stage.create_data()
    assert stage.calc(d2, x, u) == pytest.approx(data.cost, rel=1e-12)
    st = dyn.state
    h = 1e-6
    nz = st.ndx + dyn.nu
    g = np.zeros(nz)
    for i in range(nz):
        if i < st.ndx:
            e = np.zeros(st.ndx)
            e[i] = h
            cp = stage.calc(d2, st.integrate(x, e), u)
            cm = stage.calc(d2, st.integrate(x, -e), u)
        else:
            du = np.zeros(dyn.nu)
            du[i - st.ndx] = h
            cp, cm = stage.calc(d2, x, u + du), stage.calc(d2, x, u - du)
        g[i] = (cp - cm) / (2 * h)
    np.testing.assert_allclose(data.Lz, g, atol=1e-6 * max(1.0, np.abs(g).max()))
    np.testing.assert_allclose(data.Lzz, data.Lzz.T, atol=1e-12)
    assert np.linalg.eigvalsh(data.Lzz).min() > -1e-9


def test_cost_model_names_and_weights():
    res = wbc.ControlResidual(2)
    costs = CostModel([CostTerm("u", res, 1.0)])
    assert costs["u"].residual is res
    with pytest.raises(wbc.WBCError, match="duplicate"):
        costs.add(CostTerm("u", res))
    with pytest.raises(wbc.WBCError, match="no cost term 'v'; terms: u"):
        costs["v"]
    with pytest.raises(wbc.WBCError, match="weight"):
        CostTerm("w", res, -1.0)
    with pytest.raises(wbc.WBCError, match="3 entries"):
        wbc.CoMPositionResidual([0.0, 1.0])


@pytest.mark.parametrize("activation", [Quadratic(np.linspace(0.1, 2.0, 70)), SmoothAbs(0.2)])
def test_structured_gauss_newton_equals_generic(setup, activation):
    """Residuals with structured Jacobians (state, control) assemble J^T a'' J exactly."""
    from wbc._activations import _add_gauss_newton

    robot, dyn, x, u, rng = setup
    kin = dyn.kinematics
    for res in (wbc.StateResidual(dyn.state, dyn.state.integrate(dyn.state.zero(),
                                                                 rng.standard_normal(70))),
                wbc.JointVelocityResidual(robot.nv)):
        if res.nr != getattr(activation.w, "shape", (res.nr,))[0]:
            continue
        sp = res.span(robot.nv, dyn.nu)
        J = np.zeros((res.nr, sp.stop - sp.start))
        res.init_jacobian(J)
        r = np.zeros(res.nr)
        kin.compute(x[: robot.nq], x[robot.nq :], res.need, True)
        res.calc(kin, x, u, r)
        res.jacobian(kin, x, u, J)
        _, g, h, c = activation.local(r)
        g1, H1 = np.zeros(J.shape[1]), np.zeros((J.shape[1],) * 2)
        g2, H2 = np.zeros(J.shape[1]), np.zeros((J.shape[1],) * 2)
        res.add_gauss_newton(J, g, h, c, g1, H1, 0.7)
        _add_gauss_newton(J, g, h, c, g2, H2, 0.7)
        np.testing.assert_allclose(g1, g2, atol=1e-12)
        np.testing.assert_allclose(H1, H2, atol=1e-10)


def _term_by_term(costs, kin, x, u, nv, nu, scale):
    """Reference for `CostModel.calc_diff`: each active term's own activation derivatives
    on its full-width Jacobian, summed."""
    nz = 2 * nv + nu
    grad, hess, total = np.zeros(nz), np.zeros((nz, nz)), 0.0
    for t in costs.terms:
        if t.weight == 0:
            continue
        res = t.residual
        sp = res.span(nv, nu)
        J = np.zeros((res.nr, sp.stop - sp.start))
        res.init_jacobian(J)
        r = np.zeros(res.nr)
        res.calc(kin, x, u, r)
        res.jacobian(kin, x, u, J)
        Jfull = np.zeros((res.nr, nz))
        Jfull[:, sp] = J
        total += t.weight * t.activation.derivatives(r, Jfull, grad, hess, scale * t.weight)
    return total, grad, hess


def test_cost_model_equals_term_by_term_sum_through_weight_changes(setup):
    """The stacked evaluation (the compiled frame terms and activation kernels) gives the
    sum of the terms' own derivatives, also after terms are switched off and on again
    (no stale rows)."""
    from wbc._activations import Barrier
    from wbc._residuals import ContactWrenchResidual

    robot, dyn, x, u, rng = setup
    nv, nu = robot.nv, dyn.nu
    activations = {
        "com": SmoothAbs(0.1),
        "foot_position": SmoothAbs(0.05, np.array([1.0, 2.0, 0.5])),
        "com_velocity": Quadratic(np.array([1.0, 3.0, 0.2])),
    }
    terms = [
        CostTerm(n, r, float(rng.uniform(0.5, 2.0)), activations.get(n, Quadratic()))
        for n, r in _residuals(robot, dyn, rng).items()
    ]
    for f in robot.feet:
        wrench = ContactWrenchResidual(f.side, 0.3, 0.5 * f.length, 0.5 * f.width)
        terms.append(CostTerm(f"{f.side.value}_wrench", wrench, 5.0, Barrier()))
    # An augmented Lagrangian (compiled as a barrier on the shifted residual) and the
    # joint limits (structured, Python) with multipliers.
    from wbc._activations import AugmentedLagrangian

    # With the yaw-torque rows of the surface contact's wrench cone (17 rows).
    wrench = ContactWrenchResidual(robot.feet[0].side, 0.5, 0.08, 0.02, torsion_mu=0.4)
    assert wrench.nr == 17
    al = AugmentedLagrangian(wrench.nr)
    al.shift[:] = rng.uniform(0.0, 3.0, wrench.nr)
    terms.append(CostTerm("wrench_al", wrench, 2.0, al))
    limits = wbc.JointLimitResidual(robot.model, 0.3)
    al_limits = AugmentedLagrangian(limits.nr)
    al_limits.shift[:] = rng.uniform(0.0, 0.1, limits.nr)
    terms.append(CostTerm("limits_al", limits, 3.0, al_limits))
    costs = CostModel(terms)
    contacts = ContactSet.at(robot, robot.q_standing, [f.side for f in robot.feet])
    stage = ContactStage(dyn, costs, contacts, dt=0.01)
    data, d2 = stage.create_data(), stage.create_data()
    weights = {t.name: t.weight for t in costs.terms}
    off_sets = [(), ("foot_velocity", "foot_position", "left_wrench"), ("com", "torso_vertical")]
    for off in [*off_sets, ()]:
        for t in costs.terms:
            t.weight = 0.0 if t.name in off else weights[t.name]
        stage.calc_diff(data, x, u)
        kin = data.dynamics.kinematics  # the knot's own
        total, grad, hess = _term_by_term(costs, kin, x, u, nv, nu, stage.cost_scale)
        assert data.cost == pytest.approx(stage.cost_scale * total, rel=1e-12), off
        np.testing.assert_allclose(data.Lz, grad, rtol=1e-12, atol=1e-12 * np.abs(grad).max())
        np.testing.assert_allclose(data.Lzz, hess, rtol=1e-12, atol=1e-12 * np.abs(hess).max())
        assert stage.calc(d2, x, u) == pytest.approx(data.cost, rel=1e-12)
        values = {t.name: v for t, v in zip(costs.terms, data.costs.values, strict=True)}
        assert all(values[n] == 0.0 for n in off)
        # The barrier is active: the random torques pull the soles off the ground.
        assert sum(values[f"{f.side.value}_wrench"] for f in robot.feet) > 0
        # The kernel restored the residuals it saw shifted.
        i = [t.name for t in costs.terms].index("wrench_al")
        r = np.zeros(costs.terms[i].residual.nr)
        costs.terms[i].residual.calc(data.dynamics.kinematics, x, u, r)
        np.testing.assert_array_equal(data.costs.r[i], r)


def test_each_knot_keeps_its_own_pinocchio_buffers(setup):
    # Two knots evaluated one after the other: the first one's contact wrenches and
    # kinematics are still its own afterwards (they lived on the shared dynamics object,
    # overwritten by the next knot).
    robot, dyn, x, u, rng = setup
    left = ContactSet.at(robot, robot.q_standing, (Side.LEFT,))
    both = ContactSet.at(robot, robot.q_standing, (Side.LEFT, Side.RIGHT))
    costs = wbc.whole_body_costs(dyn, wbc.WholeBodyWeights(wrench=1.0))
    a, b = ContactStage(dyn, costs, left, dt=0.01), ContactStage(dyn, costs, both, dt=0.01)
    da, db = a.create_data(), b.create_data()
    a.calc_diff(da, x, u)
    forces, com = da.dynamics.kinematics.forces.copy(), da.dynamics.kinematics.data.com[0].copy()
    x2 = dyn.state.integrate(x, 0.1 * rng.standard_normal(dyn.state.ndx))
    b.calc_diff(db, x2, u)
    assert da.dynamics is not db.dynamics
    np.testing.assert_array_equal(da.dynamics.kinematics.forces, forces)
    np.testing.assert_array_equal(da.dynamics.kinematics.data.com[0], com)
    assert db.dynamics.kinematics.forces.shape == (12,) and forces.shape == (6,)


def test_batched_frame_velocity_derivatives_equal_single_frame(setup):
    robot, dyn, x, _, _ = setup
    kin = dyn.kinematics
    need = wbc.Need.VELOCITY | wbc.Need.FRAMES | wbc.Need.VELOCITY_DERIVATIVES
    m = robot.model
    frames = (m.getFrameId(robot.base_frame), m.getFrameId(robot.torso_frame),
              *(f.frame_id for f in robot.feet))
    kin.compute(x[: robot.nq], x[robot.nq :], need, True)
    kin.frame_velocity_jacobians(frames)
    batched = [kin.frame_velocity_jacobian(f).copy() for f in frames]
    kin.compute(x[: robot.nq], x[robot.nq :], need, True)
    for f, J in zip(frames, batched, strict=True):
        np.testing.assert_allclose(kin.frame_velocity_jacobian(f), J, rtol=0, atol=1e-14)


def _rotation(axis, angle):
    import pinocchio as pin

    axis = np.asarray(axis, dtype=float)
    return pin.exp3(angle * axis / np.linalg.norm(axis))


@pytest.mark.parametrize("angle", [0.0, 1e-7, 3e-5, 0.3, 2.0, np.pi - 2e-3, np.pi - 1e-6])
def test_compiled_log3_and_jlog3_equal_pinocchio(angle):
    """The compiled log3 / Jlog3 of the relative-orientation terms, in every branch
    (small angle, general, near pi)."""
    import pinocchio as pin

    from wbc import _kernels

    rng = np.random.default_rng(3)
    for _ in range(5):
        R = _rotation(rng.standard_normal(3), angle)
        w, Jl = np.zeros(3), np.zeros((3, 3))
        theta = _kernels.log3(R, w)
        assert theta == pytest.approx(np.linalg.norm(pin.log3(R)), abs=1e-9)
        np.testing.assert_allclose(w, pin.log3(R), rtol=0, atol=1e-9 if angle > 3 else 1e-12)
        if angle < 3:  # Jlog3 is singular at pi
            _kernels.jlog3(theta, w, Jl)
            np.testing.assert_allclose(Jl, pin.Jlog3(R), rtol=0, atol=1e-9)


def test_wrench_cone_torsion_rows_hold_exactly_the_sums_of_corner_forces():
    """The yaw-torque rows of `ContactWrenchResidual` (Caron et al. 2015): every wrench that
    four corner point forces inside the friction pyramid can make satisfies all 17
    rows, and the pure yaw torque they can make at most, μ (l + w) f_z, is on the
    boundary: 1 % more violates a row, which the 9 rows without torsion do not see."""
    from wbc._residuals import ContactWrenchResidual

    l, w, mu = 0.085, 0.025, 0.5
    plain = ContactWrenchResidual(None, mu, l, w)
    cone = ContactWrenchResidual(None, mu, l, w, torsion_mu=mu)
    assert (plain.nr, cone.nr) == (9, 17)
    np.testing.assert_array_equal(cone.A[:9], plain.A)
    rng = np.random.default_rng(3)
    corners = [np.array([sx * l, sy * w, 0.0]) for sx in (1, -1) for sy in (1, -1)]
    worst = -np.inf
    for _ in range(2000):
        wrench = np.zeros(6)
        for p in corners:
            fz = rng.uniform(0.0, 100.0)
            f = np.array([rng.uniform(-mu, mu) * fz, rng.uniform(-mu, mu) * fz, fz])
            wrench[:3] += f
            wrench[3:] += np.cross(p, f)
        worst = max(worst, float((cone.A @ wrench).max()) / wrench[2])
    assert worst <= 1e-12
    fz = 400.0
    for sign in (1.0, -1.0):
        spin = np.array([0.0, 0.0, fz, 0.0, 0.0, sign * mu * (l + w) * fz])
        assert (cone.A @ spin).max() == pytest.approx(0.0, abs=1e-9)
        spin[5] *= 1.01
        assert (cone.A @ spin).max() > 0.0
        assert (plain.A @ spin).max() < 0.0
    with pytest.raises(wbc.WBCError, match="torsion"):
        ContactWrenchResidual(None, mu, l, w, torsion_mu=-0.1)


def test_torsion_friction_weight_builds_the_yaw_rows_into_both_wrench_terms():
    robot = robots.load("g1")
    dyn = wbc.MultibodyDynamics(robot)
    off = wbc.whole_body_costs(dyn, wbc.WholeBodyWeights(wrench=1.0))
    on = wbc.whole_body_costs(
        dyn, wbc.WholeBodyWeights(wrench=1.0, torsion_friction=0.5),
        contact_constraints="augmented_lagrangian",
    )
    for side in ("left", "right"):
        assert off[f"{side}_wrench"].residual.nr == 9
        assert on[f"{side}_wrench"].residual.nr == 17
        assert on[f"{side}_wrench"].activation.shift.shape == (17,)
