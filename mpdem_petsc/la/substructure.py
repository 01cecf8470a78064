"""The rank boundaries of a banded distributed matrix as separators: who owns what, the local
matrices and where every value of them comes from (the structure behind `la.spike.SpikePC`).

The matrix A (PETSc MPIAIJ, rows of rank p the contiguous range [r₀ₚ, r₁ₚ)) is banded, so
only neighbouring ranks are coupled, and only through a few unknowns near their boundary.
The separator G_k of the boundary between ranks k and k+1 is a *minimum vertex separator* of
the edges that cross it (an edge (i, j): a nonzero at (i, j) or (j, i) with i on rank k, j on
rank k+1): a minimum vertex cover of that bipartite graph (`min_vertex_cover`, König's
construction from a maximum matching), so it holds unknowns of both ranks, as few as a
maximum matching has edges (9–12 in the full overlap, by where the boundary falls; 3 in the
string and in the partial overlap's chain).  Until issue 22 G_k was every unknown of rank k with an
edge to rank k+1 (rows of rank k reading rank k+1 ∪ columns of rank k read by it: 10–26).

Removing every G_k leaves the interiors I_p uncoupled: a row of I_p reads only columns of
I_p, G_{p-1} and G_p.  Rank p's *local matrix* is

    M_p = [ A_II   A_IG ]      I = I_p,  G = G_{p-1} ∪ G_p (the separators beside it, last)
          [ A_GI   Γ    ]      Γ = diag(γ): a stand-in for A_GG (`la.spike` chooses γ)

in the *local order*: the interior in storage order (reversed on the last rank, so that on
every rank of a pair the rows that touch the separator come last; a middle rank, coupled at
both ends, starts beside its smaller separator), then G.  Its values come
from four sources, mapped once here and gathered at every refill: the diagonal block of the
Jacobian (own rows and columns: most entries, slice copies), the few own rows that read
other ranks' columns (``MatGetRow``), the neighbours' rows of G_{p-1} and G_p sent by them
(their entries in columns of I_p) and γ.  The entries of separator rows in separator columns
(A_GG) go to the separator system S instead (`SEntries`).

`Substructure.build` is collective and refuses (``None`` and the reason) a matrix that is not
of this shape: a rank coupled to a non-neighbour, an interior row reading another rank's
columns outside G, or an interior smaller than `MIN_INTERIOR` rows (a small problem on many
ranks), so that the caller falls back on a redundant factorization.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpdem_petsc.la import seqaij

__all__ = ["SEntries", "LocalCSR", "index_runs", "min_vertex_cover", "Substructure", "MIN_INTERIOR"]

#: the smallest interior a rank may have (rows) for the substructured solve
MIN_INTERIOR = 256
#: rows per chunk when the local matrix's map is built (bounded temporaries)
_CHUNK = 1 << 16


class SEntries(NamedTuple):
    """Entries of S taken from a source array: ``src`` indices into it, S row and column."""

    src: np.ndarray
    row: np.ndarray
    col: np.ndarray


class LocalCSR(NamedTuple):
    """The local matrix's CSR and where its values come from (`fill`)."""

    indptr: np.ndarray
    indices: np.ndarray
    runs: np.ndarray  # (k, 4): M entries [a, b) ← the diagonal block's [c, d) (reversed if d < c)
    take_pos: np.ndarray  # the other diagonal-block entries of M: positions …
    take_src: np.ndarray  # … and their index in the diagonal block's values
    patch_pos: np.ndarray  # positions of the entries from the other sources …
    patch_kind: np.ndarray  # … 1 boundary rows, 2 received rows, 3 γ, 5 −δ, 6 +δ …
    patch_src: np.ndarray  # … and their index in that source
    shifted: np.ndarray  # positions of the shifted diagonals (+δ_j on the diagonal block's value)
    n: int  # the order of M: nI + nG + number of shifts

    def fill(self, out: np.ndarray, ad_vals: np.ndarray):
        """M's values that are the diagonal block's: slice copies of whole runs of rows, and
        the rows that touch G one entry at a time."""
        for a, b, c, d in self.runs:
            out[a:b] = ad_vals[c:d] if d >= c else ad_vals[c - 1:(d - 1 if d > 0 else None):-1]
        out[self.take_pos] = ad_vals[self.take_src]


def _boundary_rows(P: PETSc.Mat, r0: int, r1: int, n_off: int) -> dict:
    """{global row: its columns} of the own rows that read other ranks' columns: the first and
    last rows of the range, widened until they hold all ``n_off`` off-rank entries."""
    nloc, k = r1 - r0, 64
    while True:
        k = min(k, nloc)
        found = {}
        for r in sorted(set(range(r0, r0 + k)) | set(range(r1 - k, r1))):
            cols = P.getRow(r)[0].astype(np.int64)
            if ((cols < r0) | (cols >= r1)).any():
                found[r] = cols
        if sum(int(((c < r0) | (c >= r1)).sum()) for c in found.values()) == n_off or k == nloc:
            return found
        k *= 2


def index_runs(idx: np.ndarray) -> list[tuple[int, int, slice]]:
    """``idx`` as runs of step +1 or −1: (start, stop, slice) with ``idx[start:stop]`` =
    ``arange(n)[slice]``, so ``a[idx]`` is a few slice copies (a run starts wherever the step
    is not ±1 or changes)."""
    idx = np.asarray(idx, dtype=np.int64)
    n = idx.size
    d = np.diff(idx)
    start = np.ones(n, dtype=bool)
    if n > 1:
        start[1:] = np.abs(d) != 1
        start[2:] |= d[1:] != d[:-1]
    bounds = np.append(np.flatnonzero(start), n)
    out = []
    for i, j in zip(bounds[:-1], bounds[1:]):
        a, b = int(idx[i]), int(idx[j - 1])
        out.append((int(i), int(j), slice(a, b + 1) if b >= a else slice(a, b - 1 if b > 0 else None, -1)))
    return out


def min_vertex_cover(edges: np.ndarray) -> np.ndarray:
    """A minimum vertex cover of the bipartite graph with ``edges`` (k, 2) = (low, high) vertex
    pairs (the two sides are disjoint sets of numbers): a maximum matching by augmenting paths
    (Kuhn), then König's construction — Z = the low vertices left unmatched and all that
    alternating paths reach from them; the cover is (low ∖ Z) ∪ (high ∩ Z), as many vertices
    as the matching has edges.  Sorted; deterministic (the same edges give the same cover on
    every rank)."""
    edges = np.unique(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=0)
    if not edges.size:
        return np.zeros(0, np.int64)
    low = np.unique(edges[:, 0])
    adj = {int(u): [int(v) for v in edges[edges[:, 0] == u, 1]] for u in low}
    match_hi: dict[int, int] = {}

    def augment(u, seen):
        for v in adj[u]:
            if v not in seen:
                seen.add(v)
                if v not in match_hi or augment(match_hi[v], seen):
                    match_hi[v] = u
                    return True
        return False

    for u in adj:
        augment(u, set())
    matched_lo = set(match_hi.values())
    z_lo = [u for u in adj if u not in matched_lo]
    seen_lo, seen_hi, stack = set(z_lo), set(), list(z_lo)
    while stack:  # alternating paths: low → high by any edge, high → low by the matching
        for v in adj[stack.pop()]:
            if v not in seen_hi:
                seen_hi.add(v)
                w = match_hi.get(v)
                if w is not None and w not in seen_lo:
                    seen_lo.add(w)
                    stack.append(w)
    cover = [u for u in adj if u not in seen_lo] + sorted(seen_hi)
    assert len(cover) == len(match_hi)
    return np.array(sorted(cover), dtype=np.int64)


def _position_in(arr: np.ndarray, values) -> np.ndarray:
    """The index in ``arr`` (distinct numbers) of each of ``values`` (-1: not there)."""
    values = np.asarray(values, dtype=np.int64)
    order = np.argsort(arr, kind="stable")
    srt = arr[order]
    out = np.full(values.shape, -1, dtype=np.int64)
    if srt.size:
        i = np.minimum(np.searchsorted(srt, values), srt.size - 1)
        hit = srt[i] == values
        out[hit] = order[i[hit]]
    return out


def _proc_null():

    return MPI.PROC_NULL


def _neighbour(comm, obj, up: bool):
    """Send ``obj`` to the next rank (``up``) or the previous one and receive the other's."""
    p, size = comm.rank, comm.size
    nxt = p + 1 if p + 1 < size else _proc_null()
    prv = p - 1 if p > 0 else _proc_null()
    return comm.sendrecv(obj, dest=nxt if up else prv, source=prv if up else nxt)


class Substructure:
    """Separators, local order and value maps of one rank (module docstring); `build`."""

    @classmethod
    def build(cls, P: PETSc.Mat, min_interior: int = MIN_INTERIOR):
        """(Substructure, None) or (None, reason).  Collective on P's communicator."""
        self = cls()
        comm = P.getComm().tompi4py()
        self.comm, self.rank, self.size = comm, comm.rank, comm.size
        self.ranges = np.asarray(P.getOwnershipRanges(), dtype=np.int64)
        r0, r1 = self.r0, self.r1 = int(self.ranges[self.rank]), int(self.ranges[self.rank + 1])
        self.nloc = r1 - r0
        ia, ja, _ = seqaij.csr(P.getDiagonalBlock())
        n_off = int(P.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]) - int(ia[-1])
        bnd = _boundary_rows(P, r0, r1, n_off)
        self.brows = np.array(sorted(bnd), dtype=np.int64)
        self.bcols = [bnd[r] for r in self.brows]
        b_rows = np.concatenate([np.full(c.size, r, np.int64) for r, c in zip(self.brows, self.bcols)]
                                + [np.zeros(0, np.int64)])
        b_cols = np.concatenate(self.bcols + [np.zeros(0, np.int64)])
        up, down = b_cols >= r1, b_cols < r0
        # the cross edges of the boundary with the next rank: (low vertex, high vertex), both
        # directions of the pattern (mine upwards, the next rank's downwards)
        got = _neighbour(comm, np.stack([b_cols[down], b_rows[down]], axis=1), up=False)
        mine = np.zeros(0, np.int64)
        if self.rank + 1 < self.size:
            mine = min_vertex_cover(np.concatenate([np.stack([b_rows[up], b_cols[up]], axis=1), got]))
        self.seps = [np.asarray(s, dtype=np.int64) for s in comm.allgather(mine)][: self.size - 1]
        reason = self._check(min_interior)
        reasons = comm.allgather(reason)
        if any(reasons):
            return None, next(r for r in reasons if r)
        self._order()
        self._sources(ia, ja, b_rows, b_cols)
        return self, None

    def _check(self, min_interior):
        p, size = self.rank, self.size
        lo_ok, hi_ok = self.ranges[max(p - 1, 0)], self.ranges[min(p + 2, size)]
        if any((c < lo_ok).any() or (c >= hi_ok).any() for c in self.bcols):
            return "a rank is coupled to a rank that is not its neighbour (not banded)"
        below = self.seps[p - 1] if p > 0 else np.zeros(0, np.int64)
        above = self.seps[p] if p + 1 < size else np.zeros(0, np.int64)
        if np.intersect1d(below, above).size:
            return "two separators share an unknown (too few rows per rank)"
        if (below.size and below.max() >= self.ranges[min(p + 2, size)]) or (above.size and above.min() < self.r0):
            return "a separator reaches beyond its ranks (too few rows per rank)"
        both = np.union1d(below, above)
        for r, c in zip(self.brows, self.bcols):
            remote = c[(c < self.r0) | (c >= self.r1)]
            inner = remote[~np.isin(remote, both)]
            if not np.isin(r, both):
                if inner.size:
                    return "an interior row reads another rank's columns outside the separators"
            elif inner.size and not ((np.isin(r, below) and (inner < self.r0).all())
                                     or (np.isin(r, above) and (inner >= self.r1).all())):
                return "a separator row reads the interior of a rank it does not border"
        n_int = self.nloc - int(np.isin(both, np.arange(self.r0, self.r1)).sum())
        if n_int < min_interior:
            return f"an interior of {n_int} rows (< {min_interior}): too few rows per rank"
        return None

    # ------------------------------------------------------------------ local order
    def _order(self):
        p, size, r0 = self.rank, self.size, self.r0
        self.sep_offsets = np.concatenate([[0], np.cumsum([s.size for s in self.seps])]).astype(np.int64)
        self.nGt = int(self.sep_offsets[-1])
        self.gtop = self.seps[p - 1] if p > 0 else np.zeros(0, np.int64)
        gbot = self.seps[p] if p + 1 < size else np.zeros(0, np.int64)
        #: G = G_{p-1} ∪ G_p (global numbers, M's last nG rows in this order)
        self.g_all = np.concatenate([self.gtop, gbot])
        own = (self.g_all >= r0) & (self.g_all < self.r1)
        self.is_g = np.zeros(self.nloc, dtype=bool)
        self.is_g[self.g_all[own] - r0] = True
        interior = np.flatnonzero(~self.is_g)
        # the last rank reversed: the rows beside G_{p-1} come last; a middle rank is coupled at
        # both ends and fills the columns of the separator its elimination starts beside
        # (`la.spike`, decision PA-4): it starts beside the smaller one
        self.reversed = size > 1 and (p == size - 1 or (0 < p < size - 1 and gbot.size < self.gtop.size))
        if self.reversed:
            interior = interior[::-1]
        self.nI, self.ntop, self.nG = interior.size, self.gtop.size, self.g_all.size
        #: M position of every own row: interior ones first, own separator rows at their place in G
        self.lpos = np.empty(self.nloc, dtype=np.int64)
        self.lpos[interior] = np.arange(self.nI)
        self.lpos[self.g_all[own] - r0] = self.nI + np.flatnonzero(own)
        self.interior, self.own_g = interior, self.g_all[own] - r0  # local row numbers
        self.interior_runs = index_runs(interior)
        first = self.sep_offsets[p - 1] if p > 0 else 0
        #: numbers in S of G = G_{p-1} ∪ G_p (M's last nG rows), and of the own separator rows
        self.gidx = np.arange(first, first + self.nG, dtype=np.int64)
        self.own_gidx = self.gidx[own]

    def g_position(self, cols) -> np.ndarray:
        """The position in G (0 … nG−1) of global columns (-1: not in G)."""
        return _position_in(self.g_all, cols)

    def sep_number(self, rows) -> np.ndarray:
        """The number in S of global separator rows (-1: not a separator row)."""
        rows = np.asarray(rows, dtype=np.int64)
        out = np.full(rows.shape, -1, dtype=np.int64)
        for k, s in enumerate(self.seps):
            if not s.size:
                continue
            i = np.minimum(np.searchsorted(s, rows), s.size - 1)
            hit = s[i] == rows
            out[hit] = self.sep_offsets[k] + i[hit]
        return out

    # ------------------------------------------------------------------ value sources
    def _sources(self, ia, ja, b_rows, b_cols):
        """The entries of M outside the diagonal block, and the own entries of S."""
        r0, r1, nI = self.r0, self.r1, self.nI
        # own separator rows: their entries in own separator columns go to S
        g_rows = self.own_g
        ks = [np.arange(ia[a], ia[a + 1]) for a in g_rows]
        ks = np.concatenate(ks + [np.zeros(0, np.int64)])
        rows_k = np.repeat(g_rows, np.diff(ia)[g_rows])
        gg = self.is_g[ja[ks]]
        self.S_d = SEntries(ks[gg], self.sep_number(r0 + rows_k[gg]), self.sep_number(r0 + ja[ks[gg]]))
        # boundary rows: entries in other ranks' columns, in `boundary_values` order
        remote = (b_cols < r0) | (b_cols >= r1)
        rsep, csep = self.sep_number(b_rows), self.sep_number(b_cols)
        to_m = remote & (rsep < 0)  # interior rows: columns of G on the neighbours' side
        to_s = remote & (rsep >= 0) & (csep >= 0)
        to_up = remote & (rsep >= 0) & (csep < 0) & (b_cols >= r1)  # A_{G_p, I_{p+1}}: rank p+1's
        to_down = remote & (rsep >= 0) & (csep < 0) & (b_cols < r0)  # A_{G_{p-1}, I_{p-1}}: rank p−1's
        self.S_b = SEntries(np.flatnonzero(to_s), rsep[to_s], csep[to_s])
        self.send_up, self.send_down = np.flatnonzero(to_up), np.flatnonzero(to_down)
        #: the extra (row, col, kind, src) entries of M (kind 1 boundary, 2 received, 3 γ)
        extra = [(self.lpos[b_rows[to_m] - r0], nI + self.g_position(b_cols[to_m]), 1, np.flatnonzero(to_m))]
        from_below = _neighbour(self.comm, (b_rows[to_up], b_cols[to_up]), up=True)
        from_above = _neighbour(self.comm, (b_rows[to_down], b_cols[to_down]), up=False)
        got = [g for g in (from_below, from_above) if g is not None]
        grow = np.concatenate([g[0] for g in got] + [np.zeros(0, np.int64)])
        gcol = np.concatenate([g[1] for g in got] + [np.zeros(0, np.int64)])
        self.n_recv = grow.size
        if grow.size:
            extra.append((nI + self.g_position(grow), self.lpos[gcol - r0], 2, np.arange(grow.size)))
        gi = nI + np.arange(self.nG, dtype=np.int64)
        extra.append((gi, gi, 3, np.arange(self.nG)))
        self.extra = tuple(np.concatenate([np.asarray(e[i]) if i != 2 else np.full(len(e[0]), e[2], np.int8)
                                           for e in extra]) for i in range(4))

    def received_values(self, bvals: np.ndarray) -> np.ndarray:
        """The neighbours' separator rows' entries in this rank's interior columns (collective),
        in the order of `_sources` (from the rank below, then from the rank above)."""
        a = _neighbour(self.comm, bvals[self.send_up], up=True)
        b = _neighbour(self.comm, bvals[self.send_down], up=False)
        return np.concatenate([v for v in (a, b) if v is not None] + [np.zeros(0)])

    def boundary_values(self, P: PETSc.Mat) -> np.ndarray:
        """The values of the boundary rows' entries (the order of `bcols`)."""
        vals = [P.getRow(int(r))[1] for r in self.brows]
        return np.concatenate(vals + [np.zeros(0)])

    # ------------------------------------------------------------------ the local matrix
    def window_block(self, ad, w: int) -> tuple[np.ndarray, np.ndarray]:
        """The dense leading w × w block of M (interior, local order) from the diagonal
        block's CSR ``ad`` = (ia, ja, values), and the largest entry of each of its rows."""
        ia, ja, vals = ad
        B, rowmax = np.zeros((w, w)), np.zeros(w)
        for i in range(w):
            a = self.interior[i]
            k = np.arange(ia[a], ia[a + 1])
            rowmax[i] = np.abs(vals[k]).max(initial=0.0)
            c = self.lpos[ja[k]]
            keep = c < w
            B[i, c[keep]] = vals[k[keep]]
        return B, rowmax

    def layout(self, ad, fixes=()) -> LocalCSR:
        """M's CSR in the local order with one augmentation unknown z_j after G for each
        interior row ``fixes[j]`` (M position) whose pivot `la.spike` shifts: entries (k, z_j)
        and (z_j, k) (values −δ_j, +δ_j) and γ on (z_j, z_j).  A row's diagonal-block entries
        are taken in increasing column order (decreasing in Ad on a reversed rank); the rows
        that touch G or z are sorted one by one."""
        (ia, ja, _), nI, nG = ad, self.nI, self.nG
        fixes = np.asarray(fixes, dtype=np.int64)
        nz = fixes.size
        nM = nI + nG + nz
        zc = nI + nG + np.arange(nz)
        er, ec, ek, es = (np.concatenate([x, y]) for x, y in zip(
            self.extra, (np.concatenate([fixes, zc, zc]), np.concatenate([zc, fixes, zc]),
                         np.concatenate([np.full(nz, 5), np.full(nz, 6), np.full(nz, 3)]).astype(np.int8),
                         np.concatenate([np.arange(nz), np.arange(nz), nG + np.arange(nz)]))))
        special = np.zeros(nM, dtype=bool)
        special[er] = True
        gpos = np.flatnonzero(self.is_g[ja])  # entries in own separator columns: their rows
        special[self.lpos[np.unique(np.searchsorted(ia, gpos, side="right") - 1)]] = True
        del gpos
        special[nI:] = True
        src_row = np.full(nM, -1, dtype=np.int64)  # M row → own local row (-1: G_{p-1}, z)
        src_row[self.lpos] = np.arange(self.nloc)
        count = np.zeros(nM, dtype=np.int64)
        reg = ~special
        count[reg] = np.diff(ia)[src_row[reg]]
        spec = {}
        for r in np.flatnonzero(special):
            a = src_row[r]
            parts = []
            if a >= 0:
                k = np.arange(ia[a], ia[a + 1])
                if self.is_g[a]:  # own separator row: not its separator columns
                    k = k[~self.is_g[ja[k]]]
                parts.append((self.lpos[ja[k]], k, np.zeros(k.size, np.int8), np.zeros(k.size, np.int64)))
            e = np.flatnonzero(er == r)
            parts.append((ec[e], np.zeros(e.size, np.int64), ek[e], es[e]))
            c, t, kk, sr = (np.concatenate([q[i] for q in parts]) for i in range(4))
            o = np.argsort(c, kind="stable")
            spec[int(r)] = (c[o], t[o], kk[o], sr[o])
            count[r] = c.size
        indptr = np.zeros(nM + 1, dtype=np.int64)
        np.cumsum(count, out=indptr[1:])
        nnz = int(indptr[-1])
        indices = np.empty(nnz, dtype=PETSc.IntType)
        regular = np.flatnonzero(reg)
        runs = []
        if regular.size:  # maximal runs of regular M rows whose own rows follow one another
            step = -1 if self.reversed else 1
            brk = np.flatnonzero((np.diff(regular) != 1) | (np.diff(src_row[regular]) != step)) + 1
            for f in np.split(regular, brk):
                a0, a1 = src_row[f[0]], src_row[f[-1]]
                lo, hi = (a1, a0) if self.reversed else (a0, a1)
                c, d = (ia[hi + 1], ia[lo]) if self.reversed else (ia[lo], ia[hi + 1])
                runs.append((indptr[f[0]], indptr[f[-1] + 1], c, d))
        runs = np.array(runs, dtype=np.int64).reshape(-1, 4)
        for a, b, c, d in runs:  # the column numbers of the runs, a chunk at a time
            for p0 in range(a, b, _CHUNK * 16):
                p1 = min(b, p0 + _CHUNK * 16)
                k = np.arange(c + (p0 - a), c + (p1 - a)) if d >= c else np.arange(c - 1 - (p0 - a), c - 1 - (p1 - a), -1)
                indices[p0:p1] = self.lpos[ja[k]]
        pp, pk, ps, tp, ts = [], [], [], [], []
        for r, (c, t, kk, sr) in spec.items():
            pos = indptr[r] + np.arange(c.size)
            indices[pos] = c
            tp.append(pos[kk == 0])
            ts.append(t[kk == 0])
            pp.append(pos[kk > 0])
            pk.append(kk[kk > 0])
            ps.append(sr[kk > 0])
        diag = np.array([indptr[k] + int(np.flatnonzero(spec[int(k)][0] == k)[0]) for k in fixes], dtype=np.int64)
        cat = lambda x, dt: np.concatenate(x + [np.zeros(0, dt)])  # noqa: E731
        return LocalCSR(indptr.astype(PETSc.IntType), indices, runs, cat(tp, np.int64), cat(ts, np.int64),
                      cat(pp, np.int64), cat(pk, np.int8), cat(ps, np.int64), diag, nM)
