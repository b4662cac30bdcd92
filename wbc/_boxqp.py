"""Box-constrained QP by projected Newton (Tassa, Mansard, Todorov 2014, Algorithm 1).

    minimize 0.5 k^T H k + g^T k   subject to   lower <= k <= upper

``H`` positive definite (n, n). The method alternates a Newton step on the free
subspace (variables not pinned at a bound by the gradient) with a projected
Armijo line search; it ends when the free set settles and the free gradient
vanishes. The Cholesky factor of ``H_ff`` on the final free set is returned so that
the caller can compute feedback gains on that subspace without refactoring.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.linalg import lapack

_ARMIJO = 0.1
_STEP_DECREASE = 0.6
_MIN_STEP = 1e-22


@dataclasses.dataclass(slots=True)
class BoxQPResult:
    """Solution of `box_qp`.

    Attributes:
        x: minimizer, shape (n,).
        free: boolean mask of variables not clamped at a bound, shape (n,).
        chol: lower Cholesky factor of ``H[free][:, free]`` (nf, nf; its upper triangle is
            not cleaned: use it with ``scipy.linalg.lapack.dpotrs(chol, b, lower=1)``), or
            None if nothing is free.
        ok: False if a Cholesky factorization failed (``H_ff`` not positive definite).
        iterations: Newton iterations done.
    """

    x: np.ndarray
    free: np.ndarray
    chol: np.ndarray | None
    ok: bool
    iterations: int


def box_qp(
    H: np.ndarray,
    g: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    x0: np.ndarray | None = None,
    *,
    max_iterations: int = 100,
    tolerance: float = 1e-8,
) -> BoxQPResult:
    """Solve the box QP (see module docstring) from the warm start ``x0`` (clamped)."""
    n = g.shape[0]
    x = np.zeros(n) if x0 is None else np.clip(x0, lower, upper)
    value = float(x @ (0.5 * (H @ x) + g))
    free = np.ones(n, dtype=bool)
    chol = None
    old_free = None
    it = 0
    for it in range(1, max_iterations + 1):
        grad = g + H @ x
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        if not free.any():
            chol = None
            break
        if old_free is None or not np.array_equal(free, old_free):
            chol = _cholesky(H[np.ix_(free, free)])
            if chol is None:
                return BoxQPResult(x=x, free=free, chol=None, ok=False, iterations=it)
            old_free = free
        gf = grad[free]
        if np.linalg.norm(gf) < tolerance:
            break
        # Newton step on the free subspace; clamped variables stay put.
        dx = np.zeros(n)
        dx[free] = -lapack.dpotrs(chol, gf, lower=1)[0]
        sdotg = float(dx @ grad)
        if sdotg >= 0:
            break
        step = 1.0
        while True:
            xc = np.clip(x + step * dx, lower, upper)
            vc = float(xc @ (0.5 * (H @ xc) + g))
            if vc - value <= _ARMIJO * step * sdotg:
                break
            step *= _STEP_DECREASE
            if step < _MIN_STEP:
                xc = None
                break
        if xc is None:
            break
        improvement = value - vc
        x, value = xc, vc
        if improvement < tolerance * (1.0 + abs(value)):
            break
    # The free set at the returned point (the gains are computed on it).
    grad = g + H @ x
    free = ~(((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0)))
    if not free.any():
        return BoxQPResult(x=x, free=free, chol=None, ok=True, iterations=it)
    if old_free is None or not np.array_equal(free, old_free):
        chol = _cholesky(H[np.ix_(free, free)])
        if chol is None:
            return BoxQPResult(x=x, free=free, chol=None, ok=False, iterations=it)
    return BoxQPResult(x=x, free=free, chol=chol, ok=True, iterations=it)


def _cholesky(A: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor (for lapack.dpotrs; upper triangle not cleaned), None if not PD."""
    c, info = lapack.dpotrf(A, lower=1, clean=0)
    return c if info == 0 else None
