"""The linearised string at its preload, its two lowest branches and an exact right-going
wave packet on it (the wave scene, issue 15).  Pure numpy.

Linearised about the axial preload F0 (overlap δ₀ with f_x(δ₀) = F0, eq. 60), a contact of the
glued Hertz-Mindlin law (eqs. 60-66, the consistent moment law) is three springs

    k_n = ∂f_x/∂δn = 2E₀√R₀ √δ₀,   k_t = 4μ a(δ₀)/(2-ν) (eq. 61),   k_r = B 4μ/(2-ν) R^{5/2} (eq. 66)

and a sphere carries m = ρ(4/3)πR³ and I_p = (2/5)mR² (`system.mass`).  With spacing d = 2R and
wavenumber k (s = sin(kd/2), c = cos(kd/2)) the chain's Bloch waves are

    axial (u)                ω = 2√(k_n/m) s
    transverse/rotation (v)  m I_p ω⁴ - 4[k_t I_p s² + m(R²k_t c² + k_r s²)]ω² + 16 k_t k_r s⁴ = 0,

the lower root (issue 14; `dynamic.driving.de_transverse_omega`), with the rotation of the Bloch wave
y_j = Y e^{ikjd}, ω_j = Φ e^{ikjd} fixed by the first row of the 2×2 dynamic matrix,
Φ = -i ρ(k) Y, ρ = (mω² - 4k_t s²)/(4 k_t R s c).

The packet (`bloch_packet`): the velocity profile g(x) of `dynamic.driving.pulse_profile` (Gaussian
envelope σ, carrier λ) on one field, each of its Fourier components given the displacement
and the rotation of the right-going Bloch wave of the chosen branch, u(k) = i g(k)/ω(k) for
e^{i(kx - ωt)}.  Unlike the long-wave construction of `dynamic.driving` (every component at c₀) this
leaves no left-going part: at λ = 12 d the long-wave packet sends (c₀ - c_φ)/(2c₀) ≈ 0.6 %
of its amplitude left, which would come back from the free end into the measured reflection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.inertia import micro_inertia, sphere_mass

BRANCHES = ("u", "v")


@dataclass(frozen=True)
class Chain:
    """The linearised string (module docstring): spacing d, radius R, sphere mass m and
    rotary inertia I_p, contact stiffnesses k_n, k_t (N/m) and k_r (N·m/rad); δ₀ the overlap."""

    d: float
    R: float
    m: float
    Ip: float
    kn: float
    kt: float
    kr: float
    overlap: float

    def omega(self, kind: str, k) -> np.ndarray:
        """ω(k) ≥ 0 of the axial (``u``) or the lower transverse/rotation (``v``) branch."""
        k = np.abs(np.asarray(k, dtype=float))
        if kind == "u":
            return 2.0 * np.sqrt(self.kn / self.m) * np.abs(np.sin(0.5 * k * self.d))
        return _lower_transverse(self, k)

    def rotation_ratio(self, k) -> np.ndarray:
        """ρ(k) of Φ = -i ρ Y on the lower transverse branch (module docstring); 0 where s·c
        vanishes (k = 0, kd = π), where the Bloch wave has no coupled rotation."""
        k = np.asarray(k, dtype=float)
        s, c = np.sin(0.5 * k * self.d), np.cos(0.5 * k * self.d)
        w = self.omega("v", k)
        den = 4.0 * self.kt * self.R * s * c
        ok = np.abs(den) > 1e-14 * 4.0 * self.kt * self.R
        return np.where(ok, (self.m * w * w - 4.0 * self.kt * s * s) / np.where(ok, den, 1.0), 0.0)

    def group_velocity(self, kind: str, k) -> np.ndarray:
        """dω/dk by central differences (relative step 1e-6)."""
        k = np.asarray(k, dtype=float)
        dk = 1e-6 * np.maximum(np.abs(k), 1.0 / self.d * 1e-3)
        return (self.omega(kind, k + dk) - self.omega(kind, k - dk)) / (2.0 * dk)

    def max_group_velocity(self, kind: str) -> float:
        """The largest group velocity of the branch over 0 < kd ≤ π (a fine grid)."""
        k = np.linspace(1e-4, np.pi, 4001) / self.d
        return float(np.max(self.group_velocity(kind, k)))

    def long_wave_speed(self, kind: str) -> float:
        """d√(k/m) with k = k_n (u) or k_t (v): the axial speed c₀ and the shear-wave speed
        the lower transverse branch approaches once bending no longer matters."""
        return self.d * float(np.sqrt((self.kn if kind == "u" else self.kt) / self.m))


def _lower_transverse(ch: Chain, k) -> np.ndarray:
    """The lower root of the quartic of the module docstring (a, b, c of ω⁴, ω², 1)."""
    s, c = np.sin(0.5 * k * ch.d), np.cos(0.5 * k * ch.d)
    a = ch.m * ch.Ip
    b = -4.0 * (ch.kt * ch.Ip * s**2 + ch.m * (ch.R**2 * ch.kt * c**2 + ch.kr * s**2))
    cc = 16.0 * ch.kt * ch.kr * s**4
    disc = np.sqrt(np.maximum(b * b - 4.0 * a * cc, 0.0))
    # the smaller root as 2c/(-b + √disc): no cancellation where it is small
    return np.sqrt(np.maximum(2.0 * cc / np.maximum(-b + disc, 1e-300), 0.0))


def chain_at_preload(law, rho: float, F0: float) -> Chain:
    """The `Chain` of contact law ``law`` and sphere density ``rho`` under the axial preload
    F0 > 0 (module docstring)."""
    dn0 = float(law.overlap_for_force(F0))
    kn = float(2.0 * law.E0 * np.sqrt(law.R0) * np.sqrt(dn0))
    m, Ip = sphere_mass(law.radius, rho)
    return Chain(d=2.0 * law.radius, R=law.radius, m=m, Ip=Ip, kn=kn, kt=float(law.tangential_stiffness(dn0)),
                 kr=float(law.k_roll), overlap=dn0)


def bloch_packet(chain: Chain, kind: str, x, amplitude, center, width, wavelength):
    """(displacement, velocity), each (N, 3) over (q_x, q_y, ω), of the right-going packet of
    branch ``kind`` on spheres at the equally spaced centres ``x`` (module docstring): the
    velocity of the field is g(x) itself, the rest follows from the branch."""
    x = np.asarray(x, dtype=float)
    N = x.size
    M = 1 << int(np.ceil(np.log2(max(2 * N, 8))))  # zero padding: no wrap-around
    g = pulse_profile(x, amplitude, center, width, wavelength)
    G = np.fft.rfft(g, M)
    k = 2.0 * np.pi * np.fft.rfftfreq(M, chain.d)
    w = chain.omega(kind, k)
    pos = w > 0.0
    Y = np.zeros_like(G)
    Y[pos] = 1j * G[pos] / w[pos]
    disp, vel = np.zeros((N, 3)), np.zeros((N, 3))
    comp = 0 if kind == "u" else 1
    disp[:, comp] = np.fft.irfft(Y, M)[:N]
    vel[:, comp] = g
    if kind == "v":
        Phi = -1j * chain.rotation_ratio(k) * Y
        disp[:, 2] = np.fft.irfft(Phi, M)[:N]
        vel[:, 2] = np.fft.irfft(-1j * w * Phi, M)[:N]
    return disp, vel


def spectrum_weights(chain: Chain, kind: str, x, center, width, wavelength, n: int = 0):
    """(k, w): wavenumbers of the packet's discrete spectrum and the share of its energy each
    carries (Σw = 1; a travelling Bloch wave's energy is m|V(k)|², twice its kinetic part)."""
    x = np.asarray(x, dtype=float)
    M = n or 1 << int(np.ceil(np.log2(max(8 * x.size, 8))))
    g = pulse_profile(x, 1.0, center, width, wavelength)
    G = np.fft.rfft(g, M)
    k = 2.0 * np.pi * np.fft.rfftfreq(M, chain.d)
    e = np.abs(G) ** 2
    if kind == "v":  # the rotation's kinetic energy rides along: I_p|ωΦ|² per m|ωY|²
        e = e * (1.0 + chain.Ip / chain.m * chain.rotation_ratio(k) ** 2)
    return k, e / e.sum()


__all__ = ["BRANCHES", "Chain", "chain_at_preload", "bloch_packet", "spectrum_weights", "reference_overlap",
           "impact_overlap", "peak_overlap", "de_axial_speed", "de_transverse_omega", "timoshenko_omega",
           "rod_moduli", "pulse_profile", "pulse_displacement", "pulse_profile_slope", "de_chain"]


# ---------------------------------------------------------------------- wave speeds
def reference_overlap(law, Fx: float, amplitude: float = 0.0, mass: float = 0.0) -> float:
    """The overlap that sets the contact stiffness scale: the static one under Fx, else the
    largest overlap of two spheres meeting head-on at the pulse's speed (Hertz impact: ½ m_r v²
    = (2/5) k δ^{5/2}, m_r = m/2), else a micro-overlap (1e-6 R)."""
    if Fx > 0.0:
        return float(law.overlap_for_force(Fx))
    k = (4.0 / 3.0) * law.E0 * np.sqrt(law.R0)
    if amplitude and mass:
        return float((1.25 * 0.5 * mass * amplitude**2 / k) ** 0.4)
    return 1e-6 * law.radius


def impact_overlap(law, speed: float, mass: float) -> float:
    """The largest overlap of two spheres of mass m meeting head-on at relative speed v (Hertz
    impact, eq. 60 integrated: ½ m_r v² = (8/15)E₀√R₀ δ^{5/2}, m_r = m/2)."""
    k = (4.0 / 3.0) * law.E0 * np.sqrt(law.R0)
    return float((1.25 * 0.5 * mass * float(speed) ** 2 / k) ** 0.4) if speed and mass else 0.0


def peak_overlap(law, Fx: float, preload: bool, kind: str, amplitude: float, wavelength: float,
                 mass: float) -> float:
    """The largest overlap the motion of a dynamic run can make, above which no contact is
    expected: a suddenly applied Fx without preload, twice its static overlap's force (the
    reflection of a step from the fixed end doubles it, linear estimate); an axial pulse, the
    Hertz impact (`impact_overlap`) at the packet's largest relative speed between spheres (A
    for a plain Gaussian, whose velocities lie in [0, A]; 2A with a carrier).  The explicit
    integrator's stable step takes its stiffness there (issue 20, item 3)."""
    out = 0.0
    if Fx > 0.0 and not preload:
        out = float(law.overlap_for_force(2.0 * Fx))
    elif Fx > 0.0:
        out = float(law.overlap_for_force(Fx))
    if kind == "u" and amplitude:
        out = max(out, impact_overlap(law, abs(amplitude) * (2.0 if wavelength > 0.0 else 1.0), mass))
    return out


def de_axial_speed(law, mass: float, overlap: float) -> float:
    """c₀ = d√(k_n/m), d = 2R, k_n = ∂f_x/∂δn = 2E₀√R₀ √δn (eq. 60 differentiated)."""
    kn = 2.0 * law.E0 * np.sqrt(law.R0) * np.sqrt(max(overlap, 0.0))
    return float(2.0 * law.radius * np.sqrt(kn / mass))


def de_transverse_omega(law, mass: float, inertia: float, overlap: float, q) -> np.ndarray:
    """The two frequencies (lower, upper) of the DE string's transverse/rotation branch at
    wavenumber q (consistent moment law; issue 14):
    m I ω⁴ - 4[k_t I s² + m(R² k_t c² + k_r s²)]ω² + 16 k_t k_r s⁴ = 0, s, c = sin, cos(qd/2)."""
    R, d = law.radius, 2.0 * law.radius
    kt, kr = float(law.tangential_stiffness(overlap)), law.k_roll
    s, c = np.sin(np.asarray(q, float) * d / 2), np.cos(np.asarray(q, float) * d / 2)
    a = mass * inertia
    b = -4.0 * (kt * inertia * s**2 + mass * (R**2 * kt * c**2 + kr * s**2))
    cc = 16.0 * kt * kr * s**4
    disc = np.sqrt(np.maximum(b * b - 4 * a * cc, 0.0))
    return np.sqrt(np.maximum((-b - disc) / (2 * a), 0.0)), np.sqrt((-b + disc) / (2 * a))


def timoshenko_omega(E, G, rho, r2, k) -> tuple:
    """The two branches (bending, shear) of the Timoshenko dispersion relation
    (ρr²/G)ω⁴ - [1 + r²k²(1 + E/G)]ω² + (E r²/ρ)k⁴ = 0 (issue 14; G the shear modulus of the
    v equation, r² = J/A the squared radius of gyration of the rotary inertia J per length/ρ)."""
    k = np.asarray(k, dtype=float)
    a = rho * r2 / G
    b = -(1.0 + r2 * k**2 * (1.0 + E / G))
    c = E * r2 / rho * k**4
    disc = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
    return np.sqrt(np.maximum((-b - disc) / (2 * a), 0.0)), np.sqrt((-b + disc) / (2 * a))


def rod_moduli(section, qbar):
    """(E_u, G, E_b, r²) of the q̄-scaled rod (rows scaled by equation, §2.4.3): axial modulus
    q̄_u(λ+2μ+κ), shear modulus of the v equation q̄_v(μ+κ), bending modulus E_b with
    E_b A r² = q̄_θ[(λ+2μ+κ)I + γA] (the couple stress folded in), r² = (I + A j)/A the squared
    radius of gyration of the rotary inertia (`system.mass`)."""
    qbar = np.asarray(qbar, dtype=float)
    A = section.area
    r2 = section.inertia / A + micro_inertia(section)
    return (float(qbar[0] * section.axial_modulus), float(qbar[1] * (section.mu + section.kappa)),
            float(qbar[2] * section.DI / (A * r2)), float(r2))


def pulse_profile(x, amplitude, center, width, wavelength):
    """g(x) of the module docstring."""
    s = (np.asarray(x, float) - center) / width
    g = amplitude * np.exp(-0.5 * s * s)
    if wavelength > 0.0:
        g = g * np.cos(2.0 * np.pi * (np.asarray(x, float) - center) / wavelength)
    return g


def pulse_displacement(x, amplitude, center, width, wavelength, c):
    """F(x) = (1/c) ∫_x^∞ g: the displacement of the right-going packet (module docstring),
    by the trapezoidal rule on a fine grid over ±10σ (undisturbed ahead, constant behind)."""
    grid = np.linspace(center - 10 * width, center + 10 * width, 8001)
    g = pulse_profile(grid, amplitude, center, width, wavelength)
    tail = np.concatenate([np.cumsum(((g[1:] + g[:-1]) * 0.5 * np.diff(grid))[::-1])[::-1], [0.0]])
    return np.interp(np.asarray(x, float), grid, tail / c, left=tail[0] / c, right=0.0)


def pulse_profile_slope(x, amplitude, center, width, wavelength):
    """g'(x), the derivative of `pulse_profile` (analytic)."""
    x = np.asarray(x, float)
    s = (x - center) / width
    env = amplitude * np.exp(-0.5 * s * s)
    if wavelength > 0.0:
        ph = 2.0 * np.pi * (x - center) / wavelength
        return env * (-s / width * np.cos(ph) - 2.0 * np.pi / wavelength * np.sin(ph))
    return env * (-s / width)


def de_chain(law, mass: float, inertia: float, overlap: float):
    """The linearised string (`Chain`) at the overlap ``overlap``."""
    kn = float(2.0 * law.E0 * np.sqrt(law.R0) * np.sqrt(max(overlap, 0.0)))
    return Chain(d=2.0 * law.radius, R=law.radius, m=float(mass), Ip=float(inertia), kn=kn,
                 kt=float(law.tangential_stiffness(max(overlap, 0.0))), kr=float(law.k_roll), overlap=float(overlap))
