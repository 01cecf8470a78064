"""Mass, rotary inertia and the kinetic-energy partition (report eqs. 42-48, 91, 108-113)."""

import numpy as np
import pytest

from mpdem_petsc.dynamic.driving import consistent_state, free_dofs
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.system.mass import augmented_mass_triplets, mass_model
from mpdem_petsc.model.inertia import element_mass, element_mass_quadrature, micro_inertia, sphere_mass
from mpdem_petsc.model.regions import FIXED, FREE_DE, FREE_HAT, GHOST, R_BAR, R_HAT, R_TILDE, Layout
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve

from dense import dense_triplets

SEC = MicropolarSection(E=29e9, nu=0.25, radius=0.005, kappa_ratio=0.1, gamma_factor=400.0, ell=0.01)


def test_element_mass_closed_forms_equal_gauss_quadrature():
    """Eqs. 42-48 integrated exactly: 3-point Gauss integrates the quartic N^vᵀN^v exactly."""
    h = np.array([0.01, 0.04, 0.3])
    assert np.allclose(element_mass(SEC, h, 2500.0), element_mass_quadrature(SEC, h, 2500.0),
                       rtol=1e-14, atol=0)


def test_element_mass_totals_and_lumping():
    """A rigid motion's mass per field: ρAh (u, v), ρ(I + Aj)h (θ); the lumped mass is the
    row sums (Simpson's 1/6, 1/6, 2/3 for v), positive, with the same totals."""
    h, rho = 0.04, 2500.0
    me = element_mass(SEC, h, rho)[0]
    ml = element_mass(SEC, h, rho, lumped=True)[0]
    rhoAh = rho * SEC.area * h
    rot = rho * (SEC.inertia + SEC.area * SEC.ell**2 / 10) * h
    for dofs, total in (((0, 4), rhoAh), ((1, 5, 3), rhoAh), ((2, 6), rot)):
        idx = np.array(dofs)
        assert me[np.ix_(idx, idx)].sum() == pytest.approx(total, rel=1e-14)
        assert ml[np.ix_(idx, idx)].sum() == pytest.approx(total, rel=1e-14)
    assert np.allclose(np.diag(ml), me.sum(axis=1), rtol=1e-14)
    assert np.allclose(ml, np.diag(np.diag(ml)))
    assert np.allclose(np.diag(ml)[[1, 5, 3]] / rhoAh, [1 / 6, 1 / 6, 2 / 3], rtol=1e-14)
    assert micro_inertia(SEC) == pytest.approx((2 / 5) * (SEC.ell / 2) ** 2, rel=1e-15)


def test_sphere_mass_and_rotary_inertia_by_slices():
    """m and I_p of a sphere summed from thin discs: I about a diameter = ∫ dm (a²/4 + x²)."""
    R, rho = 0.005, 2500.0
    xg, wg = np.polynomial.legendre.leggauss(20)
    x, w = R * xg, R * wg
    a2 = R**2 - x**2
    dm = rho * np.pi * a2 * w
    m, Ip = sphere_mass(R, rho)
    assert dm.sum() == pytest.approx(m, rel=1e-13)
    assert (dm * (a2 / 4 + x**2)).sum() == pytest.approx(Ip, rel=1e-13)


def _problem(scene, free_end=False, **kw):
    """The problem of a scene's run; ``free_end``: its layout without the clamp (a rigid
    motion is then admissible)."""
    run = build_runs(resolve(scene, kw))[0]
    if free_end:
        lay = run.layout
        run.layout = Layout(xp=lay.xp, radius=lay.radius, nodes=lay.nodes, hat_end=lay.hat_end,
                            tilde_end=lay.tilde_end, clamp_right=False, coupled=lay.coupled,
                            fe_radius=lay.fe_radius)
    return CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat), run


def _reduced_kinetic_energy(pb, Maug, v):
    """½ vᵀ(reduced mass)v through the augmented operator: y = M_aug v, the Z rows eliminated
    (Z = -M⁻¹y_Z/k_s carried to the free particles by k_s N_QD̂ Z = -B_D̂Qᵀ y_Z)."""
    y = Maug @ v
    R = y.copy()
    if pb.coupled:
        R[: pb.nP] -= pb.projection.apply_BT(y[pb.oZ :])
    free = free_dofs(pb)
    return 0.5 * float(v[free] @ R[free])


@pytest.mark.parametrize("scene", ["fig9", "fig12"])
@pytest.mark.parametrize("rhat", [0.0, 0.35, 1.0])
def test_partition_of_a_rigid_motion(scene, rhat):
    """Eqs. 110-113: a rigid translation (u or v) and rotation carries the partitioned total
    mass/rotary inertia (the scene without its clamp), whatever r̂: the weights 1 - r̂ of the
    overlap's spheres and r̂ of the homogenised ⟨m^e⟩ add up to the spheres' whole mass, so
    the total is Σ m (every sphere) + Σ_B̃ r̃ m^e + Σ_B̄ m^e, counted here from the roles and the
    element sizes (docs/design/decisions/mass.md MA-4 to MA-8)."""
    pb, run = _problem(scene, free_end=True)
    lay = run.layout
    rho_de, rho_fe = 2500.0, 3100.0
    mm = mass_model(lay, run.law.radius, rho_de, run.section, rho_fe, rhat)
    Maug = dense_triplets(augmented_mass_triplets(pb.dofmap, mm, pb.G_ghost), (pb.n, pb.n))
    m = rho_de * 4 / 3 * np.pi * run.law.radius**3
    role, reg = lay.particle_role, lay.element_region
    n_spheres = np.count_nonzero(role != FIXED)
    welem = np.select([reg == R_HAT, reg == R_TILDE, reg == R_BAR], [0.0, lay.qtilde, 1.0])
    A, I, j = run.section.area, run.section.inertia, run.section.ell**2 / 10
    totals = {0: n_spheres * m + (welem * rho_fe * A * lay.h).sum(),
              2: n_spheres * 0.4 * m * run.law.radius**2 + (welem * rho_fe * (I + A * j) * lay.h).sum()}
    totals[1] = totals[0]
    comp = np.concatenate([np.tile([0, 1, 2], pb.Np), np.array([0, 1, 2, 1])[np.arange(pb.nD) % 4],
                           np.full(pb.nZ, -1)])
    for c in (0, 1, 2):
        v = consistent_state(pb, np.where(comp == c, 1.0, 0.0))
        # the projection and the interpolation reproduce a rigid motion (partition of unity)
        moves = np.r_[role.repeat(3) != FIXED, pb.fe_role != 2, np.zeros(pb.nZ, bool)]
        assert np.allclose(v[moves & (comp == c)], 1.0, rtol=0, atol=1e-12)
        assert 2 * _reduced_kinetic_energy(pb, Maug, v) == pytest.approx(totals[c], rel=1e-12)
        assert mm.total()[("u", "v", "theta")[c]] == pytest.approx(totals[c], rel=1e-12)
    pb.destroy()


@pytest.mark.parametrize("rho_fe", [900.0, 2500.0, 7800.0])
def test_full_overlap_mass_is_conserved_by_the_partition(rho_fe):
    """Full overlap: the total mass of the partition is the moving spheres' for every r̂ and
    every rod density (the kinetic energy moves from the spheres to the homogenised continuum,
    ⟨m^e⟩ being the spheres' mass, not the rod's)."""
    pb, run = _problem("fig9")
    lay = run.layout
    m, _ = sphere_mass(run.law.radius, 2500.0)
    movable = np.sum(lay.particle_role != FIXED)
    totals = [mass_model(lay, run.law.radius, 2500.0, run.section, rho_fe, r).total()["u"] for r in (0, 0.5, 1)]
    assert totals == pytest.approx([movable * m] * 3, rel=1e-12)
    pb.destroy()


@pytest.mark.parametrize("scene", ["fig9", "fig13"])
def test_augmented_mass_gives_the_physical_kinetic_energy(scene):
    """For any velocity on the constraint manifold, the augmented operator with its Z rows
    eliminated (eqs. 108-109 through the B operators) gives T = ½ Σ m_p v_p² + ½ vᵀM_w v."""
    pb, run = _problem(scene)
    mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2000.0, 0.3)
    Maug = dense_triplets(augmented_mass_triplets(pb.dofmap, mm, pb.G_ghost), (pb.n, pb.n))
    rng = np.random.default_rng(4)
    for _ in range(3):
        v = consistent_state(pb, rng.standard_normal(pb.n) * free_dofs(pb))
        phys = 0.5 * float(v @ mm.times(v, pb.nP, pb.nD))
        assert _reduced_kinetic_energy(pb, Maug, v) == pytest.approx(phys, rel=1e-12)
    pb.destroy()


def test_full_overlap_qhat0_rhat0_has_the_mass_of_the_de_string():
    """q̂ = 0, r̂ = 0: the FE carries no energy, kinetic or potential, so the reduced inertia
    of the full overlap (eq. 108) is the DE string's diag(m, m, I_p) on every free sphere."""
    pb, run = _problem("fig10")
    ps, rs = _problem("string")
    mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2500.0, 0.0)
    ms = mass_model(rs.layout, rs.law.radius, 2500.0, None, 2500.0)
    Maug = dense_triplets(augmented_mass_triplets(pb.dofmap, mm, pb.G_ghost), (pb.n, pb.n))
    Ms = dense_triplets(augmented_mass_triplets(ps.dofmap, ms, ps.G_ghost), (ps.n, ps.n))
    a = consistent_state(pb, np.random.default_rng(1).standard_normal(pb.n) * free_dofs(pb))
    y = Maug @ a
    R = y[: pb.nP] - pb.projection.apply_BT(y[pb.oZ :])
    free = free_dofs(pb)[: pb.nP]
    assert np.allclose(R[free], (Ms @ a[: ps.n])[free], rtol=1e-13, atol=0)
    assert np.array_equal(free, free_dofs(ps))
    pb.destroy()
    ps.destroy()
