"""The report's and the walk's figures: what they count and label, and that nothing on
them is hidden (a colour bar of calls from 1, markers on a bound drawn whole, legends
off the curves, panel titles apart, the fall named)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

import planner
import tune
from tune import _report


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    # A quadratic whose minimum is the start point, on the bounds' corner (1000, 1000): the
    # best point sits on the edge of the plot, as beta = 0 does in the README's run.
    spec = tune.ObjectiveSpec(kind="quadratic", minimum={"beta": 1000.0, "gamma": 1000.0})
    scenario = tune.PRESETS["s2-push"].replace(name="quad", objective=spec, seed=1)
    return tune.optimize(scenario, out=tmp_path_factory.mktemp("run") / "r", calls=8,
                         initial_points=4)


def _trace(shift: float) -> dict:
    t = np.linspace(0.0, 4.0, 201)
    vx = np.where((t > 1.0) & (t < 3.0), 0.4, 0.0) + shift
    return {
        "t": t,
        "com_vel": np.column_stack([vx, 0.02 * np.sin(6 * t), 0 * t]),
        "com": np.column_stack([np.cumsum(vx) * 0.02, 0 * t, 0.68 + 0 * t]),
        "v_des": np.column_stack([np.where((t > 1.0) & (t < 3.0), 0.4, 0.0), 0 * t]),
        "footsteps": np.array([[0.0, 0.1, 0.0], [0.2, -0.1, 0.0], [0.4, 0.1, 0.0]]),
        "footstep_side": np.array([True, False, True]),
        "sole_size": np.array([0.17, 0.05]),
        "_label_weights": {"beta": 0.0, "gamma": 300.0},
        "_cost": 0.5,
    }


def test_the_weights_colour_bar_counts_calls_from_one_and_the_best_star_is_whole(result):
    fig = _report._fig_weights(result)
    ax = fig.axes[0]
    scatter = ax.collections[0]
    assert (scatter.norm.vmin, scatter.norm.vmax) == (1, len(result.history))  # as cost.png
    star = next(line for line in ax.lines if line.get_marker() == "*")
    assert tuple(star.get_xdata()) + tuple(star.get_ydata()) == (1000.0, 1000.0)  # a bound ...
    assert not star.get_clip_on()  # ... and drawn whole, inside the axes
    assert ax.get_xlim()[1] > 1000.0 and ax.get_ylim()[1] > 1000.0
    plt.close(fig)


def test_the_velocity_legend_covers_no_curve(result):
    fig = _report._fig_com_velocity(result, {"best": _trace(0.0), "start": _trace(0.05)})
    fig.canvas.draw()
    assert all(ax.get_legend() is None for ax in fig.axes)  # no legend inside the plots
    (legend,) = fig.legends
    box = legend.get_window_extent()
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent())
    plt.close(fig)


def test_the_footstep_panel_titles_do_not_collide(result):
    fig = _report._fig_footsteps(result, {"best": _trace(0.0), "start": _trace(0.05)})
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    top, bottom = fig.axes
    title = bottom.title.get_window_extent(renderer)
    assert not title.overlaps(top.get_tightbbox(renderer))
    plt.close(fig)


def test_the_walk_figures_name_the_fall(tmp_path, monkeypatch):
    import robots

    g1 = robots.load("g1")
    plan = planner.plan(g1, planner.Gait(duration=3.0, t_start_walk=1.0, t_stop_walk=2.0))
    labels = {}
    save = matplotlib.figure.Figure.savefig

    def record(fig, path, *args, **kwargs):
        legend = fig.axes[0].get_legend()
        labels[str(path).rsplit("/", 1)[-1]] = [t.get_text() for t in legend.get_texts()]
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    from planner.plots import save_figures

    save_figures(plan, tmp_path, fall_time=1.5)
    assert "fall (1.50 s)" in labels["rcof.png"]
    assert "fall (1.50 s)" in labels["com_velocity.png"]
