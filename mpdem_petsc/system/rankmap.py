"""The rows of one rank, by arithmetic: the storage order as the merge of three sorted key
sequences (docs/design/per-rank.md §3), no array of global length, no PETSc.

The storage order (`system.dofmap.spatial_order`) sorts every unknown by the key
(position, kind, logical index), kind Z = 0 < Ď = 1 < P = 2.  Each field is sorted in its
own index already:

    P  j = 3i + c      ↦ (x_i, 2, j)                 x_i = (2R)·i (`scene.geometry.string`)
    Ď  j = 4k + c      ↦ (ξ_k, 1, oD + j), c < 3;  (½(ξ_k + ξ_{k+1}), 1, oD + j), c = 3
    Z  m               ↦ (position of FE dof m, 0, oZ + m)   (the D̂ dofs are FE dofs 0 … nZ − 1)

so the storage index of element j of field q is s_q(j) = Σ_p #{l : key_p(l) < key_q(j)}, each
count a bisection over l with the keys computed on demand.  Rank r of nr owns PETSc's
default split [r0, r1) of the n rows (PetscSplitOwnership), i.e. the three contiguous index
ranges [a_q, b_q) with a_q = #{j : s_q(j) < r0} (the co-ranking of a parallel merge); its
rows in storage order are the merge (one local lexsort) of the keys of those ranges.

The keys are the global code's floats (node ξ_k = k·((b − a)/E) + a of `np.linspace`, the
window's arange piece start + h·k), not a closed form of them: a sphere on a node in exact
arithmetic is ordered by the roundings, as in the serial order.  The positions and roles
come from the layout's scalars (`model.positions.Positions`, `Roles`: the layout per rank,
step 3 of per-rank.md §6).

Owners of output entities (per-rank.md §3, disjoint): particle i → owner of P dof 3i, FE
node k → owner of Ď dof 4k, element e → owner of Ď dof 4e + 3, contact ε → owner of
particle ε; each a contiguous range of the entity's index.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from mpdem_petsc.model.positions import Positions, Roles, entity_ranges, node_nearest

__all__ = ["split_ownership", "owner_of", "positions_of", "mergeable", "RankMap", "hat_count",
           "FIELD_INDEX", "KIND"]

#: field name → sequence index q; the kind of each sequence in the storage key (ties: Z, Ď, P)
FIELD_INDEX = {"P": 0, "D": 1, "Z": 2}
KIND = (2, 1, 0)


def split_ownership(n: int, size: int, rank: int) -> tuple[int, int]:
    """PETSc's default split of n rows (PetscSplitOwnership): rank r of ``size`` owns
    [r·⌊n/size⌋ + min(r, n mod size), r0 + ⌊n/size⌋ + [r < n mod size])."""
    q, m = divmod(int(n), int(size))
    r0 = rank * q + min(rank, m)
    return r0, r0 + q + (rank < m)


def owner_of(s, n: int, size: int) -> np.ndarray:
    """Rank owning storage row(s) s under `split_ownership` (vectorised)."""
    s = np.asarray(s, dtype=np.int64)
    q, m = divmod(int(n), int(size))
    big = m * (q + 1)  # the first m ranks hold q + 1 rows
    return np.where(s < big, s // (q + 1), m + (s - big) // max(q, 1))


def positions_of(layout) -> Positions:
    """The layout's `Positions` (`model.regions.Layout.positions`: its scalars, or references
    to the arrays it was given when no formula reproduces them)."""
    return layout.positions


def mergeable(pos: Positions) -> bool:
    """Whether each field's keys are sorted in its own index (the merge's premise): centroids
    and FE points (corner, middle, corner, …) non-decreasing.  By formula: positive steps and
    ordered piece junctions (O(pieces)); for kept arrays, one pass over them (global read)."""
    if pos.xp is not None and np.any(np.diff(pos.xp) < 0):
        return False
    if pos.nodes is not None:
        pts = np.empty(2 * pos.n_nodes - 1) if pos.n_nodes else np.empty(0)
        pts[0::2] = pos.nodes
        pts[1::2] = 0.5 * (pos.nodes[:-1] + pos.nodes[1:])
        return not np.any(np.diff(pts) < 0)
    ends = [p[0] + p[1] - 1 for p in pos.pieces]  # a piece's last node (linspace: set to its end)
    k = np.array(sorted({e + d for e in ends for d in (-1, 0, 1) if 0 <= e + d < pos.n_nodes}), dtype=np.int64)
    return all(p[3] > 0 for p in pos.pieces) and not np.any(np.diff(pos.node(k)) < 0)


def _less(x1, k1, l1, x2, k2, l2):
    """Key (x1, k1, l1) < (x2, k2, l2), lexicographic, elementwise."""
    return (x1 < x2) | ((x1 == x2) & ((k1 < k2) | ((k1 == k2) & (l1 < l2))))


def _count(n: int, below) -> int:
    """#{j < n : below(j)} for a predicate true on a prefix of 0 … n − 1 (a bisection)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if below(mid):
            lo = mid + 1
        else:
            hi = mid
    return lo


class RankMap:
    """The storage layout of rank ``rank`` of ``size`` (module docstring): r0, r1, the owned
    index range [a_q, b_q) of each field, its rows in storage order, the storage index of any
    logical unknown, the owners of particles, nodes, elements and contacts.  Holds scalars
    (and, for a layout no formula reproduces, the `Layout`'s arrays by reference)."""

    def __init__(self, positions: Positions, n_elements: int, nZ: int, rank: int = 0, size: int = 1):
        self.pos = positions
        self.Np, self.Ne = positions.n_particles, int(n_elements)
        self.nP = 3 * self.Np
        self.nD = 4 * self.Ne + 3 if self.Ne else 0
        self.nZ = int(nZ)
        self.oD, self.oZ = self.nP, self.nP + self.nD
        self.n = self.oZ + self.nZ
        self.lengths = (self.nP, self.nD, self.nZ)
        self.offsets = (0, self.oD, self.oZ)
        self._offsets, self._lengths = np.array(self.offsets), np.array(self.lengths)
        self.rank, self.size = int(rank), int(size)
        self.r0, self.r1 = split_ownership(self.n, self.size, self.rank)
        self.nloc = self.r1 - self.r0
        self.a, self.b = self.split(self.r0), self.split(self.r1)
        #: roles and regions by index (`Roles`), when made from a `Layout`
        self.roles: Roles | None = None

    @classmethod
    def of_layout(cls, layout, rank: int = 0, size: int = 1) -> "RankMap | None":
        """The rank map of a `model.regions.Layout`, or None when its fields are not sorted
        in their own indices (the caller keeps the global `spatial_order`)."""
        pos = positions_of(layout)
        if not mergeable(pos):
            return None
        rm = cls(pos, layout.n_elements, hat_count(layout, pos), rank, size)
        rm.roles = layout.roles
        return rm

    # ------------------------------------------------------------------ keys and counts
    # The vectorised bisections run on "lanes": one (sequence, index) pair per array element,
    # all advanced together, so a batch of storage indices costs ~log₂ n numpy steps.
    def key(self, q, j):
        """(position, kind, logical index) of element(s) j of sequence(s) q (0 P, 1 Ď, 2 Z)."""
        j = np.asarray(j, dtype=np.int64)
        if np.ndim(q) == 0:
            x = self.pos.particle(j // 3) if q == 0 else self.pos.fe(j)
            return x, KIND[q], self.offsets[q] + j
        q = np.asarray(q, dtype=np.int64)
        x = np.empty(j.shape)
        onp = q == 0
        x[onp] = self.pos.particle(j[onp] // 3)
        x[~onp] = self.pos.fe(j[~onp])
        return x, np.array(KIND)[q], self._offsets[q] + j

    def count_below(self, p, x, kind, logical) -> np.ndarray:
        """#{l : key_p(l) < (x, kind, logical)} per lane (the arguments broadcast together,
        the result flat), by bisection over l."""
        p, x, kind, logical = (a.ravel() for a in np.broadcast_arrays(p, x, kind, logical))
        lo = np.zeros(x.shape, dtype=np.int64)
        hi = self._lengths[p]
        act = np.flatnonzero(lo < hi)
        while act.size:
            mid = (lo[act] + hi[act]) // 2
            below = _less(*self.key(p[act], mid), x[act], kind[act], logical[act])
            lo[act] = np.where(below, mid + 1, lo[act])
            hi[act] = np.where(below, hi[act], mid)
            act = act[lo[act] < hi[act]]
        return lo

    def field_storage_index(self, q, j) -> np.ndarray:
        """s_q(j): the storage index of element(s) j of sequence(s) q, Σ_p of the counts of
        sequence p below its key (sequence q's own count is j: its keys increase)."""
        j = np.asarray(j, dtype=np.int64)
        q = np.broadcast_to(np.asarray(q, dtype=np.int64), j.shape).ravel()
        jf = j.ravel()
        x, kind, logical = self.key(q, jf)
        p = (q[:, None] + np.array([1, 2])) % 3  # (lanes, 2): the two other sequences
        c = self.count_below(p, x[:, None], kind[:, None], logical[:, None]).reshape(-1, 2)
        return (jf + c.sum(axis=1)).reshape(j.shape)

    # the co-ranking, in Python scalars (a handful of lanes: numpy's per-call cost would dominate)
    def _key1(self, q: int, j: int) -> tuple:
        x = self.pos.particle1(j // 3) if q == 0 else self.pos.fe1(j)
        return (x, KIND[q], self.offsets[q] + j)

    def _storage1(self, q: int, j: int) -> int:
        """s_q(j) for one element: j plus the bisection counts of the two other sequences."""
        key, s = self._key1(q, j), j
        for p in range(3):
            if p != q:
                s += _count(self.lengths[p], lambda mid: self._key1(p, mid) < key)
        return s

    def split(self, s: int) -> tuple[int, int, int]:
        """(a_P, a_Ď, a_Z) = #{j : s_q(j) < s} per sequence q, the co-ranking of storage bound
        s: a bisection over j of `_storage1` (≈ 2·log₂² n key evaluations in all)."""
        return tuple(_count(self.lengths[q], lambda mid: self._storage1(q, mid) < s) for q in range(3))

    # ------------------------------------------------------------------ the owned rows
    def owned_range(self, name: str) -> tuple[int, int]:
        """The field-local indices [a, b) of field ``name`` (P, D, Z) owned by this rank."""
        q = FIELD_INDEX[name]
        return self.a[q], self.b[q]

    @cached_property
    def _local(self) -> tuple[np.ndarray, np.ndarray]:
        """(logical index, sequence q) of the owned rows r0 … r1 − 1, in storage order: one
        lexsort of the three owned ranges' keys."""
        xs, ks, ls, qs = [], [], [], []
        for q in range(3):
            x, kind, logical = self.key(q, np.arange(self.a[q], self.b[q]))
            xs.append(x)
            ks.append(np.full(x.size, kind))
            ls.append(logical)
            qs.append(np.full(x.size, q))
        x, k, lg, qq = (np.concatenate(v) for v in (xs, ks, ls, qs))
        order = np.lexsort((lg, k, x))
        return lg[order], qq[order]

    @property
    def owned_logical(self) -> np.ndarray:
        """Logical index of each owned storage row r0 … r1 − 1 (length nloc)."""
        return self._local[0]

    def owned_rows(self, name: str) -> np.ndarray:
        """Storage rows (global, increasing) of field ``name`` owned by this rank."""
        return self.r0 + np.flatnonzero(self._local[1] == FIELD_INDEX[name])

    def storage_index(self, logical) -> np.ndarray:
        """Storage index of arbitrary logical unknown(s) (ghosts included): per field, the
        counts of `field_storage_index` (≈ log₂ n vectorised steps per call)."""
        logical = np.asarray(logical, dtype=np.int64)
        flat = logical.ravel()
        if flat.size and (flat.min() < 0 or flat.max() >= self.n):
            raise IndexError(f"logical index outside [0, {self.n})")
        q = np.searchsorted(np.array([self.oD, self.oZ]), flat, side="right")
        out = self.field_storage_index(q, flat - self._offsets[q])
        return out.reshape(logical.shape)

    def owner(self, s) -> np.ndarray:
        """Rank owning storage row(s) s."""
        return owner_of(s, self.n, self.size)

    # ------------------------------------------------------------------ output entities
    def _entities(self) -> dict:
        return entity_ranges(self.owned_range("P"), self.owned_range("D"), self.Np, self.Ne)

    def particle_range(self) -> tuple[int, int]:
        """Particles i this rank writes: its P dof 3i owned (`entity_ranges`)."""
        return self._entities()["particles"]

    def node_range(self) -> tuple[int, int]:
        """FE nodes k this rank writes: its Ď dof 4k owned."""
        return self._entities()["nodes"]

    def element_range(self) -> tuple[int, int]:
        """Elements e this rank writes: its middle Ď dof 4e + 3 owned."""
        return self._entities()["elements"]

    def contact_range(self) -> tuple[int, int]:
        """Contacts ε this rank writes: particle ε its own (ε < Np − 1)."""
        return self._entities()["contacts"]

    def elements_touched(self) -> tuple[int, int]:
        """[e0, e1): the elements with an owned Ď or Z row among their seven dofs (an FE dof
        range [lo, hi) touches elements ⌊lo/4⌋ − [lo mod 4 < 3] … ⌊(hi − 1)/4⌋, a corner dof
        belonging to the elements on both sides of its node), clipped to [0, Ne)."""
        e0, e1 = self.Ne, 0
        for q in (1, 2):
            lo, hi = self.a[q], self.b[q]
            if hi > lo and self.Ne:
                e0 = min(e0, max(lo // 4 - (1 if lo % 4 < 3 else 0), 0))
                e1 = max(e1, min((hi - 1) // 4, self.Ne - 1) + 1)
        return (e0, e1) if e1 > e0 else (0, 0)


def hat_count(layout, pos: Positions) -> int:
    """nZ, the number of D̂ dofs: FE dofs 0 … 4k_h + 2 (the corners of nodes 0 … k_h and the
    middles of the B̂ elements 0 … k_h − 1), the clamped node's three left out when k_h = Ne;
    none unless the layout couples particles and elements (`model.regions.Layout`)."""
    Ne = layout.n_elements
    if not (layout.coupled and layout.n_particles and Ne):
        return 0
    kh = node_nearest(pos, Ne, float(layout.hat_end))
    return 4 * kh + 3 - (3 if layout.clamp_right and kh == Ne else 0)
