"""The augmented sparse system against the report's reduced equations, formed densely.

For the tiny presets we form B_D̂Q = M⁻¹N_QD̂ᵀ explicitly (numpy) and solve eqs. 122 and
125-126 in the free dofs (Q, D) with a plain dense Newton: an independent route to the same
answer, to check the design choice of `system.problem` (its module docstring; docs/design/decisions/formulation.md FO-9).
"""

import numpy as np
import pytest

from mpdem_petsc import solve
from mpdem_petsc.system.dofmap import fe_dof_roles
from mpdem_petsc.model.element import LOCAL_FIELD, element_dofs, element_stiffness
from mpdem_petsc.system.operators import interpolation_triplets
from mpdem_petsc.model.regions import FE_FREE, FE_PRESCRIBED, FREE_DE, FREE_HAT, GHOST
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve


def dense(rows, cols, vals, shape):
    A = np.zeros(shape)
    np.add.at(A, (rows, cols), vals)
    return A


def reduced_solve(scene, load):
    p = resolve(scene)
    run = build_runs(p)[0]
    lay, law, sec = run.layout, run.law, run.section
    qhat, qbar = np.array(run.qhat), np.array(run.qbar)
    Np, Ne = lay.n_particles, lay.n_elements
    nD = 4 * Ne + 3
    role_fe = fe_dof_roles(lay)
    hat = np.nonzero(role_fe == FE_PRESCRIBED)[0]
    free_D = np.nonzero(role_fe == FE_FREE)[0]
    pdof_role = np.repeat(lay.particle_role, 3)
    Qi = np.nonzero((pdof_role == FREE_DE) | (pdof_role == FREE_HAT))[0]
    Gi = np.nonzero(pdof_role == GHOST)[0]
    G = dense(*interpolation_triplets(lay), (3 * Np, nD))
    N_QDh = G[np.ix_(Qi, hat)]
    N_GDh = G[np.ix_(Gi, hat)]
    N_GD = G[np.ix_(Gi, free_D)]
    M = N_QDh.T @ N_QDh
    B_DhQ = np.linalg.solve(M, N_QDh.T)  # dense, tiny problem only
    # weighted FE stiffness (eqs. 118-119, q̄ rows)
    ke = element_stiffness(sec, lay.h, run.beam_form)
    w = lay.element_weights(qhat) * qbar[None, :]
    kw = w[:, LOCAL_FIELD][:, :, None] * ke
    dofs = element_dofs(Ne)
    K = dense(np.broadcast_to(dofs[:, :, None], kw.shape).ravel(),
              np.broadcast_to(dofs[:, None, :], kw.shape).ravel(), kw.ravel(), (nD, nD))
    wc = lay.contact_weights(qhat)
    nQ, nDf = Qi.size, free_D.size

    def full_state(z):
        Q, D = z[:nQ], z[nQ:]
        Dh = B_DhQ @ Q
        Qh = N_GDh @ Dh + N_GD @ D
        P = np.zeros(3 * Np)
        P[Qi], P[Gi] = Q, Qh
        Df = np.zeros(nD)
        Df[hat], Df[free_D] = Dh, D
        return P, Df

    def de_force(P):
        Pp = P.reshape(-1, 3)
        dn, dt, ws, wd = law.kinematics(Pp[:-1], Pp[1:])
        f = law.forces(dn, dt, ws, wd) * np.concatenate([wc, wc], axis=1)
        kt = law.tangent(dn, dt) * np.concatenate([wc, wc], axis=1)[:, :, None]
        c = np.arange(Np - 1)
        pd = np.concatenate([3 * c[:, None] + np.arange(3), 3 * (c[:, None] + 1) + np.arange(3)], axis=1)
        F = np.bincount(pd.ravel(), f.ravel(), minlength=3 * Np)
        KQ = np.zeros((3 * Np, 3 * Np))
        np.add.at(KQ, (pd[:, :, None], pd[:, None, :]), kt)
        return F, KQ

    Fext = np.zeros(3 * Np)
    Fext[:3] = load
    # chain rule: dP/dz and dDf/dz
    dP = np.zeros((3 * Np, nQ + nDf))
    dP[Qi, :nQ] = np.eye(nQ)
    dP[np.ix_(Gi, np.arange(nQ))] = N_GDh @ B_DhQ
    dP[np.ix_(Gi, nQ + np.arange(nDf))] = N_GD
    dDf = np.zeros((nD, nQ + nDf))
    dDf[np.ix_(hat, np.arange(nQ))] = B_DhQ
    dDf[free_D, nQ:] = np.eye(nDf)

    def residual(z):
        P, Df = full_state(z)
        F, KQ = de_force(P)
        KD = K @ Df
        RQ = F[Qi] + (N_GDh @ B_DhQ).T @ F[Gi] + B_DhQ.T @ KD[hat] - Fext[Qi]  # eq. 125 (122)
        RD = N_GD.T @ F[Gi] + KD[free_D]  # eq. 126
        T = np.zeros((nQ + nDf, 3 * Np))  # transpose of the chain rule for the P forces
        T[:nQ][:, Qi] = np.eye(nQ)
        T[:nQ][:, Gi] = (N_GDh @ B_DhQ).T
        T[nQ:][:, Gi] = N_GD.T
        S = np.zeros((nQ + nDf, nD))
        S[:nQ][:, hat] = B_DhQ.T
        S[nQ:][:, free_D] = np.eye(nDf)
        J = T @ KQ @ dP + S @ K @ dDf
        return np.concatenate([RQ, RD]), J

    # Newton along the load path of the scene, from the closed-form overlap
    z = np.zeros(nQ + nDf)
    d = float(law.overlap_for_force(load[0] / 4))
    P0 = np.zeros(3 * Np)
    P0[0::3] = d * np.arange(Np - 1, -1, -1)
    z[:nQ] = P0[Qi]
    for target in [np.array([load[0] * f, 0, 0]) for f in (0.25, 0.5, 0.75, 1.0)] + [
        np.array([load[0], load[1] * f, load[2] * f]) for f in (0.25, 0.5, 0.75, 1.0)
    ]:
        Fext[:3] = target
        for _ in range(30):
            r, J = residual(z)
            if np.linalg.norm(r) < 1e-11 * np.linalg.norm(target):
                break
            z = z - np.linalg.solve(J, r)
    P, Df = full_state(z)
    return P.reshape(-1, 3), Df, np.linalg.norm(r)


@pytest.mark.parametrize("scene", ["fig9", "fig13"])
def test_augmented_equals_dense_reduced(scene):
    load = np.array([1e4, 1e4, 0.0])
    P_dense, D_dense, rnorm = reduced_solve(scene, load)
    assert rnorm < 1e-9 * np.linalg.norm(load)
    rr = solve(scene, load_steps=2).runs[0]
    P = rr.particles_q[-1]
    D = rr.fe_dofs[-1]
    assert np.max(np.abs(P - P_dense)) <= 1e-9 * np.max(np.abs(P_dense))
    assert np.max(np.abs(D - D_dense)) <= 1e-9 * np.max(np.abs(D_dense))
