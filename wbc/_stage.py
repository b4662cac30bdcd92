"""Stage models: one knot of a shooting problem, with ``calc`` / ``calc_diff``.

A running stage maps ``(x, u)`` to the next state and a cost::

    x' = f(x, u),   cost = l(x, u)

and its derivatives are taken in the tangent space of the state (``dx``, ``ndx``
dimensions) stacked with ``u`` into ``z = (dx, u)`` of ``nz = ndx + nu`` entries::

    dx' ≈ Fx dx + Fu du,   l ≈ l0 + Lz^T dz + 0.5 dz^T Lzz dz

The model is fixed after construction (except the references, weights and contact
sets that are meant to change between solves); all mutable numbers of one knot live
in its `StageData`, created once by `StageModel.create_data`.
"""

from __future__ import annotations

import abc

import numpy as np

from ._errors import WBCError
from ._state import VectorState


class StageData:
    """Preallocated buffers of one knot.

    Attributes:
        xnext: next state, (nx,).
        cost: stage cost.
        Fxu: dynamics Jacobian ``[Fx Fu]``, (ndx, ndx + nu); ``Fx``, ``Fu`` are views.
        Lz: cost gradient ``(Lx, Lu)``, (ndx + nu,); ``Lx``, ``Lu`` are views.
        Lzz: cost Hessian (ndx + nu, ndx + nu); ``Lxx``, ``Lux``, ``Luu`` are views.
    """

    def __init__(self, nx: int, ndx: int, nu: int) -> None:
        nz = ndx + nu
        self.xnext = np.zeros(nx)
        self.cost = 0.0
        self.Fxu = np.zeros((ndx, nz))
        self.Fx = self.Fxu[:, :ndx]
        self.Fu = self.Fxu[:, ndx:]
        self.Lz = np.zeros(nz)
        self.Lx = self.Lz[:ndx]
        self.Lu = self.Lz[ndx:]
        self.Lzz = np.zeros((nz, nz))
        self.Lxx = self.Lzz[:ndx, :ndx]
        self.Lux = self.Lzz[ndx:, :ndx]
        self.Luu = self.Lzz[ndx:, ndx:]


class StageModel(abc.ABC):
    """One knot: dynamics, cost and control bounds.

    Subclasses set ``state`` (with ``nx``, ``ndx``, ``integrate``, ``difference``),
    ``nu`` and optionally ``u_lower`` / ``u_upper`` (shape (nu,), or None for no bound),
    and implement `calc` and `calc_diff`. A terminal stage is called with ``u=None``
    and must leave ``xnext`` and ``Fxu`` alone.
    """

    state: VectorState
    nu: int
    u_lower: np.ndarray | None = None
    u_upper: np.ndarray | None = None

    @property
    def nx(self) -> int:
        return self.state.nx

    @property
    def ndx(self) -> int:
        return self.state.ndx

    def create_data(self) -> StageData:
        return StageData(self.nx, self.ndx, self.nu)

    @abc.abstractmethod
    def calc(self, data: StageData, x: np.ndarray, u: np.ndarray | None) -> float:
        """Write ``data.xnext`` and ``data.cost`` at ``(x, u)``; return the cost."""

    @abc.abstractmethod
    def calc_diff(self, data: StageData, x: np.ndarray, u: np.ndarray | None) -> None:
        """Write ``data.cost``, ``data.xnext``, ``Fxu``, ``Lz``, ``Lzz`` at ``(x, u)``.

        Self-contained: it does not rely on a previous `calc` at the same point.
        """


class LQStage(StageModel):
    """Linear dynamics, quadratic cost (for tests and as the simplest example).

    ``x' = A x + B u + c`` and
    ``l = 0.5 x^T Q x + u^T N x + 0.5 u^T R u + q^T x + r^T u`` (``N`` is (nu, nx)).
    With ``A = B = None`` the stage is terminal (``l = 0.5 x^T Q x + q^T x``).
    """

    def __init__(
        self,
        *,
        Q: np.ndarray,
        q: np.ndarray | None = None,
        A: np.ndarray | None = None,
        B: np.ndarray | None = None,
        c: np.ndarray | None = None,
        R: np.ndarray | None = None,
        r: np.ndarray | None = None,
        N: np.ndarray | None = None,
        u_lower: np.ndarray | None = None,
        u_upper: np.ndarray | None = None,
    ) -> None:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = Q.shape[0]
        if Q.shape != (n, n):
            raise WBCError(f"Q must be square, got shape {Q.shape}")
        self.state = VectorState(n)
        self.terminal = A is None
        if self.terminal:
            nu = 0 if B is None else np.atleast_2d(B).shape[1]
        else:
            B = np.atleast_2d(np.asarray(B, dtype=float))
            nu = B.shape[1]
            if np.asarray(A).shape != (n, n) or B.shape != (n, nu):
                raise WBCError(
                    f"A must be ({n}, {n}) and B ({n}, nu), got {np.shape(A)}, {B.shape}"
                )
        self.nu = int(nu)
        self.Q = Q
        self.q = np.zeros(n) if q is None else np.asarray(q, dtype=float)
        self.A = None if A is None else np.asarray(A, dtype=float)
        self.B = B
        self.c = np.zeros(n) if c is None else np.asarray(c, dtype=float)
        self.R = np.zeros((nu, nu)) if R is None else np.atleast_2d(np.asarray(R, dtype=float))
        self.r = np.zeros(nu) if r is None else np.asarray(r, dtype=float)
        self.N = np.zeros((nu, n)) if N is None else np.atleast_2d(np.asarray(N, dtype=float))
        self.u_lower = None if u_lower is None else np.asarray(u_lower, dtype=float)
        self.u_upper = None if u_upper is None else np.asarray(u_upper, dtype=float)

    def calc(self, data: StageData, x: np.ndarray, u: np.ndarray | None) -> float:
        cost = 0.5 * x @ self.Q @ x + self.q @ x
        if not self.terminal:
            data.xnext[:] = self.A @ x + self.B @ u + self.c
            cost += u @ self.N @ x + 0.5 * u @ self.R @ u + self.r @ u
        data.cost = float(cost)
        return data.cost

    def calc_diff(self, data: StageData, x: np.ndarray, u: np.ndarray | None) -> None:
        self.calc(data, x, u)
        data.Lx[:] = self.Q @ x + self.q
        data.Lxx[:] = self.Q
        if not self.terminal:
            data.Lx += self.N.T @ u
            data.Lu[:] = self.R @ u + self.N @ x + self.r
            data.Luu[:] = self.R
            data.Lux[:] = self.N
            data.Lzz[: self.ndx, self.ndx :] = self.N.T
            data.Fx[:] = self.A
            data.Fu[:] = self.B
