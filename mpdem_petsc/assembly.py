"""Vectorized sparse assembly into preallocated PETSc AIJ matrices (COO → CSR in PETSc).

Every operator is given once as COO triplets (row, col) of all its contributions, computed
with numpy for all elements / particles / contacts at once.  `MatSetPreallocationCOO` builds
the CSR pattern (duplicates are summed, as FE assembly needs) and `MatSetValuesCOO` refills
the values in place, in C, each time the operator changes.  There is no Python loop over
elements, particles or contacts, and the pattern is never rebuilt.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc


class COOMatrix:
    """A PETSc AIJ matrix with a fixed COO pattern, refilled from triplet values."""

    def __init__(self, rows, cols, shape, vals=None, comm=None, local_rows=None):
        """Global (row, col) triplets; in parallel each rank passes the triplets of the rows
        it owns (``local_rows`` of them, a contiguous range) and PETSc does the rest."""
        self.rows = np.ascontiguousarray(rows, dtype=PETSc.IntType).ravel()
        self.cols = np.ascontiguousarray(cols, dtype=PETSc.IntType).ravel()
        self.shape = (int(shape[0]), int(shape[1]))
        comm = comm or PETSc.COMM_SELF
        A = PETSc.Mat().create(comm=comm)
        if local_rows is None or comm.getSize() == 1:
            A.setSizes(self.shape)
        else:
            A.setSizes(((local_rows, self.shape[0]), (local_rows, self.shape[1])))
        A.setType(PETSc.Mat.Type.AIJ)
        A.setPreallocationCOO(self.rows, self.cols)
        self.mat = A
        self.fill(np.zeros(self.rows.size) if vals is None else vals)

    def fill(self, vals, mat=None):
        """Set the values (one per triplet; repeated triplets are summed)."""
        (mat or self.mat).setValuesCOO(np.ascontiguousarray(vals, dtype=PETSc.ScalarType),
                                       addv=PETSc.InsertMode.INSERT_VALUES)

    def duplicate(self) -> PETSc.Mat:
        """Another matrix with the same pattern (values copied)."""
        return self.mat.duplicate(copy=True)

    def mult(self, x):
        """y = A x for a numpy x."""
        X = self.mat.createVecRight()
        X.setArray(np.asarray(x, dtype=float))
        Y = self.mat.createVecLeft()
        self.mat.mult(X, Y)
        y = Y.getArray().copy()
        X.destroy()
        Y.destroy()
        return y

    def destroy(self):
        self.mat.destroy()


class logged:
    """Context manager: a PETSc log event around a block (shows in -log_view and in
    `PETSc.Log.Event(name).getPerfInfo()`, which the benchmarks read)."""

    _events: dict = {}

    def __init__(self, name: str):
        ev = self._events.get(name)
        if ev is None:
            ev = self._events[name] = PETSc.Log.Event(name)
        self.event = ev

    def __enter__(self):
        self.event.begin()
        return self

    def __exit__(self, *exc):
        self.event.end()
        return False
