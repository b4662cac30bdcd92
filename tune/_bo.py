"""The one module that talks to scikit-optimize: Bayesian optimization over named weights.

Another engine can replace it by offering the same three calls: ``ask(n)`` (a batch of
points), ``tell(points, costs, outcomes=None)``, and the constructor. Everything else in
`tune` sees points as ``{weight name: float}`` dicts.

`SafeBayesianOptimizer` is the same adapter with safe exploration (issue 16): a Gaussian
process classifier models the probability that an episode falls at a point (from the
fall outcome of every episode told), and a proposal of gp_hedge whose modelled fall
probability is not below ``safe`` is replaced by the candidate of highest expected
improvement (or, before the cost model exists, a random candidate) among those below it.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ._scenario import WeightSpace

__all__ = ["BayesianOptimizer", "SafeBayesianOptimizer", "make_optimizer"]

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

    def tell(
        self,
        points: Sequence[Mapping[str, float]],
        costs: Sequence[float],
        outcomes: Sequence[Sequence[bool]] | None = None,
    ) -> None:
        """Add evaluated points (in proposal order) and refit the model.

        ``outcomes`` (per point, the fall of each of its episodes) is what a safe
        optimizer learns from; this one ignores it.
        """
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


class SafeBayesianOptimizer(BayesianOptimizer):
    """`BayesianOptimizer` that proposes only points with a modelled P(fall) below ``safe``.

    The fall model is a `sklearn.gaussian_process.GaussianProcessClassifier` (constant ×
    RBF kernel on the optimizer's normalized space) fitted to one sample per episode
    told: (point, fell). Until both outcomes have been seen it has nothing to separate
    and every proposal stands. A proposal at or above ``safe`` is replaced by the
    candidate (of `CANDIDATES` drawn uniformly, seeded by the seed and the number of
    points told) of highest expected improvement of the cost GP among those below
    ``safe`` (a random one of them while the cost model is not fitted yet); with no such
    candidate, the candidate of least modelled fall probability. Deterministic like the
    plain optimizer.

    Attributes:
        replaced: how many proposals were replaced so far.
    """

    CANDIDATES = 2000

    def __init__(
        self,
        space: WeightSpace,
        *,
        initial_points: int,
        seed: int,
        safe: float,
        acquisition: str = "gp_hedge",
    ) -> None:
        super().__init__(space, initial_points=initial_points, seed=seed, acquisition=acquisition)
        if not 0.0 < safe < 1.0:
            raise ValueError(f"safe must be a probability in (0, 1), got {safe}")
        self.safe = float(safe)
        self.seed = int(seed)
        self._x: list[list[float]] = []  # normalized points, one per episode
        self._fell: list[int] = []
        self._classifier = None
        self.replaced = 0

    def tell(self, points, costs, outcomes=None) -> None:
        super().tell(points, costs)
        if outcomes is None:
            outcomes = [[] for _ in costs]  # nothing known about falls
        t0 = time.perf_counter()
        for p, falls in zip(points, outcomes, strict=True):
            xt = self._normalized([[float(p[n]) for n in self.names]])[0]
            for f in falls:
                self._x.append(list(xt))
                self._fell.append(int(bool(f)))
        self._classifier = None
        if 0 < sum(self._fell) < len(self._fell):
            from sklearn.gaussian_process import GaussianProcessClassifier
            from sklearn.gaussian_process.kernels import RBF, ConstantKernel

            kernel = ConstantKernel(1.0, (1e-2, 1e2)) * RBF(
                length_scale=[0.3] * len(self.names), length_scale_bounds=(0.03, 10.0)
            )
            gpc = GaussianProcessClassifier(kernel=kernel, random_state=self.seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gpc.fit(np.asarray(self._x), np.asarray(self._fell))
            self._classifier = gpc
        self.seconds += time.perf_counter() - t0

    def fall_probability(self, points: Sequence[Mapping[str, float]]) -> np.ndarray:
        """The modelled probability that an episode at each point falls, shape (n,)
        (NaN while the classifier has not seen both outcomes)."""
        if self._classifier is None:
            return np.full(len(points), np.nan)
        xt = self._normalized([[float(p[n]) for n in self.names] for p in points])
        return self._classifier.predict_proba(np.asarray(xt))[:, 1]

    def ask(self, n: int) -> list[dict[str, float]]:
        proposals = super().ask(n)
        if self._classifier is None or not proposals:
            return proposals
        t0 = time.perf_counter()
        p_fall = self.fall_probability(proposals)
        out: list[dict[str, float]] = []
        candidates: list[dict[str, float]] | None = None
        for proposal, p in zip(proposals, p_fall, strict=True):
            if p < self.safe:
                out.append(proposal)
                continue
            if candidates is None:
                candidates, c_fall, score = self._candidates()
                taken = np.zeros(len(candidates), dtype=bool)
            ok = (c_fall < self.safe) & ~taken
            if ok.any():
                i = int(np.flatnonzero(ok)[np.argmax(score[ok])])
            else:
                i = int(np.argmin(np.where(taken, np.inf, c_fall)))
            taken[i] = True
            _log.info(
                "safe: proposal %s has P(fall) = %.2f >= %.2f; proposing %s (P(fall) = %.2f)",
                proposal, p, self.safe, candidates[i], c_fall[i],
            )
            out.append(candidates[i])
            self.replaced += 1
        self.seconds += time.perf_counter() - t0
        return out

    def _normalized(self, xs: Sequence[Sequence[float]]) -> list[list[float]]:
        return [list(map(float, x)) for x in self._opt.space.transform([list(x) for x in xs])]

    def _candidates(self) -> tuple[list[dict[str, float]], np.ndarray, np.ndarray]:
        rng = np.random.default_rng([self.seed, self.told, 0x5AFE])
        xs = self._opt.space.rvs(n_samples=self.CANDIDATES, random_state=int(rng.integers(2**31)))
        points = [self._point(x) for x in xs]
        c_fall = self.fall_probability(points)
        if self._opt.models:
            from skopt.acquisition import gaussian_ei

            xt = np.asarray(self._opt.space.transform(xs))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                score = gaussian_ei(xt, self._opt.models[-1], y_opt=float(np.min(self._opt.yi)))
        else:  # before the cost model: any safe candidate (they are in random order)
            score = -np.arange(len(points), dtype=float)
        return points, c_fall, np.asarray(score, dtype=float)


def make_optimizer(
    space: WeightSpace, *, initial_points: int, seed: int, safe: float | None = None
) -> BayesianOptimizer:
    """The plain gp_hedge optimizer, or the safe one when ``safe`` is a probability."""
    if safe is None:
        return BayesianOptimizer(space, initial_points=initial_points, seed=seed)
    return SafeBayesianOptimizer(space, initial_points=initial_points, seed=seed, safe=safe)
