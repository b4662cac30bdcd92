"""Contact simulators (PyBullet, MuJoCo) behind one `Backend`, and the episode runner.

`make_backend` creates a simulator of any `robots.Robot`; `run_episode` closes the loop
with a `Controller` under scheduled `Push` es and a ground friction, and returns an
`Episode` log. `PDController` is the baseline that holds the standing pose. `compare`
puts the episodes of one closed loop in several simulators side by side.
"""

from ._backend import Backend
from ._compare import (
    Comparison,
    EpisodeMetrics,
    TrajectoryDifference,
    compare,
    trajectory_difference,
)
from ._episode import (
    BLOW_UP_SPEED,
    FALL_DROP_FRACTION,
    FEET,
    STANCE_FRACTION,
    Controller,
    Episode,
    FallReason,
    default_fall_height,
    run_episode,
)
from ._errors import SimError
from ._make import make_backend
from ._pd import DEFAULT_GAIN_PATTERNS, PDController, PDGains
from ._types import BackendKind, FootContact, Push
from ._urdf import MASSLESS_LINK_MASS

__all__ = [
    "BLOW_UP_SPEED",
    "DEFAULT_GAIN_PATTERNS",
    "FALL_DROP_FRACTION",
    "FEET",
    "MASSLESS_LINK_MASS",
    "STANCE_FRACTION",
    "Backend",
    "BackendKind",
    "Comparison",
    "Controller",
    "Episode",
    "EpisodeMetrics",
    "FallReason",
    "FootContact",
    "PDController",
    "PDGains",
    "Push",
    "SimError",
    "TrajectoryDifference",
    "compare",
    "default_fall_height",
    "make_backend",
    "run_episode",
    "trajectory_difference",
]
