"""sim/: both backends on G1 — conventions, masses, falls, pushes, friction, episode logs."""

import json
import math

import numpy as np
import pinocchio as pin
import pytest

import robots
import sim
from robots import Side
from sim import FallReason, Push, SimError

BACKENDS = ("pybullet", "mujoco")
G = 9.81


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request, g1):
    b = sim.make_backend(request.param, g1)
    yield b
    b.close()


class ZeroTorque:
    def __init__(self, nu):
        self.nu = nu

    def reset(self, t, q, v):
        pass

    def __call__(self, t, q, v):
        return np.zeros(self.nu)


def _random_state(robot, rng):
    q = robot.q_standing.copy()
    q[:3] = (0.1, -0.2, 1.5)
    quat = rng.standard_normal(4)
    quat /= np.linalg.norm(quat)
    q[3:7] = quat * np.sign(quat[3])  # backends return w >= 0
    q[7:] += 0.1 * rng.standard_normal(robot.nu)
    v = rng.standard_normal(robot.nv)
    return q, v


# --------------------------------------------------------------------------- API errors
def test_unknown_backend_lists_valid_names(g1):
    with pytest.raises(SimError, match=r"'bullet'.*pybullet, mujoco"):
        sim.make_backend("bullet", g1)
    assert sim.BackendKind.parse("MuJoCo") is sim.BackendKind.MUJOCO


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(force=(1, 2), start=0, duration=1), "3 finite numbers"),
        (dict(force=(1, 2, "x"), start=0, duration=1), "3 numbers"),
        (dict(force=(0, 0, 0), start=-1, duration=1), "start must be finite and >= 0"),
        (dict(force=(0, 0, 0), start=0, duration=0), "duration must be > 0"),
        (dict(force=(0, 0, math.nan), start=0, duration=1), "finite"),
    ],
)
def test_push_validation(kwargs, match):
    with pytest.raises(SimError, match=match):
        Push(**kwargs)


def test_push_window_and_bad_link(backend):
    push = Push(force=(1, 0, 0), start=0.5, duration=0.2)
    assert push.link is None and push.end == pytest.approx(0.7)
    assert [push.active(t) for t in (0.499, 0.5, 0.699, 0.7)] == [False, True, True, False]
    with pytest.raises(SimError, match=r"'torso'.*close matches: torso_link"):
        backend.add_push(Push(force=(1, 0, 0), start=0, duration=1, link="torso"))
    with pytest.raises(SimError, match="positive"):
        backend.set_friction(0.0)
    with pytest.raises(SimError, match=r"tau must have shape \(29,\)"):
        backend.step(np.zeros(3))
    with pytest.raises(SimError, match=r"q must have shape \(36,\)"):
        backend.reset(np.zeros(7))


# ------------------------------------------------------------- state, masses, conventions
def test_reset_then_readout_and_total_mass(backend, g1):
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, v = _random_state(g1, rng)
        backend.reset(q, v)
        q_read, v_read = backend.state()
        np.testing.assert_allclose(q_read, q, atol=1e-9)
        np.testing.assert_allclose(v_read, v, atol=1e-9)
        assert backend.time == 0.0
    # Pinocchio counts the four inertia-less G1 links as 0 kg; simulators get 1e-5 kg each.
    assert backend.total_mass() == pytest.approx(g1.mass, abs=1e-4)


def test_velocity_is_pinocchio_local_base_twist(backend, g1):
    """One step of a robot in the air moves q by v dt on Pinocchio's manifold."""
    rng = np.random.default_rng(1)
    q, v = _random_state(g1, rng)
    v[6:] = 0.0
    v[:6] *= 2.0
    backend.reset(q, v)
    backend.step(np.zeros(g1.nu))
    q1, _ = backend.state()
    dv = pin.difference(g1.model, q, q1) / backend.dt
    # Gravity and gyroscopic terms change v by O(dt): 0.05 in m/s and rad/s.
    np.testing.assert_allclose(dv[:6], v[:6], atol=0.05)
    assert np.linalg.norm(v[:6]) > 1.0  # a frame mistake would be O(1)


def test_push_changes_momentum_by_its_impulse(backend, g1):
    """In the air, a 0.1 s push of (20, -10, 0) N changes the CoM velocity by F T / m."""
    q = g1.q_standing.copy()
    q[2] += 1.0
    backend.set_pushes([Push(force=(20.0, -10.0, 0.0), start=0.0, duration=0.1)])
    backend.reset(q)
    data = g1.model.createData()
    for _ in range(150):
        backend.step(np.zeros(g1.nu))
    qe, ve = backend.state()
    backend.set_pushes(())
    pin.centerOfMass(g1.model, data, qe, ve)
    expected = np.array([20.0, -10.0, 0.0]) * 0.1 / g1.mass + np.array([0, 0, -G * 0.15])
    np.testing.assert_allclose(data.vcom[0], expected, atol=2e-3)


# ----------------------------------------------------------------------- the G1 scenarios
def test_zero_torque_collapses_and_falls(backend, g1):
    ep = sim.run_episode(backend, ZeroTorque(g1.nu), duration=3.0)
    assert ep.fell
    assert ep.fall_reason in (FallReason.BASE_HEIGHT, FallReason.NON_FOOT_CONTACT)
    assert 0.05 < ep.fall_time < 1.5
    # The episode stopped at the fall, not after 3 s.
    assert ep.duration == pytest.approx(ep.fall_time, abs=1.5 * backend.dt)
    assert ep.base_height[-1] < sim.default_fall_height(g1) + 0.01


def test_zero_torque_ends_lying_with_non_foot_contact(backend, g1):
    ep = sim.run_episode(backend, ZeroTorque(g1.nu), duration=2.0, stop_on_fall=False,
                         log_every=50)
    assert ep.fell and ep.duration == pytest.approx(2.0)
    assert ep.base_height[-1] < 0.35
    assert backend.non_foot_contact()


def test_pd_keeps_g1_standing_for_3_s(backend, g1):
    ep = sim.run_episode(backend, sim.PDController(g1), duration=3.0)
    assert not ep.fell and ep.fall_reason is FallReason.NONE and math.isnan(ep.fall_time)
    assert ep.duration == pytest.approx(3.0)
    assert ep.base_height.min() > g1.q_standing[2] - 0.02
    assert ep.com[-1, 2] == pytest.approx(g1.com_height, abs=0.02)
    # At rest the feet carry the weight, the CoPs lie in the soles, the ZMP between them.
    weight = g1.mass * G
    assert ep.foot_normal[-1].sum() == pytest.approx(weight, rel=0.02)
    assert ep.foot_contact[-1].all()
    assert ep.rcof[-1] < 0.05
    wrenches = backend.contact_wrenches()
    q, _ = backend.state()
    soles = g1.sole_placements(q)
    for side in Side:
        local = soles[side].actInv(wrenches[side].cop)
        foot = g1.foot(side)
        assert abs(local[0]) <= foot.length / 2 + 0.006  # spheres r = 5 mm
        assert abs(local[1]) <= foot.width / 2 + 0.006
    assert ep.zmp[-1] == pytest.approx(ep.com[-1, :2], abs=0.01)
    assert ep.foot_slip[-1].max() < 2e-3


def test_large_push_knocks_pd_over_small_one_does_not(backend, g1):
    small = sim.run_episode(backend, sim.PDController(g1), duration=2.0,
                            pushes=[Push(force=(30, 0, 0), start=0.5, duration=0.2)])
    assert not small.fell
    big = sim.run_episode(backend, sim.PDController(g1), duration=3.0,
                          pushes=[Push(force=(150, 0, 0), start=0.5, duration=0.2)])
    assert big.fell and big.fall_time > 0.5
    assert big.fall_reason in (FallReason.BASE_HEIGHT, FallReason.NON_FOOT_CONTACT)
    assert big.com[-1, 0] > big.com[0, 0] + 0.1  # fell forward, along the push
    assert big.summary()["pushes"] == [
        {"force": [150.0, 0.0, 0.0], "start": 0.5, "duration": 0.2, "link": None}
    ]


def test_lateral_push_slides_feet_further_on_ice(backend, g1):
    push = [Push(force=(0, 50, 0), start=0.2, duration=0.2)]
    slip = {}
    for mu in (0.1, 1.0):
        ep = sim.run_episode(backend, sim.PDController(g1), duration=1.0, friction=mu,
                             pushes=push)
        assert backend.friction == mu
        slip[mu] = ep.summary()["max_foot_slip"]
        # Coulomb: the stance feet never get more tangential force than mu f_n.
        assert np.nanmax(ep.rcof) <= mu + 1e-3
    assert slip[0.1] > 0.03
    assert slip[0.1] > 3 * slip[1.0]


def test_free_drop_agrees_between_backends(g1):
    """G1 dropped from 0.3 m above standing, PD holding: base height trajectories agree.

    Before touch-down both follow the free fall of the CoM (semi-implicit Euler, exact
    to 0.1 mm); over the whole 0.6 s (impact and recovery) the two base heights stay
    within 2.5 cm of each other.
    """
    q0 = g1.q_standing.copy()
    q0[2] += 0.3
    eps = {}
    for name in BACKENDS:
        with sim.make_backend(name, g1) as b:
            eps[name] = sim.run_episode(b, sim.PDController(g1), duration=0.6, q0=q0)
    a, c = eps["pybullet"], eps["mujoco"]
    assert not a.fell and not c.fell
    k = np.arange(len(a.t))
    impact = min(np.argmax(a.foot_normal.sum(1) > 0), np.argmax(c.foot_normal.sum(1) > 0))
    assert 0.2 < a.t[impact] < 0.3  # sqrt(2 * 0.3 / g) = 0.247 s
    com0 = a.com[0, 2]
    discrete = com0 - G * a.dt**2 * k * (k + 1) / 2  # v_{k+1} = v_k - g dt; z += v dt
    for ep in (a, c):
        np.testing.assert_allclose(ep.com[:impact, 2], discrete[:impact], atol=1e-4)
    np.testing.assert_allclose(a.base_height[:impact], c.base_height[:impact], atol=1e-4)
    assert np.abs(a.base_height - c.base_height).max() < 0.025


# ------------------------------------------------------------------- robustness, logs
def test_blown_up_state_is_a_fall_not_an_exception(backend, g1):
    v0 = np.zeros(g1.nv)
    v0[10] = 1e3
    ep = sim.run_episode(backend, sim.PDController(g1), duration=1.0, v0=v0)
    assert ep.fell and ep.fall_reason is FallReason.BLOW_UP and ep.fall_time == 0.0

    class NaNController(ZeroTorque):
        def __call__(self, t, q, v):
            return np.full(self.nu, np.nan if t >= 0.1 else 0.0)

    ep = sim.run_episode(backend, NaNController(g1.nu), duration=1.0)
    assert ep.fell and ep.fall_reason is FallReason.BAD_TORQUE
    assert ep.fall_time == pytest.approx(0.1, abs=1.5e-3)


def test_controller_exception_propagates(backend, g1):
    class Broken(ZeroTorque):
        def __call__(self, t, q, v):
            raise RuntimeError("controller bug")

    with pytest.raises(RuntimeError, match="controller bug"):
        sim.run_episode(backend, Broken(g1.nu), duration=0.1)


def test_episode_log_save_load_and_summary(backend, g1, tmp_path):
    steps = []
    ep = sim.run_episode(backend, sim.PDController(g1), duration=0.2, log_every=10, seed=7,
                         friction=0.5, progress=lambda t, d: steps.append(t),
                         pushes=[Push(force=(0, 5, 0), start=0.1, duration=0.05)])
    assert len(ep.t) == 21 and ep.t[-1] == pytest.approx(0.2)
    assert ep.q.shape == (21, g1.nq) and ep.foot_cop.shape == (21, 2, 3)
    assert steps and steps[-1] == pytest.approx(0.2)
    s = ep.summary()
    json.dumps(s)
    assert s["seed"] == 7 and s["friction"] == 0.5 and s["backend"] == backend.kind.value
    assert s["wall_per_sim_s"] == pytest.approx(s["wall_s"] / 0.2)
    assert s["realtime_factor"] == pytest.approx(0.2 / s["wall_s"])
    assert s["rtf"] == s["wall_per_sim_s"]  # deprecated name
    # The simulator's own share of the wall time, measured by the runner.
    assert 0 < s["sim_wall_s"] == ep.sim_wall_s < ep.wall_s
    path = ep.save(tmp_path / "ep.npz")
    back = sim.Episode.load(path)
    np.testing.assert_array_equal(back.q, ep.q)
    np.testing.assert_array_equal(back.foot_contact, ep.foot_contact)
    assert back.sim_wall_s == ep.sim_wall_s
    assert back.summary() == s
    with pytest.raises(SimError, match="not found"):
        sim.Episode.load(tmp_path / "missing.npz")


def test_pd_default_gains_follow_stack_and_stay_stable(g1):
    gains = sim.PDGains.default(g1, dt=1e-3)
    idx = {n: i for i, n in enumerate(g1.joint_names)}
    scale = g1.mass / sim._pd.REFERENCE_MASS
    assert gains.kp[idx["left_knee_joint"]] == pytest.approx(250 * scale)
    assert gains.kd[idx["left_hip_pitch_joint"]] == pytest.approx(5 * scale)
    assert gains.kp[idx["right_ankle_pitch_joint"]] == pytest.approx(300 * scale)
    assert gains.kp[idx["left_elbow_joint"]] == pytest.approx(40 * scale)
    # The wrist roll moves ~3.6e-4 kg m^2: Kd 1 would chatter at 1 kHz, so it is capped.
    assert gains.kd[idx["left_wrist_roll_joint"]] < 0.5
    with pytest.raises(SimError, match="29 actuated"):
        sim.PDController(g1, gains=sim.PDGains(kp=np.ones(3), kd=np.ones(3)))
    with pytest.raises(SimError, match=">= 0"):
        sim.PDGains(kp=-np.ones(3), kd=np.ones(3))


@pytest.mark.parametrize("name", BACKENDS)
def test_talos_loads_and_pd_stands_1_s(name):
    """Another robot: Talos (90 kg, MuJoCo orders its joints differently from Pinocchio)."""
    talos = robots.load("talos")
    with sim.make_backend(name, talos) as b:
        assert b.total_mass() == pytest.approx(talos.mass, abs=1e-4)
        rng = np.random.default_rng(2)
        q, v = _random_state(talos, rng)
        b.reset(q, v)
        np.testing.assert_allclose(np.concatenate(b.state()), np.concatenate([q, v]), atol=1e-9)
        ep = sim.run_episode(b, sim.PDController(talos), duration=1.0)
    assert not ep.fell
    assert ep.base_height.min() > talos.q_standing[2] - 0.06
    assert ep.foot_contact[-1].all()
