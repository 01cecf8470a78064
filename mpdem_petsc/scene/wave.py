"""The wave scene (issue 15): a long preloaded string that passes a wave packet through the
overlap into the continuum.  Resolving it sets the rod, the region bounds, the packet and
the measurement time from the string and its preload (`resolve_wave`, called by
`scene.resolve.resolve`); pure arithmetic, no PETSc.

Along x (d = 2R the spacing, h = n d the element, n = ``element_spheres``):

    B^DE  [0, x_m)                spheres only; the packet starts here, inside [x_c ± 4σ]
    B̂     [x_m, x_m + n̂ h]        ``hat_elements`` n̂ elements, free spheres, prescribed nodes
    B̃     (.., x_m + (n̂ + 1) h]   one element of ghosts; the last sphere sits on its right node
    B̄     .. x_end (clamped)      the rod only, long enough that the transmitted wave's front
                                  does not reach the clamp before the measurement

Every node lies on a sphere centre (as in the report's layouts, `scene.geometry.partial`); the B̃
element is filled with ghosts, so q̃ = r̃ = 0 with the calibrated section (below).

The rod calibrated to the chain (`studies.calibration`; the chain linearised at the preload,
`model.chain.Chain`): per unit length the continuum has the chain's mass, rotary inertia and
long-wave stiffnesses,

    ρA = m/d,  ρ(I + A j) = I_p/d,  EA = k_n d,  κGA = k_t d,  EI = k_r d.

We take ρ_FE = ρ_DE, so A = (4/3)πR³/d = (2/3)πR² (the spheres' volume per length: a B̃
element full of ghosts has q̃ = 0), ν and κ/μ the spheres' ν and 0.1, the shear modulus of
the v and θ equations (μ + κ)A = k_t d (``beam_form = symmetric``: the classical Timoshenko
rod, conservative), the axial stiffness through the row factor q̄_u(λ + 2μ + κ)A = k_n d
(q̄_v = q̄_θ = 1), the bending stiffness (λ+2μ+κ)I + γA = k_r d through γ, and the micro-
inertia j = ℓ²/10 (`system.mass`) from the rotary inertia: ℓ² = 10(I_p/(ρd) - I)/A = (7/3)R².

The measurement window (`geometry`): the packet's tail x_c - 4σ must have crossed the
overlap and the reflection of its last part come back to x_m, t_m = 1.05 (x_t + L - x_c + 4σ)
/c_g with c_g the chain's group velocity at the carrier and L the overlap's length (room for
B̂ of up to 4 elements, so that the table's settings share one string, one t_m and one truth
run); meanwhile the first reflection, at the chain's largest group velocity, must not reach
the free end x = 0: with the packet centred 5σ before x_m, x_m ≥ ρ(2L + 9σ) - σ + d with
ρ = 1.05·1.02 c_max/c_g.  The time step is
the smaller of half the transit time of a sphere spacing and 0.2/ω(k₀): the trapezoidal rule
then has a relative phase error (ωΔt)²/12 below 0.4 % at the carrier, and it maps each
frequency of the linear system to another without changing the modes, so it does not alter
the reflected fraction, only the window's timing (which the margins absorb).
"""

from __future__ import annotations

import math
import sys

from mpdem_petsc.errors import SceneError
from mpdem_petsc.model.chain import Chain, chain_at_preload
from mpdem_petsc.model.contact import HertzMindlin

SUPPORT = 4.0  # the packet's half-width in σ (energy outside ±4σ: 1.5e-8 of it)
WINDOW = 1.05  # margin on the slowest group velocity
HAT_ROOM = 4  # the layout leaves room for B̂ of up to this many elements
KAPPA_RATIO = 0.1
MIN_PARTICLES = 400


def law_of_wave(p) -> HertzMindlin:
    return HertzMindlin(E=p["de_E"], nu=p["de_nu"], radius=p["de_radius"], B=p["de_B"],
                        radius_law=p["contact_radius"], moment_law=p["contact_moment"])


def continuum_of_chain(chain: Chain, rho: float, nu: float, where: str = "option") -> dict:
    """The rod's parameters (scene keys fe_*, qbar, beam_form) calibrated to ``chain`` (module
    docstring)."""
    d = chain.d
    A = chain.m / (rho * d)
    r = math.sqrt(A / math.pi)
    I = 0.25 * math.pi * r**4
    mu = chain.kt * d / (A * (1.0 + KAPPA_RATIO))
    E = 2.0 * mu * (1.0 + nu)
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    axial = lam + 2.0 * mu + KAPPA_RATIO * mu
    gamma = (chain.kr * d - axial * I) / A
    if not gamma > 0.0:
        raise SceneError(f"{where}: de_B: the chain's bending stiffness k_r d = {chain.kr * d:.4g} N*m^2 is below the "
                         f"calibrated rod's stretch part (lambda+2mu+kappa) I = {axial * I:.4g} N*m^2, which leaves it no "
                         "couple-stress stiffness; allowed: a larger de_B")
    ell2 = 10.0 * (chain.Ip / (rho * d) - I) / A
    ell = math.sqrt(ell2)
    return dict(fe_E=E, fe_nu=nu, fe_radius=r, fe_kappa=KAPPA_RATIO, fe_gamma=gamma / (ell2 * mu), fe_ell=ell,
                beam_form="symmetric", qbar=(chain.kn * d / (axial * A), 1.0, 1.0), fe_rho=rho)


def wavelength_of(p, h: float, d: float, given: set, where: str) -> float:
    """λ (m): ``pulse_wavelength`` when given, else ``wavelength_h`` h; at least h (λ/h < 1
    puts most of the packet beyond what the mesh can show) and four spacings (the chain's
    group velocity at λ = 4d is 0.71 c₀; at 2d it is zero)."""
    lam = p["pulse_wavelength"] if "pulse_wavelength" in given and p["pulse_wavelength"] > 0 else p["wavelength_h"] * h
    low = max(h, 4.0 * d)
    if lam < low * (1 - 1e-12) or lam > 1000.0 * h:
        name = "pulse_wavelength" if "pulse_wavelength" in given and p["pulse_wavelength"] > 0 else "wavelength_h"
        raise SceneError(f"{where}: {name}: the wavelength {lam:g} m (lambda/h = {lam / h:g}) is too short for the mesh "
                         f"and string or too long; allowed: wavelength_h in [{low / h:g}, 1000] (lambda in "
                         f"[{low:g}, {1000 * h:g}] m; h = {h:g} m, sphere spacing {d:g} m)")
    return float(lam)


def geometry(chain: Chain, kind: str, lam: float, sigma: float, n: int, n_hat: int, particles: int | None,
             center: float | None, where: str = "option") -> dict:
    """Region bounds, sizes, packet centre, measurement time and time step (module
    docstring).  ``particles``: a given string length (None: the automatic one, at least
    400, with x_m independent of n̂ so that the settings of a table share it); ``center``: a
    given packet centre (None: 5σ before x_m)."""
    d = chain.d
    h = n * d
    a = SUPPORT * sigma
    k0 = 2.0 * math.pi / lam
    cg = float(chain.group_velocity(kind, k0))
    cmax = max(chain.max_group_velocity(kind), cg)
    rho = WINDOW * 1.02 * cmax / cg
    L_ref = (max(n_hat, HAT_ROOM) + 1) * h
    L = (n_hat + 1) * h
    if rho >= 2.0:
        raise SceneError(f"{where}: wavelength_h: the chain's group velocity at lambda = {lam:g} m ({cg:.4g} m/s) is too "
                         f"far below its largest ({cmax:.4g} m/s) for a clean window; allowed: a longer wavelength")
    gap = sigma  # the packet's profile is cut at x_m, 5σ from its centre (e^{-12.5} of its peak)
    xm_min = math.ceil((rho * (2 * L_ref + 2 * a + gap) - gap + d) / d) * d
    if center is None:  # the automatic centre x_m - a - gap must leave the packet inside B^DE (issue 20)
        xm_min = max(xm_min, math.ceil((2 * a + gap) / d) * d)
    n_min = int(round(xm_min / d)) + 1 + n_hat * n + n
    if particles is not None and particles < n_min:
        raise SceneError(f"{where}: particles = {particles} is too short a string for this packet: its reflection "
                         f"would reach the free end before the transmission is complete; allowed: particles >= {n_min}")
    if particles is None:  # at least 400 spheres with one B̂ element: x_m is the same for any n̂
        xm = max(xm_min, (MIN_PARTICLES - 1 - 2 * n) * d)
    else:
        xm = (particles - 1 - (n_hat + 1) * n) * d
    N = int(round(xm / d)) + 1 + (n_hat + 1) * n
    xc = xm - a - gap if center is None else float(center)
    if not (a <= xc <= xm - a):
        raise SceneError(f"{where}: pulse_center = {xc:g} m puts the packet (+-4 sigma = +-{a:g} m) outside B^DE "
                         f"[0, {xm:g}] m; allowed: pulse_center in [{a:g}, {xm - a:g}] m")
    t_m = WINDOW * (xm + 2 * L_ref - (xc - a)) / cg
    front = 2 * xm - xc - a - 1.02 * cmax * t_m  # the first reflection's front at t_m (at x_m at (x_m - x_c - a)/c)
    if front < d:
        raise SceneError(f"{where}: pulse_center = {xc:g} m: the reflection would reach the free end x = 0 before "
                         f"the measurement; allowed: pulse_center >= {xc + (d - front) / (rho - 1.0):.6g} m")
    x_front = xc + a + 1.3 * 1.02 * cmax * t_m  # the transmitted front, with room for a faster rod
    n_mesh = int(math.ceil((max(x_front, xm + L_ref) - xm) / h)) + 2
    omega0 = float(chain.omega(kind, k0))
    dt = min(0.5 * d / cmax, 0.2 / omega0)
    return dict(particles=N, elements=n_mesh, mesh_start=xm, hat_end=xm + n_hat * h, tilde_end=xm + L,
                mesh_end=xm + n_mesh * h, pulse_center=xc, t_measure=t_m, dt=dt, group_velocity=cg,
                max_group_velocity=cmax, omega0=omega0, h=h)


def resolve_wave(p: dict, given: set, where: str = "option") -> dict:
    """The derived parameters of a wave scene ``p`` (module docstring), after its checks:
    a preload F0 = Fx > 0 and -preload, a u or v packet, a wavelength the mesh and string
    can show, a packet inside B^DE, a string long enough."""
    if not p["Fx"] >= sys.float_info.min:  # (a subnormal F0 underflows the chain's closed forms to 0)
        raise SceneError(f"{where}: Fx = {p['Fx']:g} N: the wave scene needs an axial preload F0 (the chain's "
                         "stiffness and the rod's calibration come from it); allowed: Fx > 0")
    if not (p["dynamics"] and p["preload"]):
        key = "dynamics" if not p["dynamics"] else "preload"
        raise SceneError(f"{where}: {key} = false: the wave scene integrates a packet in time from the preloaded "
                         f"string; allowed: {key} = true")
    if p["pulse_amplitude"] == 0.0:
        raise SceneError(f"{where}: pulse_amplitude = 0 m/s: the wave scene measures a packet; allowed: a nonzero "
                         "peak velocity (small: the default 0.001 m/s keeps the Hertz contacts linear to 1e-4)")
    if p["pulse"] not in ("u", "v"):
        raise SceneError(f"{where}: pulse = {p['pulse']!r}: the wave scene sends an axial or a transverse packet; "
                         "allowed: u or v")
    chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
    n, n_hat = p["element_spheres"], p["hat_elements"]
    h = n * chain.d
    lam = wavelength_of(p, h, chain.d, given, where)
    sigma = p["pulse_width"] if "pulse_width" in given and p["pulse_width"] > 0 else lam
    geo = geometry(chain, p["pulse"], lam, sigma, n, n_hat, p["particles"] if "particles" in given else None,
                   p["pulse_center"] if "pulse_center" in given else None, where)
    out = continuum_of_chain(chain, p["de_rho"], p["de_nu"], where)
    out.update({k: geo[k] for k in ("particles", "elements", "mesh_start", "hat_end", "tilde_end", "mesh_end",
                                    "pulse_center")})
    out.update(pulse_width=sigma, pulse_wavelength=lam, Fy=0.0, M=0.0)
    out["wave"] = dict(t_measure=geo["t_measure"], dt=geo["dt"], h=h, wavelength_h=lam / h,
                       group_velocity=geo["group_velocity"], max_group_velocity=geo["max_group_velocity"],
                       omega0=geo["omega0"], kn=chain.kn, kt=chain.kt, kr=chain.kr, overlap=chain.overlap,
                       sphere_mass=chain.m, sphere_inertia=chain.Ip)
    return out


__all__ = ["resolve_wave", "continuum_of_chain", "geometry", "wavelength_of", "law_of_wave", "SUPPORT", "HAT_ROOM"]
