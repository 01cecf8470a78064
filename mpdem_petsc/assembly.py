"""Vectorized sparse assembly: the CSR pattern of an operator built once in numpy, its values
refilled in place.

Every operator is given as the (row, col) of all its contributions, computed with numpy for
all elements / particles / contacts at once.  `csr_pattern` sorts them once (one in-place
sort of 64-bit keys that carry the contribution number in their low bits: row and band
offset col - row above, so no argsort and no second pass) into the sorted, duplicate-free
CSR pattern and the *slot* (position in the CSR value array) of every contribution.  The
values are then ``bincount(slot, vals)`` (duplicates summed, as FE assembly needs) or, for a
part refilled many times, ``np.add.at(values, slot, vals)`` on that part alone.

`AIJ` makes the PETSc matrix of such a pattern.  In serial it is created with
``MatCreateSeqAIJWithArrays`` on the numpy arrays themselves: PETSc keeps no copy, a write
into `AIJ.values` followed by `AIJ.refresh` (MatAssembly: the object state changes, so a PC
refactors) is the whole refill.  In parallel (an MPIAIJ copies) each rank gives the pattern
of its own rows once (``MatSetPreallocationCOO`` of the duplicate-free keys) and `refresh`
copies the values in (``MatSetValuesCOO``).  There is no Python loop over elements,
particles or contacts, and no pattern is built twice.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from petsc4py import PETSc


class Pattern(NamedTuple):
    """A sorted, duplicate-free CSR pattern of ``nrows`` (local) rows and the slot of each of
    the contributions it was built from (``indices[slot[t]]`` is contribution t's column)."""

    indptr: np.ndarray  # (nrows + 1,) PETSc.IntType
    indices: np.ndarray  # (nnz,) PETSc.IntType, increasing within each row
    slot: np.ndarray  # (T,) int32 (int64 when nnz does not fit)
    #: with ``csr_pattern(..., tail=t0)``: the contributions t ≥ t0 (numbered t - t0) in
    #: increasing slot order (ties in contribution order)
    tail: np.ndarray | None = None

    @property
    def nnz(self) -> int:
        return int(self.indices.size)

    @property
    def nrows(self) -> int:
        return int(self.indptr.size - 1)


def _index_dtype(n: int):
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


#: elements per chunk of the passes over all contributions (the temporaries stay in cache)
_CHUNK = 1 << 17
#: bits of the sort keys (a test lowers it to exercise the argsort fallback)
_KEY_BITS = 64


def _chunks(n: int):
    for a in range(0, n, _CHUNK):
        yield a, min(a + _CHUNK, n)


def csr_pattern(blocks, nrows: int, row0: int = 0, tail: int | None = None) -> Pattern:
    """The CSR pattern of contributions given as blocks ``(rows, cols)`` of integer arrays:
    rows local (0 ≤ row < nrows, i.e. global row - row0), columns global.  The slots of
    the contributions are in block order; ``tail`` (a contribution number t0): also the
    order by slot of the contributions from t0 on (`Pattern.tail`).  One in-place sort of
    T 64-bit keys (T = all contributions), the other passes chunk by chunk; ~12 bytes per
    contribution while it runs.  A list of blocks is emptied: each block is dropped once
    encoded (pass the only reference to let its memory go)."""
    given = blocks
    blocks = [(np.asarray(r).ravel(), np.asarray(c).ravel()) for r, c in blocks]
    if isinstance(given, list):
        given.clear()  # the blocks are dropped as soon as they are encoded
    nrows, row0 = int(nrows), int(row0)
    T = sum(r.size for r, _ in blocks)
    if T == 0:
        e = np.zeros(0, np.int32)
        return Pattern(np.zeros(nrows + 1, PETSc.IntType), np.zeros(0, PETSc.IntType), e, None if tail is None else e)
    # band offsets col - row (global): the key is row * W + (col - row - lo), W the band width
    lo, hi = None, None
    for r, c in blocks:
        for a, b in _chunks(r.size):
            d = c[a:b] - r[a:b]
            dlo, dhi = int(d.min()), int(d.max())
            lo = dlo if lo is None else min(lo, dlo)
            hi = dhi if hi is None else max(hi, dhi)
    lo -= row0
    hi -= row0
    W = hi - lo + 1
    ib = max(T - 1, 1).bit_length()
    shift = lo + row0  # key = row * (W - 1) + col - shift

    def keys(r, c):
        k = r.astype(np.int64)
        k *= W - 1
        k += c
        k -= shift
        return k

    if max(nrows * W - 1, 1).bit_length() + ib <= _KEY_BITS:
        # the contribution number rides in the low bits: a plain (SIMD) sort is the argsort
        packed = np.empty(T, dtype=np.uint64)
        o = 0
        while blocks:
            r, c = blocks.pop(0)
            for a, b in _chunks(r.size):
                k = keys(r[a:b], c[a:b])
                k <<= ib
                k |= np.arange(o + a, o + b, dtype=np.int64)
                packed[o + a : o + b] = k.view(np.uint64)
            o += r.size
            del r, c
        packed.sort()
        mask = np.uint64((1 << ib) - 1)

        def decode(a, b):
            ch = packed[a:b]
            return (ch >> np.uint64(ib)).view(np.int64), (ch & mask).view(np.int64)
    else:  # keys too long to carry the contribution number: a stable argsort
        key = np.concatenate([keys(r, c) for r, c in blocks])
        order = np.argsort(key, kind="stable")
        key = key[order]

        def decode(a, b):
            return key[a:b], order[a:b]

    # one pass over the sorted keys: the slot of every contribution, the unique keys
    idt = _index_dtype(T + 1)
    slot = np.empty(T, dtype=idt)
    cols, counts, tails = [], np.zeros(nrows, dtype=np.int64), []
    last, nnz = -1, 0
    for a, b in _chunks(T):
        k, idx = decode(a, b)
        if tail is not None:
            tails.append((idx[idx >= tail] - tail).astype(idt))
        new = np.empty(k.size, dtype=bool)
        new[0] = k[0] != last
        np.not_equal(k[1:], k[:-1], out=new[1:])
        rank = np.cumsum(new, dtype=idt)
        rank += nnz - 1
        slot[idx] = rank
        nnz = int(rank[-1]) + 1
        last = int(k[-1])
        u = k[new]
        rows = u // W
        cols.append((u - rows * W + rows + shift).astype(PETSc.IntType))
        # rows are sorted: count them by runs
        run = np.flatnonzero(np.diff(rows)) + 1
        starts = np.concatenate([[0], run])
        counts[rows[starts]] += np.diff(np.append(starts, rows.size))
    if nnz < np.iinfo(np.int32).max and idt is not np.int32:
        slot = slot.astype(np.int32)
    indptr = np.zeros(nrows + 1, dtype=PETSc.IntType)
    np.cumsum(counts, out=indptr[1:])
    return Pattern(indptr, np.concatenate(cols), slot,
                   None if tail is None else np.concatenate(tails) if tails else np.zeros(0, idt))


def sub_pattern(pattern: Pattern, slots) -> tuple[Pattern, np.ndarray]:
    """The pattern of the part of ``pattern`` that ``slots`` (some contributions' slots)
    reaches, with those contributions' slots in it, and the positions (slots of
    ``pattern``) of its entries."""
    mark = np.zeros(pattern.nnz, dtype=bool)
    mark[slots] = True
    pos = np.flatnonzero(mark).astype(_index_dtype(pattern.nnz + 1))
    idt = _index_dtype(pos.size + 1)
    rank = np.empty(pattern.nnz + 1, dtype=idt)
    rank[0] = 0
    np.cumsum(mark, dtype=idt, out=rank[1:])
    indptr = rank[pattern.indptr].astype(PETSc.IntType)
    sub = rank[1:][slots]
    sub -= 1
    return Pattern(indptr, pattern.indices[pos], sub), pos


class AIJ:
    """A PETSc AIJ matrix of a `Pattern`'s rows whose values are the numpy array `values`.

    Serial: the Mat is made on the arrays (no copy); write into `values`, then `refresh`.
    Parallel: each rank's rows, COO-preallocated once with the duplicate-free keys; `refresh`
    copies `values` in.  ``values`` may be a view of a longer buffer (a spare slot at its
    end for contributions that go nowhere)."""

    def __init__(self, indptr, indices, values, shape, comm=None, row0: int = 0):
        comm = comm or PETSc.COMM_SELF
        self.indptr, self.indices, self.values = indptr, indices, values
        self.serial = comm.getSize() == 1
        nloc = indptr.size - 1
        if self.serial:
            self.mat = PETSc.Mat().createAIJWithArrays(shape, (indptr, indices, values), comm=comm)
            self.mat.assemble()
        else:
            A = PETSc.Mat().create(comm=comm)
            A.setSizes(((nloc, shape[0]), (nloc, shape[1])))
            A.setType(PETSc.Mat.Type.AIJ)
            rows = np.repeat(np.arange(row0, row0 + nloc, dtype=PETSc.IntType), np.diff(indptr))
            A.setPreallocationCOO(rows, indices)
            del rows
            self.mat = A
            self.refresh()

    def refresh(self, mat: PETSc.Mat | None = None):
        """The values are new: tell PETSc (serial) or copy them in (parallel)."""
        A = mat or self.mat
        if self.serial:
            A.assemble()
        else:
            A.setValuesCOO(self.values, addv=PETSc.InsertMode.INSERT_VALUES)

    def mult(self, x) -> np.ndarray:
        """y = A x for a numpy x (serial)."""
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


def assemble_aij(triplets, shape, comm=None) -> AIJ:
    """An `AIJ` (serial, all rows) of COO triplets (rows, cols, vals); duplicates summed."""
    r, c, v = triplets
    pat = csr_pattern([(r, c)], int(shape[0]))
    vals = np.bincount(pat.slot, weights=np.asarray(v, dtype=float), minlength=pat.nnz)
    return AIJ(pat.indptr, pat.indices, vals, shape, comm=comm or PETSc.COMM_SELF)


class COOMatrix:
    """A PETSc AIJ matrix with a fixed COO pattern, refilled from triplet values (the axial
    problem of `admissible`, built only when a load path needs it)."""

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
