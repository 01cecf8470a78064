"""The raw CSR arrays of a PETSc SeqAIJ matrix and the trailing block of its LU factor.

petsc4py copies a matrix's CSR row by row (``getValuesCSR``) and cannot read a factored
matrix at all.  ``MatSeqAIJGetCSRAndMemType`` (public PETSc API) hands out the three arrays
themselves; here they are wrapped as numpy views (no copy) for

* `csr`: the arrays (row pointers, column indices, values) of an assembled SeqAIJ — the
  diagonal block of a distributed Jacobian is read in place this way at every refill;
* `trailing_lu`: the last k rows and columns of the factors L, U of a SeqAIJ LU factor
  (PETSc's own, MATSOLVERPETSC), from which `la.spike` reads a Schur complement: if the matrix
  is [[A, B], [C, D]] with D of order k last, then L₂₂U₂₂ = D − C A⁻¹B.

The layout of PETSc's SeqAIJ LU factor (``MatLUFactorSymbolic_SeqAIJ``, the layout its
``MatSolve`` reads): row i of the unit lower factor L (strictly lower entries, natural
column numbers once the ordering is natural) at positions ``i[row] … i[row+1]``; the upper
factor U after them, by rows from the last to the first, each row's off-diagonal entries
(columns > row) followed by its diagonal, stored inverted (1/u_ii).  So the last k rows of U
are the first k row blocks after ``i[n]``, each ending at the entry whose column is its row.
`tests/la/test_spike.py` checks the block read here against a dense factorization, so a PETSc
that changed this layout fails loudly there.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.petsc import seqaij_arrays

__all__ = ["csr", "trailing_lu"]


def csr(mat: PETSc.Mat):
    """(indptr, indices, values) of an assembled SeqAIJ matrix: views of PETSc's own arrays
    (valid while the matrix lives and is not preallocated again)."""
    return seqaij_arrays(mat, None)


def trailing_lu(factor: PETSc.Mat, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(L₂₂, U₂₂): the dense k × k trailing blocks of the factors of a SeqAIJ LU factor made
    with the natural ordering (L₂₂ unit lower, U₂₂ upper; module docstring)."""
    n = factor.getSize()[0]
    nz = int(factor.getInfo()["nz_used"])
    fi, fj, fa = seqaij_arrays(factor, nz)
    s = n - k
    L, U = np.eye(k), np.zeros((k, k))
    for i in range(s, n):
        cols, vals = fj[fi[i]:fi[i + 1]], fa[fi[i]:fi[i + 1]]
        keep = cols >= s
        L[i - s, cols[keep] - s] = vals[keep]
    p = int(fi[n])
    for i in range(n - 1, s - 1, -1):  # U's row blocks, last row first
        q = p
        while fj[q] != i:
            q += 1
        U[i - s, fj[p:q] - s] = fa[p:q]
        U[i - s, i - s] = 1.0 / fa[q]
        p = q + 1
    return L, U
