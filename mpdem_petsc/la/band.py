"""The CSR pattern of a banded operator from its band, without sorting its contributions.

In storage order (`system.dofmap.spatial_order`: unknowns by position along x) every row of
the coupled system reaches only the unknowns of its neighbourhood, so a contribution (row,
col) has a band offset col - row in a small range [lo, hi] known before any contribution
is looked at (each block's ``band()``).  `band_pattern` gives every contribution the cell
``row·W + (col - row - lo)`` of the (nrows, W) band, W = hi - lo + 1:

1. one pass marks the cells that contributions reach (a boolean band);
2. the band, packed to bits (64 cells a word), *is* the pattern: the row pointers are its
   row counts, the column indices its set cells in order, and the slot of a cell is its
   rank, the number of set cells before it: a prefix count over the words plus the
   popcount of the word's lower bits;
3. a second pass gives every contribution its slot by that rank, in contribution order.

So the slot of every contribution is known from its (row, col) alone: no sort of the
contributions and no search among them (`la.aij.csr_pattern`, one sort of all of them,
stays the general path and the test oracle: the two give the same pattern and, slot by slot,
the same sums).  What it costs is the band: nrows·W cells (a byte each while marking, a
bit each after), so it is used where the band is dense enough (`MAX_FILL`); a sparse or very
wide band (few elements holding many particles) goes to `csr_pattern`.

L's slot sums are kept as `csr_pattern` keeps them (`la.aij._SlotSums`): the correctly
rounded sum of each slot's contributions and what the rounding lost, summed in extended
precision in contribution order, so both paths give the same bits.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.aij import _CHUNK, AIJ, Pattern, _ArrayBlock, csr_pattern

__all__ = ["band_pattern", "assemble_banded", "MAX_FILL"]

#: the band is used when it has at most this many cells per contribution (else None:
#: the caller takes `la.aij.csr_pattern`)
MAX_FILL = 16


def _blocks(blocks):
    return [b if hasattr(b, "chunks") else _ArrayBlock(*b) for b in blocks]


def _rank(words, cum, k):
    """The slot (rank among the set cells) of band cells k (int64)."""
    w = k >> 6
    bits = (k & 63).astype(np.uint64)
    below = words[w] & ((np.uint64(1) << bits) - np.uint64(1))
    return cum[w] + np.bitwise_count(below)


def _read_band(occ, nrows: int, W: int, base):
    """(indptr, indices, words, cum) of the marked band ``occ``: the row counts, the columns
    of the set cells in order, the band packed to 64-bit words and the set cells before each."""
    cells = nrows * W
    counts = np.count_nonzero(occ[:cells].reshape(nrows, W), axis=1)
    indptr = np.zeros(nrows + 1, dtype=PETSc.IntType)
    np.cumsum(counts, out=indptr[1:])
    del counts
    indices = np.empty(int(indptr[-1]), dtype=PETSc.IntType)
    step = 1 << 22
    o = 0
    for a in range(0, cells, step):
        kk = np.flatnonzero(occ[a : min(a + step, cells)])
        kk += a
        np.subtract(kk, base[kk // W], out=indices[o : o + kk.size], casting="unsafe")
        o += kk.size
    words = np.packbits(occ, bitorder="little").view(np.uint64)
    cum = np.zeros(words.size, dtype=np.int64)
    np.cumsum(np.bitwise_count(words[:-1]), out=cum[1:])
    return indptr, indices, words, cum


def band_pattern(blocks, nrows: int, row0: int = 0, values=None, keep_from: int | None = None, ref=None):
    """The `la.aij.Pattern` of `csr_pattern(blocks, nrows, row0, values, keep_from)` (same
    arguments, same indptr, indices, summed, summed_lo, covered) built from the band (module
    docstring), or None when the band is too sparse (more than `MAX_FILL` cells a
    contribution).  Instead of ``order``/``order_slot`` it returns the slots of the kept
    contributions (t ≥ keep_from) in contribution order: ``(pattern, kept_slots)``.

    The band is col - (row0 + row); with ``ref`` (nrows,) it is col - ref[row] (a
    rectangular operator whose columns follow the rows at another rate)."""
    blocks = _blocks(blocks)
    nrows, row0 = int(nrows), int(row0)
    T = sum(b.size for b in blocks)
    if T == 0 or nrows == 0:
        return None
    if ref is None:
        bands = [b.band() for b in blocks if b.size]
        lo = min(x[0] for x in bands) - row0
        hi = max(x[1] for x in bands) - row0
        ref = np.arange(row0, row0 + nrows, dtype=np.int64)
    else:
        ref = np.asarray(ref, dtype=np.int64)
        d = [c - ref[r] for blk in blocks for r, c in blk.chunks(_CHUNK)]
        lo, hi = min(int(x.min()) for x in d), max(int(x.max()) for x in d)
        del d
    W = hi - lo + 1
    cells = nrows * W
    if cells > MAX_FILL * T + (1 << 20):
        return None
    # cell = row·W + col - ref[row] - lo
    base = np.arange(nrows, dtype=np.int64) * W - ref - lo

    def cell_chunks():
        for blk in blocks:
            for r, c in blk.chunks(_CHUNK):
                k = base[r]
                k += c
                yield k

    # 1. the cells reached
    nw = (cells + 63) // 64
    occ = np.zeros(nw * 64, dtype=bool)
    for k in cell_chunks():
        occ[k] = True
    # 2. the pattern: row counts, set cells in order, the rank structure
    indptr, indices, words, cum = _read_band(occ, nrows, W, base)
    del occ
    nnz = int(indptr[-1])
    # 3. every contribution's slot
    sdt = np.int32 if nnz < np.iinfo(np.int32).max else np.int64
    nv = 0 if values is None else int(np.size(values))
    slots_v = np.empty(nv, dtype=sdt)
    kf = T if keep_from is None else int(keep_from)
    kept = np.empty(T - kf, dtype=sdt) if keep_from is not None else None
    t = 0
    for k in cell_chunks():
        s = _rank(words, cum, k)
        a, b = t, t + k.size
        if a < nv:
            slots_v[a : min(b, nv)] = s[: min(b, nv) - a]
        if kept is not None and b > kf:
            kept[max(a, kf) - kf : b - kf] = s[max(a, kf) - a :]
        t = b
    del words, cum
    summed = summed_lo = covered = None
    if values is not None:
        summed, summed_lo, covered = _slot_sums(slots_v, np.asarray(values, dtype=float), nnz)
    return Pattern(indptr, indices, None, None, summed, covered, summed_lo), kept


def _slot_sums(slots, values, nnz: int):
    """(summed, summed_lo, covered) of contributions ``values`` in ``slots`` (contribution
    order): a slot of one contribution takes its value exactly, a slot of several their sum
    in np.longdouble in contribution order (`la.aij._SlotSums`), as the float64 pair."""
    mult = np.bincount(slots, minlength=nnz)
    covered = mult > 0
    summed = np.zeros(nnz)
    summed_lo = np.zeros(nnz)
    summed[slots] = values  # (a slot of several: overwritten by its sum below)
    ms = np.flatnonzero(mult > 1)
    if ms.size:
        many = mult[slots] > 1
        s = slots[many]
        mult[ms] = np.arange(ms.size)  # (the counts, read: now each shared slot's number)
        w, v = mult[s], values[many]
        del s, mult
        acc = np.zeros(ms.size, dtype=np.longdouble)
        # by layers: each slot's first remaining contribution (in contribution order) is
        # added, so every sum is sequential in contribution order, as `_SlotSums` sums a run
        # (np.add.at in np.longdouble is ten times slower than these int passes)
        rem = np.arange(w.size)
        while rem.size:
            first = np.full(ms.size, w.size, dtype=np.int64)
            np.minimum.at(first, w[rem], rem)
            f = first[first < w.size]
            acc[w[f]] += v[f]
            done = np.zeros(w.size, dtype=bool)
            done[f] = True
            rem = rem[~done[rem]]
        h = acc.astype(float)
        summed[ms] = h
        summed_lo[ms] = (acc - h).astype(float)
    return summed, summed_lo, covered


def assemble_banded(triplets, shape, comm=None) -> AIJ:
    """`la.aij.assemble_aij` (a serial `AIJ` of COO triplets, duplicates summed, the same
    bits) from the band about each row's first column (a rectangular N follows its rows at
    its own rate); the sort when that band is too sparse."""
    r, c, v = triplets
    r, c = np.asarray(r).ravel(), np.asarray(c).ravel()
    v = np.asarray(v, dtype=float)
    n = int(shape[0])
    ref = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(ref, r, c)
    ref[ref == np.iinfo(np.int64).max] = 0
    got = band_pattern([(r, c)], n, values=v, ref=ref) if r.size else None
    pat = got[0] if got is not None else csr_pattern([(r, c)], n, values=v)
    return AIJ(pat.indptr, pat.indices, pat.summed, shape, comm=comm or PETSc.COMM_SELF)
