"""The strongly nonlinear pulse (issue 24's truth): the independent Hertz chain of
`tests/solitary_chain.py` against Nesterenko's closed forms, its energy, and the project's string
against it (docs/theory/solitary.md; the long run is bench/solitary.py, bench/SOLITARY.md).

Tolerances and their sources:
  * the speed-amplitude law: V ∝ ξ_m^{1/4} is exact for the discrete chain (f ∝ δ^{3/2} is
    homogeneous: u → λu, t → λ^{-1/4}t maps solutions to solutions); at a fixed step the fitted
    exponent differs by the integrator's error, ≤ 1e-3 here;
  * the long-wave formula's constant: the discrete wave, five diameters wide, is faster than the
    long-wave one; the excess measured is +1.24 % without preload (the first test; it changes
    by 1.5e-5 from Δt = 2 µs to 0.5 µs), +0.70 % for the bench's wave (bench/SOLITARY.md),
    and it vanishes as ξ_m/ξ0 → 1 (the weakly nonlinear, wide, KdV wave); asserted: 0 ≤ excess
    ≤ 1.5 %, growing with the amplitude ratio;
  * the energy: velocity Verlet's energy error is second order; bounded by (ω_max Δt)²/4 of the
    pulse's energy (a harmonic oscillator's relative energy oscillation under velocity Verlet,
    ω_max = 2√(f'(δ_peak)/m) the highest frequency of the chain at the wave's peak);
  * the project's string: the same initial state (to the project's quadrature of the packet's
    displacement, 1e-8 of it; the velocities exactly); its difference from the chain is
    the two second-order integrators' (trapezoidal against Verlet): it falls ×4 when Δt halves,
    and its Richardson extrapolation to Δt = 0 is below a tenth of it.
"""

import sys

import numpy as np
import pytest

from solitary_chain import STRING_MATERIAL, HertzChain, nesterenko_speed, run, settled_wave

DT = 1e-6


def _settled(ch, u, v, dt, stations, travel):
    """Run until the wave has passed the last station by a few spacings; measure it."""
    guess = max(ch.sound_speed, nesterenko_speed(ch.c, 2e-4 * (max(v) / 0.1) ** 0.8))
    rec = run(ch, u, v, dt, (stations[-1] + travel) * ch.d / guess, stations, energy_every=1)
    return rec, settled_wave(rec, stations, ch.d, baseline_dn=ch.delta0)


def test_uncompressed_chain_speed_amplitude_law_and_width():
    """Impacts of 0.02, 0.1, 0.5 m/s on sphere 1 of a 300-sphere uncompressed chain: the wave
    that forms has a steady amplitude, V_s ∝ ξ_m^{1/4} (∝ F_m^{1/6}) with the constant of
    Nesterenko's (2/√5)c to the discrete excess, about five diameters wide."""
    ch = HertzChain.from_material(300, **STRING_MATERIAL)
    st = np.arange(100, 201, 10)
    V, xi, Fm, width = [], [], [], []
    for v0 in (0.02, 0.1, 0.5):
        rec, w = _settled(ch, *ch.impact(v0), DT, st, 40)
        assert np.std(w["peak_dn"]) <= 1e-4 * np.mean(w["peak_dn"])  # settled: one steady solitary wave
        V.append(w["speed"])
        xi.append(np.mean(w["peak_dn"]) / ch.d)
        Fm.append(ch.A * np.mean(w["peak_dn"]) ** 1.5)
        u = rec.extra["u"]
        dn = u[:-1] - u[1:]
        width.append(int(np.sum(dn > 1e-3 * dn.max())))
    V, xi, Fm = map(np.asarray, (V, xi, Fm))
    p_xi = np.polyfit(np.log(xi), np.log(V), 1)[0]
    p_F = np.polyfit(np.log(Fm), np.log(V), 1)[0]
    ratio = V / nesterenko_speed(ch.c, xi)
    print(f"\nV {V} m/s, xi_m {xi}, exponents {p_xi:.5f} (1/4) {p_F:.5f} (1/6), V/V_N {ratio}, width {width}",
          file=sys.stderr)
    assert p_xi == pytest.approx(0.25, abs=1e-3) and p_F == pytest.approx(1 / 6, abs=1e-3)
    assert np.all(ratio > 1.0) and np.all(ratio < 1.015)
    # the compressed contacts (overlap > 1e-3 of the peak) at the end: the long-wave support is
    # 5πd/√10 = 4.97 d (cos⁴ above 1e-3 on 89 % of it)
    assert all(4 <= n <= 6 for n in width)


def test_long_wave_profile_settles_into_the_same_discrete_wave():
    """Nesterenko's long-wave wave (ξ_m = 2e-4) as the initial state of the uncompressed chain:
    close to the discrete wave, it keeps most of its energy in one steady leading wave, whose
    V_s/ξ_m^{1/4} is the impact-made wave's (the discrete solitary waves are one family up to
    the exact scaling: the same constant, to the step's error: it changes by 3e-6 from Δt = 1 µs
    to 0.5 µs; asserted 2e-5)."""
    ch = HertzChain.from_material(320, **STRING_MATERIAL)  # (the run ends before the wave meets the end)
    st = np.arange(100, 201, 10)
    ratios = []
    for u, v in (ch.solitary_state(2e-4, 20 * ch.d), ch.impact(0.1)):
        rec, w = _settled(ch, u, v, DT, st, 10)
        assert np.std(w["peak_dn"]) <= 1e-4 * np.mean(w["peak_dn"])
        ratios.append(w["speed"] / nesterenko_speed(ch.c, np.mean(w["peak_dn"]) / ch.d))
        if len(ratios) == 1:
            uu, vv = rec.extra["u"], rec.extra["v"]
            k = int(np.argmax(vv))
            dn = np.maximum(uu[:-1] - uu[1:], 0.0)
            e = 0.5 * ch.m * vv**2
            e[:-1] += 0.4 * ch.A * dn**2.5
            share = e[k - 10: k + 10].sum() / rec.energy_scale
    print(f"\nlong-wave start: {share:.4f} of the energy in the leading wave; V/V_N {ratios}", file=sys.stderr)
    assert share > 0.95
    assert ratios[0] == pytest.approx(ratios[1], abs=2e-5)


def test_precompressed_chain_follows_nesterenko_with_the_discrete_excess():
    """The same chain under a held preload F0 = 0.1 N (ξ0 = 2.1e-5, c0 = 233 m/s): impacts of
    0.01, 0.1, 1 m/s make waves of F_m/F0 ≈ 2, 30, 500; each travels at the precompressed
    long-wave speed V_s(ξ_m, ξ0) to a discrete excess that grows from ~0 (the wide,
    weakly nonlinear wave) toward the uncompressed +1.24 %, and is faster than sound."""
    ch = HertzChain.from_material(400, F0=0.1, **STRING_MATERIAL)
    st = np.arange(150, 301, 10)
    ex, fr = [], []
    for v0 in (0.01, 0.1, 1.0):
        _, w = _settled(ch, *ch.impact(v0), DT * (0.1 / v0) ** 0.2, st, 30)
        xi_m = (np.mean(w["peak_dn"]) + ch.delta0) / ch.d
        ex.append(w["speed"] / nesterenko_speed(ch.c, xi_m, ch.delta0 / ch.d) - 1.0)
        fr.append((xi_m * ch.d / ch.delta0) ** 1.5)
        assert w["speed"] > ch.sound_speed
    print(f"\nF_m/F0 {np.round(fr, 2)}, excess over the long-wave speed {ex}", file=sys.stderr)
    assert fr[0] < 3 and fr[2] > 300
    assert 0.0 <= ex[0] < ex[1] < ex[2] < 0.015
    assert ex[0] < 2e-3  # nearly the KdV limit: the long-wave speed is exact there


def test_energy_drift_is_second_order_and_bounded():
    """Velocity Verlet on the preloaded chain struck at 0.1 m/s: max |H(t) - H(0)| over every
    step, relative to the pulse's energy, below (ω_max Δt)²/4 and ×4 smaller at half the step."""
    ch = HertzChain.from_material(200, F0=0.1, **STRING_MATERIAL)
    drift, peak = [], 0.0
    for dt in (2 * DT, DT):
        rec = run(ch, *ch.impact(0.1), dt, 150 * ch.d / 320, [100], energy_every=1)
        drift.append(rec.energy_drift / rec.energy_scale)
        peak = max(peak, float(np.max(rec.dn)))
    w_max = 2.0 * np.sqrt(1.5 * ch.A * np.sqrt(peak) / ch.m)
    print(f"\nenergy drift {drift} of the pulse's energy; bound {(w_max * DT) ** 2 / 4:.2e} at dt {DT}",
          file=sys.stderr)
    assert drift[1] <= (w_max * DT) ** 2 / 4
    assert drift[0] / drift[1] == pytest.approx(4.0, rel=0.1)


@pytest.fixture(scope="module")
def string_runs():
    """The project's string (Python API, as `python -m mpdem_petsc -scene string -dynamics
    -preload -Fx 0.1 -Fy 0 -pulse u -pulse_amplitude 0.1 -pulse_center 0 -pulse_width 0.003
    -ts_time_step dt -output_every 1`) at two steps; the pulse, σ = 0.3 d on sphere 1, is an
    impact of 0.1 m/s (sphere 2 gets 4e-3 of it) with the long-wave displacement."""
    from test_dynamics import dyn

    out = {}
    for dt in (2 * DT, DT):
        res = dyn("string", petsc={"ts_time_step": dt, "ts_max_time": 75 * 0.01 / 322}, particles=100, preload=True,
                  Fx=0.1, Fy=0.0, pulse="u", pulse_amplitude=0.1, pulse_center=0.0, pulse_width=0.003,
                  output_every=1)
        rr = res.runs[0]
        out[dt] = (rr.time, rr.particles_q[:, :, 0], rr.particles_v[:, :, 0])
    return out


def test_project_string_agrees_with_the_independent_chain(string_runs):
    """Stations 30 ... 70 of 100 spheres: the arrival times, peak overlaps and peak velocities of
    the string and of the chain (same step, same sampling) differ by the integrators' errors
    only; at Δt = 1 µs within 1e-3 (a tenth of the issue's 1 % goal for the moving window)."""
    ch = HertzChain.from_material(100, F0=0.1, **STRING_MATERIAL)
    st = np.arange(30, 71, 10)
    u0, v0 = ch.gaussian_pulse(0.1, 0.003, 0.0)
    diffs = {}
    for dt, (t, q, v) in string_runs.items():
        # the same state: the displacement to the project's quadrature of ∫g (trapezoidal, 8001
        # points over ±10σ: ~1e-8 of the pulse's displacement), the velocities to round-off
        pulse = u0 - ch.static_state()[0]
        assert np.max(np.abs(q[0] - u0)) <= 1e-7 * np.max(np.abs(pulse)) and np.max(np.abs(v[0] - v0)) <= 1e-15

        class Rec:
            pass

        pr = Rec()
        pr.t, pr.v, pr.dn = t, v[:, st], q[:, st] - q[:, st + 1]
        wp = settled_wave(pr, st, ch.d, baseline_dn=ch.delta0)
        wc = settled_wave(run(ch, u0, v0, dt, t[-1], st, energy_every=0), st, ch.d, baseline_dn=ch.delta0)
        diffs[dt] = np.concatenate([(wp["arrival"] - wc["arrival"]) / wc["arrival"][-1],
                                    wp["peak_dn"] / wc["peak_dn"] - 1.0, wp["peak_v"] / wc["peak_v"] - 1.0])
    d1, d2 = diffs[2 * DT], diffs[DT]
    rich = (4.0 * d2 - d1) / 3.0
    print(f"\nstring - chain (arrival/travel, peak overlap, peak velocity): dt 2e-6 {np.max(np.abs(d1)):.2e}, "
          f"1e-6 {np.max(np.abs(d2)):.2e}, extrapolated {np.max(np.abs(rich)):.2e}", file=sys.stderr)
    assert np.max(np.abs(d2)) <= 1e-3
    assert np.max(np.abs(d2)) <= 0.3 * np.max(np.abs(d1))
    assert np.max(np.abs(rich)) <= 0.1 * np.max(np.abs(d1))
