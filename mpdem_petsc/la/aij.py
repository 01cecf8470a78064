"""Vectorized sparse assembly: the CSR pattern of an operator built once in numpy, its values
refilled in place.

Every operator is given as the (row, col) of all its contributions, computed with numpy for
all elements / particles / contacts at once (arrays, or a lazy block that generates them a
chunk at a time).  `csr_pattern` sorts them once: one in-place sort of 64-bit keys that
carry the contribution number in their low bits (row and band offset col - row above), so
the sort is the argsort; one pass over the sorted keys then gives the sorted, duplicate-free
CSR pattern, the sum of the values that fall in each slot (duplicates summed, as FE
assembly needs) and, for a part refilled many times, its contributions in slot order.

`AIJ` makes the PETSc matrix of such a pattern.  In serial it is created with
``MatCreateSeqAIJWithArrays`` on the numpy arrays themselves: PETSc keeps no copy, a write
into `AIJ.values` followed by `AIJ.refresh` (MatAssembly: the object state changes, so a PC
refactors) is the whole refill.  In parallel (an MPIAIJ copies) each rank gives the CSR of
its own rows once (``MatCreateMPIAIJWithArrays``) and `refresh` copies the values in
(``MatUpdateMPIAIJWithArray``, a row-by-row copy: no COO maps, which cost 16 bytes an
entry).  There is no Python loop over elements, particles or contacts, and no pattern is
built twice.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.petsc import update_mpiaij

__all__ = ["Pattern", "csr_pattern", "AIJ", "assemble_aij", "COOMatrix"]


class Pattern(NamedTuple):
    """A sorted, duplicate-free CSR pattern of ``nrows`` (local) rows, and what
    `csr_pattern` was asked to keep of the contributions it was built from."""

    indptr: np.ndarray  # (nrows + 1,) PETSc.IntType
    indices: np.ndarray  # (nnz,) PETSc.IntType, increasing within each row
    #: the contributions t ≥ ``keep_from`` (numbered t - keep_from) in increasing slot order
    #: (ties in contribution order) …
    order: np.ndarray | None = None
    #: … and their slots (positions in ``indices``), non-decreasing
    order_slot: np.ndarray | None = None
    #: (nnz,) per slot, the sum of the ``values`` of its contributions (0 where none),
    #: correctly rounded from an extended-precision sum …
    summed: np.ndarray | None = None
    #: (nnz,) per slot, whether a contribution with a value reaches it
    covered: np.ndarray | None = None
    #: … and what that rounding lost: summed + summed_lo is the slot's sum to ~1e-19
    #: relative (np.longdouble), so an operator can be applied with its exact entries
    summed_lo: np.ndarray | None = None

    def slots(self) -> np.ndarray:
        """The slot of each kept contribution, in contribution order."""
        out = np.empty_like(self.order_slot)
        out[self.order] = self.order_slot
        return out

    @property
    def nnz(self) -> int:
        return int(self.indices.size)

    @property
    def nrows(self) -> int:
        return int(self.indptr.size - 1)

    def part(self, mask) -> tuple["Pattern", np.ndarray]:
        """The pattern of the slots where ``mask`` (nnz,) holds, and their positions here."""
        pos = np.flatnonzero(mask).astype(_index_dtype(self.nnz + 1))
        rank = np.zeros(self.nnz + 1, dtype=_index_dtype(pos.size + 1))
        np.cumsum(mask, out=rank[1:])
        indptr = rank[self.indptr].astype(PETSc.IntType)
        return Pattern(indptr, self.indices[pos]), pos


def _index_dtype(n: int):
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


#: elements per chunk of the passes over all contributions (the temporaries stay in cache)
_CHUNK = 1 << 17
#: bits of the sort keys (a test lowers it to exercise the argsort fallback)
_KEY_BITS = 64


def _chunks(n: int):
    for a in range(0, n, _CHUNK):
        yield a, min(a + _CHUNK, n)


class _ArrayBlock:
    """A block of contributions given as arrays (rows, cols); `csr_pattern` also takes any
    object with ``size``, ``band()`` (min and max of col - row) and ``chunks(size)`` (the
    (rows, cols) in order, a piece at a time), so a block need not exist as arrays."""

    def __init__(self, rows, cols):
        self.rows, self.cols = np.asarray(rows).ravel(), np.asarray(cols).ravel()
        self.size = self.rows.size

    def band(self):
        lo, hi = None, None
        for a, b in _chunks(self.size):
            d = self.cols[a:b] - self.rows[a:b]
            lo = int(d.min()) if lo is None else min(lo, int(d.min()))
            hi = int(d.max()) if hi is None else max(hi, int(d.max()))
        return lo, hi

    def chunks(self, size):
        for a in range(0, self.size, size):
            yield self.rows[a : a + size], self.cols[a : a + size]


def _sorted_keys(blocks: list, T: int, nrows: int, row0: int):
    """The T contributions of ``blocks`` (emptied as they are encoded) sorted by their key
    row * W + (col - row - lo), W the band width: ``decode(a, b)`` gives the sorted keys
    a … b - 1 and their contribution numbers; returned with W and shift = lo + row0."""
    # band offsets col - row (global): the key is row * W + (col - row - lo), W the band width
    bands = [b.band() for b in blocks if b.size]
    lo = min(x[0] for x in bands) - row0
    hi = max(x[1] for x in bands) - row0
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
            blk = blocks.pop(0)
            for r, c in blk.chunks(_CHUNK):
                k = keys(r, c)
                k <<= ib
                k |= np.arange(o, o + r.size, dtype=np.int64)
                packed[o : o + r.size] = k.view(np.uint64)
                o += r.size
            del blk
        packed.sort()
        mask = np.uint64((1 << ib) - 1)

        def decode(a, b):
            ch = packed[a:b]
            return (ch >> np.uint64(ib)).view(np.int64), (ch & mask).view(np.int64)
    else:  # keys too long to carry the contribution number: a stable argsort
        key = np.concatenate([keys(r, c) for blk in blocks for r, c in blk.chunks(_CHUNK)])
        blocks.clear()
        korder = np.argsort(key, kind="stable")
        key = key[korder]

        def decode(a, b):
            return key[a:b], korder[a:b]

    return decode, W, shift


def _count_distinct(decode, T: int) -> int:
    """The number of distinct sorted keys (the slots)."""
    nnz = 0
    last = -1
    for a, b in _chunks(T):
        k = decode(a, b)[0]
        nnz += int(k[0] != last) + int(np.count_nonzero(k[1:] != k[:-1]))
        last = int(k[-1])
    return nnz


def csr_pattern(blocks, nrows: int, row0: int = 0, values=None, keep_from: int | None = None) -> Pattern:
    """The CSR pattern of contributions given as blocks ``(rows, cols)`` of integer arrays:
    rows local (0 ≤ row < nrows, i.e. global row - row0), columns global; contributions are
    numbered in block order.  Kept: with ``keep_from``, the contributions from there on in
    slot order and their slots (`Pattern.order`, `Pattern.order_slot`); with ``values``
    (one per contribution 0 … len(values) - 1) the sum of the values in each slot and which
    slots they reach (`Pattern.summed`, `Pattern.covered`; sums in contribution order).

    One in-place sort of T 64-bit keys (T = all contributions: row and band offset col - row
    above, the contribution number in the low bits, so the sort is the argsort), then one
    pass over the sorted keys chunk by chunk; ~8 bytes per contribution while it runs.  A
    list of blocks is emptied: each block is dropped once encoded (pass the only reference
    to let its memory go)."""
    given = blocks
    blocks = [b if hasattr(b, "chunks") else _ArrayBlock(*b) for b in blocks]
    if isinstance(given, list):
        given.clear()
    nrows, row0 = int(nrows), int(row0)
    T = sum(b.size for b in blocks)
    nv = 0 if values is None else int(np.size(values))
    idt = _index_dtype(T + 1)
    keep = keep_from is not None
    if T == 0:
        e = np.zeros(0, idt)
        return Pattern(np.zeros(nrows + 1, PETSc.IntType), np.zeros(0, PETSc.IntType), e if keep else None,
                       e if keep else None, None if values is None else np.zeros(0),
                       None if values is None else np.zeros(0, bool))
    decode, W, shift = _sorted_keys(blocks, T, nrows, row0)
    del blocks
    # the number of distinct keys first, so every output is allocated once at its size
    nnz = _count_distinct(decode, T)
    sdt = _index_dtype(nnz + 1)
    indices = np.empty(nnz, dtype=PETSc.IntType)
    counts = np.zeros(nrows, dtype=np.int64)
    nk = T - keep_from if keep else 0
    order_out = np.empty(nk, dtype=idt) if keep else None
    oslot_out = np.empty(nk, dtype=sdt) if keep else None
    summed = np.zeros(nnz) if values is not None else None
    summed_lo = np.zeros(nnz) if values is not None else None
    covered = np.zeros(nnz, dtype=bool) if values is not None else None
    sums = _SlotSums(summed, summed_lo)
    # one pass over the sorted keys: unique keys, kept contributions, sums
    last, u0, o0 = -1, 0, 0  # last key, distinct keys so far, kept contributions so far
    for a, b in _chunks(T):
        k, idx = decode(a, b)
        new = np.empty(k.size, dtype=bool)
        new[0] = k[0] != last
        np.not_equal(k[1:], k[:-1], out=new[1:])
        rank = np.cumsum(new, dtype=sdt)
        rank += u0 - 1  # the slot of each contribution here
        if keep:
            sel = idx >= keep_from
            m = int(np.count_nonzero(sel))
            np.subtract(idx[sel], keep_from, out=order_out[o0 : o0 + m], casting="unsafe")
            oslot_out[o0 : o0 + m] = rank[sel]
            o0 += m
        if values is not None:
            v = idx < nv
            sums.add(rank[v], values[idx[v]])
            covered[rank[v]] = True
        u = k[new]
        if u.size:
            rows = u // W
            np.add(u - rows * W, rows + shift, out=indices[u0 : u0 + u.size], casting="unsafe")
            # rows are sorted: count them by runs
            starts = np.concatenate([[0], np.flatnonzero(np.diff(rows)) + 1])
            counts[rows[starts]] += np.diff(np.append(starts, rows.size))
        u0 += u.size
        last = int(k[-1])
    del decode
    sums.flush()
    indptr = np.zeros(nrows + 1, dtype=PETSc.IntType)
    np.cumsum(counts, out=indptr[1:])
    return Pattern(indptr, indices, order_out, oslot_out, summed, covered, summed_lo)


class _SlotSums:
    """Sums of the contributions of each slot in np.longdouble, written as a float64 pair
    (hi, lo): hi the rounded sum, lo = sum - hi.  Contributions come chunk by chunk in slot
    order, so each slot's terms are one run; the last run of a chunk may go on in the next
    and is held (in extended precision) until a later slot appears.

    Why: an FE row's entries are sums of element contributions (k_e + k_e', …) whose exact
    values make the rows of L annihilate a rigid translation exactly; rounded to float64
    they leave ~1e-16·|L| per entry, which times positions of ~10² m is a spurious force
    whose sum along a 10⁶-sphere chain moves the answer by far more than its own rounding
    (`system.precision.IncrementalState`, docs/design/decisions/accuracy.md AC-2)."""

    def __init__(self, hi, lo):
        self.hi, self.lo = hi, lo
        self.slot, self.value = -1, np.longdouble(0)

    def _write(self, slots, seg):
        h = seg.astype(float)
        self.hi[slots] = h
        self.lo[slots] = (seg - h).astype(float)

    def add(self, slots, vals):
        if not slots.size:
            return
        starts = np.flatnonzero(np.concatenate([[True], slots[1:] != slots[:-1]]))
        lens = np.diff(np.append(starts, slots.size))
        first = slots[starts]
        # the last run may go on in the next chunk: it is held, in extended precision
        tail = np.sum(vals[int(starts[-1]) :].astype(np.longdouble))
        if first[0] == self.slot:
            if starts.size == 1:  # the whole chunk continues the held run
                self.value += tail
                return
            head = np.sum(vals[: int(lens[0])].astype(np.longdouble))
            self._write(np.array([self.slot]), np.array([self.value + head]))
            starts, lens, first = starts[1:], lens[1:], first[1:]
        elif self.slot >= 0:
            self._write(np.array([self.slot]), np.array([self.value]))
        starts, lens, first = starts[:-1], lens[:-1], first[:-1]
        if starts.size:
            # a slot of one term is exact as it is; only runs of several are summed
            one = lens == 1
            self.hi[first[one]] = vals[starts[one]]
            self.lo[first[one]] = 0.0
            if not np.all(one):
                many = ~one
                o = int(starts[0])
                take = np.repeat(many, lens)
                sub = vals[o : o + take.size][take].astype(np.longdouble)
                sub_starts = np.concatenate([[0], np.cumsum(lens[many])[:-1]])
                self._write(first[many], np.add.reduceat(sub, sub_starts))
        self.slot, self.value = int(slots[-1]), tail

    def flush(self):
        if self.slot >= 0:
            self._write(np.array([self.slot]), np.array([self.value]))
            self.slot = -1


class AIJ:
    """A PETSc AIJ matrix of a `Pattern`'s rows whose values are the numpy array `values`.

    Serial: the Mat is made on the arrays (no copy); write into `values`, then `refresh`.
    Parallel: each rank's rows are given as CSR once (``MatCreateMPIAIJWithArrays``: PETSc
    splits them into its diagonal and off-diagonal blocks, no COO maps); `refresh` copies
    `values` in row by row (``MatUpdateMPIAIJWithArray``)."""

    def __init__(self, indptr, indices, values, shape, comm=None, row0: int = 0):
        comm = comm or PETSc.COMM_SELF
        self.indptr, self.indices, self.values = indptr, indices, values
        self.serial = comm.getSize() == 1
        nloc = indptr.size - 1
        if self.serial:
            self.mat = PETSc.Mat().createAIJWithArrays(shape, (indptr, indices, values), comm=comm)
        else:
            self.mat = PETSc.Mat().createAIJWithArrays(((nloc, shape[0]), (nloc, shape[1])),
                                                       (indptr, indices, values), comm=comm)
        self.mat.assemble()

    def refresh(self, mat: PETSc.Mat | None = None):
        """The values are new: tell PETSc (serial) or copy them in (parallel)."""
        A = mat or self.mat
        if self.serial:
            A.assemble()
        else:
            update_mpiaij(A, self.values)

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
    v = np.asarray(v, dtype=float)
    pat = csr_pattern([(r, c)], int(shape[0]), values=v)
    return AIJ(pat.indptr, pat.indices, pat.summed, shape, comm=comm or PETSc.COMM_SELF)


class COOMatrix:
    """A PETSc AIJ matrix with a fixed COO pattern, refilled from triplet values (the axial
    problem of `system.admissible`, built only when a load path needs it)."""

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
        A.setPreallocationCOO(self.rows.copy(), self.cols.copy())  # (PETSc may reorder them)
        self.mat = A
        self.fill(np.zeros(self.rows.size) if vals is None else vals)

    def fill(self, vals, mat=None):
        """Set the values (one per triplet; repeated triplets are summed)."""
        (mat or self.mat).setValuesCOO(np.ascontiguousarray(vals, dtype=PETSc.ScalarType),
                                       addv=PETSc.InsertMode.INSERT_VALUES)

    def destroy(self):
        self.mat.destroy()


