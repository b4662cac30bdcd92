"""State spaces: where the iLQG's states live, with ``integrate`` / ``difference``.

A state ``x`` has ``nx`` coordinates; its tangent space (where deviations ``dx``,
gains and value-function derivatives live) has ``ndx`` dimensions. For a robot with
a free-flyer base ``x = (q, v)``, ``nx = nq + nv`` and ``ndx = 2 nv`` (nq = nv + 1: the
base orientation is a unit quaternion).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ._errors import WBCError


class VectorState:
    """Euclidean state space R^n (``nx == ndx == n``): for toy problems and tests."""

    def __init__(self, n: int) -> None:
        if int(n) != n or n <= 0:
            raise WBCError(f"state dimension must be a positive integer, got {n!r}")
        self.nx = self.ndx = int(n)

    def zero(self) -> np.ndarray:
        return np.zeros(self.nx)

    def integrate(self, x: np.ndarray, dx: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``x ⊕ dx``, shape (nx,)."""
        return np.add(x, dx, out=out)

    def difference(
        self, x0: np.ndarray, x1: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """``x1 ⊖ x0``: the tangent vector taking ``x0`` to ``x1``, shape (ndx,)."""
        return np.subtract(x1, x0, out=out)

    def jdifference(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of ``x1 ⊖ x0`` with respect to ``x0`` and ``x1`` (tangent), (ndx, ndx) each."""
        eye = np.eye(self.ndx)
        return -eye, eye


class MultibodyState:
    """``x = (q, v)`` of a Pinocchio model; ``dx = (dq, dv)`` with ``dq`` in the Lie algebra.

    ``x ⊕ dx = (pin.integrate(q, dq), v + dv)`` and
    ``x1 ⊖ x0 = (pin.difference(q0, q1), v1 - v0)``.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.nx = self.nq + self.nv
        self.ndx = 2 * self.nv

    def zero(self) -> np.ndarray:
        return np.concatenate([pin.neutral(self.model), np.zeros(self.nv)])

    def integrate(self, x: np.ndarray, dx: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``x ⊕ dx``, shape (nx,)."""
        nq, nv = self.nq, self.nv
        if out is None:
            out = np.empty(self.nx)
        out[:nq] = pin.integrate(self.model, x[:nq], dx[:nv])
        np.add(x[nq:], dx[nv:], out=out[nq:])
        return out

    def difference(
        self, x0: np.ndarray, x1: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """``x1 ⊖ x0``, shape (ndx,)."""
        nq, nv = self.nq, self.nv
        if out is None:
            out = np.empty(self.ndx)
        out[:nv] = pin.difference(self.model, x0[:nq], x1[:nq])
        np.subtract(x1[nq:], x0[nq:], out=out[nv:])
        return out

    def jdifference(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of ``x1 ⊖ x0`` with respect to ``x0`` and ``x1`` (tangent), (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        j0 = np.zeros((self.ndx, self.ndx))
        j1 = np.zeros((self.ndx, self.ndx))
        j0[:nv, :nv] = pin.dDifference(self.model, x0[:nq], x1[:nq], pin.ARG0)
        j1[:nv, :nv] = pin.dDifference(self.model, x0[:nq], x1[:nq], pin.ARG1)
        j0[nv:, nv:] = -np.eye(nv)
        j1[nv:, nv:] = np.eye(nv)
        return j0, j1
