"""An independent check of "contact k would open": the tension-capable axial problem in the
report's *reduced* unknowns, formed densely (tests only, small scenes).

The axial equations of eqs. 122 and 125-126 are the gradient of the partitioned energy

    Π(z) = Σ_ε w_ε φ(δn_ε) + ½ Uᵀ K_w^uu U − Fx q_x1,   z = [Q_x free spheres, U free nodes],

with D̂ = B_D̂Q Q (B = M⁻¹Nᵀ formed densely), ghosts Q̂ = N_Q̂D̂ D̂ + N_Q̂D D, and φ the energy of
the odd (tension-capable) extension g(δ) = sign(δ) c|δ|^{3/2} of Hertz.  Π is strictly convex,
so its minimizer is the one equilibrium; a contact with δn ≤ 0 there proves that the Hertz
problem has none (docs/design/decisions/validity.md VA-6).  Minimized by Newton on the dense Hessian with an
Armijo line search on Π: a route independent of the solver's (augmented sparse rows, PETSc).
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.system.dofmap import fe_dof_roles
from mpdem_petsc.model.element import LOCAL_FIELD, dof_field, element_dofs, element_stiffness
from mpdem_petsc.system.operators import interpolation_triplets
from mpdem_petsc.model.regions import FE_FREE, FE_PRESCRIBED, FREE_DE, FREE_HAT, GHOST
from mpdem_petsc.scene.runs import build_runs


def _dense(rows, cols, vals, shape):
    A = np.zeros(shape)
    np.add.at(A, (rows, cols), vals)
    return A


class DenseAxial:
    def __init__(self, params):
        run = build_runs(params)[0]
        lay, law = run.layout, run.law
        self.law = law
        qhat, qbar = np.asarray(run.qhat, float), np.asarray(run.qbar, float)
        Np, Ne = lay.n_particles, lay.n_elements
        self.Np = Np
        self.c = (4.0 / 3.0) * law.E0 * np.sqrt(law.R0)
        self.w = lay.contact_weights(qhat)[:, 0]
        role = lay.particle_role
        Qi = np.nonzero((role == FREE_DE) | (role == FREE_HAT))[0]
        Gi = np.nonzero(role == GHOST)[0]
        assert Qi[0] == 0, "the load acts on sphere 1, which must be free"
        nQ = Qi.size
        if Ne:
            nD = 4 * Ne + 3
            frole = fe_dof_roles(lay)
            u = np.nonzero(dof_field(nD) == 0)[0]
            hat = u[frole[u] == FE_PRESCRIBED]
            free = u[frole[u] == FE_FREE]
            G = _dense(*interpolation_triplets(lay), (3 * Np, nD))
            Gx = G[0::3]  # q_x rows
            N_QDh = Gx[np.ix_(Qi, hat)]
            B = np.linalg.solve(N_QDh.T @ N_QDh, N_QDh.T) if hat.size else np.zeros((0, nQ))
            ke = element_stiffness(run.section, lay.h, run.beam_form)
            kw = (lay.element_weights(qhat) * qbar[None, :])[:, LOCAL_FIELD][:, :, None] * ke
            dofs = element_dofs(Ne)
            K = _dense(np.broadcast_to(dofs[:, :, None], kw.shape).ravel(),
                       np.broadcast_to(dofs[:, None, :], kw.shape).ravel(), kw.ravel(), (nD, nD))
            nU = free.size
            S = np.zeros((nD, nQ + nU))  # z → every FE dof (u only; clamped and v, θ zero)
            S[np.ix_(hat, np.arange(nQ))] = B
            S[free, nQ:] = np.eye(nU)
            self.KS = K @ S
            self.S = S
            T = np.zeros((Np, nQ + nU))  # z → q_x of every sphere (fixed ones zero)
            T[Qi, :nQ] = np.eye(nQ)
            T[Gi] = Gx[Gi] @ S
        else:
            T = np.zeros((Np, nQ))
            T[Qi, :nQ] = np.eye(nQ)
            self.S = np.zeros((0, nQ))
            self.KS = np.zeros((0, nQ))
        self.Dd = T[:-1] - T[1:]  # z → δn of every contact
        self.nz = T.shape[1]

    def energy(self, z, Fx):
        dn = self.Dd @ z
        U = self.S @ z
        return np.sum(self.w * 0.4 * self.c * np.abs(dn) ** 2.5) + 0.5 * U @ (self.KS @ z) - Fx * z[0]

    def gradient(self, z, Fx):
        dn = self.Dd @ z
        g = self.c * np.sign(dn) * np.abs(dn) ** 1.5
        r = self.Dd.T @ (self.w * g) + self.S.T @ (self.KS @ z)
        r[0] -= Fx
        return r

    def solve(self, Fx, tol=1e-11, max_it=300):
        """(δn at the minimizer, contact forces g(δn), ‖∇Π‖)."""
        d = float(self.law.overlap_for_force(Fx))
        z = np.linalg.lstsq(self.Dd, np.full(self.Dd.shape[0], d), rcond=None)[0]
        kref = 1.5 * self.c * np.sqrt(d)
        H0 = self.S.T @ self.KS
        for _ in range(max_it):
            r = self.gradient(z, Fx)
            if np.linalg.norm(r) <= tol * Fx:
                break
            dn = self.Dd @ z
            k = np.maximum(1.5 * self.c * np.sqrt(np.abs(dn)), 1e-9 * kref) * self.w
            H = self.Dd.T @ (k[:, None] * self.Dd) + H0
            y = np.linalg.solve(H, r)
            e0, slope, lam = self.energy(z, Fx), -r @ y, 1.0
            while lam > 1e-14:
                zt = z - lam * y
                if self.energy(zt, Fx) <= e0 + 1e-4 * lam * slope or np.linalg.norm(self.gradient(zt, Fx)) < 0.5 * np.linalg.norm(r):
                    break
                lam *= 0.5
            z = z - lam * y
        dn = self.Dd @ z
        return dn, self.c * np.sign(dn) * np.abs(dn) ** 1.5, float(np.linalg.norm(self.gradient(z, Fx)))
