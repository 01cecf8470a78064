"""What drives a dynamic run: the load history, the initial wave packet, the long-wave speeds
and the time scales of a scene.  Plain numpy on a `problem.CoupledProblem`'s layout.

Load history (``-load_history``, ``-load_time`` T): the scene's end loads (Fx, Fy, M) times
h(t), h = 1 (``step``) or min(t/T, 1) (``ramp``).  With ``-preload`` the static solution under
Fx starts the run at rest and Fx is held: the load is (Fx, h(t)Fy, h(t)M).

Wave packet (``-pulse u|v|theta``): a velocity profile along x

    g(x) = A exp(-(x - x0)²/(2σ²)) [cos(2π(x - x0)/λ) if λ > 0]

on the chosen field (q_x and u; q_y and v; ω and θ) of every dof that moves freely (free
particles, free FE dofs), with the displacement of a wave travelling toward +x at speed c,
u(x, t) = F(x - ct): u_t = -cF' = g at t = 0, so F(x) = (1/c) ∫_x^∞ g(s) ds (undisturbed ahead
of the packet, displaced by (1/c)∫g behind it).  The prescribed dofs follow
(`consistent_state`: D̂ by the projection, ghosts by the interpolation), so the packet
starts on the constraint manifold.  c is the long-wave speed of the model the dof belongs to
(`wave_speeds`): DE axial c₀ = d√(k_n/m) (k_n = ∂f_x/∂δn at the reference overlap), FE axial
√(q̄_u (λ+2μ+κ)/ρ); transverse and rotation packets take the phase speed of the lowest branch
at k = 2π/λ (k = 1/σ for a plain Gaussian): the DE string's transverse/rotation quartic
(issue 14; derived for the consistent moment law) and the Timoshenko quartic of the rod.
"""

from __future__ import annotations

import numpy as np

from .partitioning import FE_FREE, FE_PRESCRIBED, FREE_DE, FREE_HAT, GHOST

LOAD_HISTORIES = ("step", "ramp")
PULSES = ("none", "u", "v", "theta")
_COMPONENT = {"u": 0, "v": 1, "theta": 2}


class LoadHistory:
    """The end load (Fx, Fy, M) at time t (module docstring)."""

    def __init__(self, target, kind: str = "step", duration: float = 0.0, preload: bool = False):
        self.target = np.asarray(target, dtype=float)
        self.kind, self.duration, self.preload = kind, float(duration), bool(preload)

    def factor(self, t: float) -> float:
        if self.kind == "ramp" and self.duration > 0.0:
            return float(min(max(t, 0.0) / self.duration, 1.0))
        return 1.0

    def __call__(self, t: float) -> np.ndarray:
        h = self.factor(t)
        if self.preload:
            return np.array([self.target[0], h * self.target[1], h * self.target[2]])
        return h * self.target

    def static(self) -> np.ndarray:
        """The load of the static solution that starts the run (the preload)."""
        return np.array([self.target[0], 0.0, 0.0]) if self.preload else np.zeros(3)


# ---------------------------------------------------------------------- positions of the dofs
def dof_positions(pb) -> np.ndarray:
    """x of every logical unknown (P: centroid, Ď: its node; Z: its prescribed node)."""
    lay = pb.layout
    pos = [np.repeat(lay.xp, 3)]
    if pb.Ne:
        fe = np.empty(pb.nD)
        for k in range(3):
            fe[k::4] = lay.nodes
        fe[3::4] = 0.5 * (lay.nodes[:-1] + lay.nodes[1:])
        pos += [fe, fe[pb.hat_dofs]]
    return np.concatenate(pos)


def dof_components(pb) -> np.ndarray:
    """Field (0 = u/q_x, 1 = v/q_y, 2 = θ/ω) of every logical unknown (Z: -1)."""
    comp = [np.tile(np.arange(3), pb.Np)]
    if pb.Ne:
        comp.append(np.array([0, 1, 2, 1])[np.arange(pb.nD) % 4])
        comp.append(np.full(pb.nZ, -1))
    return np.concatenate(comp)


def free_dofs(pb) -> np.ndarray:
    """Mask of the logical unknowns that move freely (free particles, free FE dofs)."""
    m = np.zeros(pb.n, dtype=bool)
    role = pb.pdof_role
    m[: pb.nP] = (role == FREE_DE) | (role == FREE_HAT)
    if pb.Ne:
        m[pb.oD : pb.oZ] = pb.fe_role == FE_FREE
    return m


def consistent_state(pb, x) -> np.ndarray:
    """x with its prescribed dofs made to follow the free ones (a new array): D̂ = the
    projection of the free particles (eq. 81), ghosts = N_Q̂D̂ D̂ + N_Q̂D D (eq. 78), fixed and
    clamped dofs 0, Z unchanged.  (Linear: fits displacements, velocities, accelerations.)"""
    x = np.array(x, dtype=float)
    free = free_dofs(pb)
    movable = free.copy()
    movable[pb.oZ :] = True  # Z is kept
    x[~movable] = 0.0
    if pb.coupled:
        x[pb.oD + pb.hat_dofs] = pb.projection.project(x[: pb.nP])
    G = pb.G_ghost
    if G.rows.size:
        D = x[pb.oD : pb.oZ]
        ghost = np.nonzero(pb.pdof_role == GHOST)[0]
        x[ghost] = 0.0
        np.add.at(x, G.rows, G.vals * D[G.cols])
    return x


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
    radius of gyration of the rotary inertia (`mass`)."""
    from .mass import micro_inertia

    qbar = np.asarray(qbar, dtype=float)
    A = section.area
    r2 = section.inertia / A + micro_inertia(section)
    return (float(qbar[0] * section.axial_modulus), float(qbar[1] * (section.mu + section.kappa)),
            float(qbar[2] * section.DI / (A * r2)), float(r2))


def wave_speeds(pb, mass_model, rho_fe: float, component: int, wavenumber: float, overlap: float):
    """(c_DE, c_FE): the long-wave (u) or lowest-branch phase (v, θ) speeds of the two
    models at ``wavenumber`` (module docstring); None for a model the scene lacks."""
    c_de = c_fe = None
    if pb.Np and pb.law is not None:
        m, _, Ip = mass_model.particle_unweighted[0]
        if component == 0:
            c_de = de_axial_speed(pb.law, m, overlap)
        else:
            w = de_transverse_omega(pb.law, m, Ip, overlap, wavenumber)[0]
            c_de = float(w / wavenumber)
    if pb.Ne:
        Eu, G, Eb, r2 = rod_moduli(pb.section, pb.qbar)
        if component == 0:
            c_fe = float(np.sqrt(Eu / rho_fe))
        else:
            c_fe = float(timoshenko_omega(Eb, G, rho_fe, r2, wavenumber)[0] / wavenumber)
    return c_de, c_fe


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


def pulse_state(pb, mass_model, rho_fe, kind, amplitude, center, width, wavelength, overlap):
    """(displacement, velocity), logical vectors of the packet (module docstring), made
    consistent with the constraints; and the speeds (c_DE, c_FE) used."""
    comp = _COMPONENT[kind]
    k = 2.0 * np.pi / wavelength if wavelength > 0.0 else 1.0 / width
    c_de, c_fe = wave_speeds(pb, mass_model, rho_fe, comp, k, overlap)
    pos, comps, free = dof_positions(pb), dof_components(pb), free_dofs(pb)
    u, v = np.zeros(pb.n), np.zeros(pb.n)
    for sl, c in ((slice(0, pb.nP), c_de), (slice(pb.oD, pb.oZ), c_fe)):
        if c is None or not c > 0.0:
            continue
        idx = np.arange(pb.n)[sl]
        idx = idx[free[idx] & (comps[idx] == comp)]
        v[idx] = pulse_profile(pos[idx], amplitude, center, width, wavelength)
        u[idx] = pulse_displacement(pos[idx], amplitude, center, width, wavelength, c)
    return consistent_state(pb, u), consistent_state(pb, v), (c_de, c_fe)


def extent(layout) -> tuple[float, float]:
    """[x_min, x_max] of a scene's particles and mesh."""
    xs = [a for a in (layout.xp, layout.nodes) if a.size]
    return float(min(a.min() for a in xs)), float(max(a.max() for a in xs))


def spacing(layout) -> float:
    """The smallest cell: the sphere spacing 2R or the element length."""
    out = []
    if layout.n_particles > 1:
        out.append(float(np.min(np.diff(layout.xp))))
    if layout.n_elements:
        out.append(float(np.min(layout.h)))
    return min(out)


__all__ = ["LOAD_HISTORIES", "PULSES", "LoadHistory", "dof_positions", "dof_components", "free_dofs",
           "consistent_state", "reference_overlap", "de_axial_speed", "de_transverse_omega", "timoshenko_omega",
           "rod_moduli", "wave_speeds", "pulse_profile", "pulse_displacement", "pulse_state", "extent", "spacing"]
