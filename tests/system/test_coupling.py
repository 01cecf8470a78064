"""Overlap coupling (§2.4): the checks of issue 4 item 7, each from physics or a closed form."""

import numpy as np
import pytest

from mpdem_petsc.model.regions import FE_CLAMPED, FIXED, FREE_DE, FREE_HAT, GHOST, Layout
from mpdem_petsc.errors import LayoutError
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation, solve

from dense import dense_residual


def _solve(scene, **kw):
    return solve(scene, **kw)


def _live(scene, **kw):
    """A solved Simulation whose problems are still alive (for their evaluators)."""
    sim = Simulation(resolve(scene, kw))
    return sim, sim.solve()


@pytest.fixture(scope="module")
def fig9_live():
    sim, res = _live("fig9", load_steps=2)
    yield sim, res
    sim.destroy()


@pytest.fixture(scope="module")
def fig9(fig9_live):
    return fig9_live[1]


def test_fig9_force_split_adds_up_to_the_applied_load(fig9):
    """Eq. 122, row of particle 1: (1-q̂)F^INT + q̂ BᵀKBQ = F^EXT; the report reads
    ≈ 6.3 kN (DE) and ≈ 3.6 kN (projected FE) off its fig. 9 for the axial part."""
    rr = fig9.runs[0]
    fde = rr.particles_f_de[-1, 0]
    ffe = rr.particles_f_fe[-1, 0]
    total = fde + ffe
    assert total[0] == pytest.approx(1e4, rel=1e-10)
    assert total[1] == pytest.approx(1e4, rel=1e-10)
    assert abs(total[2]) < 1e-8
    assert fde[0] == pytest.approx(6.3e3, abs=0.15e3)
    assert ffe[0] == pytest.approx(3.6e3, abs=0.15e3)


def test_reduced_residual_of_eq122_vanishes(fig9_live):
    """The augmented system's solution satisfies eq. 122 itself, evaluated with the KSP
    projection instead of the augmented rows."""
    sim, res = fig9_live
    rr = res.runs[0]
    RQ, RD = sim.problems[0].reduced_residual(rr.steps[-1].x)
    assert np.linalg.norm(RQ) <= 1e-10 * np.hypot(1e4, 1e4)
    assert RD.size == 0


def test_qhat_zero_full_overlap_is_exactly_the_de_string():
    """With q̂ = 0 the FE contributes no energy (eq. 122): Q equals the DE-alone solution."""
    full = _solve("fig10", load_steps=2).runs[0]
    de = _solve("string", load_steps=2).runs[0]
    q_full = full.particles_q[-1]
    q_de = de.particles_q[-1]
    assert np.max(np.abs(q_full - q_de)) <= 1e-12 * np.max(np.abs(q_de))
    assert np.allclose(full.particles_f_fe[-1], 0.0)


def test_partial_layout_qtilde_is_the_volume_fraction():
    """§2.4.4: q̃ = (hA - 2.5 (4/3)πR³)/(hA) with h = 8R, A = πR² gives 1 - 5/12 = 7/12."""
    p = resolve("fig12")
    lay = build_runs(p)[0].layout
    assert lay.qtilde[1] == pytest.approx(7.0 / 12.0, rel=1e-13)
    assert round(lay.qtilde[1], 3) == 0.583
    assert np.all(lay.qtilde[[0, 2, 3]] == 0.0)
    # roles: 0-3 open window, 4-8 free in B-hat, 9-10 ghosts; node at 20 cm clamped
    assert list(lay.particle_role) == [FREE_DE] * 4 + [FREE_HAT] * 5 + [GHOST] * 2
    assert lay.node_role[-1] == FE_CLAMPED


def test_full_layout_roles():
    lay = build_runs(resolve("fig9"))[0].layout
    assert list(lay.particle_role) == [FREE_HAT] * 20 + [FIXED]
    assert np.all(lay.contact_region == 1)


@pytest.mark.parametrize("scene", ["fig12", "fig13", "fig12_unscaled"])
def test_partial_global_force_balance(scene):
    """Partial overlap: the clamped node is the only support, so its FE reaction balances the
    applied (Fx, Fy) to round-off (partition of unity of the projection and interpolation)."""
    sim, res = _live(scene, load_steps=2)
    rr, pb = res.runs[0], sim.problems[0]
    D = rr.fe_dofs[-1]
    KD = pb.fe_force(D)
    clamped = np.nonzero(pb.fe_role == FE_CLAMPED)[0]
    # equilibrium of the clamped node: K_w Ď - R_support = 0, so R_support = (K_w Ď)_clamped
    reaction = KD[clamped]
    sim.destroy()
    assert reaction[0] + 1e4 == pytest.approx(0.0, abs=1e-9 * 1e4)
    assert reaction[1] + 1e4 == pytest.approx(0.0, abs=1e-9 * 1e4)


def test_string_global_force_balance():
    rr = _solve("string", load_steps=1).runs[0]
    f = rr.particles_f_de[-1]
    # the fixed sphere's internal force is the support reaction: F_ext + reaction = 0
    assert f[-1, 0] == pytest.approx(-1e4, rel=1e-12)
    assert f[-1, 1] == pytest.approx(-1e4, rel=1e-12)


def _partial_patch(qhat=(0.0, 0.0, 0.0)):
    """Partial layout of fig. 12 with the FE axial stiffness matched to the DE secant stiffness
    at strain ε: q̄_u (λ+2μ+κ) A ε = f_x(2Rε)."""
    p = resolve("fig12", dict(qhat=qhat))
    run = build_runs(p)[0]
    pb0 = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    eps = 0.02
    f = float(run.law.normal_force(2 * run.law.radius * eps))
    qbar_u = f / (run.section.EA * eps)
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, (qbar_u, 1.0, 1.0), run.qhat)
    pb.set_load([f, 0.0, 0.0])
    x = np.zeros(pb.n)
    lay = run.layout
    x[0 : pb.nP : 3] = -eps * (lay.xp - lay.nodes[-1])  # u = ε (L - x): compression, u(L) = 0
    x[pb.oD : pb.oZ][0::4][: lay.n_elements + 1] = -eps * (lay.nodes - lay.nodes[-1])
    pb0.destroy()
    return pb, x, f, lay


def test_patch_test_partial_overlap():
    """Uniform axial strain through the partial overlap (q̂ = 0, FE matched to DE).

    Kinematics: the projection and the ghost interpolation reproduce linear fields exactly.
    Statics (derived in docs/theory/verification.md): every particle is balanced; the only ghost
    forces are at the B̂/B̃ node (x = 8 cm) and the B̃/B̄ node (x = 12 cm), equal to
    ±(q̃ - ½) f, because the ghost string ends at the middle of the B̃ element (it carries ½ f
    there) while the element carries q̃ f.  So the patch test passes iff q̃ = ½ here; with the
    volume fraction q̃ = 7/12 of §2.4.4 it fails by exactly f/12."""
    pb, x, f, lay = _partial_patch()
    x[pb.oD + pb.hat_dofs] = pb.projection.project(x[: pb.nP])
    r = dense_residual(pb, x)
    # eliminate Z: the Z rows read k_s M Z - G = 0, so put Z = M⁻¹G / k_s and recompute
    G = -r[pb.oZ :]
    from mpdem_petsc.system.projection import L2Projection

    M = pb.projection
    M._rhs.setArray(G)
    M.ksp.solve(M._rhs, M._sol)
    x[pb.oZ :] = M._sol.getArray() / pb.ks
    r = dense_residual(pb, x)
    P_res = r[: pb.nP].reshape(-1, 3)
    free = (lay.particle_role == FREE_DE) | (lay.particle_role == FREE_HAT)
    qt = lay.qtilde[1]
    ghost_force = (qt - 0.5) * f
    # the projected force on free particles is B_D̂Qᵀ of G at node 8: its x-sum is that force
    assert np.sum(P_res[free, 0]) == pytest.approx(ghost_force, rel=1e-9)
    assert P_res[free, 0][:4] == pytest.approx(0.0, abs=1e-9 * f)  # open window: no ghost force
    # the free node at 12 cm carries the opposite ghost force
    D_res = r[pb.oD : pb.oZ]
    node12 = 4 * 2
    assert D_res[node12] == pytest.approx(-ghost_force, rel=1e-9)
    assert abs(ghost_force) == pytest.approx(f / 12.0, rel=1e-12)


def test_newton_converges_quadratically_on_coupled_problem(fig9):
    hist = fig9.runs[0].steps[0].history
    r = hist[hist > 1e-9 * hist[0]]
    assert len(r) >= 3
    # log-ratio of successive residual reductions ≈ 2 in the asymptotic range
    e = np.log(r / r[0])
    ratios = e[2:] / e[1:-1]
    assert np.max(ratios) > 1.7


def test_layout_errors_are_clear():
    x = 0.01 * np.arange(11)
    with pytest.raises(LayoutError, match="regions out of order"):
        Layout(xp=x, radius=0.005, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.12, tilde_end=0.08)
    with pytest.raises(LayoutError, match="B-bar"):
        Layout(xp=0.01 * np.arange(16), radius=0.005, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08, tilde_end=0.12)
    with pytest.raises(LayoutError, match="not a mesh node"):
        Layout(xp=x, radius=0.005, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.07, tilde_end=0.12)
    with pytest.raises(LayoutError, match="singular"):
        # one sphere per B-hat element cannot fix the quadratic v
        Layout(xp=0.1 * np.arange(3), radius=0.005, nodes=np.linspace(0.0, 0.2, 3), coupled=True)


def test_simulation_runs_every_preset():
    for scene in ("fig8", "fig12_unscaled"):
        sim = Simulation(resolve(scene, dict(load_steps=1)))
        res = sim.solve()
        assert res.complete
        for rr in res.runs:
            assert np.all(rr.reason > 0)
            assert rr.residual[-1] <= 1e-10 * np.hypot(1e4, 1e4)
        sim.destroy()
