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
KSP solve with M, factored once per scene; B_D̂Q = M⁻¹N_QD̂ᵀ is never formed.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.band import assemble_banded
from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.la.petsc import logged
from mpdem_petsc.model.regions import FE_PRESCRIBED, Layout
from mpdem_petsc.system.dofmap import fe_dof_roles
from mpdem_petsc.system.operators import (
    Triplets,
    projection_normal_triplets,
    projection_triplets,
)

__all__ = ["L2Projection"]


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
        self.zidx = np.full(n_fe, -1, dtype=np.int64)
        self.zidx[self.hat_dofs] = np.arange(self.hat_dofs.size)
        nP = 3 * layout.n_particles
        nH = self.hat_dofs.size
        self.shape = (nP, nH)
        self._cache = {}
        self._cache = {"N": self.N_triplets, "M": self.M_triplets}  # until `forget_triplets`
        self._Nop = assemble_banded(self.N_triplets, self.shape)
        self.N = self._Nop.mat
        self._Mop = assemble_banded(self.M_triplets, (nH, nH))
        self.M = self._Mop.mat
        self.ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        self.ksp.setOperators(self.M)
        configure_direct(self.ksp, "projection")
        self.ksp.setOptionsPrefix(options_prefix)
        self.ksp.setFromOptions()
        with logged("mpdemProjFactor"):
            self.ksp.setUp()  # factor once per scene
        self._rhs = self.M.createVecLeft()
        self._sol = self.M.createVecRight()
        self._q = self.N.createVecLeft()

    @property
    def N_triplets(self) -> Triplets:
        """N_QD̂ as triplets (`system.operators.projection_triplets`; made again on each use once
        `forget_triplets` is called)."""
        return self._cache.get("N") or projection_triplets(self.layout, self.zidx)  # drops clamped columns

    @property
    def M_triplets(self) -> Triplets:
        """M as triplets (`system.operators.projection_normal_triplets`; as `N_triplets`)."""
        return self._cache.get("M") or projection_normal_triplets(self.layout, self.zidx)

    def forget_triplets(self):
        """Keep no triplets (the problem's set-up is done with them): N and M stay assembled."""
        self._cache = {}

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
