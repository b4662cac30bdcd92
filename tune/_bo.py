"""The one module that talks to scikit-optimize: Bayesian optimization over named weights.

Another engine can replace it by offering the same three calls: ``ask(n)`` (a batch of
points), ``tell(points, costs)``, and the constructor. Everything else in `tune` sees
points as ``{weight name: float}`` dicts.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ._scenario import WeightSpace

__all__ = ["BayesianOptimizer"]

_log = logging.getLogger(__name__)


class BayesianOptimizer:
    """GP-based BO with the ``gp_hedge`` acquisition (paper section III-B).

    Deterministic: the same seed and the same sequence of ``ask``/``tell`` calls give the
    same proposals, which is what resume and executor-independence rely on.

    Args:
        space: the weight space; its tuned names are the dimensions, in order.
        initial_points: evaluations told before the GP is used (random proposals until then).
        seed: random state of the optimizer.
        acquisition: skopt acquisition function name.
    """

    def __init__(
        self,
        space: WeightSpace,
        *,
        initial_points: int,
        seed: int,
        acquisition: str = "gp_hedge",
    ) -> None:
        from skopt import Optimizer
        from skopt.space import Integer, Real

        self.names = space.tuned
        self._integer = frozenset(space.integer)
        dims = []
        for n in self.names:
            lo, hi = space.bounds[n]
            prior = "log-uniform" if n in space.log else "uniform"
            if n in self._integer:
                dims.append(Integer(round(lo), round(hi), prior=prior, name=n))
            else:
                dims.append(Real(lo, hi, prior=prior, name=n))
        self._opt = Optimizer(
            dims,
            base_estimator="GP",
            acq_func=acquisition,
            n_initial_points=initial_points,
            initial_point_generator="random",
            random_state=int(seed),
        )
        self.told = 0
        #: Wall time spent in ask and tell (the optimizer's own overhead). [s]
        self.seconds = 0.0

    def ask(self, n: int) -> list[dict[str, float]]:
        """The next ``n`` points to evaluate (a constant-liar batch when n > 1)."""
        if n < 1:
            return []
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            # skopt warns when a proposal repeats an evaluated point; that is harmless.
            warnings.simplefilter("ignore", UserWarning)
            xs = self._opt.ask(n_points=n) if n > 1 else [self._opt.ask()]
        self.seconds += time.perf_counter() - t0
        return [self._point(x) for x in xs]

    def tell(self, points: Sequence[Mapping[str, float]], costs: Sequence[float]) -> None:
        """Add evaluated points (in proposal order) and refit the model."""
        if not points:
            return
        xs = [
            [round(p[n]) if n in self._integer else float(p[n]) for n in self.names] for p in points
        ]
        ys = [float(c) for c in costs]
        if not all(np.isfinite(ys)):
            raise ValueError(f"costs must be finite, got {ys}")
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            self._opt.tell(xs, ys)
        self.seconds += time.perf_counter() - t0
        self.told += len(xs)

    def _point(self, x: Sequence[float]) -> dict[str, float]:
        # skopt returns numpy scalars (np.int64 for Integer dims): cast for JSON and SQLite.
        return {
            n: int(v) if n in self._integer else float(v)
            for n, v in zip(self.names, x, strict=True)
        }
