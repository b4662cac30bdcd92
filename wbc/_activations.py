"""Activations ``a(r)`` of a residual: its value, gradient and Hessian (quadratic,
smooth-abs, barrier of inequalities, augmented Lagrangian)."""

from __future__ import annotations

import abc

import numpy as np

from ._errors import WBCError


class Activation(abc.ABC):
    """Scalar function ``a(r)`` of a residual.

    Its Hessian in ``r`` has the form ``diag(h) - c g g^T`` (``g = a'(r)``), which covers
    the weighted quadratic (``c = 0``) and the smooth-abs, and lets residuals with a
    structured Jacobian assemble ``J^T a'' J`` cheaply.
    """

    @abc.abstractmethod
    def value(self, r: np.ndarray) -> float: ...

    @abc.abstractmethod
    def local(self, r: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, float]:
        """``(a(r), g = a'(r), h, c)`` with ``a''(r) = diag(h) - c g g^T``."""

    def derivatives(
        self, r: np.ndarray, J: np.ndarray, grad: np.ndarray, hess: np.ndarray, scale: float
    ) -> float:
        """Add ``scale * J^T a'(r)`` to ``grad`` and ``scale * J^T a''(r) J`` to ``hess``."""
        value, g, h, c = self.local(r)
        _add_gauss_newton(J, g, h, c, grad, hess, scale)
        return value


def _add_gauss_newton(J, g, h, c, grad, hess, scale):
    jg = g @ J
    grad += scale * jg
    hess += J.T @ ((scale * h)[:, None] * J)
    if c:
        hess -= (scale * c) * np.outer(jg, jg)


class Quadratic(Activation):
    """``a(r) = 0.5 Σ_i w_i r_i²`` (``w`` = 1 if not given)."""

    def __init__(self, weights: np.ndarray | None = None) -> None:
        self.w = None if weights is None else np.asarray(weights, dtype=float)
        if self.w is not None and np.any(self.w < 0):
            raise WBCError("activation weights must be >= 0")
        self._ones: np.ndarray | None = None

    def value(self, r: np.ndarray) -> float:
        return 0.5 * float(r @ r) if self.w is None else 0.5 * float((self.w * r) @ r)

    def local(self, r):
        if self.w is None:
            if self._ones is None or self._ones.shape != r.shape:
                self._ones = np.ones(r.shape)
            return 0.5 * float(r @ r), r, self._ones, 0.0
        wr = self.w * r
        return 0.5 * float(wr @ r), wr, self.w, 0.0


class SmoothAbs(Activation):
    """``a(r) = sqrt(Σ_i w_i r_i² + p²) - p`` (Tassa 2012): quadratic near 0, linear far.

    Args:
        p: the transition scale (in residual units), > 0.
        weights: per-component weights ``w`` (default 1).
    """

    def __init__(self, p: float, weights: np.ndarray | None = None) -> None:
        if not p > 0:
            raise WBCError(f"smooth-abs scale p must be positive, got {p!r}")
        self.p = float(p)
        self.w = None if weights is None else np.asarray(weights, dtype=float)

    def value(self, r: np.ndarray) -> float:
        wr2 = float(r @ r) if self.w is None else float((self.w * r) @ r)
        return np.sqrt(wr2 + self.p * self.p) - self.p

    def local(self, r):
        # a' = W r / s, a'' = W / s - (W r)(W r)^T / s³ = diag(w / s) - a' a'^T / s:
        # positive definite for p > 0.
        wr = r if self.w is None else self.w * r
        s = np.sqrt(float(wr @ r) + self.p * self.p)
        w = np.ones(r.shape) if self.w is None else self.w
        return s - self.p, wr / s, w / s, 1.0 / s


class Barrier(Activation):
    """``a(r) = 0.5 Σ_i w_i max(r_i, 0)²``: penalizes only positive residuals (``r <= 0`` wanted).

    For inequality residuals such as `ContactWrenchResidual`.
    """

    def __init__(self, weights: np.ndarray | None = None) -> None:
        self.w = None if weights is None else np.asarray(weights, dtype=float)

    def value(self, r: np.ndarray) -> float:
        e = np.maximum(r, 0.0)
        return 0.5 * float(e @ e) if self.w is None else 0.5 * float((self.w * e) @ e)

    def local(self, r):
        active = (r > 0).astype(float)
        w = active if self.w is None else self.w * active
        e = w * r
        return 0.5 * float(e @ r), e, w, 0.0


class AugmentedLagrangian(Activation):
    """The augmented Lagrangian of inequalities ``r <= 0`` (Rockafellar's form)::

        a(r) = 0.5 Σ_i (max(r_i + μ_i, 0)² - μ_i²),    μ = λ / ρ >= 0

    with the term's weight as the penalty ρ and ``shift`` the scaled multipliers μ, one
    per row, updated by the caller between solves (`update`: ``μ ← max(μ + r, 0)``, the
    first-order multiplier step). With μ = 0 it is `Barrier`. As the multipliers settle,
    the minimizer satisfies the inequalities exactly with a finite ρ, where a penalty
    needs ρ → ∞; its gradient ``ρ max(r + μ, 0)`` is the multiplier λ of the row.
    """

    def __init__(self, nr: int) -> None:
        self.shift = np.zeros(int(nr))
        self.w = None

    def value(self, r: np.ndarray) -> float:
        e = np.maximum(r + self.shift, 0.0)
        return 0.5 * float(e @ e - self.shift @ self.shift)

    def local(self, r):
        e = np.maximum(r + self.shift, 0.0)
        active = (e > 0).astype(float)
        return 0.5 * float(e @ e - self.shift @ self.shift), e, active, 0.0

    def update(self, r: np.ndarray, cap: float = np.inf) -> None:
        """Multiplier step at the solution's residual ``r``, μ kept in [0, cap]."""
        np.clip(self.shift + r, 0.0, cap, out=self.shift)

    def reset(self) -> None:
        self.shift[:] = 0.0
