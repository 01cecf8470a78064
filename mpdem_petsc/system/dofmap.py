"""The dof layout of the augmented system: named fields, roles, offsets, storage order, ranks.

In the spirit of DOLFINx's DofMap/IndexMap or a PETSc ``PetscSection`` with named fields,
`DofMap` is the one place that knows where an unknown lives.  The *logical* state is

    x = [ P | Ď | Z ]
          P  nP = 3 Np       every particle's (q_x, q_y, ω): free, ghost and fixed   offset 0
          D  nD = 4 Ne + 3   every FE dof, numbered as `model.element.element_dofs`         offset oD
          Z  nZ = #D̂         one multiplier per prescribed FE dof (order `hat_dofs`) offset oZ

(field "D" is the report's Ď = [D̂, D, clamped]; the problem module's docstring gives the
rows).  The *storage* order (PETSc's rows and columns) sorts the unknowns by position along
x, so every operator is banded and LU in the natural order fills only the band:
``perm[i]`` is the storage index of logical unknown i (global length, made on first use).
Each rank owns the contiguous storage range [r0, r1) (PETSc's default split), i.e. a
contiguous run of particles and elements, whose field ranges, rows and storage indices
`system.rankmap.RankMap` computes by arithmetic without ``perm`` (`owned_range`,
`storage_index`); `Gather` brings the values of other ranks' rows that a rank's contacts read.
`field_is` gives one PETSc IS per non-empty field (owned storage rows) for
``-pc_type fieldsplit`` with the named splits P, D, Z.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import ModelError
from mpdem_petsc.la.petsc import vec_to_all
from mpdem_petsc.model.regions import FE_FREE, FE_PRESCRIBED, FREE_DE, FREE_HAT, R_HAT, Layout
from mpdem_petsc.system.rankmap import RankMap, split_ownership

__all__ = ["fe_dof_roles", "spatial_order", "spatial_order_sorted", "Gather", "DofMap", "FIELDS"]

FIELDS = ("P", "D", "Z")


def fe_dof_roles(layout: Layout) -> np.ndarray:
    """Role of every FE dof: corner dofs take their node's role; a middle node is prescribed
    in a B̂ element and free otherwise."""
    Ne = layout.n_elements
    role = np.empty(4 * Ne + 3, dtype=np.int64)
    for k in range(3):
        role[k::4] = layout.node_role
    mid = np.where(layout.element_region == R_HAT, FE_PRESCRIBED, FE_FREE)
    role[3::4] = mid
    return role


def spatial_order(layout: Layout, nD: int, hat_dofs: np.ndarray) -> np.ndarray:
    """``perm`` (logical → storage): unknowns sorted by position along x (particle centroid,
    corner node, middle node), ties by kind (Z, then Ď, then P) and logical index.

    Written down from the layout, no sort: the FE points (corner, middle, corner, …) and the
    particles are each in order along x already, so the storage order is their merge; a
    point's unknowns are one run (its Z, then its Ď, then nothing else; a particle's three
    dofs), placed at the number of unknowns of the points before it.  `spatial_order_sorted`
    (one lexsort of every unknown) is the definition, kept for a layout whose FE points are
    not increasing and as the test oracle."""
    Np = layout.n_particles
    if not nD:
        return np.arange(3 * Np, dtype=np.int64)
    Ne = (nD - 3) // 4
    nodes = layout.nodes
    pts = np.empty(2 * Ne + 1)  # the FE points along x: corner 0, middle 0, corner 1, …
    pts[0::2] = nodes
    pts[1::2] = 0.5 * (nodes[:-1] + nodes[1:])
    if np.any(np.diff(pts) <= 0):
        return spatial_order_sorted(layout, nD, hat_dofs)
    # the FE point of each FE dof (4e + 0..2: corner e, 4e + 3: middle e) and its unknowns
    dof_pt = np.empty(nD, dtype=np.int64)
    for k in range(3):
        dof_pt[k::4] = 2 * np.arange(Ne + 1)
    dof_pt[3::4] = 2 * np.arange(Ne) + 1
    nz = np.bincount(dof_pt[hat_dofs], minlength=pts.size)
    size = np.bincount(dof_pt, minlength=pts.size) + nz
    fe_before = np.zeros(pts.size + 1, dtype=np.int64)  # unknowns of the FE points before
    np.cumsum(size, out=fe_before[1:])
    # the merge: a particle after the FE points at or before it, a point after the particles
    # strictly before it (ties: Z, Ď, then P)
    xp = layout.xp
    p_start = fe_before[np.searchsorted(pts, xp, side="right")] + 3 * np.arange(Np)
    pt_start = fe_before[:-1] + 3 * np.searchsorted(xp, pts, side="left")
    perm = np.empty(3 * Np + nD + hat_dofs.size, dtype=np.int64)
    perm[: 3 * Np] = (p_start[:, None] + np.arange(3)).ravel()
    # within a point: its Z (hat_dofs order), then its Ď (logical order)
    zrank = np.zeros(nD, dtype=np.int64)  # a Z's place among its point's Z
    zrank[hat_dofs] = np.arange(hat_dofs.size) - np.concatenate([[0], np.cumsum(nz)])[dof_pt[hat_dofs]]
    first = np.concatenate([[0], np.cumsum(np.bincount(dof_pt, minlength=pts.size))])[dof_pt]
    drank = np.arange(nD) - first  # a Ď's place among its point's Ď
    perm[3 * Np : 3 * Np + nD] = pt_start[dof_pt] + nz[dof_pt] + drank
    perm[3 * Np + nD :] = pt_start[dof_pt[hat_dofs]] + zrank[hat_dofs]
    return perm


def spatial_order_sorted(layout: Layout, nD: int, hat_dofs: np.ndarray) -> np.ndarray:
    """`spatial_order` by its definition: one lexsort of every unknown by (position, kind
    Z < Ď < P, logical index)."""
    nP = 3 * layout.n_particles
    pos = [np.repeat(layout.xp, 3)]
    kind = [np.full(nP, 2.0)]
    if nD:
        fe_pos = np.empty(nD)
        for k in range(3):
            fe_pos[k::4] = layout.nodes
        fe_pos[3::4] = 0.5 * (layout.nodes[:-1] + layout.nodes[1:])
        pos.append(fe_pos)
        kind.append(np.ones(nD))
        pos.append(fe_pos[hat_dofs])
        kind.append(np.zeros(hat_dofs.size))
    pos = np.concatenate(pos)
    kind = np.concatenate(kind)
    n = pos.size
    order = np.lexsort((np.arange(n), kind, pos))  # storage slot → logical index
    perm = np.empty(n, dtype=np.int64)
    perm[order] = np.arange(n)
    return perm


class Gather:
    """The values of a distributed storage-order Vec at fixed storage indices, on this rank
    (a VecScatter to a sequential Vec in parallel; a plain index in serial)."""

    def __init__(self, comm, indices: np.ndarray):
        self.indices = np.asarray(indices, dtype=np.int64)
        self.serial = comm.getSize() == 1
        self._scatter = None
        #: serial and the indices a contiguous run: the values are a slice (a view, no copy)
        i = self.indices
        self._run = None
        if self.serial and i.size and i[-1] - i[0] == i.size - 1 and np.all(np.diff(i) == 1):
            self._run = slice(int(i[0]), int(i[-1]) + 1)
        if not self.serial:
            self._vec = PETSc.Vec().createSeq(self.indices.size, comm=PETSc.COMM_SELF)
            self._is = PETSc.IS().createGeneral(self.indices.astype(PETSc.IntType), comm=PETSc.COMM_SELF)

    def __call__(self, X: PETSc.Vec) -> np.ndarray:
        """The values (read-only; a view of X or of this gather's own buffer, valid until X
        or the next call changes them)."""
        if self._run is not None:
            return X.getArray(readonly=True)[self._run]
        if self.serial:
            return X.getArray(readonly=True)[self.indices]
        if self._scatter is None:
            self._scatter = PETSc.Scatter().create(X, self._is, self._vec, None)
        self._scatter.scatter(X, self._vec, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
        return self._vec.getArray(readonly=True)

    def destroy(self):
        if not self.serial:
            for obj in (self._scatter, self._vec, self._is):
                if obj is not None:
                    obj.destroy()


class DofMap:
    """Fields P, D, Z of the augmented system: sizes, offsets, roles, storage order, ranks."""

    def __init__(self, layout: Layout, comm=None):
        self.layout = layout
        self.comm = comm or PETSc.COMM_WORLD
        self.Np, self.Ne = layout.n_particles, layout.n_elements
        self.nP = 3 * self.Np
        self.nD = 4 * self.Ne + 3 if self.Ne else 0
        rank, size = self.comm.getRank(), self.comm.getSize()
        if not layout.checked:  # a layout from scalars: each rank checks its share, one collective
            layout.check(rank, size, self.comm.tompi4py().allgather if size > 1 else None)
        #: this rank's rows by arithmetic (`system.rankmap`, per-rank.md §3); None for a layout
        #: whose fields are not sorted in their own indices (then `perm` answers everything)
        self.rankmap = RankMap.of_layout(layout, rank, size)
        #: the number of D̂ dofs (by arithmetic: they are the FE dofs 0 … nZ − 1)
        self.nZ = (self.rankmap.nZ if self.rankmap is not None
                   else int(np.count_nonzero(self.fe_role == FE_PRESCRIBED)))
        self.oD = self.nP
        self.oZ = self.nP + self.nD
        self.n = self.oZ + self.nZ
        self.sizes = {"P": self.nP, "D": self.nD, "Z": self.nZ}
        self.offsets = {"P": 0, "D": self.oD, "Z": self.oZ}
        #: PETSc's default split of the storage rows (`Vec.createMPI(n)`'s ownership range)
        self.r0, self.r1 = split_ownership(self.n, size, rank)
        self.nloc = self.r1 - self.r0
        self._field_is: dict | None = None

    # the arrays of global length, made on first use (the code not yet per rank reads them)
    @cached_property
    def pdof_role(self) -> np.ndarray:
        """Role of every particle dof (FREE_DE, FREE_HAT, GHOST, FIXED)."""
        return np.repeat(self.layout.particle_role, 3)

    @cached_property
    def fe_role(self) -> np.ndarray:
        """Role of every FE dof (FE_PRESCRIBED, FE_FREE, FE_CLAMPED)."""
        return fe_dof_roles(self.layout) if self.Ne else np.zeros(0, dtype=np.int64)

    @cached_property
    def hat_dofs(self) -> np.ndarray:
        """The prescribed FE dofs D̂ (field-D numbering); Z's k-th unknown belongs to hat_dofs[k]."""
        if self.rankmap is not None:
            return np.arange(self.nZ, dtype=np.int64)
        return np.nonzero(self.fe_role == FE_PRESCRIBED)[0]

    @cached_property
    def zidx(self) -> np.ndarray:
        """Compact D̂ index of every FE dof (-1: not prescribed)."""
        zidx = np.full(self.nD, -1, dtype=np.int64)
        zidx[self.hat_dofs] = np.arange(self.nZ)
        return zidx

    @cached_property
    def perm(self) -> np.ndarray:
        """Logical → storage index of every unknown (global length, `spatial_order`), made
        on first use: the oracle and the code not yet per rank; `owned_range`,
        `storage_index` and `field_is` do not need it."""
        return spatial_order(self.layout, self.nD, self.hat_dofs)

    # the same by index (no global array): what the code per rank reads
    def pdof_role_of(self, j) -> np.ndarray:
        """`pdof_role` of particle dof(s) j."""
        return self.layout.roles.particle(np.asarray(j, dtype=np.int64) // 3)

    def fe_role_of(self, j) -> np.ndarray:
        """`fe_role` of FE dof(s) j: a corner dof its node's role, a middle one prescribed in
        a B̂ element and free otherwise (`fe_dof_roles`)."""
        if "fe_role" in self.__dict__ or self.rankmap is None:
            return self.fe_role[j]
        k, c = np.divmod(np.asarray(j, dtype=np.int64), 4)
        roles = self.layout.roles
        mid = np.where(roles.element(np.minimum(k, max(self.Ne - 1, 0))) == R_HAT, FE_PRESCRIBED, FE_FREE)
        return np.where(c < 3, roles.node(k), mid)

    def hat_dof(self, m) -> np.ndarray:
        """`hat_dofs` of compact D̂ index(es) m (the dof itself, by the rank map)."""
        return np.asarray(m, dtype=np.int64) if self.rankmap is not None else self.hat_dofs[m]

    def zidx_of(self, j) -> np.ndarray:
        """`zidx` of FE dof(s) j (−1: not prescribed): j itself below nZ, by the rank map."""
        if self.rankmap is None:
            return self.zidx[j]
        j = np.asarray(j, dtype=np.int64)
        return np.where(j < self.nZ, j, -1)

    def owned_range(self, name: str) -> tuple[int, int]:
        """The field-local indices [a, b) of field ``name`` (P, D, Z) whose storage rows this
        rank owns (each field's storage index increases with its own index: one range)."""
        if self.rankmap is not None:
            return self.rankmap.owned_range(name)
        s = self.perm[self.field_slice(name)]
        a, b = np.searchsorted(s, [self.r0, self.r1])
        return int(a), int(b)

    def storage_index(self, logical, chunk: int = 1 << 14) -> np.ndarray:
        """Storage index of arbitrary logical unknown(s), ghosts included.  In serial (or for a
        layout without a rank map) the permutation `perm` (the serial path holds it anyway);
        on several ranks without it: an owned unknown by a gather from `_owned_place` (the
        owned unknowns of each field are one range of its indices, `owned_range`), the few
        others by the rank map's bisections (`RankMap.storage_index`), ``chunk`` at a time
        (a bisection costs ≈ 6 µs an unknown)."""
        j = np.asarray(logical, dtype=np.int64)
        if self.rankmap is None or self.comm.getSize() == 1:
            return self.perm[j]
        start, length, first, place = self._owned_place
        q = (j >= self.oD).astype(np.int64) + (j >= self.oZ)
        k = j - start[q]
        hit = (k >= 0) & (k < length[q])
        out = np.empty(j.shape, dtype=np.int64)
        out[hit] = place[first[q[hit]] + k[hit]]
        rest = j[~hit]
        if rest.size:
            out[~hit] = np.concatenate([self.rankmap.storage_index(rest[i : i + chunk])
                                        for i in range(0, rest.size, chunk)])
        return out

    @cached_property
    def _owned_place(self):
        """The owned unknowns' storage rows by field: (logical start of each field's owned
        range, its length, its first place in ``place``, ``place``): the owned unknown of
        logical index oF + a + k (field F, owned range [a, b)) is in storage row
        ``place[first[F] + k]``; one array of the owned rows' length, filled by one scatter."""
        names = ("P", "D", "Z")
        ranges = [self.owned_range(f) for f in names]
        start = np.array([self.offsets[f] + a for f, (a, _) in zip(names, ranges)], dtype=np.int64)
        length = np.array([b - a for a, b in ranges], dtype=np.int64)
        first = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
        lg = np.asarray(self.rankmap.owned_logical, dtype=np.int64)
        if int(length.sum()) != lg.size:
            raise RuntimeError(f"the owned ranges hold {int(length.sum())} unknowns, the owned rows {lg.size}")
        q = (lg >= self.oD).astype(np.int64) + (lg >= self.oZ)
        place = np.empty(lg.size, dtype=np.int64)
        place[first[q] + lg - start[q]] = self.r0 + np.arange(lg.size, dtype=np.int64)
        return start, length, first, place

    @property
    def coupled(self) -> bool:
        """True when the FE has prescribed dofs D̂ (the projection and the Z field exist)."""
        return self.nZ > 0

    # ------------------------------------------------------------------ logical indices
    def fe_index(self, k):
        """Logical index of FE dof(s) k (field-D numbering)."""
        return self.oD + np.asarray(k)

    def z_index(self, k):
        """Logical index of the multiplier(s) of compact D̂ index k."""
        return self.oZ + np.asarray(k)

    def z_index_of_fe(self, k):
        """Logical index of the multiplier(s) of the prescribed FE dof(s) k."""
        return self.oZ + self.zidx_of(k)

    def field_slice(self, name: str) -> slice:
        o = self.offsets[name]
        return slice(o, o + self.sizes[name])

    def block(self, x, name: str) -> np.ndarray:
        """The part of a logical state (or stack of states, last axis) in field ``name``."""
        return np.asarray(x)[..., self.field_slice(name)]

    def particles(self, x) -> np.ndarray:
        """(Np, 3) particle states of a logical state vector."""
        return np.asarray(x[: self.nP]).reshape(-1, 3)

    def split(self, x):
        """Named blocks of a state: particles (Np, 3), FE dofs (nD,), Z (nZ,)."""
        x = np.asarray(x)
        return self.particles(x), self.block(x, "D"), self.block(x, "Z")

    def free_particle_dofs(self, span=None) -> np.ndarray:
        """Particle dofs that are unknowns of the report (free in B^DE or B̂): Q (those in
        ``span`` (a, b) only, by index, when given)."""
        if span is not None:
            j = np.arange(span[0], span[1])
            role = self.pdof_role_of(j)
            return j[(role == FREE_DE) | (role == FREE_HAT)]
        role = self.pdof_role
        return np.nonzero((role == FREE_DE) | (role == FREE_HAT))[0]

    def load_dofs(self) -> np.ndarray:
        """Logical dofs of (Fx, Fy, M): particle 1, or FE node 1 when there are no particles."""
        if self.Np:
            if self.layout.particle_role_in(0, 1)[0] not in (FREE_DE, FREE_HAT):
                raise ModelError("the load acts on particle 1, which must be free")
            return np.arange(3)
        if self.Ne:
            if self.fe_role_of(0) != FE_FREE:
                raise ModelError("the load acts on FE node 1, which must be free")
            return self.fe_index(np.arange(3))
        raise ModelError("a scene needs particles or elements")

    # ------------------------------------------------------------------ storage / ranks
    def to_storage(self, x) -> np.ndarray:
        xs = np.empty(self.n)
        xs[self.perm] = x
        return xs

    def to_logical(self, xs) -> np.ndarray:
        return np.asarray(xs)[self.perm]

    def owned(self, rows_s) -> np.ndarray:
        """Mask of the storage rows this rank owns."""
        return (rows_s >= self.r0) & (rows_s < self.r1)

    def gather(self, indices_s) -> Gather:
        """A `Gather` of the storage indices ``indices_s`` (the ghosts a rank's contacts read)."""
        return Gather(self.comm, indices_s)

    def gather_all(self, X: PETSc.Vec) -> np.ndarray:
        """The whole of X (storage order) on every rank."""
        return vec_to_all(X)

    # ------------------------------------------------------------------ fieldsplit
    def field_is(self) -> dict:
        """{name: PETSc IS of the owned storage rows of that field} for the non-empty fields
        (global indices, increasing), made once: the positions of the field's owned range in
        the rank's local merge (`RankMap.owned_rows`), + r0."""
        if self._field_is is None:
            self._field_is = {}
            for name in FIELDS:
                if not self.sizes[name]:
                    continue
                if self.rankmap is not None:
                    rows = self.rankmap.owned_rows(name)
                else:
                    rows = np.sort(self.perm[self.field_slice(name)])
                    rows = rows[self.owned(rows)]
                self._field_is[name] = PETSc.IS().createGeneral(rows.astype(PETSc.IntType), comm=self.comm)
        return self._field_is

    def apply_fieldsplit(self, pc: PETSc.PC) -> bool:
        """Give a ``fieldsplit`` PC the named splits P, D, Z (options ``-fieldsplit_P_*`` …);
        does nothing (False) for another PC type or a single non-empty field.  Call it once
        per PC, after its type is set and before its set-up (PCFieldSplitSetIS appends)."""
        fields = self.field_is()
        if pc.getType() != PETSc.PC.Type.FIELDSPLIT or len(fields) < 2:
            return False
        pc.setFieldSplitIS(*fields.items())
        return True

    def destroy(self):
        for iset in (self._field_is or {}).values():
            iset.destroy()
        self._field_is = None
