"""A run's report: the paper's figures as PNG, a summary, and a meshcat HTML replay.

Files written into ``<run>/report/``:

- ``cost.png``: J per call, falls marked (paper Fig. 7a);
- ``best_so_far.png``: the running minimum of J (paper Fig. 7b);
- ``weights.png``: the path of the explored weights (β vs γ for two weights, paper
  Fig. 6; a parallel-coordinates view for more);
- ``com_velocity.png``: CoM velocity of the best and of the start weights against v_des
  (paper Fig. 3), when the episodes were logged;
- ``footsteps.png``: planned footsteps, planned ZMP and the real CoM path of the best and
  of the start weights (paper Fig. 5);
- ``replay.html``: a self-contained meshcat replay of the best episode;
- ``summary.json``: the numbers.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import TuneError
from ._optimize import OptimizeResult, load_run, pool_break_of, run_info
from ._store import Record

__all__ = ["REPORT_DIR", "report_summary", "write_replay_html", "write_report"]

_log = logging.getLogger(__name__)

REPORT_DIR = "report"
#: Frame rate of the HTML replay. [Hz]
REPLAY_FPS = 30.0


def report_summary(result: OptimizeResult) -> dict[str, Any]:
    """The run in JSON-able numbers (what ``robustwalk report --json`` prints)."""
    history = result.history
    statuses: dict[str, int] = {}
    for r in history:
        statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
    start = result.start_record()
    info = run_info(result.run_dir)
    walls = [r.wall_time for r in history if r.wall_time is not None]
    return {
        "run_dir": str(result.run_dir),
        "scenario": result.scenario.name,
        "seed": result.seed,
        "evaluations": len(history),
        "calls_requested": info["meta"].get("calls"),
        "falls": sum(bool(r.fell) for r in history),
        # Over every episode (K per evaluation with [random] / episodes = K; else one).
        "episodes_fell": result.falls[0],
        "episodes_run": result.falls[1],
        "statuses": statuses,
        "worker_deaths": _worker_deaths(info["events"]),
        "best_cost": result.best_cost,
        "best_weights": result.best_weights,
        "best_call": result.best_call,
        "best_fell": bool(result.best_record().fell),
        "start_cost": None if start is None else start.cost,
        "start_weights": None if start is None else start.weights,
        "costs": [r.cost for r in history],
        "best_so_far": result.best_so_far.tolist(),
        "median_evaluation_wall_s": float(np.median(walls)) if walls else None,
    }


def _worker_deaths(events: list[dict[str, Any]]) -> int:
    """Worker processes lost: each own death, plus one per pool that broke under several
    calls at once (their events share the `pool_break` prefix naming them all)."""
    own = sum(e["kind"] == "worker-died" for e in events)
    breaks = {pool_break_of(e["message"]) for e in events if e["kind"] == "pool-broken"}
    return own + len(breaks)


def write_report(run_dir: str | Path, *, replay: bool = True) -> dict[str, Any]:
    """Write the report of a run directory into ``<run>/report``.

    Args:
        run_dir: a run directory (finished or not).
        replay: also write the meshcat HTML replay of the best episode (needs its log).

    Returns:
        `report_summary` plus ``files``: the files written, relative to the run directory.
    """
    import matplotlib

    matplotlib.use("Agg")
    result = load_run(run_dir)
    out = result.run_dir / REPORT_DIR
    out.mkdir(exist_ok=True)
    files: list[str] = []
    summary = report_summary(result)

    def save(fig: Any, name: str) -> None:
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        import matplotlib.pyplot as plt

        plt.close(fig)
        files.append(f"{REPORT_DIR}/{name}")

    save(_fig_cost(result), "cost.png")
    save(_fig_best(result), "best_so_far.png")
    save(_fig_weights(result), "weights.png")
    traces = {
        label: _load_trace(result.run_dir, rec)
        for label, rec in (("best", result.best_record()), ("start", result.start_record()))
    }
    traces = {k: v for k, v in traces.items() if v is not None}
    if traces:
        save(_fig_com_velocity(result, traces), "com_velocity.png")
        if any("footsteps" in tr for tr in traces.values()):
            save(_fig_footsteps(result, traces), "footsteps.png")
    if replay and "best" in traces and "q" in traces["best"]:
        try:
            write_replay_html(result.scenario.robot, traces["best"], out / "replay.html")
            files.append(f"{REPORT_DIR}/replay.html")
        except Exception as e:  # the figures stand on their own; say why there is no replay
            _log.warning("no HTML replay: %s", e)
            summary["replay_error"] = f"{type(e).__name__}: {e}"
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    files.append(f"{REPORT_DIR}/summary.json")
    return summary


def _load_trace(run_dir: Path, record: Record | None) -> dict[str, np.ndarray] | None:
    if record is None or not record.episode:
        return None
    path = run_dir / record.episode
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        trace = {k: z[k] for k in z.files}
    trace["_label_weights"] = record.weights  # type: ignore[assignment]
    trace["_cost"] = record.cost  # type: ignore[assignment]
    return trace


def _fmt_weights(w: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:.3g}" for k, v in w.items())


def _fig_cost(result: OptimizeResult) -> Any:
    import matplotlib.pyplot as plt

    calls = np.array([r.call for r in result.history]) + 1
    costs = result.costs
    fell = np.array([bool(r.fell) for r in result.history])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(calls, costs, "-", color="0.6", lw=1)
    ax.plot(calls[~fell], costs[~fell], "o", color="tab:blue", label="walked")
    if fell.any():
        ax.plot(calls[fell], costs[fell], "x", color="tab:red", label="fell / failed")
    if np.all(costs > 0) and costs.max() / max(costs.min(), 1e-12) > 100:
        ax.set_yscale("log")
    ax.set_xlabel("call")
    ax.set_ylabel("J(δ)")
    ax.set_title(f"{result.scenario.name}: BO cost per call")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    return fig


def _fig_best(result: OptimizeResult) -> Any:
    import matplotlib.pyplot as plt

    calls = np.array([r.call for r in result.history]) + 1
    best = result.best_so_far
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.step(calls, best, where="post", color="tab:green")
    ax.plot(calls, best, ".", color="tab:green")
    if np.all(best > 0) and best.max() / max(best.min(), 1e-12) > 100:
        ax.set_yscale("log")
    ax.set_xlabel("call")
    ax.set_ylabel("min J so far")
    ax.set_title(
        f"{result.scenario.name}: best J = {result.best_cost:.4g} at call {result.best_call + 1}"
    )
    ax.grid(alpha=0.3)
    return fig


def _fig_weights(result: OptimizeResult) -> Any:
    import matplotlib.pyplot as plt

    space = result.scenario.weights
    names = space.tuned
    w = np.array([[r.weights[n] for n in names] for r in result.history])
    order = np.arange(len(w))
    calls = np.array([r.call for r in result.history]) + 1  # counted from 1, as the cost plot
    best = result.history.index(result.best_record())
    if len(names) == 2:
        fig, ax = plt.subplots(figsize=(5.2, 4.6))
        ax.plot(w[:, 0], w[:, 1], "-", color="0.75", lw=0.8, zorder=1)
        sc = ax.scatter(w[:, 0], w[:, 1], c=calls, cmap="viridis", zorder=2, clip_on=False)
        # Markers on a bound (β = 0 is common) are drawn whole, not cut by the axes.
        ax.plot(*w[0], "s", ms=10, mfc="none", mec="k", label="start", clip_on=False, zorder=3)
        ax.plot(*w[best], "*", ms=16, color="tab:red", label="best", clip_on=False, zorder=4)
        for j, (set_lim, set_scale) in enumerate(
            ((ax.set_xlim, ax.set_xscale), (ax.set_ylim, ax.set_yscale))
        ):
            lo, hi = space.bounds[names[j]]
            if names[j] in space.log:
                set_scale("log")
                pad = (hi / lo) ** 0.03
                set_lim(lo / pad, hi * pad)
            else:
                pad = 0.03 * (hi - lo)
                set_lim(lo - pad, hi + pad)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        fig.colorbar(sc, ax=ax, label="call (from 1, as in cost.png)")
        ax.legend(loc="best")
    elif len(names) == 1:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        ax.plot(order + 1, w[:, 0], "o-", color="tab:blue")
        ax.plot(best + 1, w[best, 0], "*", ms=16, color="tab:red", label="best")
        ax.set_xlabel("call")
        ax.set_ylabel(names[0])
        if names[0] in space.log:
            ax.set_yscale("log")
        ax.legend(loc="best")
    else:
        # Normalized to the bounds, on the scale the optimizer explores (log or linear).
        log = np.array([n in space.log for n in names])
        lo = np.array([space.bounds[n][0] for n in names])
        hi = np.array([space.bounds[n][1] for n in names])
        z = np.empty_like(w, dtype=float)
        for j in range(len(names)):
            f = np.log if log[j] else (lambda x: x)
            z[:, j] = (f(w[:, j]) - f(lo[j])) / (f(hi[j]) - f(lo[j]))
        fig, ax = plt.subplots(figsize=(7.5, 4.2))
        cmap = plt.get_cmap("viridis")
        for i, row in enumerate(z):
            ax.plot(range(len(names)), row, color=cmap(i / max(1, len(z) - 1)), alpha=0.6)
        ax.plot(range(len(names)), z[0], "k--", lw=2, label="start")
        ax.plot(range(len(names)), z[best], color="tab:red", lw=3, label="best")
        ax.set_xticks(
            range(len(names)),
            [
                f"{n}\n[{a:g}, {b:g}]{' log' if g else ''}"
                for n, a, b, g in zip(names, lo, hi, log, strict=True)
            ],
        )
        ax.set_ylabel("weight, normalized to its bounds")
        ax.legend(loc="best")
    ax.set_title(f"{result.scenario.name}: explored weights")
    ax.grid(alpha=0.3)
    return fig


_COLORS = {"best": "tab:green", "start": "tab:orange"}


def _fig_com_velocity(result: OptimizeResult, traces: dict[str, dict]) -> Any:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    for label, tr in traces.items():
        t = tr["t"]
        text = f"{label}: {_fmt_weights(tr['_label_weights'])} (J = {tr['_cost']:.3g})"
        for k, ax in enumerate(axes):
            ax.plot(t, tr["com_vel"][:, k], color=_COLORS[label], label=text if k == 0 else None)
    ref = next(iter(traces.values()))
    if "v_des" in ref and len(ref["v_des"]):
        for k, ax in enumerate(axes):
            ax.plot(ref["t"], ref["v_des"][:, k], "k--", lw=1, label="v_des" if k == 0 else None)
    for p in result.scenario.pushes:
        for ax in axes:
            ax.axvspan(p.start, p.start + p.duration, color="tab:red", alpha=0.2)
    axes[0].set_ylabel("CoM vx [m/s]")
    axes[1].set_ylabel("CoM vy [m/s]")
    axes[1].set_xlabel("t [s]")
    # Below the plots, where it covers no curve.
    axes[0].set_title(f"{result.scenario.name}: CoM velocity, best vs start weights")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize=7,
               ncol=1, frameon=False)
    fig.tight_layout()
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def _fig_footsteps(result: OptimizeResult, traces: dict[str, dict]) -> Any:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(
        len(traces), 1, figsize=(8.0, 2.6 * len(traces)), squeeze=False, layout="constrained"
    )
    for ax, (label, tr) in zip(axes[:, 0], traces.items(), strict=True):
        length, width = tr.get("sole_size", np.array([0.17, 0.05]))
        for k, f in enumerate(tr.get("footsteps", np.zeros((0, 3)))):
            left = bool(tr["footstep_side"][k]) if "footstep_side" in tr else True
            ax.add_patch(
                Rectangle(
                    (f[0] - length / 2, f[1] - width / 2),
                    length,
                    width,
                    fill=False,
                    ec="tab:blue" if left else "tab:purple",
                )
            )
        if "plan_zmp" in tr:
            ax.plot(
                tr["plan_zmp"][:, 0],
                tr["plan_zmp"][:, 1],
                "-",
                color="tab:red",
                lw=0.8,
                label="planned ZMP",
            )
        if "plan_com" in tr:
            ax.plot(
                tr["plan_com"][:, 0],
                tr["plan_com"][:, 1],
                "--",
                color="k",
                lw=0.8,
                label="planned CoM",
            )
        ax.plot(
            tr["com"][:, 0], tr["com"][:, 1], "-", color=_COLORS[label], lw=1.5, label="real CoM"
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{label}: {_fmt_weights(tr['_label_weights'])}", fontsize=9)
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("x [m]")
    return fig


def write_replay_html(robot_name: str, trace: dict[str, np.ndarray], path: str | Path) -> Path:
    """A self-contained HTML file replaying ``trace["q"]`` in meshcat, at `REPLAY_FPS`.

    The camera looks at the walk from a three-quarter view far enough back to hold the
    whole robot over the whole walk; the planned footsteps (``trace["footsteps"]``,
    ``trace["sole_size"]``) and the CoM path (``trace["com"]``) are drawn on the ground
    when the trace has them. Starts a meshcat server on localhost for the time it takes
    to build the scene.

    Args:
        robot_name: the `robots.load` name.
        trace: with ``t`` (n,) [s] and ``q`` (n, nq).
        path: the HTML file to write.
    """
    import meshcat
    import meshcat.animation
    import meshcat.geometry as mg
    import meshcat.transformations as mt
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    import robots

    class _IndexedMeshVisualizer(MeshcatVisualizer):
        """Binary STL meshes sent as indexed triangle meshes (`_indexed_stl`)."""

        def loadMeshFromFile(self, geometry_object):
            mesh = _indexed_stl(geometry_object.meshPath, mg)
            if mesh is None:
                return super().loadMeshFromFile(geometry_object)
            # Flat shading, as the STL's own face normals drew it: the normals three.js
            # would average over the shared vertices smear the hard edges.
            r, g, b, a = (float(c) for c in geometry_object.meshColor)
            material = mg.MeshPhongMaterial(
                color=int(r * 255) * 256**2 + int(g * 255) * 256 + int(b * 255),
                opacity=a,
                flatShading=True,
            )
            return mg.Mesh(mesh, material)

    robot = robots.load(robot_name)
    t = np.asarray(trace["t"], dtype=float)
    q = np.asarray(trace["q"], dtype=float)
    if q.ndim != 2 or q.shape[1] != robot.nq or len(t) != len(q):
        raise TuneError(f"trace q has shape {q.shape}, expected (n, {robot.nq})")
    if len(t) == 0:
        raise TuneError("empty trace: nothing to replay")
    frames = np.arange(t[0], t[-1] + 1e-9, 1.0 / REPLAY_FPS)
    idx = np.clip(np.searchsorted(t, frames), 0, len(t) - 1)
    dirs = [str(d) for d in robot.package_dirs]
    visual = pin.buildGeomFromUrdf(
        robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs
    )
    # meshcat prints the server URL: keep the library quiet.
    with contextlib.redirect_stdout(io.StringIO()):
        vis = meshcat.Visualizer()
    proc = getattr(vis.window, "server_proc", None)
    try:
        # Visual meshes only: the collision geometry would double the file for nothing.
        viz = _IndexedMeshVisualizer(robot.model, pin.GeometryModel(), visual)
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName=robot.name)
        _draw_plan(vis, trace, mg, mt)
        _frame_camera(vis, q[:, :3], float(robot.q_standing[2]), mt)
        anim = meshcat.animation.Animation(default_framerate=REPLAY_FPS)
        for frame, i in enumerate(idx):
            with anim.at_frame(vis, frame) as f:
                viz.viewer = f
                viz.display(q[i])
        viz.viewer = vis
        vis.set_animation(anim, play=True, repetitions=0)
        html = vis.static_html()
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except Exception:
                proc.kill()
    path = Path(path)
    path.write_text(html)
    return path


def _indexed_stl(path: str, mg: Any) -> Any:
    """A binary STL file as a meshcat indexed triangle mesh (float32 vertices, each shared
    vertex once, uint32 faces), or None if it is not binary STL. A binary STL stores 50
    bytes a triangle (three full vertices and a normal), the indexed form about 18: the
    meshes are most of the replay's size (G1's visual meshes: 14.5 MB of STL)."""
    if not str(path).lower().endswith(".stl"):
        return None
    raw = Path(path).read_bytes()
    if len(raw) < 84:
        return None
    n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    if n == 0 or len(raw) != 84 + 50 * n:  # ASCII STL (or a damaged file): meshcat's own
        return None
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    corners = np.frombuffer(raw, dtype=record, count=n, offset=84)["v"].reshape(-1, 3)
    vertices, faces = np.unique(corners, axis=0, return_inverse=True)
    return mg.TriangularMeshGeometry(
        vertices.astype(np.float32), faces.reshape(-1, 3).astype(np.uint32)
    )


def _draw_plan(vis: Any, trace: dict[str, np.ndarray], mg: Any, mt: Any) -> None:
    """The planned footsteps (thin boxes on the ground) and the CoM path (a line)."""
    steps = np.asarray(trace.get("footsteps", np.zeros((0, 3))), dtype=float)
    length, width = np.asarray(trace.get("sole_size", (0.17, 0.05)), dtype=float)[:2]
    left = np.asarray(trace.get("footstep_side", np.ones(len(steps), dtype=bool)), dtype=bool)
    for k, f in enumerate(steps):
        colour = 0x1f77b4 if left[k] else 0x9467bd
        node = vis["plan"]["footsteps"][f"{k:03d}"]
        node.set_object(
            mg.Box([length, width, 0.002]),
            mg.MeshLambertMaterial(color=colour, opacity=0.6, transparent=True),
        )
        node.set_transform(mt.translation_matrix([f[0], f[1], 0.001]))
    com = np.asarray(trace.get("com", np.zeros((0, 3))), dtype=float)
    com = com[np.all(np.isfinite(com), axis=1)]
    if len(com) > 1:
        ground = np.column_stack([com[:, 0], com[:, 1], np.full(len(com), 0.003)])
        vis["plan"]["com"].set_object(
            mg.Line(mg.PointsGeometry(ground.T.astype(np.float32)),
                    mg.LineBasicMaterial(color=0xd62728))
        )


def _frame_camera(vis: Any, base: np.ndarray, height: float, mt: Any) -> None:
    """Aim meshcat's camera at the middle of the walk from a three-quarter view (ahead
    of the robot, to its right, above), far enough back to hold the robot (``height``
    [m]) and the whole path of its base ``base`` (n, 3) [m]."""
    xy = base[np.all(np.isfinite(base), axis=1), :2]
    lo, hi = (xy.min(axis=0), xy.max(axis=0)) if len(xy) else (np.zeros(2), np.zeros(2))
    centre = (lo + hi) / 2
    extent = max(float(np.max(hi - lo)), 2.0 * height)
    distance = 1.6 * extent + 1.0  # [m]
    vis["/Cameras/default"].set_transform(
        mt.translation_matrix([centre[0], centre[1], 0.5 * height])
    )
    # The camera's own position is in meshcat's y-up frame: (x, up, -y).
    d = distance / np.sqrt(3.0)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [d, 0.6 * d, d])
