"""The paper's trade-offs over weight sweeps, and per-axis weights acting per axis."""

import itertools

import numpy as np
import pytest

import planner
import robots
from planner import Weights


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def _single_support(plan):
    return np.array([len(plan.sample(t).contacts) == 1 for t in plan.times])


def _zmp_error(plan):
    """Mean |z − z_ref| per axis over the single-support knots (z_ref = sole centre). [m]"""
    ss = _single_support(plan)
    return np.abs(plan.zmp - plan.zmp_reference)[ss].mean(axis=0)


def _tracking_error(plan):
    """RMS of ċ − ċ_ref over the walk, x axis. [m/s]"""
    return float(np.sqrt(np.mean((plan.com_velocity - plan.velocity_reference)[:, 0] ** 2)))


def _mean_step(plan):
    return float(np.abs(plan.step_lengths()).mean())


def test_larger_beta_brings_the_zmp_closer_to_the_sole_centre(g1):
    errors = [
        np.linalg.norm(_zmp_error(planner.plan(g1, weights=Weights.uniform(beta=b))))
        for b in (0, 10, 100, 1000)
    ]
    assert all(e1 < e0 for e0, e1 in itertools.pairwise(errors)), errors
    assert errors[-1] < 0.5 * errors[0]


def test_larger_gamma_lowers_peak_rcof_and_shortens_steps(g1):
    gammas = (0, 10, 30, 100, 1000)
    plans = [planner.plan(g1, weights=Weights.uniform(gamma=g)) for g in gammas]
    peaks = [p.rcof.max() for p in plans]
    sagittal = [np.abs(p.com_acceleration[:, 0]).max() / planner.GRAVITY for p in plans]
    rms = [np.sqrt(np.mean(p.rcof**2)) for p in plans]
    steps = [_mean_step(p) for p in plans]

    def decreasing(v):
        return all(b < a for a, b in itertools.pairwise(v))

    assert decreasing(sagittal), sagittal
    assert decreasing(rms), rms
    assert decreasing(steps), steps
    # The peak falls until the lateral sway that stepping needs (G1's narrow stance,
    # ~0.13) dominates; beyond that it stays at that floor.
    assert decreasing(peaks[:3]), peaks
    assert max(peaks[2:]) < 1.02 * min(peaks[2:]), peaks
    assert peaks[0] > 0.3 and peaks[-1] < 0.5 * peaks[0]


def test_larger_alpha_tracks_the_reference_velocity_better(g1):
    errors = [
        _tracking_error(planner.plan(g1, weights=Weights.uniform(alpha=a, beta=100, gamma=100)))
        for a in (1, 10, 100)
    ]
    assert all(b < a for a, b in itertools.pairwise(errors)), errors


def test_per_axis_weights_act_on_their_own_axis(g1):
    base = planner.plan(g1, weights=Weights.uniform())
    bx = planner.plan(g1, weights=Weights(beta=(1000, 0)))
    by = planner.plan(g1, weights=Weights(beta=(0, 1000)))
    e0, ex, ey = _zmp_error(base), _zmp_error(bx), _zmp_error(by)
    assert ex[0] < 0.5 * e0[0] and ey[1] < e0[1]
    # each β pulls its own axis more than the other one does
    assert ex[0] < ey[0] and ey[1] < ex[1]
    gx = planner.plan(g1, weights=Weights(gamma=(300, 0)))
    gy = planner.plan(g1, weights=Weights(gamma=(0, 300)))
    peak = [np.abs(p.com_acceleration).max(axis=0) for p in (base, gx, gy)]
    assert peak[1][0] < 0.8 * peak[0][0] and peak[1][0] < peak[2][0]
    assert peak[2][1] < peak[0][1] and peak[2][1] < peak[1][1]


def test_scenario_one_robust_weights_lower_rcof_and_step_length(g1):
    """The paper's scenario 1: β = 70, γ = 30 against α = 1, β = γ = 0 at 1 m/s."""
    nominal = planner.plan(g1, weights=Weights.uniform())
    robust = planner.plan(g1, weights=Weights.uniform(beta=70, gamma=30))
    assert nominal.rcof.max() > 0.3  # close to μ_max = 0.4
    assert robust.rcof.max() < 0.75 * nominal.rcof.max()
    assert _mean_step(robust) < _mean_step(nominal)
    assert _tracking_error(robust) > _tracking_error(nominal)
    walking = (nominal.times >= 3) & (nominal.times < 8)
    assert nominal.com_velocity[walking, 0].mean() == pytest.approx(1.0, abs=0.05)
