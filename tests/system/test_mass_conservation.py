"""The kinetic-energy partition conserves mass (report eqs. 108-113; issue 20, item 2).

r̂ = 1 is "full continuum homogenization of the underlying particle kinetic energy": the
homogenised ⟨m^e⟩ carries the particles' mass, so for every r̂ ∈ [0, 1] and every ρ_FE the
partitioned system has the mass and rotary inertia of its spheres plus the rod outside them
(B̄, and the part of B̃ the spheres do not fill).  Both checks here are independent of the
project's mass code: (a) the totals are counted from the scene's geometry by hand formulas
and measured on the assembled M_aug of the time integrator by a rigid-motion quadratic
form; (b) the speed of a long axial packet through a full overlap is measured in a run and
compared with the chain's closed form c₀ = d√(k_n/m).
"""

import sys

import numpy as np
import pytest

from mpdem_petsc.dynamic.driving import LoadHistory, consistent_state
from mpdem_petsc.dynamic.problem import DynamicProblem
from mpdem_petsc.system.mass import mass_model
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation

from dense import dense_mat


# ---------------------------------------------------------------------- hand formulas
def _slice_volume(xc, R, a, b):
    """Volume of the sphere (centre xc on the axis, radius R) between the planes x = a and
    x = b: ∫ π(R² - (x - xc)²) dx by 3-point Gauss (exact for the quadratic integrand)."""
    lo, hi = max(a, xc - R), min(b, xc + R)
    if hi <= lo:
        return 0.0
    g, w = np.polynomial.legendre.leggauss(3)
    x = 0.5 * (lo + hi) + 0.5 * (hi - lo) * g
    return float(0.5 * (hi - lo) * np.sum(w * np.pi * (R**2 - (x - xc) ** 2)))


def hand_totals(p, rho_de, rho_fe):
    """(total mass, total rotary inertia) of a scene's spheres plus its rod outside them, from
    the scene's numbers alone: N spheres of radius R at x_i = 2R(i-1), m = ρ(4/3)πR³, I_p =
    (2/5)mR²; the rod's ρA and ρ(I + Aj) (A = πr², I = πr⁴/4, j = ℓ²/10) over B̄ = (tilde_end,
    mesh_end] and over B̃ = (hat_end, tilde_end] less the spheres' volume there."""
    N, R = p["particles"], p["de_radius"]
    m = rho_de * 4.0 / 3.0 * np.pi * R**3
    x = 2.0 * R * np.arange(N)
    hat_end = p.get("hat_end") or p["mesh_end"]
    tilde_end = p.get("tilde_end") or hat_end
    r = p["fe_radius"]
    A, I, j = np.pi * r**2, np.pi * r**4 / 4.0, p["fe_ell"] ** 2 / 10.0
    spheres_in_tilde = sum(_slice_volume(xi, R, hat_end, tilde_end) for xi in x)
    rod_volume = A * (p["mesh_end"] - hat_end) - spheres_in_tilde
    return N * m + rho_fe * rod_volume, N * 0.4 * m * R**2 + rho_fe * (I + A * j) * rod_volume / A


# ---------------------------------------------------------------------- (a) the totals
def _unclamped(scene, **kw):
    """A scene's problem without its clamp (so that a rigid motion is admissible)."""
    p = resolve(scene, dict(dynamics=True, **kw))
    run = build_runs(p)[0]
    lay = run.layout
    run.layout = Layout(xp=lay.xp, radius=lay.radius, nodes=lay.nodes, hat_end=lay.hat_end,
                        tilde_end=lay.tilde_end, clamp_right=False, coupled=lay.coupled,
                        fe_radius=lay.fe_radius, mass_split=lay.mass_split)
    return p, run, CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)


CASES = [("full", {}), ("partial", {}), ("fig9", {}), ("partial", dict(mass_split="volume"))]


@pytest.mark.parametrize("rhat", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("rho_fe,fe_mass", [(2500.0, "consistent"), (3100.0, "lumped"), (900.0, "consistent")])
@pytest.mark.parametrize("scene,kw", CASES, ids=[c[0] + "-" + "-".join(c[1].values()) for c in CASES])
def test_partition_holds_the_mass_of_the_spheres_and_the_rod_outside_them(scene, kw, rho_fe, fe_mass, rhat):
    """Eqs. 110-113: ℓᵀ M_aug x over the assembled mass matrix of the time integrator, with x a
    rigid translation (u or v) or rotation (θ/ω) written in the coupled unknowns — every
    particle dof of that component 1 (ghosts too: eq. 78 interpolates a constant exactly), every
    FE dof of it 1 (D̂ too: the L2 projection of eq. 81 reproduces a constant), Z 0 — and ℓ
    the same motion as a virtual velocity of the free unknowns: 1 on the free rows, -1 on the Z
    rows of that component (eliminating Z sends y_Z to the free particles through
    -B_D̂Qᵀ, and B_D̂Q 1 = 1 on D̂).  It must equal the hand count of `hand_totals`."""
    rho_de = 2500.0
    p, run, pb = _unclamped(scene, **kw)
    mm = mass_model(run.layout, run.law.radius, rho_de, run.section, rho_fe, rhat, fe_mass == "lumped")
    dp = DynamicProblem(pb, mm, 0.0, LoadHistory((0.0, 0.0, 0.0), "step", 0.0, False))
    perm = pb.dofmap.perm
    M = dense_mat(dp.M)[np.ix_(perm, perm)]  # logical order
    dm = pb.dofmap
    comp = np.concatenate([np.tile([0, 1, 2], pb.Np), np.array([0, 1, 2, 1])[np.arange(pb.nD) % 4],
                           np.full(pb.nZ, -1)])
    zcomp = comp[pb.oD + dm.hat_dofs]
    role = np.concatenate([pb.pdof_role, np.full(pb.nD, -1)])
    free = np.zeros(pb.n, bool)
    free[: pb.nP] = (pb.pdof_role == 0) | (pb.pdof_role == 1)  # FREE_DE, FREE_HAT
    free[pb.oD : pb.oZ] = pb.fe_role == 1  # FE_FREE
    assert not np.any(role == 3)  # no fixed sphere once the clamp is released
    mass, rotary = hand_totals(p, rho_de, rho_fe)
    measured = []
    for c in (0, 1, 2):
        x = np.where(comp == c, 1.0, 0.0)
        assert np.allclose(consistent_state(pb, x), x, rtol=0, atol=1e-12)  # on the constraint manifold
        ell = np.where(free & (comp == c), 1.0, 0.0)
        ell[pb.oZ :] = np.where(zcomp == c, -1.0, 0.0)
        measured.append(float(ell @ (M @ x)))
    print(f"\n{scene} {kw} rho_fe {rho_fe:g} {fe_mass} rhat {rhat:g}: mass {measured[0]:.9g} "
          f"(hand {mass:.9g}), rotary {measured[2]:.9g} (hand {rotary:.9g})", file=sys.stderr)
    assert measured[0] == pytest.approx(mass, rel=1e-12)
    assert measured[1] == pytest.approx(mass, rel=1e-12)
    assert measured[2] == pytest.approx(rotary, rel=1e-12)
    dp.destroy()
    pb.destroy()


# ---------------------------------------------------------------------- (b) the wave speed
def _c0(p, rho_de):
    """The preloaded chain's long-wave speed d√(k_n/m) by hand: f = (4/3)E₀√R₀ δ^{3/2} (eq. 60,
    E₀ = E/(2(1-ν²)), R₀ = R/2) at f = Fx gives δ₀, k_n = df/dδ = (3/2)Fx/δ₀."""
    R, E, nu, F = p["de_radius"], p["de_E"], p["de_nu"], p["Fx"]
    E0, R0 = E / (2 * (1 - nu**2)), R / 2
    d0 = (F / (4.0 / 3.0 * E0 * np.sqrt(R0))) ** (2.0 / 3.0)
    kn = 1.5 * F / d0
    m = rho_de * 4.0 / 3.0 * np.pi * R**3
    return 2 * R * np.sqrt(kn / m)


@pytest.mark.parametrize("rhat,fe_mass", [(0.0, "consistent"), (0.5, "consistent"), (1.0, "consistent"),
                                          (1.0, "lumped")])
def test_long_axial_packet_crosses_a_full_overlap_at_c0(rhat, fe_mass):
    """fig10 (q̂ = 0: the chain's stiffness alone) on 201 spheres, h = 2d: a packet σ = 12d long
    keeps the chain's long-wave speed c₀ for every r̂ (the homogenised mass is the spheres');
    the peak's arrival time at every sphere from 35 % to 70 % of the string by a parabola
    through the top three samples, the speed from a line through them (the run lasts long
    enough for 0.75 c₀).  The dispersion that
    remains at σ = 12d: the chain's -(d/σ)²/8-like slowing, the consistent rod's slight
    speed-up and the lumped rod's slowing, all well inside 1 %.  With ⟨m^e⟩ = the rod's mass (ρπR² per length, 1.5 times the chain's) r̂ = 1
    gave c₀/√1.5."""
    N, rho = 201, 2500.0
    p0 = resolve("fig10")
    c0 = _c0(p0, rho)
    d = 2 * p0["de_radius"]
    kw = dict(dynamics=True, quiet=True, particles=N, elements=(N - 1) // 2, preload=True, Fy=0.0, load_steps=1,
              contact_moment="consistent", pulse="u", pulse_amplitude=0.01, pulse_center=0.25 * (N - 1) * d,
              pulse_width=12 * d, output_every=1, rhat=rhat, fe_mass=fe_mass, de_rho=rho, fe_rho=rho)
    params = resolve("fig10", kw, where="argument")
    sim = Simulation(params, petsc={"ts_time_step": 0.5 * d / c0, "ts_max_time": 0.6 * (N - 1) * d / c0})
    try:
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    assert res.error is None, res.error
    rr = res.runs[0]
    v, t = rr.particles_v[:, :, 0], rr.time
    js = np.arange(int(0.35 * N), int(0.7 * N))
    arrival = []
    for j in js:
        k = int(np.argmax(v[:, j]))
        assert 0 < k < t.size - 1, f"the peak has not passed sphere {j + 1} by t = {t[-1]:.4g} s (slower than 0.75 c0)"
        y0, y1, y2 = v[k - 1 : k + 2, j]
        arrival.append(t[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (t[k + 1] - t[k]))
    speed = d / np.polyfit(js, arrival, 1)[0]
    print(f"\nrhat {rhat:g} {fe_mass}: packet speed {speed:.2f} m/s, c0 {c0:.2f} m/s, ratio {speed / c0:.5f}",
          file=sys.stderr)
    assert speed == pytest.approx(c0, rel=1e-2)
