"""Interpolation of the FE field at particle centroids and the discrete L2 projection (§2.4.1).

Eqs. 74-77 interpolate the continuum at a particle centroid with the element shape functions;
§2.4.3 writes the particle row of that interpolation as

    q^α = N^α_QD̂ d̂^e,  N^α_QD̂ = [[N1^u,0,0,0,N2^u,0,0],[0,N1^v,0,N3^v,0,N2^v,0],[0,0,N1^θ,0,0,0,N2^θ]]

in the nodal dof order [u1, v1, θ1, v3, u2, v2, θ2], with ξ(x^α) = (2/h)[x^α - (x1+x2)/2].
Assembled over particles this gives the three operators of eqs. 78-90 and 123-124:

    N_QD̂   free particles in B̂  → prescribed nodes D̂        (projection, eq. 81)
    N_Q̂D̂   ghost particles in B̃ → prescribed nodes D̂        (eq. 123)
    N_Q̂D   ghost particles in B̃ → free nodes D              (eq. 124)

(the list after eq. 124 permutes these names; docs/theory/formulation.md).  N_QD = 0 (eq. 88).

The operators are built as triplets in `system.operators` (`interpolation_triplets`,
`projection_triplets`, `projection_normal_triplets`); this module owns the projection's PETSc
objects (N and M assembled once, made again as triplets on demand).  The discrete L2
projection (eq. 81, N_QD = 0) is D̂ = M⁻¹ N_QD̂ᵀ Q, M = N_QD̂ᵀ N_QD̂.  It is a
KSP solve with M, set up once per scene; B_D̂Q = M⁻¹N_QD̂ᵀ is never formed.

One rank: N and M whole, M factored by LU (KSP preonly).  Several ranks (issue 22, per-rank
step 6): N and M are MPIAIJ whose rows are distributed as the unknowns they belong to, N's
rows over the owners of the particle dofs (``dm.owned_range("P")``), M's rows and every
D̂-sized vector over the owners of the D̂ rows (``dm.owned_range("Z")``, the Z field's rows:
one multiplier per D̂ dof, in the same order).  Each rank builds the triplets of its own rows
only, from its own particles (`owned_projection_triplets`) and the B̂ elements that touch its
D̂ rows (`owned_normal_triplets`), and M is solved by CG with block Jacobi, an LU of each
rank's diagonal block of M (M is banded, SPD and well conditioned: a handful of iterations,
independent of N; docs/design/decisions/assembly.md AS-17).
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.aij import csr_pattern
from mpdem_petsc.la.band import assemble_banded, band_pattern
from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.la.petsc import logged, vec_to_all
from mpdem_petsc.model.element import shape_u, shape_v
from mpdem_petsc.model.regions import FE_PRESCRIBED, FREE_HAT, R_HAT, Layout
from mpdem_petsc.system.dofmap import fe_dof_roles
from mpdem_petsc.system.operators import (
    _INTERP,
    Triplets,
    projection_normal_triplets,
    projection_triplets,
)

__all__ = ["L2Projection", "owned_projection_triplets", "owned_normal_triplets", "owned_projection_columns", "RTOL"]

#: the relative tolerance of the distributed CG (preconditioned residual norm): the solution
#: lands ~1e-16 from the LU's (measured in docs/design/per-rank.md §2; AS-18)
RTOL = 1e-14


# ---------------------------------------------------------------------- the rows of one rank
def _hat_points(layout: Layout, i0: int, i1: int, k_hat: int):
    """`operators.interpolation_points(layout, FREE_HAT, R_HAT)` restricted to the particles
    i0 … i1 - 1 (the same floats: e by the same search, clipped to the B̂ elements 0 … k_hat - 1,
    ξ = 2(x - x1)/h - 1).  None when there are none."""
    i0, i1 = max(int(i0), 0), min(int(i1), layout.n_particles)
    if k_hat <= 0 or i1 <= i0:
        return None
    sel = np.flatnonzero(layout.particle_role_in(i0, i1) == FREE_HAT)
    if not sel.size:
        return None
    pid = i0 + sel
    x = layout.xp_in(i0, i1)[sel]
    e = np.clip(layout.element_of(x), 0, k_hat - 1)
    x1, x2 = layout.positions.node(e), layout.positions.node(e + 1)
    xi = 2.0 * ((x - x1) / (x2 - x1)) - 1.0
    return pid, e, shape_u(xi), shape_v(xi)


def _hat_elements(layout: Layout, nZ: int) -> int:
    """k̂, the number of B̂ elements: they are elements 0 … k̂ - 1 and the D̂ dofs are FE dofs
    0 … nZ - 1 (per-rank.md §3: nZ = 4k̂ + 3, or 4k̂ when the clamped node closes B̂), so the
    compact D̂ index of an FE dof is the dof itself.  Checked at O(1) cost."""
    k = nZ // 4
    reg = layout.element_region_in(k - 1, min(k + 1, layout.n_elements)) if k >= 1 else np.zeros(0)
    if k < 1 or reg[0] != R_HAT or (reg.size > 1 and reg[1] == R_HAT) or nZ - 4 * k not in (0, 3):
        raise RuntimeError("the distributed projection needs the B̂ elements first (docs/design/per-rank.md §3)")
    return k


def _rows_of(pid, e, Nu, Nv) -> Triplets:
    """The interpolation rows of these particles (`operators.interpolation_triplets`' loop:
    component, element dof, shape function), FE dof columns, nothing dropped."""
    base = 4 * e
    r, c, v = [], [], []
    for comp, dofs, kind, col in _INTERP:
        S = Nu if kind == "u" else Nv
        for d, k in zip(dofs, col):
            r.append(3 * pid + comp)
            c.append(base + d)
            v.append(S[:, k])
    return Triplets(np.concatenate(r), np.concatenate(c), np.concatenate(v))


def owned_projection_triplets(layout: Layout, rows: tuple[int, int], nZ: int) -> Triplets:
    """The rows [a, b) of N_QD̂ (eq. 81; particle dofs 3i + c) as triplets, built from the
    particles ⌊a/3⌋ … ⌈b/3⌉ - 1 only: the entries of `operators.projection_triplets` whose
    row is in [a, b), in the same order, with the same values (compact D̂ columns)."""
    a, b = rows
    pts = _hat_points(layout, a // 3, -(-b // 3), _hat_elements(layout, nZ)) if b > a else None
    if pts is None:
        return Triplets.empty()
    r, c, v = _rows_of(*pts)
    keep = (v != 0.0) & (c < nZ) & (r >= a) & (r < b)  # (c ≥ nZ: the clamped node, not D̂)
    return Triplets(r[keep], c[keep], v[keep])


def _element_points(layout: Layout, a: int, b: int, k_hat: int):
    """`_hat_points` of the particles inside the B̂ elements that hold a D̂ dof in [a, b) (a
    corner dof belongs to the elements on both sides of its node), in order.  None if none."""
    e0 = max(a // 4 - (a % 4 < 3), 0)
    e1 = min((b - 1) // 4, k_hat - 1)
    pos = layout.positions  # (bisections over the centroids)
    # two more particles each side: a centroid within the tolerance of a node, clipped into
    # the first or last B̂ element, is still seen
    i0 = pos.first_particle_above(pos.node1(e0)) - 2
    i1 = pos.first_particle_above(pos.node1(e1 + 1), strict=True) + 2
    pts = _hat_points(layout, i0, i1, k_hat)
    if pts is None:
        return None
    sel = (pts[1] >= e0) & (pts[1] <= e1)
    return None if not sel.any() else tuple(x[sel] for x in pts)


def owned_normal_triplets(layout: Layout, rows: tuple[int, int], nZ: int) -> Triplets:
    """The rows [a, b) of M = N_QD̂ᵀ N_QD̂ (compact D̂ index) as triplets, from the B̂ elements
    holding a dof in [a, b) and the particles inside them: the entries of
    `operators.projection_normal_triplets` whose row is in [a, b), each element's sums over
    the same particles in the same order."""
    a, b = rows
    pts = _element_points(layout, a, b, _hat_elements(layout, nZ)) if b > a else None
    if pts is None:
        return Triplets.empty()
    _, e, Nu, Nv = pts
    start = np.flatnonzero(np.concatenate([[True], e[1:] != e[:-1]]))
    base = 4 * e[start]
    r, c, v = [], [], []
    for _, dofs, kind, col in _INTERP:
        S = Nu if kind == "u" else Nv
        for da, ka in zip(dofs, col):
            for db, kb in zip(dofs, col):
                r.append(base + da)
                c.append(base + db)
                v.append(np.add.reduceat(S[:, ka] * S[:, kb], start))
    r, c, v = np.concatenate(r), np.concatenate(c), np.concatenate(v)
    keep = (r >= a) & (r < b) & (c < nZ) & (v != 0.0)
    return Triplets(r[keep], c[keep], v[keep])


def owned_projection_columns(layout: Layout, cols: tuple[int, int], nZ: int) -> Triplets:
    """The entries of N_QD̂ whose column (compact D̂ index) is in [a, b): what the D̂ rows
    k_s(M D̂ - N_QD̂ᵀ P) of eq. 81 read of N (`operators.projection_rows`), from the particles of
    the B̂ elements holding those dofs: `operators.projection_triplets`' entries of those
    columns, in the same order."""
    a, b = cols
    pts = _element_points(layout, a, b, _hat_elements(layout, nZ)) if b > a else None
    if pts is None:
        return Triplets.empty()
    t = _rows_of(*pts)
    keep = (t.vals != 0.0) & (t.cols >= a) & (t.cols < b)
    return Triplets(t.rows[keep], t.cols[keep], t.vals[keep])


def _distributed_aij(t: Triplets, rows, cols, shape, comm) -> PETSc.Mat:
    """The MPIAIJ of this rank's rows [rows) (triplets of global rows and columns; duplicates
    summed as `la.band.assemble_banded` sums them: the same bits), columns owned as [cols)."""
    (r0, r1), (c0, c1) = rows, cols
    n = r1 - r0
    r = np.asarray(t.rows, dtype=np.int64) - r0
    c = np.asarray(t.cols, dtype=np.int64)
    v = np.asarray(t.vals, dtype=float)
    got = None
    if r.size:
        ref = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(ref, r, c)
        ref[ref == np.iinfo(np.int64).max] = 0
        got = band_pattern([(r, c)], n, values=v, ref=ref)
    pat = got[0] if got is not None else csr_pattern([(r, c)], n, row0=r0, values=v)
    vals = pat.summed if pat.summed is not None else np.zeros(0)
    A = PETSc.Mat().createAIJWithArrays(((n, shape[0]), (c1 - c0, shape[1])), (pat.indptr, pat.indices, vals),
                                        comm=comm)
    A.assemble()
    return A


def _default_sub_lu(ksp: PETSc.KSP, prefix: str):
    """Block Jacobi's blocks by LU (PETSc's default is ILU) unless ``-<prefix>sub_pc_type`` says
    otherwise; the blocks' options are read again once the type is set."""
    pc = ksp.getPC()
    if pc.getType() != PETSc.PC.Type.BJACOBI or PETSc.Options().hasName(prefix + "sub_pc_type"):
        return
    for sub in pc.getBJacobiSubKSP():
        sub.getPC().setType(PETSc.PC.Type.LU)
        sub.setFromOptions()


# ---------------------------------------------------------------------- the projection
class L2Projection:
    """D̂ = M⁻¹ N_QD̂ᵀ Q (eq. 81) with M = N_QD̂ᵀ N_QD̂, solved by a KSP set up once.

    ``N`` acts between the full particle dof space (3 Np) and the compact space of the
    prescribed FE dofs ``hat_dofs``.  The KSP has options prefix ``proj_`` (default: LU on one
    rank; CG with block Jacobi, LU blocks, on several: module docstring).  ``project`` and
    ``apply_BT`` take and return whole numpy vectors on every rank; ``project_vec`` and
    ``apply_BT_vec`` take and return Vecs of the distributed layout (Q: N's rows, the owned
    particle dofs; D̂: M's rows, the owned D̂ dofs).
    """

    def __init__(self, layout: Layout, fe_role=None, options_prefix: str = "proj_", dofmap=None):
        self.layout = layout
        comm = dofmap.comm if dofmap is not None else PETSc.COMM_SELF
        self.distributed = comm.getSize() > 1
        self._cache = {}
        if self.distributed:
            self._init_distributed(dofmap, comm)
        else:
            self._init_serial(fe_role)
        self.ksp = PETSc.KSP().create(comm=comm if self.distributed else PETSc.COMM_SELF)
        self.ksp.setOperators(self.M)
        configure_direct(self.ksp, "projection", comm.getSize())
        if self.distributed:
            self.ksp.setTolerances(rtol=RTOL)
        self.ksp.setOptionsPrefix(options_prefix)
        self.ksp.setFromOptions()
        with logged("mpdemProjFactor"):
            self.ksp.setUp()  # factor once per scene
            if self.distributed:
                _default_sub_lu(self.ksp, options_prefix)
                self.ksp.setUpOnBlocks()
        self._rhs = self.M.createVecLeft()
        self._sol = self.M.createVecRight()
        self._q = self.N.createVecLeft()

    def _init_serial(self, fe_role):
        layout = self.layout
        fe_role = fe_dof_roles(layout) if fe_role is None else fe_role
        self.hat_dofs = np.nonzero(fe_role == FE_PRESCRIBED)[0]
        n_fe = fe_role.size
        self.zidx = np.full(n_fe, -1, dtype=np.int64)
        self.zidx[self.hat_dofs] = np.arange(self.hat_dofs.size)
        nP = 3 * layout.n_particles
        nH = self.hat_dofs.size
        self.shape = (nP, nH)
        self.rows_P, self.rows_Z = (0, nP), (0, nH)
        self._cache = {"N": self.N_triplets, "M": self.M_triplets}  # until `forget_triplets`
        self._Nop = assemble_banded(self.N_triplets, self.shape)
        self.N = self._Nop.mat
        self._Mop = assemble_banded(self.M_triplets, (nH, nH))
        self.M = self._Mop.mat

    def _init_distributed(self, dm, comm):
        """N's rows over the particle dofs' owners, M's over the D̂ rows' owners (module docstring)."""
        self.shape = (dm.nP, dm.nZ)
        #: the owned rows of N (particle dofs) and of M (compact D̂ index = Z field index)
        self.rows_P, self.rows_Z = dm.owned_range("P"), dm.owned_range("Z")
        N = owned_projection_triplets(self.layout, self.rows_P, dm.nZ)
        self.N = _distributed_aij(N, self.rows_P, self.rows_Z, self.shape, comm)
        del N
        M = owned_normal_triplets(self.layout, self.rows_Z, dm.nZ)
        self.M = _distributed_aij(M, self.rows_Z, self.rows_Z, (dm.nZ, dm.nZ), comm)

    @property
    def N_triplets(self) -> Triplets:
        """N_QD̂ as triplets, all rows (`system.operators.projection_triplets`; made again on each
        use once `forget_triplets` is called, and always on several ranks, where they are
        `owned_projection_triplets` of all rows: the same arrays)."""
        if self.distributed:
            return owned_projection_triplets(self.layout, (0, self.shape[0]), self.shape[1])
        return self._cache.get("N") or projection_triplets(self.layout, self.zidx)  # drops clamped columns

    @property
    def M_triplets(self) -> Triplets:
        """M as triplets, all rows (`system.operators.projection_normal_triplets`; as `N_triplets`)."""
        if self.distributed:
            return owned_normal_triplets(self.layout, (0, self.shape[1]), self.shape[1])
        return self._cache.get("M") or projection_normal_triplets(self.layout, self.zidx)

    def forget_triplets(self):
        """Keep no triplets (the problem's set-up is done with them): N and M stay assembled."""
        self._cache = {}

    # ------------------------------------------------------------------ distributed layout
    def project_vec(self, Q: PETSc.Vec, out: PETSc.Vec | None = None) -> PETSc.Vec:
        """D̂ = M⁻¹ N_QD̂ᵀ Q (eq. 81) for Q in N's row layout (the owned particle dofs); the
        result in M's layout (the owned D̂ rows), into ``out`` (a new Vec when None)."""
        out = self.M.createVecRight() if out is None else out
        self.N.multTranspose(Q, self._rhs)
        self.ksp.solve(self._rhs, out)
        self._check()
        return out

    def apply_BT_vec(self, G: PETSc.Vec, out: PETSc.Vec | None = None) -> PETSc.Vec:
        """B_D̂Qᵀ G = N_QD̂ M⁻¹ G for G in M's layout; the particle forces in N's row layout."""
        out = self.N.createVecLeft() if out is None else out
        self.ksp.solve(G, self._sol)
        self._check()
        self.N.mult(self._sol, out)
        return out

    # ------------------------------------------------------------------ whole vectors
    def project(self, q):
        """D̂ (compact, ordered as ``hat_dofs``) from the particle dofs q (3 Np), on every rank."""
        a, b = self.rows_P
        self._q.setArray(np.asarray(q)[a:b])
        return self._whole(self.project_vec(self._q, self._sol))

    def apply_BT(self, g):
        """B_D̂Qᵀ g = N_QD̂ M⁻¹ g: the particle forces (3 Np, on every rank) of a force g on the
        prescribed nodes."""
        a, b = self.rows_Z
        self._rhs.setArray(np.asarray(g)[a:b])
        return self._whole(self.apply_BT_vec(self._rhs, self._q))

    def _whole(self, X: PETSc.Vec) -> np.ndarray:
        """The whole of a distributed Vec on every rank (a copy)."""
        return X.getArray().copy() if not self.distributed else vec_to_all(X)

    def _check(self):
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise RuntimeError(f"L2 projection solve failed: KSP reason {reason}")

    def destroy(self):
        for obj in (self.ksp, self.M, self.N, self._rhs, self._sol, self._q):
            obj.destroy()
