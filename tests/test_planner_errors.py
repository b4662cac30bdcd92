"""Every error path of the planner, and the `robustwalk plan` command."""

import json
import math

import numpy as np
import pytest

import planner
import robots
from planner import Gait, PlannerError, Weights
from robots import Side
from tune.cli import main


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def test_planner_error_is_a_value_error():
    assert issubclass(PlannerError, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": (0.0, 1.0)}, "alpha_x must be > 0"),
        ({"alpha": -1.0}, "alpha_x must be > 0"),
        ({"beta": (1.0, -2.0)}, "beta_y must be >= 0"),
        ({"gamma": (math.nan, 1.0)}, "gamma_x must be finite"),
        ({"beta": math.inf}, "beta_x must be finite"),
        ({"gamma": "big"}, "gamma must be a number or an"),
        ({"alpha": (1.0, 2.0, 3.0)}, "alpha must be a number or an"),
        ({"beta": ("a", 1.0)}, "beta_x must be a number"),
    ],
)
def test_bad_weights(kwargs, match):
    with pytest.raises(PlannerError, match=match):
        Weights(**kwargs)


def test_weights_uniform_and_int_accepted():
    w = Weights.uniform(alpha=2, beta=70, gamma=30)
    assert w.alpha == (2.0, 2.0) and w.beta == (70.0, 70.0) and w.gamma == (30.0, 30.0)
    assert isinstance(w.alpha[0], float)
    with pytest.raises(PlannerError, match="beta_x must be >= 0"):
        Weights.uniform(beta=-1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"step_duration": -0.4}, "step_duration must be > 0"),
        ({"double_support": 0.0}, "double_support must be > 0"),
        ({"double_support": 0.4}, "double_support=0.4 s must be shorter than step_duration"),
        ({"dt": 0.0}, "dt must be > 0"),
        ({"dt": math.nan}, "dt must be finite"),
        ({"dt": 0.07}, "not a whole multiple of the planner sample time dt=0.07"),
        ({"duration": 9.95}, "duration=9.95 s is not a whole multiple"),
        ({"duration": 1.0, "t_start_walk": 0.2, "t_stop_walk": 0.5}, "too short for one step"),
        ({"t_start_walk": 5.0, "t_stop_walk": 3.0}, "t_start_walk <= t_stop_walk"),
        ({"t_stop_walk": 12.0}, "t_stop_walk <= duration"),
        ({"step_length_min": 0.5, "step_length_max": 0.2}, "step_length_min=0.5 m exceeds"),
        ({"step_width_min": 0.3, "step_width_max": 0.2}, "step_width_min=0.3 m exceeds"),
        ({"step_width": -0.2}, "step_width must be > 0"),
        ({"lift_height": 0.0}, "lift_height must be > 0"),
        ({"velocity": math.inf}, "velocity must be finite"),
        ({"first_swing": "left"}, "first_swing must be a robots.Side"),
        ({"step_duration": "slow"}, "step_duration must be a number"),
    ],
)
def test_bad_gait(kwargs, match):
    with pytest.raises(PlannerError, match=match):
        Gait(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mu_max": 0.0}, "mu_max must be > 0"),
        ({"mu_max": math.nan}, "mu_max must be finite"),
        ({"zmp_margin": -0.01}, "zmp_margin must be >= 0"),
        ({"zmp_margin": 0.03}, "leaves no room inside"),
        ({"initial_com": [0.5, 0.0]}, "initial ZMP .* outside the support"),
        ({"initial_com": [0.0, 0.0, -0.1]}, "CoM must be above the ground"),
        ({"initial_com": [0.0]}, "initial_com must have 2 or 3 components"),
        ({"initial_com_velocity": [math.nan, 0.0]}, "initial_com_velocity must be finite"),
        ({"initial_com_acceleration": [9.0, 0.0]}, "initial CoM acceleration needs"),
        ({"initial_feet": {Side.LEFT: [0, 0.1]}}, "initial_feet must map"),
        ({"initial_feet": {Side.LEFT: [0, -0.1], Side.RIGHT: [0, 0.1]}}, "left foot must be"),
        ({"initial_feet": {Side.LEFT: [0, 0.1, 0.1], Side.RIGHT: [0, -0.1, 0.0]}}, "flat ground"),
    ],
)
def test_bad_plan_arguments(g1, kwargs, match):
    with pytest.raises(PlannerError, match=match):
        planner.plan(g1, **kwargs)


def test_bad_step_widths_for_the_robot(g1):
    with pytest.raises(PlannerError, match="must lie in"):
        planner.plan(g1, Gait(step_width=0.5, step_width_max=0.4))
    with pytest.raises(PlannerError, match="below the sole width"):
        planner.plan(g1, Gait(step_width_min=0.02))


def test_bad_types(g1):
    with pytest.raises(PlannerError, match=r"gait must be a planner\.Gait"):
        planner.plan(g1, {"velocity": 1.0})
    with pytest.raises(PlannerError, match=r"weights must be a planner\.Weights"):
        planner.plan(g1, Gait(), (1, 0, 0))


def test_infeasible_request_names_the_friction_cone(g1):
    with pytest.raises(PlannerError, match=r"friction cone mu_max=0\.05") as info:
        planner.plan(g1, Gait(velocity=3.0), mu_max=0.05)
    assert "infeasible" in str(info.value) and "v_des=3" in str(info.value)


def test_infeasible_reach_is_named(g1):
    # Feet forced 1 m apart: the CoM cannot sway from one stance foot to the other.
    gait = Gait(step_width=1.0, step_width_min=1.0, step_width_max=1.1)
    with pytest.raises(PlannerError, match="infeasible walking request") as info:
        planner.plan(g1, gait)
    assert "reachable step box" in str(info.value)


def test_plan_command_writes_plan_and_figures(tmp_path, capsys):
    out = tmp_path / "plan"
    code = main(
        [
            "plan",
            "--robot",
            "g1",
            "--velocity",
            "1.0",
            "--beta",
            "70",
            "--gamma",
            "30",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    for name in ("plan.json", "footsteps.png", "com_velocity.png", "rcof.png"):
        assert (out / name).stat().st_size > 1000, name
    text = capsys.readouterr().out
    assert "RCoF" in text and "footsteps.png" in text
    plan = planner.Plan.from_json((out / "plan.json").read_text())
    assert plan.weights == Weights.uniform(beta=70, gamma=30)
    assert plan.rcof.max() <= 0.4 + 1e-5


def test_plan_command_per_axis_weights_and_json(tmp_path, capsys):
    out = tmp_path / "p"
    code = main(
        [
            "plan",
            "--robot",
            "talos",
            "--beta-y",
            "500",
            "--gamma-x",
            "10",
            "--duration",
            "6",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["robot"] == "talos" and summary["peak_rcof"] <= 0.4 + 1e-5
    plan = planner.Plan.from_json((out / "plan.json").read_text())
    # The axes not given keep the defaults, the paper's robust weights (β = 70, γ = 30).
    assert plan.weights == Weights(alpha=(1, 1), beta=(70, 500), gamma=(10, 30))
    assert plan.duration == 6.0


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--beta", "-1"], "beta_x must be >= 0"),
        (["--alpha-y", "nan"], "alpha_y must be finite"),
        (["--velocity", "3", "--mu-max", "0.05"], "friction cone"),
        (["--duration", "9.95"], "not a whole multiple"),
        (["--mu-max", "0"], "mu_max must be > 0"),
    ],
)
def test_plan_command_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "nothing"
    assert main(["plan", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match.split()[0] in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_plan_command_unknown_robot_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["plan", "--robot", "asimo", "--out", str(tmp_path / "x")])
    assert info.value.code == 2
    assert "g1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_sampling_uses_no_solver(g1, monkeypatch):
    import proxsuite

    gait = Gait(duration=3.0, t_start_walk=1.0, t_stop_walk=2.0)
    plan = planner.plan(g1, gait)
    times = np.linspace(0, 3, 50)
    before = [plan.sample(t) for t in times]
    calls = []

    class NoSolver:  # every QP of the planner (offline and receding) is built by this class
        def __init__(self, *args, **kwargs):
            calls.append(args)
            raise AssertionError("a QP solver was constructed")

    monkeypatch.setattr(proxsuite.proxqp.dense, "QP", NoSolver)
    with pytest.raises(AssertionError, match="QP solver"):  # the patch is live: planning fails
        planner.plan(g1, gait)
    calls.clear()
    after = [plan.sample(t) for t in times]
    assert calls == []
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a.com_position, b.com_position)
        np.testing.assert_array_equal(a.zmp, b.zmp)
        assert a.contacts == b.contacts and a.rcof == b.rcof


def test_bench_planner_reports_both_solvers_agreeing(capsys):
    assert main(["bench", "planner", "--json", "--repeat", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("proxsuite_ms", "osqp_ms", "variables", "constraints"):
        assert result[key] > 0, key
    assert result["proxsuite_status"] == "PROXQP_SOLVED"
    assert result["max_solution_difference"] < 1e-4
    assert result["max_violation_osqp"] < 1e-5 and result["max_violation_proxsuite"] < 1e-5


def test_bench_planner_bad_repeat_exits_2(capsys):
    assert main(["bench", "planner", "--repeat", "0"]) == 2
    assert "--repeat" in capsys.readouterr().err


def test_bench_planner_without_the_bench_extra_names_it_and_exits_2(capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec

    def find_spec(name, *args):
        return None if name == "qpsolvers" else real(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    assert main(["bench", "planner", "--json", "--repeat", "1"]) == 2
    err = capsys.readouterr().err
    assert "qpsolvers" in err and "[bench]" in err and "Traceback" not in err
