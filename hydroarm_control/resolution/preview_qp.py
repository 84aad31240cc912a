"""The `preview` QP's fixed structure and its persistent solver (issue 17: real time).

The horizon QP of `resolution.preview` has the same sparsity at every control step; only its
values move (the knots' Jacobians, flow rates, boxes). So the pattern is built once per horizon
length (`HorizonLayout`): every step writes its values in a fixed triplet order and one
`np.bincount` turns them into the CSC data (no scipy assembly per step). The variables are
ordered by stage (interval j: u+_j, u-_j, dq_(j+1), e_(j+1); the scale s last), which makes the
KKT system block tridiagonal with one arrow column, what PIQP's `sparse_multistage` KKT solver
factorises stage by stage; the solver keeps its symbolic analysis between steps (`update`).

`python -m bench preview` measured this against PIQP's general sparse LDL^T and the other
qpsolvers backends on the same captured QPs (docs/preview.md). Other backends stay reachable
through qpsolvers (`preview.solver`), one cold solve per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import piqp
import qpsolvers
import scipy.sparse as sp

from hydroarm_control.resolution.base import FloatArray
from hydroarm_control.resolution.errors import ResolutionError

IntArray = npt.NDArray[np.int64]

PERSISTENT = "piqp"  # the backend driven directly: setup once, `update` every step


class QPFailure(ResolutionError):
    """The preview QP gave no usable answer (the step falls back to `optimal`)."""


@dataclass(frozen=True)
class Pattern:
    """A fixed CSC pattern from COO triplets given in a fixed order (duplicates summed).

    `upper`: only the entries on or above the diagonal are kept (PIQP reads P's upper
    triangle); the values are still given for the whole symmetric list."""

    shape: tuple[int, int]
    indices: IntArray
    indptr: IntArray
    slot: IntArray  # kept triplet -> data index
    keep: npt.NDArray[np.bool_]

    @classmethod
    def of(cls, rows: IntArray, cols: IntArray, shape: tuple[int, int],
           upper: bool = False) -> Pattern:
        keep = rows <= cols if upper else np.ones(rows.shape[0], dtype=bool)
        key = cols[keep].astype(np.int64) * shape[0] + rows[keep]
        unique, slot = np.unique(key, return_inverse=True)
        indices = (unique % shape[0]).astype(np.int64)
        counts = np.bincount(unique // shape[0], minlength=shape[1])
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return cls(shape=shape, indices=indices, indptr=indptr, slot=slot.astype(np.int64),
                   keep=keep)

    @property
    def nnz(self) -> int:
        return int(self.indices.shape[0])

    def matrix(self, values: FloatArray) -> sp.csc_matrix:
        data = np.bincount(self.slot, weights=values[self.keep], minlength=self.nnz)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


@dataclass(frozen=True)
class HorizonLayout:
    """Where each variable and constraint of the horizon QP lives, for n joints and hh
    intervals (module docstring; the QP itself is `resolution.preview`'s docstring).

    `up`, `um`, `dq` (hh, n): u+_j, u-_j and dq of knot j+1; `e` (hh-1, 3): the path slack of
    knot j+2; `s`: the task scale. The triplet orders below are the ones `preview` fills."""

    n: int
    hh: int
    up: IntArray
    um: IntArray
    dq: IntArray
    e: IntArray
    s: int
    hess: Pattern
    eq: Pattern
    ineq: Pattern
    rate_rows: int  # interval pairs (1..rate_rows) with acceleration rows after the supply rows
    sig: IntArray  # (n,) the step now's acceleration excess (empty without `step_rows`)

    @property
    def step_rows(self) -> bool:
        return self.sig.shape[0] > 0

    @property
    def nv(self) -> int:
        return self.s + 1

    @classmethod
    def build(cls, n: int, hh: int, rate_rows: int = 0, step_rows: bool = False
              ) -> HorizonLayout:
        up, um, dq = (np.zeros((hh, n), dtype=np.int64) for _ in range(3))
        e = np.zeros((max(hh - 1, 0), 3), dtype=np.int64)
        sig = np.zeros(0, dtype=np.int64)
        at, ar = 0, np.arange(n)
        for j in range(hh):
            up[j], um[j], dq[j] = at + ar, at + n + ar, at + 2 * n + ar
            at += 3 * n
            if j == 0 and step_rows:
                sig = at + ar
                at += n
            if j >= 1:
                e[j - 1] = at + np.arange(3)
                at += 3
        s = at
        nv = s + 1
        r, c = _hess_triplets(up, um, nv)
        hess = Pattern.of(r, c, (nv, nv), upper=True)
        r, c = _eq_triplets(up, um, dq, e, s)
        eq = Pattern.of(r, c, (hh * n + 3 + 3 * (hh - 1), nv))
        rate_rows = max(0, min(int(rate_rows), hh - 1))
        r, c = _ineq_triplets(up, um, dq, rate_rows, sig)
        rows = hh + rate_rows * n + 2 * sig.shape[0]
        ineq = Pattern.of(r, c, (rows, nv))
        return cls(n=n, hh=hh, up=up, um=um, dq=dq, e=e, s=s, hess=hess, eq=eq, ineq=ineq,
                   rate_rows=rate_rows, sig=sig)


# The smoothness terms of the Hessian: w (d^T d) with d = (u+_a - u-_a) - (u+_b - u-_b) for a
# pair of intervals (a, b), per joint: the outer product of the signs below.
_PAIR_SIGNS = np.array([1.0, -1.0, -1.0, 1.0])
PAIR_OUTER = np.outer(_PAIR_SIGNS, _PAIR_SIGNS).ravel()  # 16 values per (pair, joint)


def _pair_triplets(a_up: IntArray, a_um: IntArray, b_up: IntArray, b_um: IntArray
                   ) -> tuple[IntArray, IntArray]:
    """Rows and columns of the 16 entries per (pair, joint) of a d^T d term, (m, n) inputs."""
    four = np.stack([a_up, a_um, b_up, b_um], axis=-1)  # (m, n, 4)
    rows = np.repeat(four, 4, axis=-1).reshape(-1)
    cols = np.tile(four, (1, 1, 4)).reshape(-1)
    return rows, cols


def _hess_triplets(up: IntArray, um: IntArray, nv: int) -> tuple[IntArray, IntArray]:
    """Triplet order of P: the diagonal (nv), the first step's u+_0 / u-_0 cross terms (2n),
    then the plan smoothness between intervals j and j-1 (j = 1..hh-1, 16 n each)."""
    rows = [np.arange(nv), up[0], um[0]]
    cols = [np.arange(nv), um[0], up[0]]
    if up.shape[0] > 1:
        r, c = _pair_triplets(up[1:], um[1:], up[:-1], um[:-1])
        rows.append(r)
        cols.append(c)
    return np.concatenate(rows), np.concatenate(cols)


def _eq_triplets(up: IntArray, um: IntArray, dq: IntArray, e: IntArray, s: int
                 ) -> tuple[IntArray, IntArray]:
    """Triplet order of the equalities: motion rows j n + i (dq_(j+1) +1, u+_j -Delta_j,
    u-_j +Delta_j, then dq_j -1 for j >= 1), the step now (3 rows: J_0 on u+_0, -J_0 on u-_0,
    -xdot on s), the path rows of knots 2..hh (J_j on dq_j row-major, then -1 on e)."""
    hh, n = up.shape
    r_m = np.arange(hh * n)
    rows = [r_m, r_m, r_m, r_m[n:]]
    cols = [dq.ravel(), up.ravel(), um.ravel(), dq[:-1].ravel()]
    r0 = hh * n
    k3 = np.repeat(np.arange(3), n)
    rows += [r0 + k3, r0 + k3, r0 + np.arange(3)]
    cols += [np.tile(up[0], 3), np.tile(um[0], 3), np.full(3, s)]
    r1 = r0 + 3
    if hh > 1:
        jp = np.repeat(np.arange(hh - 1), 3 * n)
        kp = np.tile(k3, hh - 1)
        rows += [r1 + 3 * jp + kp, r1 + np.arange(3 * (hh - 1))]
        cols += [np.tile(dq[1:], (1, 3)).reshape(-1), e.ravel()]
    return np.concatenate(rows), np.concatenate(cols)


def _ineq_triplets(up: IntArray, um: IntArray, dq: IntArray, rate_rows: int,
                   sig: IntArray) -> tuple[IntArray, IntArray]:
    """Triplet order of the inequalities: the supply rows (one per interval j: G+_j on u+_j,
    G-_j on u-_j, then the pose slope on dq_j, knot j, j >= 1); with `rate_rows` then one row
    per joint and interval j >= 1, row hh + (j - 1) n + i: (u+_j - u-_j) - (u+_(j-1) - u-_(j-1))
    (values +1, -1, -1, +1 in that order, `RATE_VALUES`)."""
    hh, n = up.shape
    rj = np.repeat(np.arange(hh), n)
    rows = [rj, rj, rj[n:]]
    cols = [up.ravel(), um.ravel(), dq[:-1].ravel()]
    if rate_rows:
        m = rate_rows
        rr = hh + np.arange(m * n)
        rows += [rr] * 4
        cols += [up[1:m + 1].ravel(), um[1:m + 1].ravel(), up[:m].ravel(), um[:m].ravel()]
    if sig.shape[0]:
        # the step now's rows, 2 per joint after those: +-(u+_0 - u-_0) - sigma <= ...
        # (values `STEP_VALUES` in this order)
        r0 = hh + rate_rows * n
        ra, rb = r0 + np.arange(n), r0 + n + np.arange(n)
        rows += [ra, ra, ra, rb, rb, rb]
        cols += [up[0], um[0], sig] * 2
    return np.concatenate(rows), np.concatenate(cols)


STEP_VALUES = (1.0, -1.0, -1.0, -1.0, 1.0, -1.0)


RATE_VALUES = (1.0, -1.0, -1.0, 1.0)


@dataclass(frozen=True)
class HorizonQP:
    """One step's QP: minimise 0.5 x'Px + c'x s.t. A x = b, h_lower <= G x <= h, lb <= x <= ub,
    with P given by its upper triangle (`hess_upper`); h_lower -inf where one-sided."""

    hess_upper: sp.csc_matrix
    c: FloatArray
    a_eq: sp.csc_matrix
    b_eq: FloatArray
    g_ineq: sp.csc_matrix
    h_ineq: FloatArray
    lb: FloatArray
    ub: FloatArray
    h_lower: FloatArray | None = None

    def one_sided(self) -> tuple[sp.csc_matrix, FloatArray]:
        """G x <= h with the two-sided rows split (for backends without lower bounds)."""
        if self.h_lower is None or not np.any(np.isfinite(self.h_lower)):
            return self.g_ineq, self.h_ineq
        two = np.isfinite(self.h_lower)
        return (sp.vstack([self.g_ineq, -self.g_ineq[two]]).tocsc(),
                np.concatenate([self.h_ineq, -self.h_lower[two]]))

    def hessian(self) -> sp.csc_matrix:
        """The whole symmetric P (for backends that want it)."""
        up = self.hess_upper
        return (up + sp.triu(up, k=1).T).tocsc()

    def objective(self, x: FloatArray) -> float:
        return float(0.5 * x @ (self.hessian() @ x) + self.c @ x)


class HorizonSolver:
    """Solves the horizon QPs of one layout, step after step.

    `piqp`: one `piqp.SparseSolver` with the multistage KKT solver, set up on the first QP and
    `update`d with each next one (same pattern); after a failed solve it is set up afresh.
    Any other qpsolvers backend: a cold `qpsolvers.solve_qp` per step."""

    def __init__(self, layout: HorizonLayout, backend: str, tolerance: float) -> None:
        self.layout = layout
        self.backend = backend
        self.tolerance = tolerance
        self._piqp: piqp.SparseSolver | None = None

    def solve(self, qp: HorizonQP) -> FloatArray:
        if self.backend != PERSISTENT:
            return self._solve_cold(qp)
        solver = self._piqp
        try:
            if solver is None:
                solver = piqp.SparseSolver()
                solver.settings.eps_abs = self.tolerance
                solver.settings.eps_rel = self.tolerance
                solver.settings.kkt_solver = piqp.KKTSolver.sparse_multistage
                solver.setup(qp.hess_upper, qp.c, qp.a_eq, qp.b_eq, qp.g_ineq, qp.h_lower,
                             qp.h_ineq, qp.lb, qp.ub)
                self._piqp = solver
            else:
                solver.update(P=qp.hess_upper, c=qp.c, A=qp.a_eq, b=qp.b_eq, G=qp.g_ineq,
                              h_l=qp.h_lower, h_u=qp.h_ineq, x_l=qp.lb, x_u=qp.ub)
            status = solver.solve()
        except Exception as err:  # foreign errors stop at the boundary
            self._piqp = None
            raise QPFailure(f"piqp: {type(err).__name__}: {err}") from err
        if status != piqp.PIQP_SOLVED:
            self._piqp = None  # set up afresh next step
            raise QPFailure(f"piqp: {status}")
        x = np.array(solver.result.x, dtype=float)
        if not np.all(np.isfinite(x)):
            self._piqp = None
            raise QPFailure("piqp: a non-finite solution")
        return x

    def _solve_cold(self, qp: HorizonQP) -> FloatArray:
        kwargs: dict[str, Any] = {}
        if self.backend in ("piqp", "osqp", "proxqp", "clarabel"):
            kwargs = {"eps_abs": self.tolerance, "eps_rel": self.tolerance}
        g, h = qp.one_sided()
        hess, a_eq = qp.hessian(), qp.a_eq
        dense = self.backend in qpsolvers.dense_solvers and \
            self.backend not in qpsolvers.sparse_solvers
        try:
            if dense:
                x = qpsolvers.solve_qp(hess.toarray(), qp.c, g.toarray(), h, a_eq.toarray(),
                                       qp.b_eq, qp.lb, qp.ub, solver=self.backend, **kwargs)
            else:
                x = qpsolvers.solve_qp(hess, qp.c, g, h, a_eq, qp.b_eq, qp.lb, qp.ub,
                                       solver=self.backend, **kwargs)
        except Exception as err:  # foreign errors stop at the boundary
            raise QPFailure(f"{self.backend}: {type(err).__name__}: {err}") from err
        if x is None or not np.all(np.isfinite(x)):
            raise QPFailure(f"{self.backend} found no solution")
        return np.asarray(x, dtype=float)
