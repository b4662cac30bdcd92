"""Side by side: the same closed loop in several simulators, compared from its episode logs.

`compare` takes the `Episode` of each simulator (the same robot, plan and controller)
and returns a `Comparison`: per episode the outcome and a few scalars (`EpisodeMetrics`),
and per simulator after the first its trajectory differences from the first
(`TrajectoryDifference`), taken on the first episode's samples within the time both
episodes lasted (the other's arrays linearly interpolated when the time steps differ).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from ._episode import Episode
from ._errors import SimError


@dataclasses.dataclass(frozen=True, kw_only=True)
class EpisodeMetrics:
    """One simulator's episode in a few numbers.

    Attributes:
        label: the simulator (or the caller's label).
        fell: whether the robot fell.
        fall_time: when it fell, None if it did not. [s]
        duration: simulated time. [s]
        mean_velocity: mean forward (world x) CoM velocity over the logged samples. [m/s]
        max_foot_slip: the larger of the two feet's cumulative slip in stance. [m]
        peak_rcof: the largest measured required friction coefficient (None: no stance).
        realtime_factor: simulated seconds per wall second (> 1: faster than real time).
        wall_per_sim_s: wall seconds per simulated second (its inverse).
    """

    label: str
    fell: bool
    fall_time: float | None  # [s]
    duration: float  # [s]
    mean_velocity: float  # [m/s]
    max_foot_slip: float  # [m]
    peak_rcof: float | None
    realtime_factor: float
    wall_per_sim_s: float

    @classmethod
    def of(cls, episode: Episode, label: str | None = None) -> EpisodeMetrics:
        """The metrics of ``episode`` (labelled by its backend unless ``label`` is given)."""
        vx = np.asarray(episode.com_vel, dtype=float)[:, 0]
        vx = vx[np.isfinite(vx)]
        rcof = episode.rcof[np.isfinite(episode.rcof)]
        sim_s, wall = float(episode.duration), float(episode.wall_s)
        return cls(
            label=episode.backend if label is None else label,
            fell=bool(episode.fell),
            fall_time=float(episode.fall_time) if episode.fell else None,
            duration=sim_s,
            mean_velocity=float(vx.mean()) if vx.size else math.nan,
            max_foot_slip=float(episode.foot_slip[-1].max()) if len(episode.t) else 0.0,
            peak_rcof=float(rcof.max()) if rcof.size else None,
            realtime_factor=sim_s / wall if wall > 0 else math.nan,
            wall_per_sim_s=wall / sim_s if sim_s > 0 else math.nan,
        )


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrajectoryDifference:
    """How far episode ``other`` is from episode ``reference`` over their common time.

    Attributes:
        reference, other: the two labels.
        t_end: end of the common window [0, t_end]: the shorter episode's length. [s]
        samples: samples compared (the reference's in the window).
        com_rms, com_max: RMS and largest distance between the two CoM positions. [m]
        contact_force_rms, contact_force_max: RMS over time and feet, and largest, norm of
            the difference of a foot's ground force (fx, fy, fn), world frame. [N]
    """

    reference: str
    other: str
    t_end: float  # [s]
    samples: int
    com_rms: float  # [m]
    com_max: float  # [m]
    contact_force_rms: float  # [N]
    contact_force_max: float  # [N]


def _forces(episode: Episode) -> np.ndarray:
    """Ground force per foot (fx, fy, fn), shape (n, 2, 3). [N]"""
    return np.concatenate(
        [np.asarray(episode.foot_tangential, dtype=float),
         np.asarray(episode.foot_normal, dtype=float)[:, :, None]],
        axis=2,
    )


def _at(t: np.ndarray, ts: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` sampled at ``ts`` (rows), linearly interpolated at ``t``."""
    if ts.shape == t.shape and np.array_equal(ts, t):
        return values
    flat = values.reshape(len(ts), -1)
    out = np.column_stack([np.interp(t, ts, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((len(t), *values.shape[1:]))


def trajectory_difference(
    reference: Episode, other: Episode, *, labels: tuple[str, str] | None = None
) -> TrajectoryDifference:
    """The CoM and contact-force differences of ``other`` from ``reference``.

    Raises:
        SimError: an episode without samples.
    """
    a_label, b_label = labels or (reference.backend, other.backend)
    ta, tb = np.asarray(reference.t, dtype=float), np.asarray(other.t, dtype=float)
    if ta.size == 0 or tb.size == 0:
        raise SimError(f"cannot compare {a_label} and {b_label}: an episode has no samples")
    t_end = float(min(ta[-1], tb[-1]))
    keep = ta <= t_end + 1e-12
    t = ta[keep]
    com_a = np.asarray(reference.com, dtype=float)[keep]
    com_b = _at(t, tb, np.asarray(other.com, dtype=float))
    d_com = np.linalg.norm(com_a - com_b, axis=1)
    d_com = d_com[np.isfinite(d_com)]
    d_f = np.linalg.norm(_forces(reference)[keep] - _at(t, tb, _forces(other)), axis=2)
    return TrajectoryDifference(
        reference=a_label,
        other=b_label,
        t_end=t_end,
        samples=int(t.size),
        com_rms=float(np.sqrt(np.mean(d_com**2))) if d_com.size else math.nan,
        com_max=float(d_com.max()) if d_com.size else math.nan,
        contact_force_rms=float(np.sqrt(np.mean(d_f**2))),
        contact_force_max=float(d_f.max()),
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class Comparison:
    """What `compare` returns.

    Attributes:
        labels: the episodes' labels, in the order given.
        episodes: the episodes.
        metrics: `EpisodeMetrics` of each, in the same order.
        differences: `TrajectoryDifference` of each episode after the first from the first.
    """

    labels: tuple[str, ...]
    episodes: tuple[Episode, ...]
    metrics: tuple[EpisodeMetrics, ...]
    differences: tuple[TrajectoryDifference, ...]

    def metric(self, label: str) -> EpisodeMetrics:
        """The metrics of the episode ``label``."""
        return self.metrics[self._index(label)]

    def difference(self, label: str) -> TrajectoryDifference:
        """The differences of episode ``label`` (not the first) from the first."""
        i = self._index(label)
        if i == 0:
            raise SimError(f"{label!r} is the reference; differences are of the others from it")
        return self.differences[i - 1]

    def _index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise SimError(f"no episode {label!r}; labels: {', '.join(self.labels)}") from None

    def to_dict(self) -> dict:
        """JSON-able: ``metrics`` (one dict per episode) and ``differences``."""
        return {
            "labels": list(self.labels),
            "metrics": [dataclasses.asdict(m) for m in self.metrics],
            "differences": [dataclasses.asdict(d) for d in self.differences],
        }


def compare(episodes: Mapping[str, Episode] | Sequence[Episode]) -> Comparison:
    """Compare the episodes of one closed loop in several simulators.

    Args:
        episodes: a mapping label -> `Episode`, or a sequence (labelled by backend). The
            first is the reference the others' trajectories are compared with.

    Raises:
        SimError: fewer than two episodes, repeated labels, or episodes of different robots.
    """
    if isinstance(episodes, Mapping):
        labels, eps = tuple(episodes), tuple(episodes.values())
    else:
        eps = tuple(episodes)
        labels = tuple(e.backend for e in eps)
    if len(eps) < 2:
        raise SimError(f"compare needs at least two episodes, got {len(eps)}")
    if len(set(labels)) != len(labels):
        raise SimError(f"compare: repeated labels {list(labels)}; label the episodes apart")
    robots = {e.robot for e in eps}
    if len(robots) != 1:
        raise SimError(f"compare: episodes of different robots {sorted(robots)}")
    return Comparison(
        labels=labels,
        episodes=eps,
        metrics=tuple(EpisodeMetrics.of(e, lab) for e, lab in zip(eps, labels, strict=True)),
        differences=tuple(
            trajectory_difference(eps[0], e, labels=(labels[0], lab))
            for e, lab in zip(eps[1:], labels[1:], strict=True)
        ),
    )
