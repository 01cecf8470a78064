"""An independent axial Hertz chain for the strongly nonlinear (solitary) pulse (issue 24).

Plain numpy, written for the tests and the bench without the package's contact, mass or time
code: N equal spheres on a line, sphere 0 at x = 0 (the string's loaded end, free, the axial
preload F0 applied to it and held), sphere N-1 fixed (the string's clamped end).  Displacements
u_j from the touching reference x_j = j d (d = 2R), overlaps δ_j = u_j - u_{j+1} (> 0 in
compression), and the normal Hertz law of two equal spheres

    f(δ) = A δ^{3/2} (δ > 0),  0 (δ ≤ 0: the contact opens, no tension),
    A = (4/3) E* √R*,  E* = E / (2(1 - ν²)),  R* = R/2,

the law of the project's string (report eq. 60; derived here from E, ν, R, not read from the
package), masses m = ρ (4/3) π R³.  The equations of motion

    m ü_0 = F0 - f(δ_0),   m ü_j = f(δ_{j-1}) - f(δ_j) (0 < j < N-1),   u_{N-1} = 0,

are integrated by velocity Verlet (kick-drift-kick, one force evaluation a step, vectorised over
the chain) in the displacements from the static state under F0.  The energy H = ½ m Σ v² + Σ (2/5) A δ_+^{5/2} - F0 u_0 is conserved by the motion
(the held preload is a potential); the integrator conserves a shadow of it, the drift of H is
O(Δt²).

The long-wave closed forms (Nesterenko; docs/theory/solitary.md): c² = A d^{5/2}/m, strain
ξ = δ/d; the solitary wave of peak strain ξ_m on a chain pre-strained by ξ_0 travels at

    V_s = c ξ_0^{1/4} / (ξ_r - 1) · √((2/5)(3 + 2 ξ_r^{5/2} - 5 ξ_r)),   ξ_r = ξ_m / ξ_0,

→ (2/√5) c ξ_m^{1/4} as ξ_0 → 0, with profile ξ = ξ_m cos⁴(√10 s / (5d)), |s| < 5πd/(2√10).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import erfc

import numpy as np

__all__ = ["HertzChain", "nesterenko_speed", "nesterenko_fwhm", "nesterenko_profile", "long_wave_c", "Record", "run",
           "settled_wave", "STRING_MATERIAL"]

#: the project's preset string (mpdem_petsc/scene/presets/string.toml) and the dynamics default
#: density (scene schema, de_rho): E, ν, R, ρ
STRING_MATERIAL = dict(E=29e9, nu=0.25, R=0.005, rho=2500.0)


@dataclass
class HertzChain:
    """The chain of the module docstring.  ``A`` (N/m^{3/2}), ``m`` (kg), ``d`` (m), preload
    ``F0`` (N, held on sphere 0), ``N`` spheres (the last fixed)."""

    N: int
    A: float
    m: float
    d: float
    F0: float = 0.0

    @classmethod
    def from_material(cls, N, E, nu, R, rho, F0=0.0):
        Estar = E / (2.0 * (1.0 - nu * nu))
        A = 4.0 / 3.0 * Estar * np.sqrt(0.5 * R)
        m = rho * 4.0 / 3.0 * np.pi * R**3
        return cls(N=int(N), A=float(A), m=float(m), d=2.0 * R, F0=float(F0))

    # ------------------------------------------------------------------ closed forms of the law
    @property
    def delta0(self) -> float:
        """The static overlap under F0: (F0/A)^{2/3}."""
        return (self.F0 / self.A) ** (2.0 / 3.0) if self.F0 > 0.0 else 0.0

    @property
    def c(self) -> float:
        """c of the long-wave equation: c² = A d^{5/2}/m."""
        return long_wave_c(self.A, self.m, self.d)

    @property
    def sound_speed(self) -> float:
        """c₀ = d √(k_n/m), k_n = f'(δ0) = (3/2) A δ0^{1/2} (= √(3/2) c ξ0^{1/4})."""
        return self.d * np.sqrt(1.5 * self.A * np.sqrt(self.delta0) / self.m)

    def force(self, dn):
        dp = np.maximum(dn, 0.0)
        return self.A * dp * np.sqrt(dp)

    # ------------------------------------------------------------------ states
    def static_state(self):
        """(u, v) at rest under F0: every overlap δ0, u_j = (N-1-j) δ0."""
        u = (self.N - 1 - np.arange(self.N)) * self.delta0
        return u.astype(float), np.zeros(self.N)

    def gaussian_pulse(self, amplitude, sigma, center=0.0, speed=None):
        """The project's ``-pulse u`` packet on the static state, written out here: velocity
        g(x) = a exp(-(x - x0)²/(2σ²)) on every free sphere and the displacement of a wave
        moving to +x at speed c (default: the sound speed at δ0),
        F(x) = (1/c) ∫_x^∞ g = (a σ/c) √(π/2) erfc((x - x0)/(σ√2)) (docs/guide/dynamics.md)."""
        u, v = self.static_state()
        x = self.d * np.arange(self.N)
        c = self.sound_speed if speed is None else speed
        g = amplitude * np.exp(-0.5 * ((x - center) / sigma) ** 2)
        F = np.array([amplitude * sigma / c * np.sqrt(0.5 * np.pi) * erfc((xi - center) / (sigma * np.sqrt(2.0)))
                      for xi in x])
        g[-1] = F[-1] = 0.0
        return u + F, v + g

    def impact(self, v0):
        """Sphere 0 given the velocity v0 on the static state (a striker of its own mass)."""
        u, v = self.static_state()
        v[0] = v0
        return u, v

    def solitary_state(self, xi_m, center):
        """Nesterenko's long-wave solitary wave (ξ0 = 0 form, on the static state) as an initial
        state: the overlaps δ = d ξ_m cos⁴(√10 (x - x0)/(5d)) on its support, velocities
        V_s(ξ_m) δ/d (the travelling wave's u_t = V ξ), u summed from the right."""
        u, v = self.static_state()
        xc = self.d * (np.arange(self.N - 1) + 0.5)  # contact positions
        s = (xc - center) * np.sqrt(10.0) / (5.0 * self.d)
        dn = np.where(np.abs(s) < 0.5 * np.pi, self.d * xi_m * np.cos(s) ** 4, 0.0)
        Vs = nesterenko_speed(self.c, xi_m, 0.0)
        w = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])  # w_j - w_{j+1} = δ_j
        x = self.d * np.arange(self.N)
        vel = np.interp(x, xc, Vs * dn / self.d, left=0.0, right=0.0)
        vel[-1] = 0.0
        return u + w, v + vel

    # ------------------------------------------------------------------ dynamics
    def acceleration(self, w, out, work=None):
        """ü from the displacements ``w`` from the static state (`run` integrates w, not u: the
        overlaps δ0 + w_j - w_{j+1} carry no round-off of the large static u, and the static
        state is in balance to the last bit ahead of the pulse).  ``work``: two scratch arrays of
        N-1 (no temporaries)."""
        if work is None:
            work = (np.empty(self.N - 1), np.empty(self.N - 1))
        dn, f = work
        np.subtract(w[:-1], w[1:], out=dn)
        dn += self.delta0
        np.maximum(dn, 0.0, out=dn)
        np.sqrt(dn, out=f)
        f *= dn
        f *= self.A  # f = A δ₊^{3/2}
        out[-1] = 0.0
        np.negative(f, out=out[:-1])
        out[0] += self.F0
        out[1:-1] += f[:-1]
        out *= 1.0 / self.m
        return out

    def excess_energy(self, w, v, work=None):
        """H - H(static) from w: ½mΣv² + Σ(2/5)A[δ₊^{5/2} - δ0^{5/2}] - F0 w_0 (the static
        parts of the contact energy and of the load's potential removed exactly); ``work`` as
        in `acceleration`."""
        if work is None:
            work = (np.empty(self.N - 1), np.empty(self.N - 1))
        dp, s = work
        np.subtract(w[:-1], w[1:], out=dp)
        dp += self.delta0
        np.maximum(dp, 0.0, out=dp)
        np.sqrt(dp, out=s)
        s *= dp
        s *= dp  # δ₊^{5/2}
        d0 = self.delta0
        contact = float(np.sum(s)) - (self.N - 1) * d0 * d0 * np.sqrt(d0)
        return 0.5 * self.m * float(np.dot(v, v)) + 0.4 * self.A * contact - self.F0 * float(w[0])

    def energy(self, u, v):
        """(kinetic, contact, -F0 u_0): their sum is conserved by the motion."""
        dp = np.maximum(u[:-1] - u[1:], 0.0)
        return (0.5 * self.m * float(np.dot(v, v)), 0.4 * self.A * float(np.sum(dp * dp * np.sqrt(dp))),
                -self.F0 * float(u[0]))


def long_wave_c(A, m, d):
    return float(np.sqrt(A * d**2.5 / m))


def nesterenko_speed(c, xi_m, xi_0=0.0):
    """V_s(ξ_m, ξ0) of the module docstring (the long-wave solitary wave)."""
    xi_m = np.asarray(xi_m, dtype=float)
    if xi_0 <= 0.0:
        return 2.0 / np.sqrt(5.0) * c * xi_m**0.25
    r = xi_m / xi_0
    return c * xi_0**0.25 / (r - 1.0) * np.sqrt(0.4 * (3.0 + 2.0 * r**2.5 - 5.0 * r))


def nesterenko_fwhm(c, d, xi_m, xi_0=0.0):
    """The full width at half maximum of the long-wave solitary wave's particle velocity
    v = V_s(ξ - ξ0), in metres: from the first integral (c²d²/20) y′² = G(ξ), y = ξ^{5/4}
    (docs/theory/solitary.md), s_½ = ∫_{ξ_½}^{ξ_m} (5/4) ξ^{1/4} dξ / √(20 G/(c²d²)), by quadrature
    in t, ξ = ξ_m - t² (the square-root zero of G at ξ_m removed).  ξ0 = 0: 1.81 d."""
    from scipy.integrate import quad

    V = float(nesterenko_speed(c, xi_m, xi_0))
    G = lambda x: (0.625 * V * V * x * x - 1.25 * V * V * xi_0 * x - 0.5 * c * c * x**2.5  # noqa: E731
                   + 1.25 * c * c * xi_0**1.5 * x + 0.625 * V * V * xi_0**2 - 0.75 * c * c * xi_0**2.5)
    xi_h = xi_0 + 0.5 * (xi_m - xi_0)
    f = lambda t: 2.0 * t * 1.25 * (xi_m - t * t) ** 0.25 / np.sqrt(max(20.0 * G(xi_m - t * t), 1e-300) / (c * d) ** 2)  # noqa: E731
    half, _ = quad(f, 0.0, np.sqrt(xi_m - xi_h), limit=200, epsrel=1e-10)
    return 2.0 * half


def nesterenko_profile(s, d, xi_m):
    """ξ(s) = ξ_m cos⁴(√10 s/(5d)) on |s| < 5πd/(2√10) (ξ0 → 0), s = x - V t."""
    a = np.asarray(s, dtype=float) * np.sqrt(10.0) / (5.0 * d)
    return np.where(np.abs(a) < 0.5 * np.pi, xi_m * np.cos(a) ** 4, 0.0)


@dataclass
class Record:
    """What a run keeps: every ``every``-th step the velocities and contact overlaps at the
    station spheres/contacts, and ``frames`` snapshots of the whole velocity field (x–t)."""

    t: np.ndarray = None
    v: np.ndarray = None        # (T, S) velocities of the station spheres
    dn: np.ndarray = None       # (T, S) overlaps of the contacts (j, j+1) of the stations
    frames_t: np.ndarray = None
    frames_v: np.ndarray = None  # (F, N) velocity snapshots
    energy0: float = 0.0
    energy_drift: float = 0.0    # max |H(t) - H(0)| over the checks
    energy_scale: float = 0.0    # the pulse's energy, H(0) - H(static)
    steps: int = 0
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


def run(chain, u, v, dt, t_end, stations, every=1, frames=0, energy_every=100, snap_steps=()):
    """Velocity Verlet from (u, v) to t_end (whole steps of dt); returns a `Record` (the whole
    velocity field at the steps ``snap_steps`` in ``extra["snaps"]``)."""
    import time

    us, _ = chain.static_state()
    w = np.array(u, dtype=float) - us  # integrated: the displacement from the static state
    v = np.array(v, dtype=float)
    stations = np.asarray(stations, dtype=np.int64)
    nsteps = int(round(t_end / dt))
    a = np.empty_like(w)
    work = (np.empty(chain.N - 1), np.empty(chain.N - 1))
    chain.acceleration(w, a, work)
    snap_steps = set(int(k) for k in snap_steps)
    rec_snaps = {}
    ework = (np.empty(chain.N - 1), np.empty(chain.N - 1))
    H = lambda: chain.excess_energy(w, v, ework)  # noqa: E731
    rec = Record()
    rec.energy0 = H()
    rec.energy_scale = rec.energy0
    nrec = nsteps // every + 1
    rec.t = np.empty(nrec)
    rec.v = np.empty((nrec, stations.size))
    rec.dn = np.empty((nrec, stations.size))
    cs = np.minimum(stations, chain.N - 2)
    fr_every = max(nsteps // frames, 1) if frames else 0
    ft, fv = [], []
    k = 0
    drift = 0.0
    half = 0.5 * dt
    t0 = time.perf_counter()
    for n in range(nsteps + 1):
        if n % every == 0 and k < nrec:
            rec.t[k] = n * dt
            rec.v[k] = v[stations]
            rec.dn[k] = w[cs] - w[cs + 1] + chain.delta0
            k += 1
        if n in snap_steps:
            rec_snaps[n] = v.copy()
        if fr_every and n % fr_every == 0:
            ft.append(n * dt)
            fv.append(v.astype(np.float32))
        if energy_every and n % energy_every == 0:
            drift = max(drift, abs(H() - rec.energy0))
        if n == nsteps:
            break
        v += half * a
        w += dt * v
        chain.acceleration(w, a, work)
        v += half * a
    rec.seconds = time.perf_counter() - t0
    rec.steps = nsteps
    rec.t, rec.v, rec.dn = rec.t[:k], rec.v[:k], rec.dn[:k]
    rec.energy_drift = max(drift, abs(H() - rec.energy0))
    if frames:
        rec.frames_t, rec.frames_v = np.array(ft), np.array(fv)
    rec.extra["u"], rec.extra["v"], rec.extra["snaps"] = w + us, v, rec_snaps
    return rec


def _peak(t, y):
    """(time, value) of the largest sample of y, refined by the parabola through it and its
    neighbours."""
    k = int(np.argmax(y))
    if 0 < k < y.size - 1:
        y0, y1, y2 = y[k - 1], y[k], y[k + 1]
        den = y0 - 2.0 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den != 0.0 else 0.0
        return t[k] + off * (t[1] - t[0]), y1 - 0.25 * (y0 - y2) * off
    return t[k], y[k]


def settled_wave(rec, stations, d, baseline_dn=0.0):
    """The wave measured at the stations: arrival (time of the peak overlap of the station's
    contact), peak overlap and peak velocity of each station, the speed from a straight-line
    fit of arrival against position (spacings/s → m/s), and the width: the full width at half
    maximum of the velocity pulse in time times the speed, in diameters."""
    stations = np.asarray(stations)
    arr, pk, pv, fw = [], [], [], []
    for s in range(stations.size):
        ta, p = _peak(rec.t, rec.dn[:, s] - baseline_dn)
        arr.append(ta)
        pk.append(p)
        tv, vmax = _peak(rec.t, rec.v[:, s])
        pv.append(vmax)
        y = rec.v[:, s]
        k = int(np.argmax(y))
        h = 0.5 * y[k]
        i0 = k
        while i0 > 0 and y[i0] > h:
            i0 -= 1
        i1 = k
        while i1 < y.size - 1 and y[i1] > h:
            i1 += 1
        # linear interpolation of the two half-maximum crossings
        ta0 = rec.t[i0] + (h - y[i0]) / (y[i0 + 1] - y[i0]) * (rec.t[i0 + 1] - rec.t[i0])
        ta1 = rec.t[i1 - 1] + (h - y[i1 - 1]) / (y[i1] - y[i1 - 1]) * (rec.t[i1] - rec.t[i1 - 1])
        fw.append(ta1 - ta0)
    arr, pk, pv, fw = map(np.asarray, (arr, pk, pv, fw))
    slope = np.polyfit(stations * d, arr, 1)[0] if stations.size > 1 else np.nan
    V = 1.0 / slope
    return dict(arrival=arr, peak_dn=pk, peak_v=pv, fwhm_t=fw, speed=V, fwhm_d=fw * V / d)
