"""The explicit integrator's acceleration solve, split into what is diagonal and what is not
(issue 22, item 4; decision DY-27).

The constant matrix A of `dynamic.explicit` (M_aug on the rows with mass, L on the constraint
rows, L's Z columns) is block diagonal after a symmetric permutation: a row whose only entry
is its own diagonal *and* whose column has no other entry is an unknown nothing else touches.
Found from A itself (`isolated_rows`), they are

    every particle dof of B^DE: a free sphere's m, m, I_p alone on its row, the fixed sphere's k_s;
    with ``-fe_mass lumped``, the free FE dofs of B̄ away from B̃ (their row-sum masses);
    a clamped node's k_s where no ghost or mass row reads it.

Everything else is the *coupled block* C: the free spheres of B̂ (their k_s N_QD̂ Z columns),
the ghosts (eq. 78), the D̂ rows (eq. 81), the Z rows, the FE dofs these read, and a
consistent rod mass.  (The 301-sphere partial scene: 882 of 949 rows isolated, 902 with a lumped
rod; the full overlap: only the fixed sphere's and the clamped node's 6.)

A solve is then x_D = b_D · (1/A_DD) on the diagonal rows and x_C = A_CC⁻¹ b_C with A_CC
(PETSc ``MatCreateSubMatrix``) factored once, LU in the natural (storage) order as before.  This
is A's own solve, not a new scheme: LU in the natural order of a matrix whose diagonal rows
and columns are isolated does nothing with them but store 1/A_ii (PETSc's factor keeps the
pivots' reciprocals) and multiply, and on C it does the same eliminations in the same order as
on A_CC (no entry of a C row lies in a D column).  The test checks the accelerations and the
trajectories against the whole-matrix solve (tests/dynamic/test_explicit_fast.py).  The string
has no coupled block: no factorization at all, its solve one multiply.

Parallel runs keep the whole-matrix solve (redundant LU, `la.defaults`): the column test
needs every rank's rows.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.la.runs import IndexRuns

__all__ = ["AccelerationSolve", "isolated_rows"]


def isolated_rows(indptr, indices, values, row0: int, n: int) -> np.ndarray:
    """(nloc,) bool: the rows (serial CSR, global columns) whose only nonzero is their diagonal
    and whose column holds no other nonzero (explicit zeros do not count)."""
    nloc = indptr.size - 1
    nz = values != 0.0
    rows = np.repeat(np.arange(nloc), np.diff(indptr))
    diag = nz & (indices == rows + row0)
    off = nz & ~diag
    alone = np.zeros(nloc, dtype=bool)
    alone[rows[diag]] = True
    alone[rows[off]] = False
    col_touched = np.zeros(n, dtype=bool)
    col_touched[indices[off]] = True
    alone &= ~col_touched[row0 : row0 + nloc]
    return alone


class AccelerationSolve:
    """x = A⁻¹ b for the explicit integrator's A (an `la.aij.AIJ` ``Aop``) on the problem
    ``pb`` (module docstring); ``whole`` keeps the one factorization of all of A (the reference,
    and the parallel path)."""

    def __init__(self, Aop, pb, whole: bool = False):
        self.pb = pb
        self.ksp = None
        self._objects = []
        self.whole = bool(whole) or pb.mpisize > 1
        A = Aop.mat
        if self.whole:
            self.ksp = self._ksp(A)
            self.diag_idx = np.zeros(0, np.intp)
            self.coupled = np.arange(pb.nloc)
            return
        alone = isolated_rows(Aop.indptr, Aop.indices, Aop.values, pb.r0, pb.n)
        self.diag_idx = np.flatnonzero(alone)
        d = A.getDiagonal()
        with d as a:
            # PETSc's LU stores the pivot's reciprocal and multiplies by it
            self.inv_diag = 1.0 / a[self.diag_idx]
        d.destroy()
        self.coupled = np.flatnonzero(~alone)
        self.diag, self.coupled_runs = IndexRuns(self.diag_idx), IndexRuns(self.coupled)
        if self.coupled.size:
            self.is_c = PETSc.IS().createGeneral(self.coupled.astype(PETSc.IntType) + pb.r0, comm=pb.comm)
            self.Acc = A.createSubMatrix(self.is_c, self.is_c)
            self.ksp = self._ksp(self.Acc)
            self.bc, self.xc = self.Acc.createVecs()
            self._objects += [self.is_c, self.Acc, self.bc, self.xc]

    def _ksp(self, A):
        ksp = PETSc.KSP().create(comm=self.pb.comm)
        ksp.setOperators(A)
        configure_direct(ksp, "explicit", self.pb.mpisize)
        self._objects.insert(0, ksp)
        return ksp

    def solve(self, b: PETSc.Vec, x: PETSc.Vec):
        """x = A⁻¹ b (b is not changed)."""
        if self.whole:
            self.ksp.solve(b, x)
            self._check(self.ksp)
            return
        bb = b.getArray(readonly=True)
        with x as xx:
            if self.diag_idx.size:
                self.diag.multiply(bb, self.inv_diag, xx)
            if self.coupled.size:
                with self.bc as bc:
                    self.coupled_runs.get(bb, bc)
                self.ksp.solve(self.bc, self.xc)
                self._check(self.ksp)
                self.coupled_runs.set(xx, self.xc.getArray(readonly=True))

    @staticmethod
    def _check(ksp):
        if ksp.getConvergedReason() < 0:
            raise RuntimeError(f"explicit integrator: the acceleration solve failed (KSP reason "
                               f"{ksp.getConvergedReason()})")

    def destroy(self):
        for obj in self._objects:
            obj.destroy()
        self._objects = []
