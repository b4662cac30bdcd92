"""planner.push_capacity: the LIPM's capture bound on a push, checked by simulating it."""

import json
import math

import numpy as np
import pytest

import planner
import robots
from planner import Gait, Weights

#: G1's paper-speed cadence and its crouched model (tune.paper_speed("g1")).
G1_FAST = dict(velocity=1.0, velocity_ramp=1.0, step_duration=0.35, double_support=0.05,
               lift_height=0.03, dt=0.05)
#: The ten push starts of S1(b) (issue 14).
S1B_STARTS = np.round(np.arange(4.5, 5.45, 0.1), 2)


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


@pytest.fixture(scope="module")
def g1_plan(g1):
    return planner.plan(g1, Gait(velocity=0.5), Weights.uniform(beta=70, gamma=30))


def _final_dcm_excess(plan, mass, force, direction, start, duration, footholds=None, axis=None):
    """Simulate the DCM on the push's axis from the plan's state at ``start`` with the
    push and the ZMP always on the support edge on the push's side along ``axis``
    (default the push's main axis; the best a controller can do), until 3 s after the
    plan's end; return the final DCM minus the final support edge, along the push (> 0:
    it diverges, the walk falls)."""
    d = np.asarray(direction, float) / np.hypot(*direction)
    a = int(np.argmax(np.abs(d))) if axis is None else axis
    sign = math.copysign(1.0, d[a])
    half = 0.5 * plan.sole_size[a]
    w = plan.omega
    s = plan.sample(start)
    xi = s.com_position[a] + s.com_velocity[a] / w
    h = 1e-3
    steps = plan.footsteps
    t = start
    edge = None
    while t < plan.duration + 3.0:
        tm = t + 0.5 * h
        if footholds is None:
            smp = plan.sample(min(tm, plan.duration))
            feet = [smp.feet[side].position[a] for side in smp.contacts]
        else:
            on = [i for i, f in enumerate(steps) if f.t_start <= tm < f.t_end]
            if tm >= plan.duration:
                on = [i for i, f in enumerate(steps) if f.t_end >= plan.duration]
            feet = [footholds[i, a] for i in on]
        edge = max(sign * f for f in feet) * sign + sign * half
        push = force * d[a] if start <= tm < start + duration else 0.0
        cmp = edge - push / (mass * w**2)
        xi = math.exp(w * h) * xi + (1.0 - math.exp(w * h)) * cmp
        t += h
    return sign * (xi - edge)


@pytest.mark.parametrize("start", [4.8, 5.0, 5.3])
@pytest.mark.parametrize("direction", [(0.0, 1.0), (0.0, -1.0), (1.0, 0.5)])
def test_the_bound_is_where_the_best_zmp_stops_capturing(g1, g1_plan, start, direction):
    cap = planner.push_capacity(g1_plan, g1.mass, start=start, direction=direction)
    assert 5.0 < cap.force < 300.0
    a = cap.limiting_axis
    below = _final_dcm_excess(g1_plan, g1.mass, 0.97 * cap.force, direction, start, 0.2, axis=a)
    above = _final_dcm_excess(g1_plan, g1.mass, 1.03 * cap.force, direction, start, 0.2, axis=a)
    assert below < 0.0 < above
    if abs(cap.direction[1 - a]) > 0:  # the other axis still captures at the bound
        other = _final_dcm_excess(g1_plan, g1.mass, 1.0 * cap.force, direction, start, 0.2,
                                  axis=1 - a)
        assert other < 0.0
    assert cap.impulse == pytest.approx(0.2 * cap.force)


def test_adapted_footholds_take_more_and_stay_reachable(g1, g1_plan):
    gait = g1_plan.gait
    for start in (4.8, 5.0, 5.3):
        fixed = planner.push_capacity(g1_plan, g1.mass, start=start)
        cap = planner.push_capacity(g1_plan, g1.mass, start=start, adapt_footholds=True)
        assert cap.adapted and cap.force > fixed.force + 1.0
        f = cap.footholds
        # Footholds that land before start + reaction are the plan's.
        for i, step in enumerate(g1_plan.footsteps):
            if step.t_start < start + 0.1 - 1e-9:
                np.testing.assert_allclose(f[i], g1_plan.footholds_xy[i], atol=1e-12)
            if i >= 2:
                dy = f[i, 1] - f[i - 1, 1]
                lo, hi = gait.step_width_min, gait.step_width_max
                if step.side is robots.Side.RIGHT:
                    lo, hi = -hi, -lo
                assert lo - 1e-7 <= dy <= hi + 1e-7
        below = _final_dcm_excess(g1_plan, g1.mass, 0.97 * cap.force, (0, 1), start, 0.2, f)
        above = _final_dcm_excess(g1_plan, g1.mass, 1.03 * cap.force, (0, 1), start, 0.2, f)
        assert below < 0.0 < above


def test_a_longer_push_or_a_sole_margin_takes_less(g1, g1_plan):
    base = planner.push_capacity(g1_plan, g1.mass, start=5.0)
    longer = planner.push_capacity(g1_plan, g1.mass, start=5.0, duration=0.4)
    margin = planner.push_capacity(g1_plan, g1.mass, start=5.0, sole_margin=0.005)
    hips = planner.push_capacity(g1_plan, g1.mass, start=5.0, cmp_margin=0.01, cmp_duration=0.3)
    assert longer.force < base.force and longer.impulse > base.impulse
    assert margin.force < base.force < hips.force
    # The CMP widening adds its discounted width to the slack.
    widening = 0.01 * (1 - math.exp(-g1_plan.omega * 0.3))
    assert hips.slack[1] - base.slack[1] == pytest.approx(widening)


def test_the_papers_60_n_push_exceeds_g1s_lipm_capacity_and_not_talos(g1):
    # Issue 14's S1(b): 60 N x 0.2 s sideways at 4.5 ... 5.4 s, at 1.0 m/s. In the LIPM
    # with the plan's footholds G1 (33 kg, 5 cm soles) cannot recover it at any of the
    # ten starts; Talos (90 kg, 11 cm soles) can, and beta = 70 raises its worst start
    # (the paper's finding, in the model).
    crouched = robots.load(str(robots.EXAMPLES_DIR / "g1_crouched.toml"))
    talos = robots.load("talos")
    worst = {}
    for beta in (0.0, 70.0):
        w = Weights.uniform(beta=beta, gamma=0.0)
        g1_plan = planner.plan(crouched, Gait(**G1_FAST), w)
        g1_forces = [planner.push_capacity(g1_plan, crouched.mass, start=t).force
                     for t in S1B_STARTS]
        assert max(g1_forces) < 50.0
        t_plan = planner.plan(talos, Gait(velocity=1.0, velocity_ramp=1.0, lift_height=0.09), w)
        t_forces = [planner.push_capacity(t_plan, talos.mass, start=t).force for t in S1B_STARTS]
        worst[beta] = min(t_forces)
    assert worst[70.0] > 100.0 > worst[0.0] > 60.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"start": 12.0}, "start=12.0"),
        ({"start": 5.0, "duration": 0.0}, "duration=0.0"),
        ({"start": 5.0, "direction": (0.0, 0.0)}, "direction="),
        ({"start": 5.0, "reaction": -0.1}, "reaction=-0.1"),
        ({"start": 5.0, "sole_margin": 0.05}, "sole_margin=0.05"),
    ],
)
def test_bad_arguments_are_named(g1, g1_plan, kwargs, match):
    with pytest.raises(planner.PlannerError, match=match):
        planner.push_capacity(g1_plan, g1.mass, **kwargs)
    with pytest.raises(planner.PlannerError, match="mass=-1"):
        planner.push_capacity(g1_plan, -1.0, start=5.0)


def test_plan_command_bounds_the_push_and_draws_it(tmp_path, capsys):
    from tune.cli import main

    out = tmp_path / "plan"
    argv = ["plan", "--velocity", "0.5", "--push-capacity", "4.8:5.0", "--push-direction",
            "0,-1", "--out", str(out), "--json"]
    assert main(argv) == 0
    cap = json.loads(capsys.readouterr().out)["push_capacity"]
    assert [r["start"] for r in cap["rows"]] == pytest.approx([4.8, 4.9, 5.0])
    assert cap["direction"] == [0.0, -1.0] and cap["duration"] == 0.2
    g1 = robots.load("g1")
    p = planner.Plan.from_json((out / "plan.json").read_text())
    for r in cap["rows"]:
        ref = planner.push_capacity(p, g1.mass, start=r["start"], direction=(0, -1))
        assert r["force_fixed"] == pytest.approx(ref.force, rel=1e-9)
        assert r["force_adapted"] >= r["force_fixed"]
        assert r["stance"] in ("left", "right", "double")
    assert (out / "push_capacity.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--push-capacity", "4.5:x"], "--push-capacity"),
        (["--push-capacity", "5:4"], "--push-capacity"),
        (["--push-capacity", "12"], "start=12.0"),
        (["--push-capacity", "5", "--push-direction", "1"], "--push-direction"),
        (["--push-capacity", "5", "--push-duration", "0"], "duration=0.0"),
    ],
)
def test_plan_command_bad_push_capacity_exits_2_and_writes_nothing(tmp_path, capsys, argv,
                                                                    match):
    from tune.cli import main

    out = tmp_path / "nothing"
    assert main(["plan", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
