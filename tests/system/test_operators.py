"""The operator builders (`mpdem_petsc.system.operators`) and the contact map (`system.contactmap`), each
against a hand or dense computation written here from the report's equations.

Layout: the partial overlap of docs/theory/formulation.md (11 spheres at 0..10 cm, 4 elements of
4 cm from 4 to 20 cm, B̂ = [4, 8], B̃ = [8, 12] cm; the right node clamped): every role and
region occurs.  Distinct q̂, q̄ per field so that a field mix-up shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.system.contactmap import build_contact_map
from mpdem_petsc.system.localcontacts import localize
from mpdem_petsc.system.dofmap import DofMap
from mpdem_petsc.model.element import MicropolarSection, dof_field, element_dofs, element_stiffness
from mpdem_petsc.system.operators import (
    constraint_triplets,
    fe_stiffness_triplets,
    interpolation_triplets,
    normal_matrix_triplets,
    projection_triplets,
)
from mpdem_petsc.model.regions import (
    FE_CLAMPED,
    FE_FREE,
    FE_PRESCRIBED,
    FIXED,
    FREE_DE,
    FREE_HAT,
    GHOST,
    R_BAR,
    R_HAT,
    R_TILDE,
    Layout,
)
from mpdem_petsc.system.problem import CoupledProblem

from dense import dense_triplets

R = 0.005
QHAT = np.array([0.3, 0.4, 0.5])
QBAR = np.array([0.5, 0.7, 0.9])
SEC = MicropolarSection(E=10e9, nu=0.3, radius=R)


def partial_layout():
    return Layout(xp=0.01 * np.arange(11), radius=R, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08,
                  tilde_end=0.12)


def test_the_layout_has_every_role_and_region():
    lay = partial_layout()
    assert set(lay.particle_role) == {FREE_DE, FREE_HAT, GHOST}
    assert list(lay.element_region) == [R_HAT, R_TILDE, R_BAR, R_BAR]


@pytest.mark.parametrize("form", ["seed", "symmetric"])
def test_fe_stiffness_is_the_weighted_scaled_element_sum(form):
    """K_w = Σ_e w_e(c) q̄_c k_e on the rows of field c, with w = q̂ in B̂, q̂ + q̃_e in B̃, 1 in
    B̄ (eqs. 118-119): assembled here element by element, entry by entry."""
    lay = partial_layout()
    Ne, nD = lay.n_elements, 4 * lay.n_elements + 3
    K = fe_stiffness_triplets(lay, SEC, form, QHAT, QBAR)
    assert np.all(K.vals != 0.0)
    ke = element_stiffness(SEC, lay.h, form)
    dofs, fld = element_dofs(Ne), dof_field(nD)
    ref = np.zeros((nD, nD))
    for e in range(Ne):
        reg = lay.element_region[e]
        w = {R_HAT: QHAT, R_TILDE: QHAT + lay.qtilde[e], R_BAR: np.ones(3)}[reg]
        assert reg != R_TILDE or 0.0 < lay.qtilde[e] < 1.0
        for a in range(7):
            i = dofs[e, a]
            for b in range(7):
                ref[i, dofs[e, b]] += w[fld[i]] * QBAR[fld[i]] * ke[e, a, b]
    np.testing.assert_allclose(dense_triplets(K, (nD, nD)), ref, rtol=1e-14, atol=1e-14 * np.max(np.abs(ref)))


def test_fe_stiffness_drops_the_rows_of_a_zero_weight():
    """q̂_u = 0 in the full overlap: the u rows of B̂ elements carry no energy and are not kept."""
    lay = Layout(xp=0.01 * np.arange(21), radius=R, nodes=np.linspace(0.0, 0.2, 6))
    K = fe_stiffness_triplets(lay, SEC, "seed", (0.0, 0.4, 0.5), QBAR)
    assert np.all(K.vals != 0.0)
    assert not np.any(dof_field(4 * 5 + 3)[K.rows] == 0)
    assert np.any(dof_field(4 * 5 + 3)[K.rows] == 1)


def test_interpolation_reproduces_the_element_fields():
    """Eqs. 74-77: at every interpolated centroid, u and θ are the piecewise-linear
    interpolants of their nodal values and v, for nodal values of a quadratic g, is g."""
    lay = partial_layout()
    Np, Ne = lay.n_particles, lay.n_elements
    nD = 4 * Ne + 3
    rng = np.random.default_rng(3)
    d = np.zeros(nD)
    u, th = rng.standard_normal(Ne + 1), rng.standard_normal(Ne + 1)
    g = lambda x: 1.0 - 3.0 * x + 40.0 * x**2  # noqa: E731
    d[0::4], d[2::4] = u, th
    d[1::4] = g(lay.nodes)
    d[3::4] = g(0.5 * (lay.nodes[:-1] + lay.nodes[1:]))
    G = dense_triplets(interpolation_triplets(lay), (3 * Np, nD))
    q = (G @ d).reshape(-1, 3)
    hit = np.isin(lay.particle_role, (FREE_HAT, GHOST))
    x = lay.xp[hit]
    np.testing.assert_allclose(q[hit, 0], np.interp(x, lay.nodes, u), rtol=1e-13)
    np.testing.assert_allclose(q[hit, 1], g(x), rtol=1e-13)
    np.testing.assert_allclose(q[hit, 2], np.interp(x, lay.nodes, th), rtol=1e-13)
    assert np.all(q[~hit] == 0.0)  # open-window particles are not interpolated
    ghosts = interpolation_triplets(lay, roles=(GHOST,))
    assert set(ghosts.rows // 3) == set(np.nonzero(lay.particle_role == GHOST)[0])


def test_projection_operators_are_the_interpolation_on_the_prescribed_dofs():
    """N_QD̂ is the interpolation at the free B̂ particles restricted to the D̂ columns
    (eq. 81), and M = N_QD̂ᵀ N_QD̂ (eqs. 89-90) is symmetric positive definite."""
    lay = partial_layout()
    dm = DofMap(lay)
    N = dense_triplets(projection_triplets(lay, dm.zidx), (dm.nP, dm.nZ))
    G = dense_triplets(interpolation_triplets(lay), (dm.nP, dm.nD))
    free_hat = np.repeat(lay.particle_role == FREE_HAT, 3)
    np.testing.assert_array_equal(N[free_hat], G[np.ix_(free_hat, dm.hat_dofs)])
    assert np.all(N[~free_hat] == 0.0)
    M = dense_triplets(normal_matrix_triplets(*projection_triplets(lay, dm.zidx)), (dm.nZ, dm.nZ))
    np.testing.assert_allclose(M, N.T @ N, rtol=1e-14, atol=1e-15)
    assert np.min(np.linalg.eigvalsh(M)) > 0.0


def test_constraint_rows_are_the_augmented_system():
    """L (every linear row of the augmented system) against the rows of the problem module's
    docstring, formed densely from K_w, N_Q̂·, N_QD̂ and M: P rows (fixed k_s P; ghost
    k_s(P - N D), eq. 78; free + k_s N_QD̂ Z), Ď rows (clamped k_s Ď; free (K_w Ď); D̂
    k_s(M D̂ - N_QD̂ᵀ P), eq. 81) and Z rows (k_s M Z - (K_w Ď)_D̂)."""
    lay = partial_layout()
    dm = DofMap(lay)
    ks = 7.0e6
    Kt = fe_stiffness_triplets(lay, SEC, "seed", QHAT, QBAR)
    Gt = interpolation_triplets(lay, roles=(GHOST,))
    Nt = projection_triplets(lay, dm.zidx)
    L = dense_triplets(constraint_triplets(dm, ks, Kt, Gt, Nt, normal_matrix_triplets(*Nt)), (dm.n, dm.n))
    nP, nD, nZ, oD, oZ = dm.nP, dm.nD, dm.nZ, dm.oD, dm.oZ
    K, G, N = dense_triplets(Kt, (nD, nD)), dense_triplets(Gt, (nP, nD)), dense_triplets(Nt, (nP, nZ))
    M = N.T @ N
    ref = np.zeros((dm.n, dm.n))
    prole = np.repeat(lay.particle_role, 3)
    for i in range(nP):
        if prole[i] == FIXED:
            ref[i, i] = ks
        elif prole[i] == GHOST:
            ref[i, i] = ks
            ref[i, oD:oZ] = -ks * G[i]
        else:
            ref[i, oZ:] = ks * N[i]
    for j, role in enumerate(dm.fe_role):
        if role == FE_CLAMPED:
            ref[oD + j, oD + j] = ks
        elif role == FE_FREE:
            ref[oD + j, oD:oZ] = K[j]
        else:
            k = dm.zidx[j]
            ref[oD + j, oD + dm.hat_dofs] = ks * M[k]
            ref[oD + j, :nP] = -ks * N[:, k]
    for k, j in enumerate(dm.hat_dofs):
        ref[oZ + k, oZ:] = ks * M[k]
        ref[oZ + k, oD:oZ] = -K[j]
    assert set(dm.fe_role) == {FE_PRESCRIBED, FE_FREE, FE_CLAMPED}
    np.testing.assert_allclose(L, ref, rtol=1e-14, atol=1e-14 * np.max(np.abs(ref)))


# ---------------------------------------------------------------------------- contact map
def _coupled_problem():
    law = HertzMindlin(E=29e9, nu=0.25, radius=R, B=50.0)
    return CoupledProblem(partial_layout(), law, SEC, qbar=QBAR, qhat=QHAT)


def test_contact_map_sends_weighted_forces_where_the_report_does():
    """Any contact forces f (Nc, 6): the map's rows equal, formed densely, F_w = Σ_ε w_ε f_ε
    per particle (eqs. 114-115) on the free particle rows, N_Q̂Dᵀ F_w,Q̂ on the free FE rows
    (eq. 126) and -N_Q̂D̂ᵀ F_w,Q̂ on the Z rows; nothing on ghost, fixed, clamped or D̂ rows."""
    pb = _coupled_problem()
    lay, dm, cmap = pb.layout, pb.dofmap, pb.contact_map
    Nc = pb.Nc
    f = np.random.default_rng(4).standard_normal((Nc, 6))
    got = np.bincount(cmap.row, cmap.weight * f.ravel()[cmap.force_index], minlength=dm.n)
    w = lay.contact_weights(QHAT)
    Fw = np.zeros((lay.n_particles, 3))
    for c in range(Nc):  # contact c joins spheres c (α) and c + 1 (β)
        Fw[c] += w[c] * f[c, :3]
        Fw[c + 1] += w[c] * f[c, 3:]
    Fw = Fw.ravel()
    prole = np.repeat(lay.particle_role, 3)
    ghost = prole == GHOST
    G = dense_triplets(interpolation_triplets(lay, roles=(GHOST,)), (dm.nP, dm.nD))
    to_fe = G[ghost].T @ Fw[ghost]
    ref = np.zeros(dm.n)
    free = (prole == FREE_DE) | (prole == FREE_HAT)
    ref[: dm.nP][free] = Fw[free]
    fe_free = dm.fe_role == FE_FREE
    ref[dm.oD : dm.oZ][fe_free] = to_fe[fe_free]
    ref[dm.oZ :] = -to_fe[dm.hat_dofs]
    assert np.any(ghost) and np.any(to_fe[dm.hat_dofs] != 0.0) and np.any(to_fe[fe_free] != 0.0)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.max(np.abs(ref)))
    # readable fields: the six dofs of contact c, entries ordered by contact and component
    c = np.arange(Nc)
    np.testing.assert_array_equal(cmap.dofs, np.column_stack([3 * c, 3 * c + 1, 3 * c + 2, 3 * c + 3,
                                                              3 * c + 4, 3 * c + 5]))
    assert np.all(np.diff(cmap.force_index) >= 0)
    pb.destroy()


def test_local_contacts_of_one_rank_are_the_whole_map():
    """Serial: the rank's share assembles the map's rows in storage order, and the gathered
    values at `alpha`/`beta` are the particle dofs of its contacts."""
    pb = _coupled_problem()
    dm, cmap = pb.dofmap, pb.contact_map
    loc = localize(cmap, dm)
    np.testing.assert_array_equal(loc.contacts, np.arange(pb.Nc))
    f = np.random.default_rng(5).standard_normal((pb.Nc, 6))
    full = np.bincount(cmap.row, cmap.weight * f.ravel()[cmap.force_index], minlength=dm.n)
    np.testing.assert_allclose(loc.residual(f[loc.contacts]), dm.to_storage(full), rtol=1e-15, atol=0)
    x = np.random.default_rng(6).standard_normal(dm.n)
    g = dm.to_storage(x)[loc.gathered]
    np.testing.assert_array_equal(g[loc.alpha], x[cmap.dofs[loc.contacts, :3]])
    np.testing.assert_array_equal(g[loc.beta], x[cmap.dofs[loc.contacts, 3:]])
    pb.destroy()


def test_contact_map_of_a_string_without_mesh():
    """The string alone: every free sphere's row gets w f = f (weights 1), the fixed last
    sphere none."""
    lay = Layout(xp=2 * R * np.arange(5), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    dm = DofMap(lay)
    cmap = build_contact_map(dm, 4, lay.contact_weights(QHAT), interpolation_triplets(lay, roles=(GHOST,)))
    assert set(cmap.row) == set(range(12))  # particles 1-4, not the fixed sphere 5
    assert np.all(cmap.weight == 1.0)
    assert cmap.row.size == 4 * 6 - 3  # every component, except those on sphere 5
