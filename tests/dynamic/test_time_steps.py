"""Issue 20, items 3 and 4: the explicit integrator's stable step when nothing is compressed
at t = 0, no run completes with NaN/Inf, massless rows refused, and a transverse packet on
its lowest branch at a step that resolves it.

Every reference number is computed here from the report's contact law (eqs. 60-66, the
consistent moment law) and the spheres' mass with numpy alone: the Hertz impact overlap in
closed form, the largest frequency of a linearised chain and the modal energies of the initial
state by an eigen-decomposition of a chain assembled in this file (no project operator).
"""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from test_dynamics import dyn  # noqa: E402 (tests/ is on sys.path)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")

# the string preset's material (E, ν, R, B) and the default sphere density
E, NU, R, B, RHO = 29e9, 0.25, 5e-3, 50.0, 2500.0
E0 = E / (2 * (1 - NU**2))
R0 = R / 2
MU = E / (2 * (1 + NU))
K0 = 4 * MU / (2 - NU)
KR = B * K0 * R**2.5  # eq. 66
M = RHO * 4 / 3 * np.pi * R**3
IP = 0.4 * M * R**2
D = 2 * R


def kn(dn):
    """∂f_x/∂δn of eq. 60."""
    return 2 * E0 * np.sqrt(R0) * np.sqrt(dn)


def kt(dn):
    """eq. 61 with the printed contact radius a = √δn (the preset's contact_radius = seed)."""
    return K0 * np.sqrt(dn)


def overlap_for(F):
    return (3 * F / (4 * E0 * np.sqrt(R0))) ** (2 / 3)


def chain_matrices(n_free, dn, axial=True):
    """K and M of a string of n_free free spheres and a fixed last one, linearised at overlap dn
    at every contact (consistent moment law: U = ½k_nΔx² + ½k_tδt² + ½k_r(ω^α-ω^β)²,
    δt = y^α - y^β + R(ω^α + ω^β)); dofs (x, y, ω) per sphere, or (y, ω) with axial=False."""
    nd = 3 if axial else 2
    n = nd * n_free
    K = np.zeros((n + nd, n + nd))
    off = 1 if axial else 0
    for a in range(n_free):
        b = a + 1
        ia, ib = nd * a, nd * b
        if axial:
            g = np.zeros(n + nd)
            g[ia], g[ib] = 1, -1
            K += kn(dn) * np.outer(g, g)
        g = np.zeros(n + nd)
        g[ia + off], g[ia + off + 1], g[ib + off], g[ib + off + 1] = 1, R, -1, R
        K += kt(dn) * np.outer(g, g)
        h = np.zeros(n + nd)
        h[ia + off + 1], h[ib + off + 1] = 1, -1
        K += KR * np.outer(h, h)
    m = np.tile([M, M, IP] if axial else [M, IP], n_free)
    return K[:n, :n], m


def modes(K, m):
    """ω (ascending) and mass-normalised mode shapes of K φ = ω² diag(m) φ."""
    s = 1 / np.sqrt(m)
    w2, psi = np.linalg.eigh(s[:, None] * K * s[None, :])
    return np.sqrt(np.maximum(w2, 0)), s[:, None] * psi


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True, env=ENV,
                          timeout=timeout)


# ----------------------------------------------------------------------------- item 3
def test_explicit_step_of_an_uncompressed_chain_comes_from_the_impact():
    """-Fx 0 -Fy 0, no preload, an axial pulse of 1 m/s: nothing touches at t = 0, so the stable
    step must come from the impact.  The closed form: two spheres meeting at 1 m/s reach
    δ with ½(m/2)v² = (8/15)E₀√R₀δ^{5/2} (eq. 60 integrated); two masses on that contact's
    stiffness k_n = 2E₀√R₀√δ vibrate at ω = √(2k_n/m), and a stable step is below 2/ω.  The
    whole linearised chain at that overlap (eigenvalues here) sets the step: 0.9·2/(1.01 ω_max)."""
    v = 1.0
    dn = (15 / 32 * M * v * v / (E0 * np.sqrt(R0))) ** 0.4
    w2 = np.sqrt(2 * kn(dn) / M)
    N = 51
    rr = dyn("string", petsc={"ts_type": "basicsymplectic", "ts_max_time": 5e-5}, particles=N, Fx=0.0, Fy=0.0,
             pulse="u", pulse_amplitude=v, contact_moment="consistent").runs[0]
    assert np.isfinite(rr.dt) and 0 < rr.dt < 2 / w2
    w, _ = modes(*chain_matrices(N - 1, dn))
    assert rr.dt == pytest.approx(0.9 * 2 / (1.01 * w[-1]), rel=0.02)
    for kind in ("kinetic", "potential", "external_work"):
        assert np.isfinite(rr.energy(kind)).all()
    T0 = rr.energy("kinetic")[0]
    assert rr.energy("kinetic").max() <= 1.05 * T0 + rr.energy("potential")[0]
    assert np.abs(rr.balance).max() <= 1e-3 * T0


def test_the_printed_moment_law_case_of_the_issue_is_finite_too():
    """The issue's own command (the preset's printed moment law), run for a while: finite."""
    rr = dyn("string", petsc={"ts_type": "basicsymplectic", "ts_max_steps": 300}, particles=51, Fx=0.0, Fy=0.0,
             pulse="u", pulse_amplitude=1.0).runs[0]
    assert rr.dt < 1e-6
    assert np.isfinite(rr.energy("kinetic")).all() and np.isfinite(rr.particles_q).all()


def test_a_run_that_turns_nan_is_a_failure_not_a_success(monkeypatch):
    """A NaN anywhere in the motion (here: a load history that returns NaN after a few steps)
    ends the run with a solver failure, whatever -allow_large_deformation says; nothing
    non-finite is stored."""
    from mpdem_petsc.dynamic import driving
    from mpdem_petsc.errors import ConvergenceError

    call = driving.LoadHistory.__call__
    monkeypatch.setattr(driving.LoadHistory, "__call__",
                        lambda self, t: call(self, t) * (np.nan if t > 2e-7 else 1.0))
    with pytest.raises(ConvergenceError, match="not finite") as err:
        dyn("string", petsc={"ts_type": "basicsymplectic", "ts_max_steps": 40}, particles=21, preload=True,
            Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=0.01, allow_large_deformation=True)
    res = err.value.results
    assert not res.complete
    rr = res.runs[0]
    assert np.isfinite(rr.particles_q).all() and np.isfinite(rr.energy("kinetic")).all()


def test_explicit_with_massless_free_spheres_is_refused_in_one_line(tmp_path):
    """r̂ = 1 leaves the free B̂ spheres without mass of their own (eq. 111): velocity Verlet
    has no acceleration for them.  One line naming rhat and the allowed choices, exit 2."""
    p = cli("-scene", "partial", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1", "-pulse", "u",
            "-rhat", "1", "-ts_type", "basicsymplectic", "-quiet")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "rhat" in lines[0] and "alpha2" in lines[0] and "Traceback" not in p.stderr


# ----------------------------------------------------------------------------- item 4
def _transverse_modal_energies(rr, n_free, dn):
    """ω_j and the energy ½(ȧ_j² + ω_j² a_j²) of each mode of the independent (y, ω) chain in the
    run's initial state (frame 0: the preload has q_y = ω = 0, so the state is the packet)."""
    K, m = chain_matrices(n_free, dn, axial=False)
    w, phi = modes(K, m)
    q, v = rr.particles_q[0][:n_free, 1:], rr.particles_v[0][:n_free, 1:]
    a = phi.T @ (m * q.ravel())
    b = phi.T @ (m * v.ravel())
    return w, 0.5 * (b * b + w * w * a * a)


def _v_packet(wavelength=0.0, kind="v"):
    N, F = 101, 1e4
    rr = dyn("string", petsc={"ts_max_steps": 1}, particles=N, preload=True, Fx=F, Fy=0.0, load_steps=1, pulse=kind,
             pulse_amplitude=1e-3, pulse_wavelength=wavelength, contact_moment="consistent").runs[0]
    return rr, N - 1, overlap_for(F)


@pytest.fixture(scope="module")
def v_packet():
    return _v_packet()


def test_a_v_packet_excites_only_the_lowest_branch(v_packet):
    """The chain's (y, ω) modes split into the lower transverse branch (N modes) and the
    rotation branch (N modes, above a gap); a v packet that carries the lower branch's
    rotation puts at most 1e-6 of its energy on the rotation branch (q_y alone, as before:
    42 %; the infinite chain's Bloch rotation without the correction at the ends, 5.4e-4: its
    default centre lies 25 spheres from the free end)."""
    rr, n, dn = v_packet
    w, e = _transverse_modal_energies(rr, n, dn)
    print(f"\nv packet: rotation-branch share {e[n:].sum() / e.sum():.2e}", file=sys.stderr)
    assert w[n] > 1.5 * w[n - 1]  # the gap between the branches
    assert e[n:].sum() <= 1e-6 * e.sum()


@pytest.mark.parametrize("kind", ["v", "theta"])
def test_a_carrier_packet_lies_on_the_lowest_branch_to_round_off(kind):
    """With a carrier (λ = 4 spheres) nothing reaches the ends: v and theta packets put less
    than 1e-10 of their energy on the rotation branch."""
    rr, n, dn = _v_packet(wavelength=4 * D, kind=kind)
    w, e = _transverse_modal_energies(rr, n, dn)
    print(f"\n{kind} carrier packet: rotation-branch share {e[n:].sum() / e.sum():.2e}", file=sys.stderr)
    assert e[n:].sum() <= 1e-10 * e.sum()


def test_the_default_step_resolves_what_the_packet_excites(v_packet):
    """The default step Δt is set so that 99.9 % of the packet's spectrum lies at ω Δt ≤ 0.25,
    where the trapezoidal rule's frequency error (ωΔt)²/12 is below 0.5 %.  Checked on the
    modes of the independent chain: at most 0.3 % of the initial state's energy lies in modes
    with ω Δt > 0.25 (the finite chain's spectrum is not the profile's exactly: 0.15 %); the
    run records ω_ex·Δt ≤ 0.25 and no note."""
    rr, n, dn = v_packet
    w, e = _transverse_modal_energies(rr, n, dn)
    print(f"\nshare at omega dt > 0.25: {e[w * rr.dt > 0.25].sum() / e.sum():.2e}", file=sys.stderr)
    assert e[w * rr.dt > 0.25].sum() <= 3e-3 * e.sum()
    assert rr.omega_dt <= 0.25 and not rr.dt_note


def test_the_axial_default_step_is_unchanged():
    """An axial packet of the default width keeps the default step, half a cell's transit
    at c₀ = d√(k_n/m) (eq. 60 at the preload)."""
    F = 1e4
    rr = dyn("string", petsc={"ts_max_steps": 1}, particles=41, preload=True, Fx=F, Fy=0.0, load_steps=1,
             pulse="u", pulse_amplitude=1e-3, contact_moment="consistent").runs[0]
    assert rr.dt == pytest.approx(0.5 * D / (D * np.sqrt(kn(overlap_for(F)) / M)), rel=1e-9)


def test_a_step_that_does_not_resolve_the_packet_says_so(tmp_path):
    """A -ts_time_step above what the v packet needs: the run says so on stdout and in the
    results file, with ω_ex·Δt."""
    out = tmp_path / "v.h5"
    p = cli("-scene", "string", "-particles", "101", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1",
            "-pulse", "v", "-pulse_amplitude", "1e-3", "-contact_moment", "consistent", "-ts_time_step", "3e-6",
            "-ts_max_steps", "2", "-output", str(out))
    assert p.returncode == 0, p.stderr
    assert "does not resolve" in p.stdout
    with h5py.File(out) as h:
        g = h[[k for k in h if isinstance(h[k], h5py.Group) and "time" in h[k]][0]] if "time" not in h else h
        assert "does not resolve" in g.attrs["dt_note"] and g.attrs["omega_excited_dt"] > 0.25
