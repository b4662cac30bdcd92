"""Cost terms: weighted activations of residuals, with analytic Gauss-Newton derivatives.

A term is ``weight * a(r(x, u))`` with a residual ``r`` (``nr`` entries) and an
activation ``a``. Its gradient and Gauss-Newton Hessian in ``z = (dq, dv, u)`` are
``weight * J^T a'(r)`` and ``weight * J^T a''(r) J`` with ``J = dr/dz`` (only the
columns ``span`` of ``z`` the residual depends on are stored).

Residuals read the robot's kinematics from a `Kinematics` context that the stage
fills once per knot (forward kinematics, frame placements, CoM, Jacobians), so that
ten terms on one robot share a single kinematics pass.
"""

from __future__ import annotations

import dataclasses
import operator

import numpy as np

from . import _kernels
from ._activations import Activation, AugmentedLagrangian, Barrier, Quadratic, SmoothAbs
from ._errors import WBCError
from ._kinematics import Kinematics, Need
from ._residuals import _FRAME_CODES, Residual, _FrameBatch, _IdentityJacobian

# --------------------------------------------------------------------------- terms and sums


@dataclasses.dataclass(eq=False)
class CostTerm:
    """``weight * activation(residual)``; ``weight`` may be changed between solves."""

    name: str
    residual: Residual
    weight: float = 1.0
    activation: Activation = dataclasses.field(default_factory=Quadratic)

    def __post_init__(self) -> None:
        if not self.weight >= 0:
            raise WBCError(f"cost term {self.name!r}: weight must be >= 0, got {self.weight!r}")


class CostData:
    """Residual and Jacobian buffers of one cost model at one knot.

    Terms whose residual has its own (structured) `Residual.add_gauss_newton` keep a
    private Jacobian; all others are stacked, in term order, into one residual vector
    ``r_dense`` and one (nr_dense, nz) Jacobian ``J_dense``. The residuals of terms with
    an identity Jacobian (`ControlResidual`, `JointVelocityResidual`) are stacked into
    ``r_ident``. Each stacked term's ``r[i]`` and ``J[i]`` are views of these.
    """

    def __init__(self, terms: list[CostTerm], nv: int, nu: int) -> None:
        nz = 2 * nv + nu
        self.nv = nv
        self.spans = [t.residual.span(nv, nu) for t in terms]
        self.structured = [
            type(t.residual).add_gauss_newton is not Residual.add_gauss_newton for t in terms
        ]
        identity = [isinstance(t.residual, _IdentityJacobian) for t in terms]
        n_dense = sum(t.residual.nr for t, st in zip(terms, self.structured, strict=True) if not st)
        n_ident = sum(t.residual.nr for t, i in zip(terms, identity, strict=True) if i)
        self.r_dense = np.zeros(n_dense)
        self.J_dense = np.zeros((n_dense, nz))
        self.r_ident = np.zeros(n_ident)
        self.r, self.J, self.rows, self.ident_rows = [], [], [], []
        row = row_i = 0
        for t, sp, st, ident in zip(terms, self.spans, self.structured, identity, strict=True):
            nr = t.residual.nr
            if st:
                if ident:
                    self.r.append(self.r_ident[row_i : row_i + nr])
                    self.ident_rows.append(slice(row_i, row_i + nr))
                    row_i += nr
                else:
                    self.r.append(np.zeros(nr))
                    self.ident_rows.append(None)
                self.J.append(np.zeros((nr, sp.stop - sp.start)))
                self.rows.append(None)
            else:
                self.r.append(self.r_dense[row : row + nr])
                self.J.append(self.J_dense[row : row + nr, sp])
                self.rows.append(slice(row, row + nr))
                self.ident_rows.append(None)
                row += nr
        self.values = np.zeros(len(terms))
        for t, J in zip(terms, self.J, strict=True):
            t.residual.init_jacobian(J)
        # Scratch of the compiled kernel: one term's activation gradient, the upper
        # triangle of the Gauss-Newton Hessian.
        self.g = np.zeros(max([t.residual.nr for t in terms], default=0))
        self.H = np.zeros((nz, nz))
        self._plans: dict[tuple, _Plan] = {}

    def plan(self, terms: list[CostTerm], key: tuple) -> _Plan:
        """The evaluation plan for the weights ``key`` (the weight of each term)."""
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) > 64:  # weights changed freely: do not grow without bound
                self._plans.clear()
            plan = self._plans[key] = _Plan(self, terms)
        return plan


#: Activations the compiled kernel evaluates, by its code for them.
_KERNEL_KINDS = {
    Quadratic: _kernels.QUADRATIC,
    Barrier: _kernels.BARRIER,
    SmoothAbs: _kernels.SMOOTH_ABS,
}


class _Plan:
    """How a `CostModel` evaluates one CostData for one set of weights.

    The stacked frame terms are evaluated together (`_FrameBatch`), every other active
    residual by its term. The activations and Gauss-Newton products of the stacked and
    identity-Jacobian terms with a quadratic, barrier or smooth-abs activation go to one
    compiled call (`wbc._kernels.accumulate`), with their layout (rows, column spans,
    weights) in the arrays made here; other activations (user-defined) and structured
    residuals go term by term, in term order.
    """

    def __init__(self, cd: CostData, terms: list[CostTerm]) -> None:
        active = [(i, t) for i, t in enumerate(terms) if t.weight != 0]
        self.inactive = np.array([i for i, t in enumerate(terms) if t.weight == 0], dtype=int)
        frame_terms = [
            (i, t) for i, t in active
            if type(t.residual) in _FRAME_CODES and cd.rows[i] is not None
        ]
        self.batches = []
        if frame_terms:
            rows = [cd.rows[i].start for i, _ in frame_terms]
            residuals = [t.residual for _, t in frame_terms]
            self.batches.append(_FrameBatch(residuals, rows, cd.nv))
        in_batch = {i for i, _ in frame_terms}
        self.residual_calls = [
            (t.residual, cd.r[i], cd.J[i]) for i, t in active if i not in in_batch
        ]
        self.activation_calls = []
        compiled = []
        w_dense, w_ident = np.ones(cd.r_dense.shape), np.ones(cd.r_ident.shape)
        # Augmented Lagrangians run in the kernel as barriers on the shifted residual
        # r + μ (their value less the constant 0.5 w μ·μ): (term, rows, array, activation).
        self.shifts = []
        for i, t in active:
            kind = _KERNEL_KINDS.get(type(t.activation))
            rows = cd.rows[i] if cd.rows[i] is not None else cd.ident_rows[i]
            if isinstance(t.activation, AugmentedLagrangian) and rows is not None:
                kind = _kernels.BARRIER
                arr = cd.r_dense if cd.rows[i] is not None else cd.r_ident
                buffer = np.zeros(rows.stop - rows.start)  # the unshifted residual
                self.shifts.append((i, rows, arr, t.activation, t.weight, buffer))
            if kind is None or rows is None:
                self.activation_calls.append((i, t, t.residual, cd.r[i], cd.J[i]))
                continue
            dense = cd.rows[i] is not None
            if t.activation.w is not None:
                (w_dense if dense else w_ident)[rows] = t.activation.w
            p = t.activation.p if kind == _kernels.SMOOTH_ABS else 0.0
            sp = cd.spans[i]
            compiled.append((kind, i, rows.start, rows.stop, sp.start, sp.stop, dense,
                             t.weight, p))
        cols = list(zip(*compiled, strict=True)) or [()] * 9
        ints = [np.array(c, dtype=np.int64) for c in cols[:6]]
        self.kernel_layout = (
            w_dense, w_ident, *ints, np.array(cols[6], dtype=np.bool_),
            np.array(cols[7], dtype=float), np.array(cols[8], dtype=float),
        )


def _shift(shifts) -> None:
    """Shift the augmented Lagrangians' residuals by their multipliers, for the kernel,
    keeping the unshifted values in each term's buffer."""
    for _, rows, arr, act, _, buffer in shifts:
        buffer[:] = arr[rows]
        arr[rows] += act.shift


def _unshift(shifts, values) -> float:
    """Restore the residuals `_shift` moved; correct the terms' values by the augmented
    Lagrangians' constant -0.5 w μ·μ; return the total correction."""
    correction = 0.0
    for i, rows, arr, act, weight, buffer in shifts:
        arr[rows] = buffer
        c = 0.5 * weight * float(act.shift @ act.shift)
        values[i] -= c
        correction += c
    return correction


_WEIGHT = operator.attrgetter("weight")
_NO_Z, _NO_ZZ = np.zeros(0), np.zeros((0, 0))  # calc: no derivatives to add to


class CostModel:
    """A sum of named cost terms (names unique); ``costs["com"]`` gives a term.

    Term weights and residual references may change between evaluations. The terms'
    activations, residual types and row layout are read into an evaluation plan the
    first time a set of weights is evaluated (`CostData.plan`): to change an activation
    or a residual's frames, build a new model rather than change them in place.
    """

    def __init__(self, terms: list[CostTerm] | tuple[CostTerm, ...] = ()) -> None:
        self.terms: list[CostTerm] = []
        self._index: dict[str, int] = {}
        self._need, self._need_key = Need.NONE, ()
        for t in terms:
            self.add(t)

    def add(self, term: CostTerm) -> CostTerm:
        if term.name in self._index:
            raise WBCError(f"duplicate cost term name {term.name!r}")
        self._index[term.name] = len(self.terms)
        self.terms.append(term)
        return term

    def __getitem__(self, name: str) -> CostTerm:
        try:
            return self.terms[self._index[name]]
        except KeyError:
            raise WBCError(
                f"no cost term {name!r}; terms: {', '.join(self._index) or 'none'}"
            ) from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def _key(self) -> tuple:
        return tuple(map(_WEIGHT, self.terms))

    @property
    def need(self) -> Need:
        """What the active terms (weight > 0) need computed (cached on the weights)."""
        key = tuple(map(_WEIGHT, self.terms))
        if key != self._need_key:
            need = Need.NONE
            for t in self.terms:
                if t.weight > 0:
                    need |= t.residual.need
            self._need, self._need_key = need, key
        return self._need

    def create_data(self, nv: int, nu: int) -> CostData:
        return CostData(self.terms, nv, nu)

    def calc(self, cd: CostData, kin: Kinematics, x, u) -> float:
        plan = cd.plan(self.terms, self._key())
        values = cd.values
        values[plan.inactive] = 0.0
        rd = cd.r_dense
        for batch in plan.batches:
            batch.evaluate(kin, rd, cd.J_dense, False)
        for res, r, _ in plan.residual_calls:
            res.calc(kin, x, u, r)
        _shift(plan.shifts)
        total = _kernels.accumulate(
            rd, cd.J_dense, cd.r_ident, *plan.kernel_layout, 1.0, False, values, _NO_Z,
            _NO_ZZ, cd.g, cd.H,
        )
        total -= _unshift(plan.shifts, values)
        for i, t, _, r, _ in plan.activation_calls:
            values[i] = t.weight * t.activation.value(r)
            total += values[i]
        return total

    def calc_diff(
        self, cd: CostData, kin: Kinematics, x, u, Lz: np.ndarray, Lzz: np.ndarray, scale: float
    ) -> float:
        """Add ``scale *`` gradient and Gauss-Newton Hessian to ``Lz``, ``Lzz``; return the cost."""
        plan = cd.plan(self.terms, self._key())
        values = cd.values
        values[plan.inactive] = 0.0
        rd, Jd = cd.r_dense, cd.J_dense
        for batch in plan.batches:
            batch.evaluate(kin, rd, Jd, True)
        for res, r, J in plan.residual_calls:
            res.calc(kin, x, u, r)
            res.jacobian(kin, x, u, J)
        _shift(plan.shifts)
        total = _kernels.accumulate(
            rd, Jd, cd.r_ident, *plan.kernel_layout, scale, True, values, Lz, Lzz, cd.g, cd.H
        )
        total -= _unshift(plan.shifts, values)
        for i, t, res, r, J in plan.activation_calls:
            v, g, h, c = t.activation.local(r)
            sp = cd.spans[i]
            res.add_gauss_newton(J, g, h, c, Lz[sp], Lzz[sp, sp], scale * t.weight)
            values[i] = t.weight * v
            total += values[i]
        return total
