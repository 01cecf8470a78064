"""What drives a dynamic run: the load history, the initial wave packet, the long-wave speeds
and the time scales of a scene.  Plain numpy on a `system.problem.CoupledProblem`'s layout.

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

from mpdem_petsc.model.chain import (
    de_axial_speed,
    de_chain,
    de_transverse_omega,
    pulse_displacement,
    pulse_profile,
    pulse_profile_slope,
    rod_moduli,
    timoshenko_omega,
)
from mpdem_petsc.model.regions import FE_FREE, FREE_DE, FREE_HAT, GHOST
from mpdem_petsc.system.window import storage_of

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


def free_at(pb, logical) -> np.ndarray:
    """Mask of the logical unknowns ``logical`` that move freely (`free_dofs` at those only)."""
    j = np.asarray(logical, dtype=np.int64)
    m = np.zeros(j.shape, dtype=bool)
    inP = j < pb.nP
    m[inP] = np.isin(pb.pdof_role[j[inP]], (FREE_DE, FREE_HAT))
    if pb.Ne:
        inD = (j >= pb.oD) & (j < pb.oZ)
        m[inD] = pb.fe_role[j[inD] - pb.oD] == FE_FREE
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


def consistent_rows(pb, rows, xr) -> np.ndarray:
    """`consistent_state` on a rank's owned rows: ``xr`` the values of the owned storage rows
    (their logical unknowns ``rows``, `system.window.owned_logical`); returns the rows made
    consistent (a new array).  D̂ by the distributed projection (`L2Projection.project_vec` of
    the owned particle rows, its owned D̂ values brought to the owned Ď rows by a scatter), the
    ghosts from the FE values their interpolation reads (a gather of those storage rows): no
    array of global length.  The same numbers as `consistent_state` in serial."""
    x = np.array(xr, dtype=float)
    movable = free_at(pb, rows) | (rows >= pb.oZ)  # Z is kept
    x[~movable] = 0.0
    dm = pb.dofmap
    if pb.coupled:
        proj = pb.projection
        q = proj.N.createVecLeft()
        q.setArray(x[rows < pb.nP])  # (the owned P rows, in their logical order: increasing storage)
        dhat = proj.project_vec(q)
        at = np.flatnonzero((rows >= pb.oD) & (rows < pb.oZ))
        z = pb.zidx[rows[at] - pb.oD]  # the owned Ď rows of D̂ dofs and their compact D̂ index
        at, z = at[z >= 0], z[z >= 0]
        read = dm.gather(z)  # (dhat's layout: the compact D̂ index)
        x[at] = read(dhat)
        read.destroy()
        q.destroy()
        dhat.destroy()
    G = pb.G_ghost
    if G.rows.size:
        s = pb.create_vec()
        s.setArray(x)
        ghost_rows = np.flatnonzero(np.isin(rows, G.rows))
        x[ghost_rows] = 0.0
        mine = np.isin(G.rows, rows[ghost_rows])
        gr, gc, gv = G.rows[mine], G.cols[mine], G.vals[mine]
        read = dm.gather(storage_of(dm, pb.oD + gc))
        D = np.array(read(s))
        read.destroy()
        s.destroy()
        order = np.argsort(rows[ghost_rows])
        pos = ghost_rows[order][np.searchsorted(rows[ghost_rows][order], gr)]
        np.add.at(x, pos, gv * D)
    return x


def wave_speeds(pb, mass_model, rho_fe: float, component: int, wavenumber: float, overlap: float):
    """(c_DE, c_FE): the long-wave (u) or lowest-branch phase (v, θ) speeds of the two
    models at ``wavenumber`` (module docstring); None for a model the scene lacks."""
    c_de = c_fe = None
    if pb.Np and pb.law is not None:
        m, _, Ip = mass_model.sphere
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


def _lower_branch_multipliers(ch, k):
    """(V, W) of the lower transverse/rotation branch at wavenumbers k ≥ 0 (Bloch waves
    y_j = Y e^{ikjd}, ω_j = Φ e^{ikjd}; `model.chain`): Φ = V·ΔY and ΔY = W·Φ, ΔY the transform of
    the differences y_j - y_{j+1}.  From the second row of the 2×2 dynamic matrix,
    Φ = 4i k_t R s c Y / D, D = 4R²k_t c² + 4k_r s² - I_p ω², and ΔY = (1 - e^{ikd}) Y:
    V = -2 k_t R c e^{-ikd/2}/D (V(0) = -1/d: a rigid rotation is the chain's slope),
    W = 1/V, set to 0 where c → 0 (kd = π: there the lower branch carries no rotation)."""
    s, c = np.sin(0.5 * k * ch.d), np.cos(0.5 * k * ch.d)
    w = ch.omega("v", k)
    D = 4.0 * ch.R**2 * ch.kt * c * c + 4.0 * ch.kr * s * s - ch.Ip * w * w
    ph = np.exp(-0.5j * k * ch.d)
    scale = 4.0 * ch.R**2 * ch.kt + 4.0 * ch.kr
    Dsafe = np.where(np.abs(D) > 1e-12 * scale, D, np.inf)
    V = -2.0 * ch.kt * ch.R * c * ph / Dsafe
    num = 2.0 * ch.kt * ch.R * c
    ok = np.abs(num) > 1e-9 * 2.0 * ch.kt * ch.R
    W = np.where(ok, -D / (np.where(ok, num, 1.0) * ph), 0.0)
    return V, W


def de_lower_branch_state(ch, kind, x, amplitude, center, width, wavelength, c, ends=(False, True)):
    """(y, θ, ẏ, θ̇) on spheres at the equally spaced centres ``x`` for a packet on the lower
    transverse/rotation branch of the linearised string ``ch`` (issue 20, item 4): the chosen
    field (``v``: q_y; ``theta``: ω) has the profile g of `pulse_profile` as its rate and the
    right-going displacement F of `pulse_displacement` (speed c), and the other field is the
    branch's, Fourier component by Fourier component (`_lower_branch_multipliers`).  The
    fields are computed on the lattice extended on both sides (the packet's plateaus run on),
    in difference form (no step is transformed) and with the transverse field summed from the
    right, where nothing moves ahead of the packet.  Then the ends: the infinite chain's
    rotation reaches ~6 spheres beyond the transverse motion (the branch's kernel decays by
    e^{-0.155} a sphere on the preset string), and at an end it is not in balance; the
    rotation rows' residual there, K_θθθ + K_θy y - I_p (ω²θ)_Bloch (zero inside), is removed
    by the quasi-static correction δθ = -K_θθ⁻¹ r over the last 200 spheres of each end
    (``ends``: (left, right) has a neighbour at rest, else a free end)."""
    x = np.asarray(x, dtype=float)
    N = x.size
    pad = int(np.ceil(12.0 * width / ch.d)) + 64
    xe = x[0] + ch.d * np.arange(-pad, N + pad)
    Ne = xe.size
    M = 1 << int(np.ceil(np.log2(2 * Ne)))
    k = 2.0 * np.pi * np.fft.rfftfreq(M, ch.d)
    V, W = _lower_branch_multipliers(ch, k)
    w2 = ch.omega("v", k) ** 2
    shift = 1.0 - np.exp(1j * k * ch.d)
    g = pulse_profile(xe, amplitude, center, width, wavelength)
    F = pulse_displacement(xe, amplitude, center, width, wavelength, c)
    out = []
    for field in (F, g):
        if kind == "v":
            dy = np.append(field[:-1] - field[1:], 0.0)  # localized: no plateau transformed
            DY = np.fft.rfft(dy, M)
            th = np.fft.irfft(V * DY, M)[:Ne]
            th2 = np.fft.irfft(w2 * V * DY, M)[:Ne]  # (ω²θ) of the Bloch waves
            y = field
        else:
            # ΔY = W Φ = W(0) Φ + Q ΔΦ, Q = (W - W(0))/(1 - e^{ikd}) (Q(0) = d/2): only the
            # localized ΔΦ is transformed, the plateau of Φ behind the packet goes through W(0) = -d
            th = field
            dth = np.append(th[:-1] - th[1:], 0.0)
            DT = np.fft.rfft(dth, M)
            Q = np.empty_like(W)
            Q[1:] = (W[1:] + ch.d) / shift[1:]
            Q[0] = 0.5 * ch.d
            dy = -ch.d * th + np.fft.irfft(Q * DT, M)[:Ne]
            y = np.cumsum(dy[::-1])[::-1]  # y_j = Σ_{l ≥ j} Δy_l: y_j - y_{j+1} = Δy_j, 0 far right
            R2 = np.zeros_like(W)
            R2[1:] = w2[1:] / shift[1:]  # ω²Φ = (ω²/(1 - e^{ikd})) ΔΦ, 0 at k = 0 (ω² ~ k²)
            th2 = np.fft.irfft(R2 * DT, M)[:Ne]
        sl = slice(pad, pad + N)
        yy, tt = y[sl], th[sl]
        out.append((yy, tt + _end_correction(ch, yy, tt, th2[sl], ends)))
    (y, th), (yd, thd) = out
    return y, th, yd, thd


def _end_correction(ch, y, th, th2, ends, window: int = 200):
    """δθ = -K_θθ⁻¹ r at the ends of the chain (`de_lower_branch_state`), r the rotation rows'
    residual of the consistent law, U = ½k_t δt² + ½k_r(θ^α - θ^β)², δt = y^α - y^β + R(θ^α + θ^β)
    (eqs. 61, 66), minus the Bloch waves' inertia I_p(ω²θ); a neighbour at rest (``ends``)
    closes an end with y = θ = 0 there.  Dense solves on ``window`` spheres at each end."""
    N = y.size
    R, kt, kr = ch.R, ch.kt, ch.kr
    left, right = ends
    ye = np.concatenate([[0.0], y, [0.0]])
    te = np.concatenate([[0.0], th, [0.0]])
    a = np.arange(N + 1)  # contacts (a, a+1) of the padded chain; contact 0 and N exist only with a neighbour
    live = np.ones(N + 1, dtype=bool)
    live[0], live[N] = left, right
    dt = ye[a] - ye[a + 1] + R * (te[a] + te[a + 1])
    roll = te[a] - te[a + 1]
    fa = np.where(live, kt * R * dt + kr * roll, 0.0)  # ∂U/∂θ^α
    fb = np.where(live, kt * R * dt - kr * roll, 0.0)  # ∂U/∂θ^β
    r = fa[1:] + fb[:-1] - ch.Ip * th2
    diag = np.where(live[1:], kt * R * R + kr, 0.0) + np.where(live[:-1], kt * R * R + kr, 0.0)
    off = kt * R * R - kr
    out = np.zeros(N)
    spans = [(0, min(window, N))] + ([(max(N - window, min(window, N)), N)] if N > window else [])
    for i0, i1 in spans:
        n = i1 - i0
        K = np.diag(diag[i0:i1]) + off * (np.eye(n, k=1) + np.eye(n, k=-1))
        out[i0:i1] = -np.linalg.solve(K, r[i0:i1])
    return out


def _fe_slope_companion(kind, x, amplitude, center, width, wavelength, c):
    """(v, θ, v̇, θ̇) at the nodes ``x`` for the rod's packet on its lowest (bending) branch in the
    long-wave limit θ = v_,x (Timoshenko's shear strain v_,x - θ vanishes; eq. 37): for ``v``
    the profile is v̇ and θ its slope; for ``theta`` it is θ̇ and v = -∫_x^∞ θ."""
    x = np.asarray(x, dtype=float)
    g = pulse_profile(x, amplitude, center, width, wavelength)
    F = pulse_displacement(x, amplitude, center, width, wavelength, c)
    if kind == "v":
        return F, -g / c, g, pulse_profile_slope(x, amplitude, center, width, wavelength)
    lo = min(center - 10.0 * width, float(np.min(x)))
    grid = np.linspace(lo, center + 10.0 * width, 16001)
    Fg = pulse_displacement(grid, amplitude, center, width, wavelength, c)
    tail = np.concatenate([np.cumsum(((Fg[1:] + Fg[:-1]) * 0.5 * np.diff(grid))[::-1])[::-1], [0.0]])
    v = -np.interp(x, grid, tail, left=tail[0], right=0.0)
    return v, F, -c * F, g


def pulse_state(pb, mass_model, rho_fe, kind, amplitude, center, width, wavelength, overlap, consistent=True):
    """(displacement, velocity), logical vectors of the packet (module docstring), made
    consistent with the constraints; and the speeds (c_DE, c_FE) used.  A ``v`` or ``theta``
    packet is one of the lowest transverse/rotation branch: on the spheres the Bloch-wave
    companion of `de_lower_branch_state`, on the rod the slope of `_fe_slope_companion`; the
    chosen field alone would put about half its energy on the rotation branch, whose
    frequencies are 10-100 times higher (issue 20, item 4)."""
    comp = _COMPONENT[kind]
    k = 2.0 * np.pi / wavelength if wavelength > 0.0 else 1.0 / width
    c_de, c_fe = wave_speeds(pb, mass_model, rho_fe, comp, k, overlap)
    pos, comps, free = dof_positions(pb), dof_components(pb), free_dofs(pb)
    u, v = np.zeros(pb.n), np.zeros(pb.n)
    for spheres, sl, c in ((True, slice(0, pb.nP), c_de), (False, slice(pb.oD, pb.oZ), c_fe)):
        if c is None or not c > 0.0:
            continue
        idx = np.arange(pb.n)[sl]
        if comp == 0:
            idx = idx[free[idx] & (comps[idx] == comp)]
            v[idx] = pulse_profile(pos[idx], amplitude, center, width, wavelength)
            u[idx] = pulse_displacement(pos[idx], amplitude, center, width, wavelength, c)
            continue
        iy = idx[free[idx] & (comps[idx] == 1)]
        ith = idx[free[idx] & (comps[idx] == 2)]
        if spheres:  # the spheres: y and ω of the same free spheres (contiguous, spacing 2R)
            m, _, Ip = mass_model.sphere
            sph = np.intersect1d(iy // 3, ith // 3)
            if sph.size < 2:
                continue
            ends = (bool(sph[0] > 0), bool(sph[-1] + 1 < pb.Np))  # a neighbour (fixed or ghost) at rest
            y, th, yd, thd = de_lower_branch_state(de_chain(pb.law, m, Ip, overlap), kind, pb.layout.xp[sph],
                                                   amplitude, center, width, wavelength, c, ends=ends)
            u[3 * sph + 1], u[3 * sph + 2], v[3 * sph + 1], v[3 * sph + 2] = y, th, yd, thd
        else:
            for ids, which in ((iy, 0), (ith, 1)):
                if not ids.size:
                    continue
                parts = _fe_slope_companion(kind, pos[ids], amplitude, center, width, wavelength, c)
                u[ids], v[ids] = parts[which], parts[2 + which]
    if not consistent:  # (the caller makes its rows consistent: `consistent_rows`)
        return u, v, (c_de, c_fe)
    return consistent_state(pb, u), consistent_state(pb, v), (c_de, c_fe)


#: the resolution a default step keeps: ω_ex Δt ≤ 0.25 at the top of the excited band (the
#: trapezoidal rule's frequency error (ωΔt)²/12 ≤ 0.5 % there; the axial default, half a
#: cell's transit, gives 0.23 for the default packet, σ = 5 cells)
RESOLVED_OMEGA_DT = 0.25
#: the share of the packet's energy below ω_ex
EXCITED_SHARE = 0.999


def profile_wavenumber(width, wavelength, share: float = EXCITED_SHARE, weight=None) -> float:
    """The wavenumber below which ``share`` of the energy of the profile g (`pulse_profile`)
    lies: |G(k)|² ∝ exp(-σ²(k - k₀)²) + exp(-σ²(k + k₀)²), k₀ = 2π/λ (0 without a carrier),
    times ``weight(k)`` (the energy a unit of g carries at k on its branch; default 1)."""
    k0 = 2.0 * np.pi / wavelength if wavelength > 0.0 else 0.0
    k = np.linspace(0.0, k0 + 10.0 / width, 40001)
    e = np.exp(-(width * (k - k0)) ** 2) + np.exp(-(width * (k + k0)) ** 2)
    if weight is not None:
        e = e * weight(k)
    cum = np.cumsum(e)
    return float(k[min(int(np.searchsorted(cum, share * cum[-1])), k.size - 1)])


def excited_branch_omega(pb, mass_model, rho_fe, kind: str, width: float, wavelength: float, overlap: float):
    """(ω_DE, ω_FE): the frequency below which 99.9 % of a packet's energy lies on each model's
    branch (None for a model the scene lacks): the chain's axial or lower transverse branch (k
    folded into the Brillouin zone kd ≤ π; a v packet's energy per unit of g grows with the
    rotation it carries, 1 + I_p ρ(k)²/m, `model.chain`), the rod's axial or Timoshenko bending
    branch."""
    component = _COMPONENT[kind]
    w_de = w_fe = None
    if pb.Np and pb.law is not None:
        m, _, Ip = mass_model.sphere
        ch = de_chain(pb.law, m, Ip, overlap)
        weight = None
        if kind == "v":
            weight = lambda k: 1.0 + ch.Ip / ch.m * ch.rotation_ratio(np.minimum(k, np.pi / ch.d)) ** 2  # noqa: E731
        kq = min(profile_wavenumber(width, wavelength, weight=weight), np.pi / ch.d)
        w_de = float(ch.omega("u" if component == 0 else "v", kq))
    if pb.Ne:
        Eu, G, Eb, r2 = rod_moduli(pb.section, pb.qbar)
        kq = profile_wavenumber(width, wavelength)
        w_fe = float(np.sqrt(Eu / rho_fe) * kq) if component == 0 else float(timoshenko_omega(Eb, G, rho_fe, r2, kq)[0])
    return w_de, w_fe


def rayleigh_omega(energies, x_base, shape, scale: float) -> float:
    """√(U_exc/T) of the displacement εs (s = ``shape``, a state on the constraint manifold, on
    the energies' window of the unknowns (`system.window.RankWindow`) as ``x_base``, ε·max|s| = ``scale``): the energy-weighted rms frequency of the modes s contains,
    from the run's own energies (`system.energy.Energies`, the partitioned masses of eqs. 110-113 and
    the weighted contacts and elements of eqs. 114-121).  0 for a shape without mass."""
    s = np.asarray(shape, dtype=float)
    top = energies.w.max(float(np.max(np.abs(s))) if s.size else 0.0)  # (the window's: the whole's max)
    if not top > 0.0:
        return 0.0
    eps = scale / top
    T = float(energies.kinetic(eps * s).sum())
    if not T > 0.0:
        return 0.0
    U = float(energies.potential_excess(x_base + eps * s).sum())
    return float(np.sqrt(max(U, 0.0) / T))


def _chunks(n: int, chunk: int = 1 << 16):
    """Ranges [a, b) of at most ``chunk`` of n entities (the layout read by range)."""
    return [(a, min(a + chunk, n)) for a in range(0, n, chunk)]


def extent(layout) -> tuple[float, float]:
    """[x_min, x_max] of a scene's particles and mesh (read by range: no global array)."""
    xs = [layout.xp_in(a, b) for a, b in _chunks(layout.n_particles)]
    xs += [layout.nodes_in(a, b) for a, b in _chunks(layout.n_elements + 1 if layout.n_elements else 0)]
    return float(min(a.min() for a in xs)), float(max(a.max() for a in xs))


def spacing(layout) -> float:
    """The smallest cell: the sphere spacing 2R or the element length (the minima of the
    differences, read by range: the same numbers, no global array)."""
    out = []
    if layout.n_particles > 1:
        out.append(min(float(np.min(np.diff(layout.xp_in(a, min(b + 1, layout.n_particles)))))
                       for a, b in _chunks(layout.n_particles - 1)))
    if layout.n_elements:
        out.append(min(float(np.min(layout.h_in(a, b))) for a, b in _chunks(layout.n_elements)))
    return min(out)


__all__ = ["LOAD_HISTORIES", "PULSES", "LoadHistory", "dof_positions", "dof_components", "free_dofs",
           "free_at", "consistent_state", "consistent_rows", "wave_speeds", "pulse_state", "de_lower_branch_state", "profile_wavenumber",
           "excited_branch_omega", "rayleigh_omega", "RESOLVED_OMEGA_DT", "EXCITED_SHARE", "extent",
           "spacing"]
