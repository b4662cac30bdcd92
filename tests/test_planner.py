"""The first-stage planner: constraints at every instant, LIPM consistency, swing feet."""

import itertools
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import planner
import robots
from planner import GRAVITY, Gait, Weights
from planner._lipm import condense, transition
from robots import Side

TOL = 1e-5  # [m] or RCoF units: the QP's feasibility tolerance


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


@pytest.fixture(scope="module")
def talos():
    return robots.load("talos")


_PLANS = {}


def _plan(robot, weights, **kwargs):
    key = (robot.name, weights, tuple(sorted(kwargs.items())))
    if key not in _PLANS:
        _PLANS[key] = planner.plan(robot, weights=weights, **kwargs)
    return _PLANS[key]


def _sample_times(plan, per_knot=4):
    return np.linspace(0.0, plan.duration, plan.gait.knots * per_knot + 1)


def _hull_violation(points_xy, half, z):
    """How far z lies outside the hull of the boxes of half size ``half`` at the points."""
    corners = np.array(
        [p + half * np.array([sx, sy]) for p in points_xy for sx in (-1, 1) for sy in (-1, 1)]
    )
    eq = ConvexHull(corners).equations
    return float(np.max(eq[:, :2] @ z + eq[:, 2]))


@pytest.mark.parametrize("robot_name", ["g1", "talos"])
@pytest.mark.parametrize(
    "weights", [Weights.uniform(), Weights.uniform(beta=70, gamma=30)], ids=["a1b0g0", "a1b70g30"]
)
def test_every_constraint_holds_at_knots_and_between(robot_name, weights, request):
    robot = request.getfixturevalue(robot_name)
    plan = _plan(robot, weights)
    half = plan.zmp_half_extents
    gait = plan.gait
    assert plan.info["status"] == "PROXQP_SOLVED"
    single = double = 0
    for t in _sample_times(plan):
        s = plan.sample(t)
        # friction cone (the polyhedral one is inscribed in the circle)
        assert s.rcof <= plan.mu_max + TOL
        # ZMP in the support polygon of the feet on the ground (margin included)
        feet = [s.feet[side].position[:2] for side in s.contacts]
        if len(feet) == 1:
            single += 1
            assert np.all(np.abs(s.zmp - feet[0]) <= half + TOL), (t, s.zmp, feet)
        else:
            double += 1
            assert len(feet) == 2
            assert _hull_violation(feet, half, s.zmp) <= TOL, (t, s.zmp, feet)
    assert single > 0 and double > 0
    # reachable box relative to the stance foot, no leg crossing
    steps = plan.footsteps
    for prev, new in itertools.pairwise(steps[1:]):
        d = new.position - prev.position
        assert prev.side is not new.side
        assert gait.step_length_min - TOL <= d[0] <= gait.step_length_max + TOL
        lateral = d[1] if new.side is Side.LEFT else -d[1]
        assert gait.step_width_min - TOL <= lateral <= gait.step_width_max + TOL
    # measured initial state (default: standing at rest) and the terminal rest
    s0 = plan.sample(0.0)
    np.testing.assert_allclose(s0.com_velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(s0.com_acceleration, 0.0, atol=1e-9)
    standing = robot.com(robot.q_standing)
    np.testing.assert_allclose(s0.com_position[:2], standing[:2], atol=1e-9)
    end = plan.sample(plan.duration)
    np.testing.assert_allclose(end.com_velocity, 0.0, atol=1e-6)
    np.testing.assert_allclose(end.com_acceleration, 0.0, atol=1e-5)
    assert end.contacts == {Side.LEFT, Side.RIGHT}
    # the CoM height is the constant LIPM height
    assert s0.com_position[2] == pytest.approx(robot.com_height)


@pytest.mark.parametrize("weights", [Weights.uniform(), Weights.uniform(beta=70, gamma=30)])
def test_lipm_relation_and_derivatives_hold_between_knots(g1, weights):
    plan = _plan(g1, weights)
    w2 = GRAVITY / plan.com_height
    h = 1e-4
    rng = np.random.default_rng(0)
    for t in rng.uniform(h, plan.duration - h, 60):
        s, sm, sp = plan.sample(t), plan.sample(t - h), plan.sample(t + h)
        # z = c − c̈/ω² with c̈ from the positions by finite differences
        acc_fd = (sp.com_position - 2 * s.com_position + sm.com_position) / h**2
        np.testing.assert_allclose(acc_fd[:2], s.com_acceleration[:2], atol=2e-3)
        np.testing.assert_allclose(
            s.zmp, s.com_position[:2] - s.com_acceleration[:2] / w2, atol=1e-12
        )
        vel_fd = (sp.com_position - sm.com_position) / (2 * h)
        np.testing.assert_allclose(vel_fd, s.com_velocity, atol=1e-6)
    # knot arrays agree with sampling
    for k in (0, 7, 33, plan.gait.knots):
        s = plan.sample(plan.times[k])
        np.testing.assert_allclose(s.com_position[:2], plan.com[k], atol=1e-9)
        np.testing.assert_allclose(s.zmp, plan.zmp[k], atol=1e-9)


def test_stable_condensing_matches_forward_integration():
    omega, dt, n = math.sqrt(GRAVITY / 0.68), 0.1, 12
    powers, m_zeta, m_xi = condense(omega, dt, n)
    rng = np.random.default_rng(1)
    z = rng.uniform(-0.1, 0.1, n + 1)
    c0, cd0 = 0.02, -0.1
    zeta = powers * (c0 - cd0 / omega) + m_zeta @ z
    # the backward DCM map ends at rest on z_N; integrate forward from its ξ_0
    xi = m_xi @ z
    cd0_consistent = omega * (xi[0] - zeta[0]) / 2
    c0_consistent = (xi[0] + zeta[0]) / 2
    a, b = transition(omega, dt)
    state = np.array([c0_consistent, cd0_consistent, z[0]])
    for k in range(n):
        state = a @ state + b * (z[k + 1] - z[k]) / dt
        assert state[0] == pytest.approx((xi[k + 1] + zeta[k + 1]) / 2, abs=1e-9)
        assert state[1] == pytest.approx(omega * (xi[k + 1] - zeta[k + 1]) / 2, abs=1e-8)
    assert np.abs(m_zeta).max() <= 1.0 and np.abs(m_xi).max() <= 1.0


def test_swing_feet_lift_and_land_with_zero_velocity(g1):
    plan = _plan(g1, Weights.uniform(beta=70, gamma=30))
    lift = plan.gait.lift_height
    swings = 0
    for side in Side:
        contacts = [f for f in plan.footsteps if f.side is side]
        for before, after in itertools.pairwise(contacts):
            t0, t1 = before.t_end, after.t_start
            assert t1 - t0 == pytest.approx(plan.gait.step_duration)
            for t, pos in ((t0, before.position), (t1, after.position)):
                foot = plan.sample(t).feet[side]
                np.testing.assert_allclose(foot.position, pos, atol=1e-12)
                np.testing.assert_allclose(foot.velocity, 0.0, atol=1e-12)
                np.testing.assert_allclose(foot.acceleration, 0.0, atol=1e-9)
            mid = plan.sample(0.5 * (t0 + t1))
            assert side not in mid.contacts and mid.stance is side.other
            assert mid.feet[side].position[2] - plan.ground_height == pytest.approx(lift)
            heights = [plan.sample(t).feet[side].position[2] for t in np.linspace(t0, t1, 41)]
            assert max(heights) == pytest.approx(lift + plan.ground_height)
            assert min(heights) >= plan.ground_height - 1e-12
            # velocity is the derivative of position
            t = t0 + 0.3 * (t1 - t0)
            h = 1e-5
            fd = (
                plan.sample(t + h).feet[side].position - plan.sample(t - h).feet[side].position
            ) / (2 * h)
            np.testing.assert_allclose(fd, plan.sample(t).feet[side].velocity, atol=1e-6)
            swings += 1
    assert swings == plan.schedule.steps


def test_contacts_follow_the_footsteps_and_time_clamps(g1):
    plan = _plan(g1, Weights.uniform())
    for t in _sample_times(plan, per_knot=2):
        s = plan.sample(t)
        down = {
            f.side
            for f in plan.footsteps
            if f.t_start <= t < f.t_end or (t == plan.duration and f.t_end == plan.duration)
        }
        assert s.contacts == down, t
        assert (s.stance is None) == (len(s.contacts) == 2)
    late = plan.sample(plan.duration + 5.0)
    assert late.t == plan.duration
    np.testing.assert_allclose(late.com_position, plan.sample(plan.duration).com_position)
    early = plan.sample(-1.0)
    assert early.t == 0.0
    assert plan.footsteps[0].t_start == 0.0 and plan.footsteps[-1].t_end == plan.duration


def test_json_round_trip_samples_identically(g1):
    plan = _plan(g1, Weights(alpha=(1, 2), beta=(70, 10), gamma=(30, 5)))
    again = planner.Plan.from_json(plan.to_json())
    assert again.weights == plan.weights and again.gait == plan.gait
    for t in (0.0, 1.234, 5.55, plan.duration):
        a, b = plan.sample(t), again.sample(t)
        np.testing.assert_allclose(a.com_position, b.com_position, atol=1e-12)
        np.testing.assert_allclose(a.zmp, b.zmp, atol=1e-12)
        assert a.contacts == b.contacts
        for side in Side:
            np.testing.assert_allclose(a.feet[side].position, b.feet[side].position, atol=1e-12)
    with pytest.raises(planner.PlannerError, match="not a valid plan JSON"):
        planner.Plan.from_json('{"version": 1}')
    with pytest.raises(planner.PlannerError, match="version"):
        planner.Plan.from_json('{"version": 99}')


def test_measured_initial_state_is_respected(g1):
    feet = {Side.LEFT: np.array([0.1, 0.13, 0.0]), Side.RIGHT: np.array([0.05, -0.1, 0.0])}
    plan = planner.plan(
        g1,
        Gait(duration=4.0, t_start_walk=1.0, t_stop_walk=3.0, velocity=0.3),
        initial_com=[0.08, 0.02],
        initial_com_velocity=[0.05, 0.1],
        initial_com_acceleration=[0.2, -0.3],
        initial_feet=feet,
    )
    s = plan.sample(0.0)
    np.testing.assert_allclose(s.com_position[:2], [0.08, 0.02], atol=1e-9)
    np.testing.assert_allclose(s.com_velocity[:2], [0.05, 0.1], atol=1e-9)
    np.testing.assert_allclose(s.com_acceleration[:2], [0.2, -0.3], atol=1e-9)
    for side in Side:
        np.testing.assert_allclose(s.feet[side].position, feet[side], atol=1e-12)


@pytest.mark.parametrize("robot_name", ["g1", "talos"])
@pytest.mark.parametrize(
    "weights", [Weights.uniform(), Weights.uniform(beta=0, gamma=10)], ids=["b0g0", "b0g10"]
)
def test_the_walk_ends_at_rest_over_the_middle_of_the_feet(robot_name, weights, request):
    # Without a ZMP-margin weight the stop used to end at rest with the CoM on the toe
    # edge of the final feet (80 mm ahead of their middle on G1), where the closed loop
    # tipped over once stopped. The terminal rest is now centred over the final support.
    robot = request.getfixturevalue(robot_name)
    plan = _plan(robot, weights, gait=Gait(velocity=0.5))
    end = plan.sample(plan.duration)
    last_two = np.array([f.position[:2] for f in plan.footsteps[-2:]])
    np.testing.assert_allclose(end.com_position[:2], last_two.mean(axis=0), atol=TOL)
    np.testing.assert_allclose(end.zmp, last_two.mean(axis=0), atol=TOL)
    np.testing.assert_allclose(end.com_velocity[:2], 0.0, atol=TOL)
    # ...and the plan still walks: it is the stop that changed, not the speed.
    walking = [plan.sample(t).com_velocity[0] for t in np.arange(3.0, 8.0, 0.05)]
    assert np.mean(walking) > 0.4


def test_velocity_ramp_spares_the_walk_a_velocity_step():
    gait = planner.Gait(velocity=1.0, velocity_ramp=1.0)
    assert gait.velocity_reference(1.99) == 0.0
    assert gait.velocity_reference(2.5) == pytest.approx(0.5)
    assert gait.velocity_reference(3.0) == pytest.approx(1.0)
    assert gait.velocity_reference(7.99) == pytest.approx(1.0)
    assert gait.velocity_reference(8.5) == pytest.approx(0.5)
    assert gait.velocity_reference(9.0) == 0.0
    robot = robots.load("g1")
    weights = planner.Weights.uniform()
    stepped = planner.plan(robot, planner.Gait(velocity=1.0), weights)
    ramped = planner.plan(robot, gait, weights)
    t = np.arange(1.5, 3.0, 0.01)
    v_step = np.array([stepped.sample(s).com_velocity[0] for s in t])
    v_ramp = np.array([ramped.sample(s).com_velocity[0] for s in t])
    # The stepped plan starts early and overshoots (1.1 m/s at 2.2 s); the ramped one
    # stays near its reference and still walks at v_des once the ramp is over.
    assert v_step.max() > 1.05 and v_ramp.max() < v_step.max()
    assert np.mean([ramped.sample(s).com_velocity[0] for s in np.arange(3.5, 7.5, 0.01)]) > 0.97
    with pytest.raises(planner.PlannerError, match="velocity_ramp"):
        planner.Gait(velocity_ramp=-0.1)
    with pytest.raises(planner.PlannerError, match="velocity_ramp"):
        planner.Gait(velocity_ramp=2.5)  # t_stop_walk = 8 s + 2.5 s > duration = 10 s
