"""Risk-aware aggregates of an evaluation's K episode costs, and the Wilson interval.

An evaluation of one weight vector runs K episodes with costs J_1 … J_K (eq. 2 each);
its value is one of

* ``mean``: (1/K) Σ J_k;
* ``cvar:A`` (0 < A <= 1): the mean of the worst A fraction of the episodes,
  CVaR_A = (1 / (A K)) Σ_i w_i J_(i), J_(1) >= J_(2) >= … sorted worst first,
  w_i = min(1, max(0, A K − (i − 1))): the discrete Rockafellar–Uryasev CVaR, so when
  A K is not an integer the boundary episode counts with its fraction;
* ``worst``: max_k J_k (= ``cvar:A`` for A <= 1/K).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence

import numpy as np

from ._errors import TuneError

__all__ = ["Aggregate", "AggregateKind", "cvar", "wilson_interval"]


class AggregateKind(enum.Enum):
    MEAN = "mean"
    CVAR = "cvar"
    WORST = "worst"


def cvar(costs: Sequence[float], level: float) -> float:
    """CVaR at ``level`` (the worst fraction, 0 < level <= 1) of ``costs`` (see module)."""
    x = np.sort(np.asarray(costs, dtype=float))[::-1]
    if x.size == 0:
        raise TuneError("CVaR of no episode")
    if not 0.0 < level <= 1.0:
        raise TuneError(f"CVaR level must be in (0, 1], got {level:g}")
    tail = level * x.size
    w = np.clip(tail - np.arange(x.size), 0.0, 1.0)
    return float(np.dot(w, x) / tail)


@dataclasses.dataclass(frozen=True)
class Aggregate:
    """How an evaluation's episode costs become its value (``mean``, ``cvar:A``, ``worst``).

    Attributes:
        kind: which aggregate.
        level: A of ``cvar:A`` (the worst fraction); 1 for ``mean``, 0 for ``worst``.
    """

    kind: AggregateKind = AggregateKind.MEAN
    level: float = 1.0

    @classmethod
    def parse(cls, text: str | Aggregate) -> Aggregate:
        """``"mean"``, ``"worst"`` or ``"cvar:A"`` with 0 < A <= 1.

        Raises:
            TuneError: anything else (the message lists the valid forms).
        """
        if isinstance(text, Aggregate):
            return text
        valid = "valid: 'mean', 'cvar:A' with 0 < A <= 1 (e.g. 'cvar:0.2'), 'worst'"
        if not isinstance(text, str):
            raise TuneError(f"unknown objective {text!r}; {valid}")
        t = text.strip().lower()
        if t == "mean":
            return cls(AggregateKind.MEAN, 1.0)
        if t == "worst":
            return cls(AggregateKind.WORST, 0.0)
        if t.startswith("cvar:"):
            try:
                level = float(t[5:])
            except ValueError:
                raise TuneError(f"unknown objective {text!r}; {valid}") from None
            if not (math.isfinite(level) and 0.0 < level <= 1.0):
                raise TuneError(f"objective {text!r}: the CVaR level must be in (0, 1]; {valid}")
            return cls(AggregateKind.CVAR, level)
        raise TuneError(f"unknown objective {text!r}; {valid}")

    def __str__(self) -> str:
        if self.kind is AggregateKind.CVAR:
            return f"cvar:{self.level:g}"
        return self.kind.value

    def __call__(self, costs: Sequence[float]) -> float:
        """The aggregate of the episode costs (at least one)."""
        x = np.asarray(costs, dtype=float)
        if x.size == 0:
            raise TuneError("aggregate of no episode")
        if self.kind is AggregateKind.MEAN:
            return float(np.mean(x))
        if self.kind is AggregateKind.WORST:
            return float(np.max(x))
        return cvar(x, self.level)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for the default z).

    Returns:
        (low, high) in [0, 1]; (0, 1) for n = 0.
    """
    if n < 0 or not 0 <= successes <= n:
        raise TuneError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return (max(0.0, centre - half), min(1.0, centre + half))
