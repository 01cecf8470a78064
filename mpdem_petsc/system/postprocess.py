"""Quantities of a state for the results file and the checks: forces per particle, the
report's reduced residual.  Functions of a `system.problem.CoupledProblem` and a logical state x
(replicated, serial numpy; the projection's KSP solves where B_D̂Qᵀ is needed).

    fe_force            K_w Ď (eqs. 54-58, 118-119, q̄ rows)
    contact_forces      f^INT,ε of every contact (eq. 62)
    weighted_de_force   Σ_ε w_ε f^INT,ε per particle (eqs. 114-115)
    projected_fe_force  B_D̂Qᵀ F^INT,D̂ per particle (eqs. 81, 122)
    reduced_residual    R^Q, R^D of eqs. 122 / 125-126 on the free dofs
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.regions import FE_FREE
from mpdem_petsc.system.contactmap import contact_kinematics

__all__ = ["fe_force", "contact_forces", "weighted_de_force", "projected_fe_force", "reduced_residual"]


def fe_force(pb, D) -> np.ndarray:
    """K_w Ď: the weighted, q̄-scaled FE internal force (rows of every FE dof), element by
    element (`system.problem.CoupledProblem.K_blocks`)."""
    if not pb.Ne:
        return np.zeros(0)
    dofs, kw = pb.K_blocks
    fe = np.einsum("eab,eb->ea", kw, np.asarray(D, dtype=float)[dofs])
    return np.bincount(dofs.ravel(), weights=fe.ravel(), minlength=pb.nD)


def contact_forces(pb, x) -> np.ndarray:
    """Unweighted contact forces f^INT,ε (Nc, 6) at logical state x (eq. 62)."""
    k = contact_kinematics(pb.law, pb.dofmap.particles(x))
    return pb.law.forces(k.dn, k.dt, k.wsum, k.wdiff)


def weighted_de_force(pb, x) -> np.ndarray:
    """(Np, 3) the weighted DE force Σ w_ε f^INT,ε on each particle (eqs. 114-115)."""
    if not pb.Nc:
        return np.zeros((pb.Np, 3))
    f = contact_forces(pb, x)
    w = pb.layout.contact_weights(pb.qhat)
    fw = f * np.concatenate([w, w], axis=1)
    # contact ε acts on spheres ε (α, components 0-2) and ε + 1 (β, 3-5): a sphere's two terms
    # summed from zero, as a bincount over the contacts' six dofs 3ε … 3ε + 5 sums them
    F = np.zeros((pb.Np, 3))
    F[1:] += fw[:, 3:]
    F[:-1] += fw[:, :3]
    return F


def projected_fe_force(pb, x) -> np.ndarray:
    """(Np, 3) B_D̂Qᵀ F^INT,D̂: the weighted FE force on the prescribed nodes carried to the
    free particles by the L2 projection (a KSP solve with M); zero where none."""
    if not pb.coupled:
        return np.zeros((pb.Np, 3))
    D = pb.dofmap.block(x, "D")
    g = fe_force(pb, D)[pb.hat_dofs]
    return pb.projection.apply_BT(g).reshape(-1, 3)


def reduced_residual(pb, x):
    """(R^Q, R^D): the report's residual (eqs. 122 / 125-126) on the free dofs, evaluated
    with the projection (KSP) rather than the augmented rows; for checking convergence."""
    dm = pb.dofmap
    D = dm.block(x, "D")
    Fw = weighted_de_force(pb, x).ravel()
    RQ = Fw.copy()
    free_D = dm.fe_role == FE_FREE
    if pb.Ne:
        KD = fe_force(pb, D)
        G = pb.G_ghost
        g = np.bincount(G.cols, weights=G.vals * Fw[G.rows], minlength=dm.nD)
        RD = (g + KD)[free_D]
        if pb.coupled:
            RQ += pb.projection.apply_BT((g + KD)[dm.hat_dofs])
    else:
        RD = np.zeros(0)
    b = dm.to_logical(pb.b)
    RQ -= dm.block(b, "P")
    RD = RD - dm.block(b, "D")[free_D] if pb.Ne else RD
    return RQ[dm.free_particle_dofs()], RD
