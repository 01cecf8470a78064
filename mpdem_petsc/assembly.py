"""Vectorized sparse assembly: COO triplets → a fixed CSR pattern → preallocated PETSc AIJ.

The nonzero pattern of every operator is computed once from the (row, col) triplets of all
its contributions; afterwards a refill only sums the triplet values into the CSR value array
(`np.bincount` over a precomputed slot map) and hands the array to PETSc.  There is no Python
loop over elements, particles or contacts.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc


class CSRPattern:
    """The CSR pattern of a set of COO (row, col) triplets, with a slot map for refills.

    ``slot[k]`` is the position in the CSR value array of triplet k; duplicate triplets share
    a slot and are summed, as finite element assembly requires.
    """

    def __init__(self, rows, cols, shape):
        rows = np.asarray(rows, dtype=np.int64).ravel()
        cols = np.asarray(cols, dtype=np.int64).ravel()
        nrows, ncols = shape
        self.shape = (int(nrows), int(ncols))
        key = rows * ncols + cols
        ukey, slot = np.unique(key, return_inverse=True)
        self.slot = slot.astype(np.int64)
        urow = ukey // ncols
        self.indices = (ukey % ncols).astype(PETSc.IntType)
        counts = np.bincount(urow, minlength=nrows)
        self.indptr = np.zeros(nrows + 1, dtype=PETSc.IntType)
        np.cumsum(counts, out=self.indptr[1:])
        self.nnz = ukey.size
        self.rows_of_slot = urow

    def values(self, vals):
        """Sum triplet values (in the order given at construction) into CSR values."""
        return np.bincount(self.slot, weights=np.asarray(vals, dtype=float).ravel(), minlength=self.nnz)

    def create_mat(self, vals=None, data=None, comm=None) -> PETSc.Mat:
        """A preallocated sequential AIJ matrix with this pattern, filled with triplet values
        ``vals`` or CSR values ``data`` (zeros if neither is given)."""
        if data is None:
            data = np.zeros(self.nnz) if vals is None else self.values(vals)
        A = PETSc.Mat().createAIJ(
            size=self.shape,
            csr=(self.indptr, self.indices, data),
            comm=comm or PETSc.COMM_SELF,
        )
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        A.assemble()
        return A

    def fill(self, A: PETSc.Mat, vals) -> None:
        """Refill ``A`` (created by `create_mat`) in place with new triplet values."""
        self.fill_csr(A, self.values(vals))

    def fill_csr(self, A: PETSc.Mat, data) -> None:
        A.zeroEntries()
        A.setValuesCSR(self.indptr, self.indices, data, addv=PETSc.InsertMode.INSERT_VALUES)
        A.assemble()

    def matvec(self, data, x):
        """y = A x for CSR values ``data`` of this pattern (numpy, no PETSc)."""
        prod = data * x[self.indices]
        return np.bincount(self.rows_of_slot, weights=prod, minlength=self.shape[0])


def vec_from(array, comm=None) -> PETSc.Vec:
    """A sequential PETSc Vec holding a copy of ``array``."""
    v = PETSc.Vec().createSeq(len(array), comm=comm or PETSc.COMM_SELF)
    v.setArray(np.asarray(array, dtype=float))
    return v
