"""Verification of the dynamics (issue 14): frequencies, dispersion, wave speeds, the energy
balance and dynamic relaxation, each against physics (docs/theory/verification.md, "Dynamics")."""

import sys

import numpy as np
import pytest

from mpdem_petsc.model.chain import de_axial_speed, de_transverse_omega, timoshenko_omega
from mpdem_petsc.model.element import MicropolarSection, element_dofs, element_stiffness
from mpdem_petsc.model.inertia import element_mass, micro_inertia, sphere_mass
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import solve
from mpdem_petsc.static.solver import Solver
from mpdem_petsc.solvers.loadpath import load_path

from dense import dense_mat
from test_dynamics import dyn

SEC = MicropolarSection(E=29e9, nu=0.25, radius=0.005, kappa_ratio=0.1, gamma_factor=400.0, ell=0.01)
RHO = 2500.0


def _rod(Ne, L, form):
    """Dense K and M of a rod of Ne equal elements over [0, L] (eqs. 54-58, 42-48)."""
    h = np.full(Ne, L / Ne)
    n = 4 * Ne + 3
    K, M = np.zeros((n, n)), np.zeros((n, n))
    dofs = element_dofs(Ne)
    ke, me = element_stiffness(SEC, h, form), element_mass(SEC, h, RHO)
    for e in range(Ne):
        K[np.ix_(dofs[e], dofs[e])] += ke[e]
        M[np.ix_(dofs[e], dofs[e])] += me[e]
    return K, M


def _frequencies(K, M, keep, count):
    w2 = np.linalg.eigvals(np.linalg.solve(M[np.ix_(keep, keep)], K[np.ix_(keep, keep)]))
    w2 = np.sort(np.abs(w2.real))
    return np.sqrt(w2[w2 > 1e-6 * w2.max()][:count]) if np.any(w2 < 0) else np.sqrt(w2[:count])


@pytest.mark.parametrize("form", ["symmetric", "seed"])
def test_rod_bending_frequencies_converge_to_the_timoshenko_dispersion_relation(form):
    """Simply supported rod (v = 0 at both ends, θ' = 0 natural): the modes v = sin kx,
    θ = Θ cos kx with k = nπ/L are exact, so ω_n is the bending root of
    (G_vA k² - ρAω²)(D k² + G_θA - ρJω²) = k² G_v G_θ A²  (G_θ = μ+κ symmetric, κ seed; the
    issue's relation for G_v = G_θ); the first three converge at second order."""
    L = 0.2
    Gv = SEC.mu + SEC.kappa
    Gt = SEC.theta_shear_modulus(form)
    A, D, J = SEC.area, SEC.DI, SEC.inertia + SEC.area * micro_inertia(SEC)
    k = np.arange(1, 4) * np.pi / L
    # the bending root of the 2x2 determinant
    a = RHO * A * RHO * J
    b = -(RHO * A * (D * k**2 + Gt * A) + RHO * J * Gv * A * k**2)
    c = Gv * A * k**2 * (D * k**2 + Gt * A) - k**2 * Gv * Gt * A**2
    exact = np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a))
    if form == "symmetric":  # the form of the relation
        Eb, r2 = D / (A * (J / A)), J / A
        assert np.allclose(timoshenko_omega(Eb, Gv, RHO, r2, k)[0], exact, rtol=1e-12)
    errs = []
    for Ne in (8, 16, 32):
        K, M = _rod(Ne, L, form)
        i = np.arange(K.shape[0])
        keep = i[(i % 4 != 0) & (i != 1) & (i != 4 * Ne + 1)]  # v, θ; v = 0 at both ends
        w = _frequencies(K, M, keep, 3)
        errs.append(np.abs(w - exact) / exact)
    errs = np.array(errs)
    rates = np.log2(errs[:-1] / errs[1:])
    print(f"\n[{form}] bending frequency errors (Ne 8, 16, 32):\n{errs}\nrates:\n{rates}", file=sys.stderr)
    assert np.all(errs[-1] < 2e-3)
    assert np.all(rates[-1] > 1.9)


def test_rod_axial_frequencies_fixed_free():
    """Axial modes of the rod clamped at x = L, free at 0: ω_n = (2n-1)π c/(2L), c = √((λ+2μ+κ)/ρ);
    linear elements with the consistent mass overestimate them by (kh)²/24: rate 2."""
    L = 0.2
    c = np.sqrt(SEC.axial_modulus / RHO)
    exact = (2 * np.arange(1, 4) - 1) * np.pi * c / (2 * L)
    errs = []
    for Ne in (8, 16, 32):
        K, M = _rod(Ne, L, "seed")
        keep = 4 * np.arange(Ne)  # u of every corner node but the clamped one
        w = _frequencies(K, M, keep, 3)
        errs.append((w - exact) / exact)
        kh = exact / c * L / Ne
        assert np.allclose(errs[-1], kh**2 / 24, rtol=0.05)
    errs = np.array(errs)
    assert np.all(errs > 0) and np.all(np.log2(errs[:-1] / errs[1:]) > 1.95)


def _preloaded_string(N, moment="consistent"):
    p = resolve("string", dict(particles=N, contact_moment=moment))
    run = build_runs(p)[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    solver = Solver(pb)
    solver.solve(load_path(p["Fx"], 0.0, 0.0, 1))
    J = pb.create_jacobian()
    pb.formJacobian(None, pb.create_vec(), J, J)
    K = dense_mat(J)[np.ix_(pb.perm, pb.perm)]
    J.destroy()
    dn = float(np.median(pb.state.base_kin[0]))
    law = run.law
    solver.destroy()
    pb.destroy()
    return K, law, dn


def test_de_string_axial_eigenfrequencies_at_the_preload():
    """Linearised about the preload F0 (k_n = dF/dδ there), the fixed-free chain of N - 1
    moving spheres has ω_j = 2√(k_n/m) sin(q_j d/2), q_j d = (2j-1)π/(2N-1): the axial
    dispersion ω = 2√(k_n/m)|sin(qd/2)| at the chain's wavenumbers."""
    N = 30
    K, law, dn = _preloaded_string(N)
    m, _ = sphere_mass(law.radius, RHO)
    ux = 3 * np.arange(N - 1)
    w = np.sort(np.sqrt(np.abs(np.linalg.eigvals(K[np.ix_(ux, ux)] / m))))
    kn = 2 * law.E0 * np.sqrt(law.R0) * np.sqrt(dn)
    qd = (2 * np.arange(1, N) - 1) * np.pi / (2 * N - 1)
    assert np.allclose(w, 2 * np.sqrt(kn / m) * np.sin(qd / 2), rtol=1e-9)
    # and the long-wave speed c0 = d√(k_n/m) is the slope at q → 0
    assert de_axial_speed(law, m, dn) == pytest.approx(2 * law.radius * np.sqrt(kn / m), rel=1e-15)


def test_de_string_transverse_rotation_branch_is_the_quartic():
    """The Bloch symbol of the linearised string (an interior sphere's rows of K_T on (q_y, ω))
    with M = diag(m, I_p) solves the issue's quartic
    m I ω⁴ - 4[k_t I s² + m(R² k_t c² + k_r s²)]ω² + 16 k_t k_r s⁴ = 0 (consistent moment law)."""
    N = 21
    K, law, dn = _preloaded_string(N)
    m, Ip = sphere_mass(law.radius, RHO)
    d = 2 * law.radius
    i = N // 2  # an interior sphere
    rows = [3 * i + 1, 3 * i + 2]
    for q in np.linspace(0.3, np.pi - 0.3, 5) / d:
        sym = np.zeros((2, 2), dtype=complex)
        for j in (-1, 0, 1):
            cols = [3 * (i + j) + 1, 3 * (i + j) + 2]
            sym += K[np.ix_(rows, cols)] * np.exp(1j * q * j * d)
        w2 = np.sort(np.linalg.eigvals(np.diag([1 / m, 1 / Ip]) @ sym).real)
        lo, hi = de_transverse_omega(law, m, Ip, dn, q)
        assert np.allclose(np.sqrt(w2), [lo, hi], rtol=1e-9)


def test_long_axial_pulse_travels_at_c0():
    """A long (σ = 10 d), small packet on the preloaded string travels at c₀ = d√(k_n/m); the
    dispersion slows its peak by about (d/σ)²/8 ≈ 0.1 %."""
    N = 200
    p = resolve("string")
    law = build_runs(p)[0].law
    d = 2 * law.radius
    m, _ = sphere_mass(law.radius, RHO)
    c0 = de_axial_speed(law, m, float(law.overlap_for_force(p["Fx"])))
    res = dyn("string", petsc={"ts_time_step": 0.5 * d / c0, "ts_max_time": 0.55 * N * d / c0}, particles=N,
              preload=True, Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=0.01, pulse_center=0.2 * N * d,
              pulse_width=10 * d, output_every=1)
    rr = res.runs[0]
    v, t = rr.particles_v[:, :, 0], rr.time
    js = np.arange(int(0.3 * N), int(0.7 * N))
    arrival = []
    for j in js:  # time of the velocity peak at sphere j (parabola through the top three)
        k = int(np.argmax(v[:, j]))
        y0, y1, y2 = v[k - 1 : k + 2, j]
        arrival.append(t[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (t[1] - t[0]))
    speed = d / np.polyfit(js, arrival, 1)[0]
    print(f"\npulse speed {speed:.3f} m/s, c0 {c0:.3f} m/s, ratio {speed / c0:.5f}", file=sys.stderr)
    assert speed == pytest.approx(c0, rel=4e-3)


def test_uncompressed_hertz_chain_solitary_wave_speed():
    """A sphere of the uncompressed chain struck at v₀: the solitary wave that forms travels at
    Nesterenko's V_s = (2/√5) c ξ_m^{1/4}, c² = K d^{5/2}/m (= 2E/(πρ(1-ν²)), f = Kδ^{3/2}),
    ξ_m the peak overlap strain; within 2 % (the discrete wave is ~1.2 % faster).  Contacts
    behind the wave open (`model.opening`)."""
    N = 50
    p = resolve("string")
    law = build_runs(p)[0].law
    d = 2 * law.radius
    m, _ = sphere_mass(law.radius, RHO)
    K = 4 / 3 * law.E0 * np.sqrt(law.R0)
    c = np.sqrt(K * d**2.5 / m)
    res = dyn("string", petsc={"ts_time_step": 2e-6, "ts_max_time": 0.8 * N * d / 300}, particles=N, Fx=0.0,
              Fy=0.0, pulse="u", pulse_amplitude=0.1, pulse_center=0.0, pulse_width=0.3 * d, output_every=1)
    rr = res.runs[0]
    q, t = rr.particles_q[:, :, 0], rr.time
    dn = q[:, :-1] - q[:, 1:]
    js = np.arange(int(0.3 * N), int(0.7 * N))
    arrival, peak = [], []
    for j in js:
        k = int(np.argmax(dn[:, j]))
        y0, y1, y2 = dn[k - 1 : k + 2, j]
        off = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        arrival.append(t[k] + off * (t[1] - t[0]))
        peak.append(y1 - 0.25 * (y0 - y2) * off)
    V = d / np.polyfit(js, arrival, 1)[0]
    xi = np.mean(peak) / d
    Vs = 2 / np.sqrt(5) * c * xi**0.25
    print(f"\nsolitary wave {V:.3f} m/s, Nesterenko {Vs:.3f} m/s, ratio {V / Vs:.4f}, xi_m {xi:.3e}", file=sys.stderr)
    assert np.std(peak) <= 1e-3 * np.mean(peak)  # formed: a steady amplitude
    assert V == pytest.approx(Vs, rel=0.02)
    assert np.min(dn[-1, : int(0.2 * N)]) < 0.0  # behind it the spheres have separated


@pytest.mark.parametrize("pulse", ["u", "v"])
def test_energy_balance_of_a_linear_case_with_the_trapezoidal_rule(pulse):
    """ρ∞ = 1 (α_m = α_f = ½): T + U - W closes to round-off for a linear, conservative system
    (the rod with the symmetric θ equation), under a packet and a ramped end load; required
    1e-6 of the energy put in."""
    res = dyn("beam", petsc={"ts_max_steps": 300, "ts_alpha_radius": 1.0}, elements=40, beam_form="symmetric",
              pulse=pulse, pulse_amplitude=0.1, pulse_width=0.01, Fx=50.0, Fy=20.0, load_history="ramp",
              load_time=5e-5)
    rr = res.runs[0]
    e_in = max(rr.energy("kinetic")[0], np.max(np.abs(rr.energy("external_work"))))
    print(f"\n[{pulse}] energy balance {np.max(np.abs(rr.balance)) / e_in:.2e} of the input", file=sys.stderr)
    assert np.max(np.abs(rr.balance)) <= 1e-6 * e_in
    assert np.max(np.abs(rr.energy("external_work"))) > 0.1 * rr.energy("kinetic")[0]  # the load worked


def test_energy_drift_of_the_nonlinear_string_is_second_order():
    """The Hertz string under the same rule: the balance error is the quadrature error of
    ∫F·dx, O(Δt²) (halving Δt divides it by ~4); reported in docs/theory/verification.md."""
    drift = []
    for dt in (2e-6, 1e-6):
        res = dyn("string", petsc={"ts_time_step": dt, "ts_max_time": 6e-4}, particles=101, preload=True, Fy=0.0,
                  load_steps=1, pulse="u", pulse_amplitude=0.1, output_every=1000)
        rr = res.runs[0]
        drift.append(np.max(np.abs(rr.balance)) / rr.energy("kinetic")[0])
    print(f"\nnonlinear string drift (dt 2e-6, 1e-6 s): {drift}", file=sys.stderr)
    assert drift[0] < 1e-6 and drift[0] / drift[1] == pytest.approx(4.0, rel=0.25)


@pytest.mark.parametrize("scene", ["fig9", "fig13"])
def test_dynamic_relaxation_ends_at_the_static_answer(scene):
    """-damping with -relax_tol: the damped run from the preload under the ramped transverse
    load stops at |R| ≤ tol |F| with T decayed, at the static answer to 1e-6.  The preset's
    printed moment law flutters in time: the run uses the consistent law (issue 20, item 1), so
    the answer is the consistent law's static one (the printed law's: -allow_flutter,
    tests/dynamic/test_flutter.py)."""
    static = solve(scene, load_steps=4, contact_moment="consistent").runs[0]
    res = dyn(scene, petsc={"ts_time_step": 1e-4, "ts_max_time": 0.2, "ts_alpha_radius": 0.5}, preload=True,
              load_steps=4, damping=1000.0, relax_tol=1e-8, load_history="ramp", load_time=1e-3)
    rr = res.runs[0]
    assert rr.stop_reason.startswith("relaxed")
    for a, b in ((rr.particles_q[-1], static.particles_q[-1]), (rr.fe_d[-1], static.fe_d[-1])):
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b))
