"""Interpolation of the FE field at particle centroids and the discrete L2 projection (§2.4.1).

Eqs. 74-77 interpolate the continuum at a particle centroid with the element shape functions;
§2.4.3 writes the particle row of that interpolation as

    q^α = N^α_QD̂ d̂^e,  N^α_QD̂ = [[N1^u,0,0,0,N2^u,0,0],[0,N1^v,0,N3^v,0,N2^v,0],[0,0,N1^θ,0,0,0,N2^θ]]

in the nodal dof order [u1, v1, θ1, v3, u2, v2, θ2], with ξ(x^α) = (2/h)[x^α - (x1+x2)/2].
Assembled over particles this gives the three operators of eqs. 78-90 and 123-124:

    N_QD̂   free particles in B̂  → prescribed nodes D̂        (projection, eq. 81)
    N_Q̂D̂   ghost particles in B̃ → prescribed nodes D̂        (eq. 123)
    N_Q̂D   ghost particles in B̃ → free nodes D              (eq. 124)

(the list after eq. 124 permutes these names; docs/FORMULATION.md).  N_QD = 0 (eq. 88).

The discrete L2 projection (eq. 81, N_QD = 0) is D̂ = M⁻¹ N_QD̂ᵀ Q, M = N_QD̂ᵀ N_QD̂.  It is a
KSP solve with M, factored once per scene; B_D̂Q = M⁻¹N_QD̂ᵀ is never formed.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .assembly import COOMatrix, logged
from .element import shape_u, shape_v
from .partitioning import FE_FREE, FE_PRESCRIBED, FREE_HAT, GHOST, R_HAT, R_TILDE, Layout


def interpolation_triplets(layout: Layout, roles=(FREE_HAT, GHOST)):
    """COO triplets (particle dof, FE dof, N) of the FE interpolation at particle centroids.

    Free particles in B̂ are interpolated by the B̂ element holding them, ghosts by the B̃
    element holding them (a centroid on a shared node takes its own region's element).
    """
    nodes = layout.nodes
    rows, cols, vals = [], [], []
    for role, region in ((FREE_HAT, R_HAT), (GHOST, R_TILDE)):
        if role not in roles:
            continue
        pid = np.nonzero(layout.particle_role == role)[0]
        els = np.nonzero(layout.element_region == region)[0]
        if pid.size == 0 or els.size == 0:
            continue
        x = layout.xp[pid]
        e = np.searchsorted(nodes, x, side="right") - 1
        e = np.clip(e, els[0], els[-1])
        h = nodes[e + 1] - nodes[e]
        xi = (2.0 / h) * (x - 0.5 * (nodes[e] + nodes[e + 1]))
        Nu = shape_u(xi)  # (n, 2)  N^u = N^θ
        Nv = shape_v(xi)  # (n, 3)  corner 1, corner 2, middle
        base = 4 * e
        # q_x ← u1, u2 ; q_y ← v1, v2, v3 ; ω ← θ1, θ2
        rows += [3 * pid, 3 * pid, 3 * pid + 1, 3 * pid + 1, 3 * pid + 1, 3 * pid + 2, 3 * pid + 2]
        cols += [base, base + 4, base + 1, base + 5, base + 3, base + 2, base + 6]
        vals += [Nu[:, 0], Nu[:, 1], Nv[:, 0], Nv[:, 1], Nv[:, 2], Nu[:, 0], Nu[:, 1]]
    if not rows:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    rows = np.concatenate(rows).astype(np.int64)
    cols = np.concatenate(cols).astype(np.int64)
    vals = np.concatenate(vals)
    keep = vals != 0.0
    return rows[keep], cols[keep], vals[keep]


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


def normal_matrix_triplets(rows, cols, vals):
    """Triplets of NᵀN from those of N (each row of N has at most 3 nonzeros)."""
    order = np.argsort(rows, kind="stable")
    r, c, v = rows[order], cols[order], vals[order]
    # pair every entry with every entry of the same row
    start = np.searchsorted(r, r, side="left")
    stop = np.searchsorted(r, r, side="right")
    width = int(np.max(stop - start)) if r.size else 0
    I, J, V = [], [], []
    for k in range(width):  # at most 3 passes
        j = start + k
        ok = j < stop
        I.append(c[ok])
        J.append(c[j[ok]])
        V.append(v[ok] * v[j[ok]])
    if not I:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(I), np.concatenate(J), np.concatenate(V)


class L2Projection:
    """D̂ = M⁻¹ N_QD̂ᵀ Q (eq. 81) with M = N_QD̂ᵀ N_QD̂ factored once by a KSP.

    ``N`` acts between the full particle dof space (3 Np) and the compact space of the
    prescribed FE dofs ``hat_dofs``.  The KSP has options prefix ``proj_`` (default LU).
    """

    def __init__(self, layout: Layout, fe_role=None, options_prefix: str = "proj_"):
        self.layout = layout
        fe_role = fe_dof_roles(layout) if fe_role is None else fe_role
        self.hat_dofs = np.nonzero(fe_role == FE_PRESCRIBED)[0]
        n_fe = fe_role.size
        zidx = np.full(n_fe, -1, dtype=np.int64)
        zidx[self.hat_dofs] = np.arange(self.hat_dofs.size)
        r, c, v = interpolation_triplets(layout, roles=(FREE_HAT,))
        keep = zidx[c] >= 0  # drop clamped columns: they are neither D̂ nor projected
        self.N_rows, self.N_cols, self.N_vals = r[keep], zidx[c[keep]], v[keep]
        nP = 3 * layout.n_particles
        nH = self.hat_dofs.size
        self.shape = (nP, nH)
        self._Nop = COOMatrix(self.N_rows, self.N_cols, self.shape, self.N_vals)
        self.N = self._Nop.mat
        mr, mc, mv = normal_matrix_triplets(self.N_rows, self.N_cols, self.N_vals)
        self.M_triplets = (mr, mc, mv)
        self._Mop = COOMatrix(mr, mc, (nH, nH), mv)
        self.M = self._Mop.mat
        self.ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        self.ksp.setOperators(self.M)
        self.ksp.setType("preonly")
        self.ksp.getPC().setType("lu")
        self.ksp.setOptionsPrefix(options_prefix)
        self.ksp.setFromOptions()
        with logged("mpdemProjFactor"):
            self.ksp.setUp()  # factor once per scene
        self._rhs = self.M.createVecLeft()
        self._sol = self.M.createVecRight()
        self._q = self.N.createVecLeft()

    def project(self, q):
        """D̂ (compact, ordered as ``hat_dofs``) from the particle dofs q (3 Np)."""
        self._q.setArray(q)
        self.N.multTranspose(self._q, self._rhs)
        self.ksp.solve(self._rhs, self._sol)
        self._check()
        return self._sol.getArray().copy()

    def apply_BT(self, g):
        """B_D̂Qᵀ g = N_QD̂ M⁻¹ g: the particle forces of a force g on the prescribed nodes."""
        self._rhs.setArray(g)
        self.ksp.solve(self._rhs, self._sol)
        self._check()
        self.N.mult(self._sol, self._q)
        return self._q.getArray().copy()

    def _check(self):
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise RuntimeError(f"L2 projection solve failed: KSP reason {reason}")

    def destroy(self):
        for obj in (self.ksp, self.M, self.N, self._rhs, self._sol, self._q):
            obj.destroy()
