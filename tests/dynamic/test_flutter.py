"""Issue 20, items 1 and 7: the printed moment law flutters in time; the project knows it before
a dynamic run, uses the consistent law (preset) or refuses (typed), and a run whose energy grows
without a source stops (exit 3).

The stability check here shares no code with `mpdem_petsc.dynamic.stability`: the contact forces of
the report's eqs. 60-62, 66 (and the rigid-rotation invariant variant) are written out again,
their tangent by hand (eqs. 63-65 with ∂δt/∂q = [0, 1, R, 0, -1, R]) and checked against
central differences of those forces, the chain is assembled densely with its own masses
(m = ρ(4/3)πR³, I_p = (2/5)mR²), and its eigenvalues come from numpy.
"""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")

# the report's spheres (§2.4.3) and the string preset's preload
R, E, NU, B, RHO, F0 = 0.005, 29e9, 0.25, 50.0, 2500.0, 1e4


# ------------------------------------------------------------------ an independent contact law
def _constants(radius_law):
    E0 = E / (2 * (1 - NU**2))
    R0 = R / 2
    mu = E / (2 * (1 + NU))
    k0 = 4 * mu / (2 - NU)
    dn = (3 * F0 / (4 * E0 * np.sqrt(R0))) ** (2 / 3)  # eq. 60 solved for the preload's overlap
    a = (lambda d: np.sqrt(d)) if radius_law == "seed" else (lambda d: np.sqrt(R0 * d))
    return E0, R0, k0, dn, a


def _forces(q, law, radius_law):
    """f^INT,ε of eq. 62 at q^ε = (qxα, qyα, ωα, qxβ, qyβ, ωβ): eqs. 60, 61, 66 (seed) or the
    consistent moment f_ω^{α,β} = ±k_r(ωα - ωβ) + R f_y."""
    E0, R0, k0, _, a = _constants(radius_law)
    kr = B * k0 * R**2.5
    dn = q[0] - q[3]
    dt = q[1] - q[4] + R * (q[2] + q[5])
    fx = 4 / 3 * E0 * np.sqrt(R0) * dn**1.5
    fy = k0 * a(dn) * dt
    if law == "seed":
        fw = kr * (q[2] + q[5]) + R * fy
        return np.array([fx, fy, fw, -fx, -fy, -fw])
    roll = kr * (q[2] - q[5])
    return np.array([fx, fy, roll + R * fy, -fx, -fy, -roll + R * fy])


def _tangent(law, radius_law):
    """∂f^INT,ε/∂q^ε at the preload (δn = dn, δt = 0), by hand (eqs. 63-65 mended)."""
    E0, R0, k0, dn, a = _constants(radius_law)
    kr = B * k0 * R**2.5
    ddn = np.array([1, 0, 0, -1, 0, 0.0])
    ddt = np.array([0, 1, R, 0, -1, R])
    kt = k0 * a(dn)
    rx = 2 * E0 * np.sqrt(R0) * np.sqrt(dn) * ddn
    ry = kt * ddt  # (the δn term of ∂f_y/∂q carries δt = 0)
    if law == "seed":
        rw = kr * np.array([0, 0, 1, 0, 0, 1.0]) + R * ry
        return np.array([rx, ry, rw, -rx, -ry, -rw]), dn
    rwa = kr * np.array([0, 0, 1, 0, 0, -1.0]) + R * ry
    rwb = -kr * np.array([0, 0, 1, 0, 0, -1.0]) + R * ry
    return np.array([rx, ry, rwa, -rx, -ry, rwb]), dn


def _masses():
    m = RHO * 4 / 3 * np.pi * R**3
    return m, 0.4 * m * R**2


def _chain(law, radius_law, N, periodic=False):
    """ω² of the linearised string: N spheres, the last fixed (the string scene), or a ring."""
    K6, _ = _tangent(law, radius_law)
    m, Ip = _masses()
    K = np.zeros((3 * N, 3 * N))
    for c in range(N if periodic else N - 1):
        idx = np.r_[3 * c : 3 * c + 3, (3 * (c + 1) + np.arange(3)) % (3 * N)]
        K[np.ix_(idx, idx)] += K6
    keep = np.arange(3 * N) if periodic else np.arange(3 * (N - 1))
    minv = np.tile([1 / m, 1 / m, 1 / Ip], N)[keep]
    return np.linalg.eigvals(minv[:, None] * K[np.ix_(keep, keep)])


def _growth(w2):
    return float(np.max(np.abs(np.sqrt(w2.astype(complex)).imag)))


@pytest.mark.parametrize("radius_law", ["seed", "mindlin"])
def test_independent_tangent_is_the_derivative_of_the_forces(radius_law):
    for law in ("seed", "consistent"):
        K6, dn = _tangent(law, radius_law)
        q0 = np.array([dn, 0, 0, 0, 0, 0.0])
        fd = np.empty((6, 6))
        for j in range(6):
            h = 1e-7 * (dn if j in (0, 3) else 1e-3)
            e = np.zeros(6)
            e[j] = h
            fd[:, j] = (_forces(q0 + e, law, radius_law) - _forces(q0 - e, law, radius_law)) / (2 * h)
        assert np.allclose(K6, fd, rtol=1e-6, atol=1e-6 * np.abs(K6).max())


@pytest.mark.parametrize("radius_law", ["seed", "mindlin"])
def test_stability_verdict_against_independent_eigenvalues(radius_law):
    """The printed law: complex ω², the fastest mode growing at 1/τ ≈ 1.3e7 1/s (e-folding in
    75 ns) at the 10 kN preload; the consistent law: every ω² real and positive.  The project's
    periodic-cell verdict against a 40-sphere ring (exactly its Bloch wavenumbers 2πj/40, which
    hold the fastest qd = π/2) and against the clamped 21-sphere string."""
    from mpdem_petsc.dynamic import stability
    from mpdem_petsc.model.contact import HertzMindlin

    m, Ip = _masses()
    for law in ("seed", "consistent"):
        hm = HertzMindlin(E=E, nu=NU, radius=R, B=B, radius_law=radius_law, moment_law=law)
        _, dn = _tangent(law, radius_law)
        v = stability.verdict(hm, m, Ip, dn)
        ring = _chain(law, radius_law, 40, periodic=True)
        string = _chain(law, radius_law, 21)
        qd = 2 * np.pi * np.arange(40) / 40
        mine = stability.bloch_omega2(hm, m, Ip, dn, qd).ravel()
        scale = np.abs(ring).max()
        # the same spectrum: every ring eigenvalue is one of the cell's (and conversely)
        assert np.max(np.min(np.abs(ring[:, None] - mine[None]), axis=1)) <= 1e-9 * scale
        assert np.max(np.min(np.abs(mine[:, None] - ring[None]), axis=1)) <= 1e-9 * scale
        if law == "seed":
            assert np.max(np.abs(string.imag)) > 1e-3 * scale  # complex ω²: flutter
            g_ring, g_string = _growth(ring), _growth(string)
            assert 1.25e7 < g_string < 1.40e7  # the 1.3e7 1/s (75 ns)
            assert v.rate == pytest.approx(g_ring, rel=1e-8)
            assert g_string == pytest.approx(v.rate, rel=1e-2)
            assert v.qd == pytest.approx(np.pi / 2, abs=1e-3)
            assert not v.stable and v.asymmetry > 0.1
        else:
            assert np.max(np.abs(string.imag)) <= 1e-12 * scale and string.real.min() > 0.0
            assert np.max(np.abs(ring.imag)) <= 1e-12 * scale and ring.real.min() >= -1e-12 * scale
            assert v.stable and v.rate == 0.0 and v.asymmetry <= 1e-15


def test_generalized_alpha_amplification_against_an_independent_step():
    """The per-step amplification the -allow_flutter note quotes: the spectral radius of
    TSALPHA2's step matrix against stepping the scalar modal equation ẍ + ω²x = 0 by hand
    (ω² complex: a fluttering mode), over many steps."""
    from mpdem_petsc.dynamic import stability

    for rho in (1.0, 0.5):
        am, af = (2 - rho) / (1 + rho), 1 / (1 + rho)
        g, b = 0.5 + am - af, 0.25 * (1 + am - af) ** 2
        for w2dt2 in (0.3j, 4.0 + 2.0j, 1e4j):
            x, v, a = 1.0 + 0j, 0.3 + 0j, -w2dt2 * 1.0
            n, log = 2000, 0.0
            for _ in range(n):  # dt = 1, one step of the method solved for a1
                a1 = -(w2dt2 * ((1 - af) * x + af * (x + v + (0.5 - b) * a)) + (1 - am) * a) / (am + af * b * w2dt2)
                x, v, a = x + v + (0.5 - b) * a + b * a1, v + (1 - g) * a + g * a1, a1
                s = abs(x) + abs(v) + abs(a)
                log += np.log(s)
                x, v, a = x / s, v / s, a / s
            rate = np.exp(log / n)
            assert stability.alpha2_radius([w2dt2], 1.0, (am, af, g, b))[0] == pytest.approx(rate, rel=2e-2)


# ------------------------------------------------------------------------------------ the runs
def _run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "mpdem_petsc", *args, "-quiet"], capture_output=True, text=True,
                          env=ENV, timeout=timeout)


# (args, the balance error allowed relative to the energy put in): the string (consistent law, no
# FE) conserves its energy to round-off; the coupled scenes' element (the printed θ equation,
# q̄_v ≠ q̄_θ) is not conservative, its exchange bounded (3e-3 of the work of the step Fy on fig9;
# ±0.6 of the v packet's energy on the full overlap over 4 ms, not growing).  On main all three
# end in "|omega| exceeds 0.5 rad" (at t = 5.9e-4, 4.5e-4, 2.0e-4 s).
@pytest.mark.parametrize("args, tol", [
    (["-scene", "string", "-dynamics", "-preload", "-ts_max_time", "6e-4"], 1e-9),
    (["-scene", "fig9", "-dynamics", "-preload", "-ts_max_time", "6e-4"], 1e-2),
    (["-scene", "full", "-particles", "101", "-dynamics", "-preload", "-Fy", "0", "-pulse", "v",
      "-ts_max_time", "3e-4"], 1.0),
])
def test_natural_transverse_runs_use_the_consistent_law_and_say_so(args, tol, tmp_path):
    """The issue's runs with the preset's printed law and transverse motion: no validity refusal,
    one line on stdout naming the flutter's growth rate, the law used and why in the results."""
    out = tmp_path / "r.h5"
    p = _run(*args, "-output", str(out))
    assert p.returncode == 0, p.stderr
    note = [ln for ln in p.stdout.splitlines() if "flutter" in ln]
    assert len(note) == 1 and "1/tau" in note[0] and "consistent" in note[0], p.stdout
    with h5py.File(out) as h:
        import json

        par = json.loads(h.attrs["parameters"])
        assert par["contact_moment"] == "consistent" and par["contact_moment_requested"].startswith("seed")
        assert "flutter" in par["contact_moment_reason"] and par["flutter_rate"] > 1e6
        bal, T, W = h["energy/balance"][()], h["energy/kinetic"][()], h["energy/external_work"][()]
        X = h["energy/potential_excess"][()]
        e_in = max(T[0] + X[0], np.max(np.abs(W)))
        assert np.all(np.isfinite(bal)) and np.max(np.abs(bal)) <= tol * e_in


def test_partial_transverse_pulse_keeps_its_energy():
    """`-scene partial -dynamics -preload -pulse v -Fy 0` (issue 20, item 7): the balance reached
    10^3 times the energy put in with the printed law (kinetic energy 5.2 J from a 1e-4 J
    packet); with the consistent law the packet's energy stays within the exchange of the
    partial scene's non-conservative element (the printed θ equation, q̄_v ≠ q̄_θ: 11 % measured)."""
    from mpdem_petsc import solve

    with pytest.warns(UserWarning, match="flutter"):
        res = solve("partial", dynamics=True, preload=True, pulse="v", Fy=0.0, quiet=True,
                    petsc={"ts_max_time": 2e-4})
    rr = res.runs[0]
    assert res.parameters["contact_moment"] == "consistent"
    e_in = rr.energy("kinetic")[0] + rr.energy("potential_excess")[0]
    wave = rr.energy("kinetic") + rr.energy("potential_excess")
    assert np.max(np.abs(wave - wave[0])) <= 0.2 * e_in


def test_axial_dynamics_keep_the_printed_law():
    """Pure axial motion (no Fy, a u pulse) never leaves the axial subspace: the printed law
    stays, with no note."""
    import warnings

    from mpdem_petsc import solve

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = solve("string", dynamics=True, preload=True, pulse="u", Fy=0.0, quiet=True,
                    petsc={"ts_max_steps": 5})
    assert res.parameters["contact_moment"] == "seed" and "contact_moment_reason" not in res.parameters


def test_typed_printed_law_is_refused_in_transverse_dynamics(tmp_path):
    """-contact_moment seed typed (command line, API keyword, the user's scene file) with
    transverse motion: one line naming the flutter, its growth rate and the remedy, exit 2."""
    from mpdem_petsc import SceneError, solve

    p = _run("-scene", "string", "-dynamics", "-preload", "-contact_moment", "seed")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "flutter" in lines[0] and "1/tau = 1.34e+07 1/s" in lines[0]
    assert "-contact_moment consistent" in lines[0] and "e-folding" in lines[0]
    with pytest.raises(SceneError, match=r"argument: contact_moment = 'seed' .*flutter.*-contact_moment consistent"):
        solve("string", dynamics=True, preload=True, contact_moment="seed", pulse="theta", Fy=0.0)
    own = tmp_path / "mine.toml"
    own.write_text('model = "full"\n[de]\ncontact_moment = "seed"\n')
    p = _run("-scene_file", str(own), "-dynamics", "-preload", "-Fy", "0", "-pulse", "v")
    assert p.returncode == 2 and "mine.toml: [de] contact_moment" in p.stderr and "flutter" in p.stderr
    # the same file without the key: the preset's law, replaced
    own.write_text('model = "full"\n[de]\nparticles = 21\n')
    p = _run("-scene_file", str(own), "-dynamics", "-preload", "-Fy", "0", "-pulse", "v", "-ts_max_steps", "3")
    assert p.returncode == 0 and "uses contact_moment = consistent" in p.stdout, p.stderr


def test_statics_do_not_look_at_the_flutter():
    """A static run with the typed printed law is the static run (no dynamics, no verdict)."""
    from mpdem_petsc import solve

    a = solve("string", contact_moment="seed", load_steps=2).runs[0].particles_q[-1]
    b = solve("string", load_steps=2).runs[0].particles_q[-1]
    assert np.array_equal(a, b)


def test_energy_growth_stops_the_run_whatever_the_validity_flag():
    """The issue's run (the preset's printed law, a v packet, Δt = 5e-8 s that resolves the
    flutter, -allow_large_deformation): main ended it with exit 0 and 3e28 J of kinetic energy
    after 5 µs; now it runs the consistent law and its balance closes.  The printed law kept
    with -allow_flutter at ρ∞ = 1 (no numerical damping): the energy grows as e^{2t/τ}; the run
    stops with exit 3 naming the growing motion, -allow_large_deformation or not."""
    import re

    base = ["-scene", "string", "-particles", "101", "-dynamics", "-preload", "-Fy", "0", "-pulse", "v",
            "-pulse_amplitude", "1e-3", "-ts_time_step", "5e-8", "-ts_max_time", "5e-6"]
    p = _run(*base, "-allow_large_deformation")
    assert p.returncode == 0, p.stderr
    T, bal = (float(x) for x in re.search(r"kinetic (\S+) J.*balance T\+U\+D-W (\S+) J", p.stdout).groups())
    assert T < 1e-7 and abs(bal) < 1e-9  # the packet's 1.5e-8 J; main: 3e28 J
    args = base + ["-contact_moment", "seed", "-allow_flutter"]
    for extra in ([], ["-allow_large_deformation"]):
        p = _run(*args, *extra)
        assert p.returncode == 3, (p.returncode, p.stderr)
        assert "the motion is growing" in p.stderr and "tolerance 10" in p.stderr
        note = [ln for ln in p.stdout.splitlines() if ln.startswith("allow_flutter")]
        assert len(note) == 1 and "not damped" in note[0]


def test_allow_flutter_relaxation_says_why_it_converges():
    """-allow_flutter with ρ∞ = 0.5 and a large step (the relaxation of fig9 in docs/guide/dynamics.md): the
    fluttering modes are multiplied by < 1 per step (the integrator's own amplification), the
    note says so, and the relaxation ends at the printed law's static answer."""
    from mpdem_petsc import solve

    static = solve("fig9", load_steps=4).runs[0]
    with pytest.warns(UserWarning, match=r"at most 0\.\d+ per step \(< 1\): they are damped"):
        res = solve("fig9", dynamics=True, preload=True, load_steps=4, damping=1000.0, relax_tol=1e-8,
                    load_history="ramp", load_time=1e-3, allow_flutter=True, quiet=True,
                    petsc={"ts_time_step": 1e-4, "ts_max_time": 0.2, "ts_alpha_radius": 0.5})
    rr = res.runs[0]
    assert res.parameters["contact_moment"] == "seed" and res.parameters["flutter_step_amplification"] < 1
    assert rr.stop_reason.startswith("relaxed")
    assert np.max(np.abs(rr.particles_q[-1] - static.particles_q[-1])) <= 1e-6 * np.max(np.abs(static.particles_q[-1]))


def test_string_step_load_without_preload_names_cause_and_remedy():
    """`-scene string -dynamics`: the preset's Fy as a step on a chain with no overlap (no
    tangential stiffness) fails (exit 3): the message names the cause and -preload /
    -load_history ramp."""
    p = _run("-scene", "string", "-dynamics", "-ts_max_steps", "20")
    assert p.returncode == 3, p.stderr
    assert "no tangential stiffness" in p.stderr and "-preload" in p.stderr and "-load_history ramp" in p.stderr


def test_step_load_overshoot_refusal_names_cause_and_remedy():
    """A step Fx without -preload whose static overlap is inside the bound but whose dynamic
    overshoot is not: the refusal (exit 2) says so and names -preload and -load_history ramp."""
    p = _run("-scene", "string", "-dynamics", "-Fx", "2.5e4", "-Fy", "0", "-ts_max_time", "1e-4")
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()
    assert len(line) == 1 and "overlap/radius" in line[0] and "overshoots" in line[0]
    assert "-preload" in line[0] and "-load_history ramp" in line[0] and "static overlap/radius" in line[0]


def test_partial_swing_is_the_model_and_is_said():
    """The partial scene's v packet swings its balance by about 8 % of the energy put in: the
    printed element's θ equation and q̄_v ≠ q̄_θ make the FE rows non-conservative.  The same run
    with the symmetric element and equal v/θ weights (q̄, q̂) is conservative and must close its
    balance to round-off of the trapezoidal rule (a conservation law, not the code's own
    numbers); the non-conservative run says so in its summary note and results file."""
    from mpdem_petsc import solve

    kw = dict(dynamics=True, preload=True, pulse="v", Fy=0.0, quiet=True, petsc={"ts_max_time": 2e-4})
    with pytest.warns(UserWarning, match="flutter"):
        printed = solve("partial", **kw).runs[0]
    with pytest.warns(UserWarning, match="flutter"):
        sym = solve("partial", beam_form="symmetric", qbar=(0.0195, 1.0, 1.0), qhat=(0.5, 0.5, 0.5), **kw).runs[0]
    for rr, tol in ((printed, None), (sym, 1e-7)):
        e_in = rr.energy("kinetic")[0] + rr.energy("potential_excess")[0]
        swing = np.max(np.abs(rr.balance)) / e_in
        if tol is None:
            assert swing > 1e-3 and "not conservative" in rr.balance_note
        else:
            assert swing <= tol and rr.balance_note == ""


def test_massless_spheres_still_get_the_consistent_law():
    """r̂ = 1 on the full overlap: every sphere hands its kinetic energy to the rod, so no periodic
    cell has a mass and no growth rate is defined; the printed law's tangent is still not
    symmetric (its antisymmetric part, checked here with the test's own tangent, is not zero),
    so a dynamic transverse run replaces it, and a typed seed is refused."""
    from mpdem_petsc import SceneError, solve
    K, _ = _tangent("seed", "seed")
    assert np.max(np.abs(K - K.T)) > 1e-3 * np.max(np.abs(K))
    with pytest.warns(UserWarning, match="not conservative.*r-hat = 1"):
        res = solve("fig9", dynamics=True, preload=True, rhat=1.0, quiet=True, petsc={"ts_max_steps": 3})
    assert res.parameters["contact_moment"] == "consistent"
    with pytest.raises(SceneError, match=r"contact_moment = 'seed' is refused.*r-hat = 1"):
        solve("fig9", dynamics=True, preload=True, rhat=1.0, contact_moment="seed", quiet=True)
