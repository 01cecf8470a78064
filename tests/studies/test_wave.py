"""The wave scene (issue 15): the rod calibrated to the chain, the mass partition at the
region bounds, the sharp-interface baseline against its closed form, the measured reflection
of an axial packet through the overlap, the transverse packet's direction, bad input."""

import os
import subprocess
import sys

import numpy as np
import pytest

from mpdem_petsc.model.chain import rod_moduli, timoshenko_omega
from mpdem_petsc.system.mass import mass_model
from mpdem_petsc.scene.runs import build_runs, section_of
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.studies.sharp import closed_form_reflection, rod_bands, run_sharp
from mpdem_petsc.scene.wave import law_of_wave
from mpdem_petsc.studies.waves import run_wave
from mpdem_petsc.model.chain import chain_at_preload

ENV = dict(os.environ, PYTHONPATH=os.getcwd())


def scene(**kw):
    return resolve("wave", dict(quiet=True, **kw), where="argument")


def test_calibrated_rod_carries_the_chains_long_waves():
    """ρA = m/d, ρ(I + Aj) = I_p/d, the rod's axial speed is c₀ = d√(k_n/m) exactly, and its
    Timoshenko lower branch (driving's quartic) meets the chain's transverse/rotation branch
    (wavepacket's quartic) at long waves: λ = 1000 d to 1e-4, λ = 100 d to 1e-2."""
    p = scene()
    chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
    sec = section_of(p)
    from mpdem_petsc.model.inertia import micro_inertia

    assert p["fe_rho"] * sec.area == pytest.approx(chain.m / chain.d, rel=1e-13)
    assert p["fe_rho"] * (sec.inertia + sec.area * micro_inertia(sec)) == pytest.approx(chain.Ip / chain.d, rel=1e-12)
    Eu, G, Eb, r2 = rod_moduli(sec, p["qbar"])
    assert np.sqrt(Eu / p["fe_rho"]) == pytest.approx(chain.long_wave_speed("u"), rel=1e-13)
    assert G * sec.area == pytest.approx(chain.kt * chain.d, rel=1e-13)  # κGA = k_t d
    assert Eb * sec.area * r2 == pytest.approx(chain.kr * chain.d, rel=1e-13)  # EI = k_r d
    for lam, tol in ((1000, 1e-4), (100, 1e-2)):
        k = 2 * np.pi / (lam * chain.d)
        w_rod = timoshenko_omega(Eb, G, p["fe_rho"], r2, k)[0]
        assert w_rod == pytest.approx(float(chain.omega("v", k)), rel=tol)
    # the B-tilde element is full of ghosts: no volume left for q-tilde
    lay = build_runs(p)[0].layout
    assert np.all(lay.qtilde == 0.0)


@pytest.mark.parametrize("fe_mass", ["lumped", "consistent"])
def test_homogenised_mass_is_the_calibrated_rods_in_the_wave_scene(fe_mass):
    """The rod carries the chain's line density and every overlap element holds 4 spheres' worth
    of volume (volume split): ⟨m^e⟩, the spheres' mass spread over the element (eq. 112,
    docs/design/decisions/mass.md MA-4 to MA-8), is the rod's own m^e there to round-off, so the scene's masses
    and numbers are those it had when ⟨m^e⟩ was read as m^e."""
    from mpdem_petsc.model.inertia import element_mass, sphere_mass
    from mpdem_petsc.system.mass import homogenized_mass
    from mpdem_petsc.model.regions import R_BAR

    p = scene(hat_elements=2)
    lay = build_runs(p)[0].layout
    m, Ip = sphere_mass(p["de_radius"], p["de_rho"])
    hom = homogenized_mass(lay, m, Ip, fe_mass == "lumped")
    own = element_mass(section_of(p), lay.h, p["fe_rho"], fe_mass == "lumped")
    ov = lay.element_region != R_BAR
    assert np.count_nonzero(ov) == 3 and not np.any(hom[~ov])
    assert np.allclose(hom[ov], own[ov], rtol=1e-12, atol=0)


@pytest.mark.parametrize("rhat", [0.0, 0.5, 1.0])
def test_volume_split_counts_every_half_sphere_once(rhat):
    """The partition's total mass is the string's (N - ½ spheres: the last one's right half is
    the rod's) plus the rod beyond the last sphere's centre, exactly with -mass_split volume;
    by centroids it is off by m/2 for every r̂ (the sphere on tilde_end counted whole, as a
    ghost and in ⟨m^e⟩, under the B̄ rod's half cell; the one on mesh_start is whole either
    way: what its weight 1 - r̂ loses, ⟨m^e⟩ of the first element gets)."""
    p = scene(rhat=rhat)
    chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
    xN = (p["particles"] - 1) * chain.d
    want = (p["particles"] - 0.5) * chain.m + chain.m / chain.d * (p["mesh_end"] - xN)
    for split, off in (("volume", 0.0), ("centroid", 0.5 * chain.m)):
        lay = build_runs(dict(p, mass_split=split))[0].layout
        mm = mass_model(lay, p["de_radius"], p["de_rho"], section_of(p), p["fe_rho"], rhat, lumped=True)
        assert mm.total()["u"] - want == pytest.approx(off, abs=1e-12 * want)
        if split == "volume":
            w = mm.particle[:, 0] / chain.m
            on_start = np.isclose(lay.xp, p["mesh_start"])
            assert w[on_start] == pytest.approx(1 - rhat / 2) and w[-1] == pytest.approx((1 - rhat) / 2)


@pytest.mark.parametrize("lam_h, rtol", [(4, 2e-2), (10, 1e-6)])
def test_sharp_interface_baseline_matches_its_closed_form(lam_h, rtol):
    """String joined at a node to the lumped rod (linear, trapezoidal rule): the reflected
    fraction of the packet equals the closed form R = (cos(pd/2) - cos(qh/2))/(cos(pd/2) +
    cos(qh/2)) averaged over the packet's spectrum; energy conserved to round-off.  The
    issue's (kh)²/16 estimate: right at λ/h = 10, a factor 3 low at λ/h = 4."""
    p = scene(wavelength_h=lam_h)
    r = run_sharp(p)
    cf = closed_form_reflection(p)
    assert abs(r["balance"]) < 1e-12
    assert r["reflected"] == pytest.approx(cf["packet"], rel=rtol)
    assert cf["small_kh"] == pytest.approx(cf["carrier"], rel=0.03 if lam_h == 10 else 0.6)


def test_rod_bands_end_where_the_elements_cut_off():
    """The calibrated rod's axial band ends at 2c/h lumped and 2√3 c/h consistent (linear
    elements, c = d√(k_n/m)); the transverse lumped rod has a stop band above its first."""
    p = scene()
    w = p["wave"]
    c_over_h = 2 * p["de_radius"] * np.sqrt(w["kn"] / w["sphere_mass"]) / w["h"]
    assert rod_bands(p, "u")[0][1] == pytest.approx(2 * c_over_h, rel=1e-9)
    assert rod_bands(dict(p, fe_mass="consistent"), "u")[0][1] == pytest.approx(2 * np.sqrt(3) * c_over_h, rel=1e-9)
    (_, top), (bottom, _) = rod_bands(scene(pulse="v"), "v")[:2]
    assert bottom > 1.1 * top


def test_axial_packet_through_the_overlap():
    """λ/h = 10, axial, ≥ 400 spheres, the preset's setting (q̂ = 0, r̂ = ½, B̂ of 1, volume
    split): the energies close (E_refl + E_trans + E_rest = E_inc to the integrator's
    accuracy), the reflection is measured on a plateau with nothing else arriving (the truth
    run has no energy left of x_m), and it is below the sharp-interface baseline; the
    transmitted wave lags the truth's by the rod's phase lag D(q/k - 1)."""
    m, res = run_wave()
    p = res.parameters
    assert p["particles"] >= 400 and p["wave"]["wavelength_h"] == 10
    assert m.start_in_de > 1 - 1e-7
    assert abs(m.balance) < 1e-7
    assert (m.E_refl + m.E_trans + m.E_rest - m.E_inc) / m.E_inc == pytest.approx(m.balance, abs=1e-15)
    assert m.plateau < 1e-3 * m.reflected and abs(m.leakage) < 1e-6
    base = run_sharp(p)["reflected"]
    assert base == pytest.approx(closed_form_reflection(p)["packet"], rel=1e-6)
    assert 0 < m.reflected < base, (m.reflected, base)
    # the transmitted wave's shape: the rod's carrier lags by D(q/k - 1), D its travel in B-bar
    c = res.run("wave")
    nodes = c.layout.nodes
    fe_v = c.frames[-1].v[c.nP :: 4][: nodes.size]
    bar = nodes > p["tilde_end"]
    D = np.sum(nodes[bar] * fe_v[bar] ** 2) / np.sum(fe_v[bar] ** 2) - p["tilde_end"]
    d, h, k = 2 * p["de_radius"], p["wave"]["h"], 2 * np.pi / p["pulse_wavelength"]
    q = 2 / h * np.arcsin(h / d * np.sin(k * d / 2))
    assert -m.shift == pytest.approx(D * (q / k - 1), rel=0.3)
    assert m.l2_shifted < 0.5 * m.l2


def test_transverse_packet_travels_right_only():
    """The v packet carries the rotation of the lower branch's Bloch wave: on the string alone
    nothing is left behind x_m when the window closes, and the energy is conserved."""
    m, _ = run_wave(pulse="v", wave_runs="truth")
    assert abs(m.leakage) < 1e-6 and abs(m.balance) < 1e-7


@pytest.mark.parametrize("kw, words", [
    (dict(wavelength_h=0.5), "wavelength_h: the wavelength 0.02 m (lambda/h = 0.5) is too short for the mesh"),
    (dict(pulse_wavelength=0.03), "pulse_wavelength: the wavelength 0.03 m"),
    (dict(pulse_center=0.5), "pulse_center = 0.5 m puts the packet"),
    (dict(Fx=0.0), "Fx = 0 N: the wave scene needs an axial preload F0"),
    (dict(Fx=-10.0), "Fx = -10 N: the wave scene needs an axial preload F0"),
    (dict(preload=False), "preload = false"),
    (dict(dynamics=False), "dynamics = false"),
    (dict(pulse="theta"), "allowed: u or v"),
    (dict(pulse_amplitude=0.0), "pulse_amplitude = 0 m/s"),
    (dict(particles=300), "particles = 300 is too short a string"),
])
def test_bad_input_is_named(kw, words):
    with pytest.raises(SceneError) as err:
        scene(**kw)
    assert words in str(err.value) and "allowed" in str(err.value)


def test_bad_input_exits_2_with_one_line():
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "wave", "-Fx", "0"], capture_output=True,
                       text=True, env=ENV, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "Fx = 0 N" in p.stderr and "allowed: Fx > 0" in p.stderr


@pytest.mark.parametrize("lam_h", [3, 20])
def test_settings_share_the_string_and_the_window(lam_h):
    """B̂ of 1, 2 or 4 elements: the same B^DE, mesh, packet and t_m (one truth run serves
    them all), at least 400 spheres."""
    ps = [scene(wavelength_h=lam_h, hat_elements=nh) for nh in (1, 2, 4)]
    for p in ps:
        assert p["particles"] >= 400
        for k in ("mesh_start", "mesh_end", "pulse_center", "pulse_width"):
            assert p[k] == ps[0][k], k
        assert p["wave"]["t_measure"] == ps[0]["wave"]["t_measure"] and p["wave"]["dt"] == ps[0]["wave"]["dt"]
