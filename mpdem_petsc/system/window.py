"""What a rank of a dynamic run reads of the state: its output entities and the few values
beyond them that their energies need (docs/design/per-rank.md §3, step 10).  Plain numpy.

The owners of per-rank.md §3 (particle i: the owner of dof 3i; FE node k: of FE dof 4k;
element e: of FE dof 4e + 3; contact c: the owner of particle c) partition each entity's
index range over the ranks.  A rank's *window* is the logical unknowns

    P  dofs 3 i0 … 3 w1 − 1    its particles [i0, i1) and the second particle of its last
                               contact (w1 = max(i1, c1 + 1)): the contact's kinematics
    Ď  FE dofs d0 … d1 − 1     the seven dofs of each of its elements [e0, e1) and the three
                               of each of its corner nodes [k0, k1)

so a frame, the kinetic energy (eqs. 91-93, 110-113), the contact and element energies
(eqs. 114-121) and the work of the load are sums over the rank's own entities read from its
window alone, and the whole system's values one allreduce of those sums.  In serial the
window is every P and Ď unknown in logical order (the frames and energies of before issue 22,
the same numbers).  The window's logical indices are the rows of a `DofMap.gather` (a
VecScatter of its storage indices in parallel): nothing of global length.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.positions import entity_ranges

__all__ = ["RankWindow", "owned_logical", "storage_of"]


class RankWindow:
    """The window of the module docstring for a rank owning the field-local ranges [aP, bP)
    of P and [aD, bD) of Ď (`DofMap.owned_range`); ``comm`` (petsc4py) for the sums, None in
    serial.  Plain integers and, made on first use, the window's logical indices."""

    def __init__(self, Np: int, Ne: int, P=(None, None), D=(None, None), comm=None):
        self.Np, self.Ne = int(Np), int(Ne)
        self.nP, self.nD = 3 * self.Np, 4 * self.Ne + 3 if self.Ne else 0
        aP, bP = (0, self.nP) if P[0] is None else P
        aD, bD = (0, self.nD) if D[0] is None else D
        self.comm = comm if comm is not None and comm.getSize() > 1 else None
        own = entity_ranges((aP, bP), (aD, bD), self.Np, self.Ne)
        self.particles, self.contacts, self.nodes, self.elements = (
            own["particles"], own["contacts"], own["nodes"], own["elements"])
        i0, i1 = self.particles
        c0, c1 = self.contacts
        w1 = min(max(i1, c1 + 1 if c1 > c0 else i1), self.Np)
        self.p0, self.p1 = 3 * i0, 3 * max(w1, i0)  # the window's P dofs
        lo, hi = [], []
        (k0, k1), (e0, e1) = self.nodes, self.elements
        if k1 > k0:
            lo.append(4 * k0)
            hi.append(4 * (k1 - 1) + 3)
        if e1 > e0:
            lo.append(4 * e0)
            hi.append(4 * e1 + 3)
        self.d0, self.d1 = (min(lo), min(max(hi), self.nD)) if lo else (0, 0)
        self.nPw = self.p1 - self.p0
        self.size = self.nPw + self.d1 - self.d0
        self.whole = (self.p0, self.p1, self.d0, self.d1) == (0, self.nP, 0, self.nD)

    @classmethod
    def of(cls, dm) -> "RankWindow":
        """The window of a `DofMap`'s rank (the whole in serial)."""
        if dm.comm.getSize() == 1:
            return cls(dm.Np, dm.Ne)
        P = dm.owned_range("P") if dm.Np else (0, 0)
        D = dm.owned_range("D") if dm.Ne else (0, 0)
        return cls(dm.Np, dm.Ne, P, D, dm.comm)

    # ------------------------------------------------------------------ indices
    def logical(self) -> np.ndarray:
        """The window's logical unknowns, in window order (its P dofs, then its Ď dofs)."""
        return np.concatenate([np.arange(self.p0, self.p1, dtype=np.int64),
                               self.nP + np.arange(self.d0, self.d1, dtype=np.int64)])

    def position(self, logical) -> np.ndarray:
        """The window position of logical unknowns (-1: outside the window)."""
        j = np.asarray(logical, dtype=np.int64)
        out = np.full(j.shape, -1, dtype=np.int64)
        inP = (j >= self.p0) & (j < self.p1)
        out[inP] = j[inP] - self.p0
        f = j - self.nP
        inD = (f >= self.d0) & (f < self.d1)
        out[inD] = self.nPw + f[inD] - self.d0
        return out

    # ------------------------------------------------------------------ views of a window state
    def P(self, x) -> np.ndarray:
        """(particles w1 − i0, 3) of a window state: particle i at row i − i0."""
        return np.asarray(x)[: self.nPw].reshape(-1, 3)

    def D(self, x) -> np.ndarray:
        """The Ď dofs of a window state: FE dof f at d0 + its index."""
        return np.asarray(x)[self.nPw : self.size]

    def element_dofs(self) -> np.ndarray:
        """(own elements, 7) window-Ď indices of the seven dofs of each own element."""
        e0, e1 = self.elements
        return 4 * np.arange(e0, e1)[:, None] + np.arange(7)[None, :] - self.d0

    # ------------------------------------------------------------------ the whole system's values
    def sum(self, a):
        """The sum over the ranks of per-rank sums ``a`` (an array or a float; itself in serial)."""
        if self.comm is None:
            return a
        return self.comm.tompi4py().allreduce(a)

    def max(self, a: float) -> float:
        if self.comm is None:
            return a
        from mpi4py import MPI

        return self.comm.tompi4py().allreduce(a, op=MPI.MAX)

    def any(self, flag: bool) -> bool:
        if self.comm is None:
            return bool(flag)
        from mpi4py import MPI

        return bool(self.comm.tompi4py().allreduce(bool(flag), op=MPI.LOR))


def owned_logical(dm) -> np.ndarray:
    """The logical unknown of each owned storage row r0 … r1 − 1 of a `DofMap` (length nloc):
    the rank map's local merge (per-rank.md §3); a layout without one keeps the global order."""
    if dm.rankmap is not None:
        return dm.rankmap.owned_logical
    inverse = np.empty(dm.n, dtype=np.int64)
    inverse[dm.perm] = np.arange(dm.n)
    return inverse[dm.r0 : dm.r1]


def storage_of(dm, logical) -> np.ndarray:
    """`DofMap.storage_index` of logical unknowns mostly among the rank's owned rows (a window,
    an operator's rows, the slabs' reads): owned ones by their place, the few others by the
    rank map's bisections (`DofMap.storage_index`); serial: the permutation."""
    return dm.storage_index(logical)
