"""Is the motion a dynamic run is about to integrate stable?  The flutter of the printed moment
law, the choice of the moment law in time, the energy-growth guard, and what a failing dynamic
run says about its cause (issue 20, items 1 and 7; docs/design/decisions/dynamics.md DY-10 to DY-18).

**Flutter of the printed moment law** (report eqs. 60-66).  Linearised about a uniform overlap
δn (the preload; δt = 0, ω = 0), contact ε's tangent K^ε = ∂f^INT,ε/∂q^ε (eqs. 62-65 mended,
`model.contact.HertzMindlin.tangent`) has the 3×3 blocks K_αα, K_αβ, K_βα, K_ββ on (q_x, q_y, ω) of
its spheres α (left) and β (right).  A sphere of the infinite string is α of the contact on its
right and β of the one on its left, so a Bloch wave q_n = Q e^{i n qd} (d = 2R) has the symbol

    K(qd) = K_αα + K_ββ + K_αβ e^{iqd} + K_βα e^{-iqd},      ω² = eig(M⁻¹ W K(qd))

with W = diag(w_u, w_v, w_θ) the weights of the contact force rows (1 in B^DE, 1 - q̂ in the
overlap, eqs. 114-115) and M = w_m diag(m, m, I_p) (w_m the kinetic weight of the spheres, 1 or
1 - r̂, eqs. 110-111).  A mode grows as e^{t/τ} with 1/τ = |Im ω| (either root of ω²).

* ``consistent``: the contact forces are the gradient of (8/15)E₀√R₀δn^{5/2} + ½k_t δt² +
  ½k_r(ω^α - ω^β)² at δt = 0, so K^ε is symmetric, K(qd) Hermitian, W M⁻¹ K(qd) similar to a
  Hermitian matrix: every ω² is real and ≥ 0 (stable).
* ``seed`` (as printed): f_ω^β = -f_ω^α = -(k_r(ω^α + ω^β) + R f_y).  The rolling block alone is
  k_r[[1, 1], [-1, -1]] on (ω^α, ω^β), whose symbol is 2i k_r sin(qd): ω² = 2i w_θ k_r sin(qd)/
  (w_m I_p) is complex, and the fastest mode (qd ≈ π/2, a period of four spheres) grows at
  1/τ ≈ √(w_θ k_r/(w_m I_p)), whatever the overlap: 1.34e7 1/s for the report's spheres
  (e-folding in 75 ns), for either contact radius.

Pure axial motion (no Fy, no M, no v or θ packet) never leaves the axial subspace: at δt = 0
and ω = 0 the forces f_y and f_ω are exactly zero, so q_y = ω = 0 stays exact and the printed
law is stable there.

**The moment law in time** (`choose_moment_law`, before the set-up): a dynamic run with the
printed law and any transverse or rotational motion (Fy, M, a v or θ packet) uses the
consistent law instead when the printed law came from a preset (and says so: one line, and
``contact_moment`` = consistent with ``contact_moment_requested``/``contact_moment_reason`` in
the results file's parameters); when the user typed ``contact_moment = seed`` (command line, API
keyword, own scene file: ``parameter_sources`` of `scene.resolve.resolve`) it is refused (`SceneError`,
exit 2) naming the flutter, its growth rate and the remedy; ``-allow_flutter`` runs the printed
law anyway (dynamic relaxation) and `integrator_note` says, from the integrator's own
amplification matrix, whether its step damps the fluttering modes.

**Energy-growth guard** (`GrowthGuard`): a dynamic run whose energy T + U + D - W_ext grows by
more than `GROWTH_TOL` of the energy put in stops with `GrowingMotionError` (exit 3), whatever
``-allow_large_deformation`` says.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from functools import partial

import numpy as np

from mpdem_petsc.errors import ConvergenceError, GrowingMotionError, SceneError, ValidityError
from mpdem_petsc.model.chain import reference_overlap
from mpdem_petsc.model.inertia import sphere_mass
from mpdem_petsc.model.regions import FREE_HAT, GHOST
from mpdem_petsc.scene.runs import law_of
from mpdem_petsc.system.mass import particle_mass_weights

#: the growth guard's tolerance on T + U + D - W_ext - (T + U)(0), relative to the energy put
#: in (module docstring; docs/design/decisions/dynamics.md DY-16): a conservative model integrated by the
#: implicit default (the balance closes to the quadrature error of ∫F·dx, ≤ 1e-4 measured), by
#: velocity Verlet (its energy oscillates by O((ω_max Δt)²) in the top modes: 5e-3 measured on a
#: θ packet), and a non-conservative one (the printed θ equation of the element, q̄_v ≠ q̄_θ or
#: q̂_v ≠ q̂_θ, the printed moment law: the work of the non-symmetric forces, bounded while the
#: motion is, 0.6 measured over 4 ms of a v packet through the full overlap)
#: A run without -preload closes its contacts in time (a Hertz impact: the contact stiffness
#: jumps from 0, unresolved by any step): its balance error is that of the impact, 3e-3 to 5e-3
#: measured on the string under a step Fx of 10-25 kN at the default step; it takes the
#: explicit tolerance.
GROWTH_TOL = 1e-2
GROWTH_TOL_EXPLICIT = 1e-1
GROWTH_TOL_NONCONSERVATIVE = 10.0
#: the Bloch wavenumbers qd in (0, π] of the verdict's grid (plus a refinement of its maximum)
N_Q = 1025


# ---------------------------------------------------------------------------------- the cell
def cell_tangent(law, dn: float) -> np.ndarray:
    """K^ε (6×6) of one contact at overlap ``dn`` and δt = 0 (eqs. 62-65 mended)."""
    return law.tangent(np.array([float(dn)]), np.array([0.0]))[0]


def bloch_symbol(law, dn: float, qd) -> np.ndarray:
    """K(qd) = K_αα + K_ββ + K_αβ e^{iqd} + K_βα e^{-iqd}, shape (nq, 3, 3) (module docstring)."""
    K = cell_tangent(law, dn)
    qd = np.atleast_1d(np.asarray(qd, dtype=float))
    e = np.exp(1j * qd)[:, None, None]
    return (K[:3, :3] + K[3:, 3:])[None] + K[:3, 3:][None] * e + K[3:, :3][None] / e


def bloch_omega2(law, m: float, inertia: float, dn: float, qd, weights=(1.0, 1.0, 1.0),
                 mass_weight: float = 1.0) -> np.ndarray:
    """ω² of the periodic string cell at wavenumbers ``qd``, shape (nq, 3), complex: the
    eigenvalues of M⁻¹ W K(qd) (module docstring), sorted by real part."""
    minv = np.array([1.0 / m, 1.0 / m, 1.0 / inertia]) / float(mass_weight)
    A = (minv * np.asarray(weights, dtype=float))[None, :, None] * bloch_symbol(law, dn, qd)
    lam = np.linalg.eigvals(A)
    return np.take_along_axis(lam, np.argsort(lam.real, axis=1), axis=1)


def growth_rates(omega2) -> np.ndarray:
    """1/τ = |Im √ω²| of each ω² (1/s): 0 for a real ω² ≥ 0, √|ω²| for a real ω² < 0 (a static
    instability), > 0 for a complex one (flutter).  ω² within 1e-10 of the largest |ω²| of the
    same row of being real and ≥ 0 count as such (round-off of a zero frequency)."""
    w2 = np.atleast_2d(np.asarray(omega2, dtype=complex))
    scale = np.max(np.abs(w2), axis=-1, keepdims=True)
    re = np.where(np.abs(w2.real) <= 1e-10 * scale, 0.0, w2.real)
    im = np.where(np.abs(w2.imag) <= 1e-10 * scale, 0.0, w2.imag)
    return np.abs(np.sqrt(re + 1j * im).imag)


@dataclass(frozen=True)
class Verdict:
    """The stability of one periodic cell at one overlap: the fastest growth rate (1/s) over
    the Bloch wavenumbers, where it is, and the size of the tangent's non-symmetric part."""

    moment_law: str
    overlap: float
    rate: float  # 1/τ, 0 when every ω² is real and ≥ 0
    qd: float  # the wavenumber of the fastest growth (0 when stable)
    asymmetry: float  # ‖S - Sᵀ‖ / ‖S + Sᵀ‖ of the mass-scaled contact tangent S = M^-1/2 K^ε M^-1/2
    weights: tuple = (1.0, 1.0, 1.0)
    mass_weight: float = 1.0

    @property
    def stable(self) -> bool:
        return self.rate == 0.0

    @property
    def tau(self) -> float:
        return 1.0 / self.rate if self.rate > 0.0 else np.inf


def verdict(law, m: float, inertia: float, dn: float, weights=(1.0, 1.0, 1.0), mass_weight: float = 1.0,
            nq: int = N_Q) -> Verdict:
    """The `Verdict` of the periodic cell: ω² on qd ∈ (0, π] (``nq`` points, which hold π/2),
    the maximum growth refined by golden-section search between its grid neighbours."""
    qd = np.linspace(0.0, np.pi, nq)[1:]
    rates = growth_rates(bloch_omega2(law, m, inertia, dn, qd, weights, mass_weight)).max(axis=1)
    s = 1.0 / np.sqrt(np.tile([m, m, inertia], 2))
    K = s[:, None] * cell_tangent(law, dn) * s[None, :]  # M^-1/2 K^ε M^-1/2: the ω rows weigh in
    asym = float(np.linalg.norm(K - K.T) / max(np.linalg.norm(K + K.T), 1e-300))
    i = int(np.argmax(rates))
    if not rates[i] > 0.0:
        return Verdict(law.moment_law, float(dn), 0.0, 0.0, asym, tuple(weights), float(mass_weight))

    def f(q):
        return float(growth_rates(bloch_omega2(law, m, inertia, dn, [q], weights, mass_weight)).max())

    a, b = qd[max(i - 1, 0)], qd[min(i + 1, qd.size - 1)]
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(60):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    best = max((rates[i], qd[i]), (fc, c), (fd, d))
    return Verdict(law.moment_law, float(dn), float(best[0]), float(best[1]), asym, tuple(weights),
                   float(mass_weight))


def cells(layout, qhat, mass_weights=None, chunk: int = 1 << 16):
    """The distinct periodic cells of a layout's contacts: (row weights, kinetic weight of the
    spheres) for every class of contacts (B^DE; the overlap), skipping massless spheres.
    ``mass_weights``: (Np,) kinetic weights of the spheres (default 1), or a function of a
    range (a, b) giving theirs.  The contacts are read ``chunk`` at a time by range
    (`Layout.contact_weights(qhat, a, b)`): the distinct rows of every chunk, then of those
    (the same set as of all at once), no array of global length."""
    Nc = layout.n_particles - 1
    if Nc < 1:
        return []
    if mass_weights is None or callable(mass_weights):
        of = mass_weights or (lambda a, b: np.ones(b - a))
    else:
        arr = np.asarray(mass_weights, dtype=float)
        of = lambda a, b: arr[a:b]  # noqa: E731
    found = []
    for a in range(0, Nc, chunk):
        b = min(a + chunk, Nc)
        w = np.round(layout.contact_weights(qhat, a, b), 12)
        found.append(np.unique(np.column_stack([w, np.round(of(a, b), 12)]), axis=0))
    rows = np.unique(np.concatenate(found), axis=0)
    return [(tuple(float(x) for x in r[:3]), float(r[3])) for r in rows if r[3] > 0.0]


def scene_verdict(law, m, inertia, dn, layout, qhat, mass_weights=None) -> Verdict | None:
    """The fastest-growing cell of a layout (`cells`, `verdict`); None without contacts."""
    out = [verdict(law, m, inertia, dn, w, mw) for w, mw in cells(layout, qhat, mass_weights)]
    return max(out, key=lambda v: v.rate) if out else None


# ------------------------------------------------------------------ the integrator's amplification
def alpha2_radius(omega2, dt: float, alpha, damping: float = 0.0) -> np.ndarray:
    """Spectral radius of one generalized-α step (TSALPHA2's (α_m, α_f, γ, β), x_α = x₀ + α(x₁ - x₀))
    on the modal equation ẍ + a ẋ + ω² x = 0 (mass-proportional damping a is modal), for each
    (complex) ω²: the amplification matrix on (x, Δt ẋ, Δt² ẍ) of

        x₁ = x₀ + Δt ẋ₀ + Δt²((½ - β)ẍ₀ + β ẍ₁),   ẋ₁ = ẋ₀ + Δt((1 - γ)ẍ₀ + γ ẍ₁),
        ẍ_{α_m} + a ẋ_{α_f} + ω² x_{α_f} = 0."""
    am, af, gam, beta = (float(v) for v in alpha)
    W = np.atleast_1d(np.asarray(omega2, dtype=complex)) * dt * dt
    xi = float(damping) * dt
    den = am + xi * af * gam + W * af * beta
    # ẍ₁Δt² = -(c_x x₀ + c_v Δtẋ₀ + c_a Δt²ẍ₀)/den
    cx = W
    cv = xi + W * af
    ca = (1.0 - am) + xi * af * (1.0 - gam) + W * af * (0.5 - beta)
    a1 = -np.stack([cx, cv, ca], axis=-1) / den[:, None]
    A = np.zeros(W.shape + (3, 3), dtype=complex)
    A[:, 2] = a1
    A[:, 0] = np.array([1.0, 1.0, 0.5 - beta])[None] + beta * a1
    A[:, 1] = np.array([0.0, 1.0, 1.0 - gam])[None] + gam * a1
    return np.max(np.abs(np.linalg.eigvals(A)), axis=-1)


def verlet_radius(omega2, dt: float, damping: float = 0.0) -> np.ndarray:
    """Spectral radius of one velocity-Verlet step (the damping force at the velocity of the
    start of each kick, `dynamic.explicit`) on ẍ + a ẋ + ω² x = 0, on (x, Δt ẋ)."""
    W = np.atleast_1d(np.asarray(omega2, dtype=complex)) * dt * dt
    xi = float(damping) * dt
    A = np.zeros(W.shape + (2, 2), dtype=complex)
    # V_h = V0 - ½(W X0 + ξ V0); X1 = X0 + V_h; V1 = V_h - ½(W X1 + ξ V_h)
    vh_x, vh_v = -0.5 * W, 1.0 - 0.5 * xi
    x1_x, x1_v = 1.0 + vh_x, vh_v
    A[:, 0, 0], A[:, 0, 1] = x1_x, x1_v
    A[:, 1, 0] = vh_x * (1.0 - 0.5 * xi) - 0.5 * W * x1_x
    A[:, 1, 1] = vh_v * (1.0 - 0.5 * xi) - 0.5 * W * x1_v
    return np.max(np.abs(np.linalg.eigvals(A)), axis=-1)


# ------------------------------------------------------------------------ the moment law in time
def transverse_motion(p: dict) -> str:
    """What makes a dynamic run move transversely or rotate ('' for pure axial motion)."""
    why = []
    if p.get("Fy", 0.0) != 0.0:
        why.append(f"Fy = {p['Fy']:g} N")
    if p.get("M", 0.0) != 0.0:
        why.append(f"M = {p['M']:g} N*m")
    if p.get("pulse", "none") in ("v", "theta"):
        why.append(f"a {p['pulse']} pulse")
    return ", ".join(why)


def _sphere(p):

    return sphere_mass(p["de_radius"], p.get("de_rho", 2500.0))


def _reference_overlap(p, law, m):

    if p.get("preload"):
        return reference_overlap(law, abs(p["Fx"]))
    return reference_overlap(law, max(abs(p["Fx"]), abs(p["Fy"])),
                             abs(p["pulse_amplitude"]) if p.get("pulse", "none") != "none" else 0.0, m)


def _mass_weights(layout, p, a: int = 0, b: int | None = None):
    """Kinetic weight of spheres a … b − 1 (all by default) before the set-up: 1, 1 - r̂ for
    the free spheres of the overlap (eqs. 110-111); by range from the layout's roles."""
    role = layout.particle_role if b is None else layout.particle_role_in(a, b)
    w = np.ones(role.size)
    w[(role == FREE_HAT) | (role == GHOST)] = 1.0 - float(p.get("rhat", 0.0))
    return w


def rate_text(v: Verdict) -> str:
    return f"growth rate 1/tau = {v.rate:.3g} 1/s (e-folding in {v.tau * 1e9:.3g} ns)"


def choose_moment_law(p: dict, runs, notify=None) -> None:
    """Before the set-up of a dynamic run (module docstring): keep, replace or refuse the printed
    moment law.  Changes ``p`` and the runs' laws in place when it replaces it; raises
    `SceneError` when the user typed it; ``notify`` (a callable taking one line; default a
    `UserWarning`) says so."""
    if not p.get("dynamics") or p.get("contact_moment") != "seed":
        return
    lawful = [r for r in runs if r.law is not None and r.layout.n_particles > 1]
    motion = transverse_motion(p)
    if not lawful or not motion:
        return
    m, inertia = _sphere(p)
    law = lawful[0].law
    dn = _reference_overlap(p, law, m)
    v = max((scene_verdict(law, m, inertia, dn, r.layout, r.qhat, partial(_mass_weights, r.layout, p))
             for r in lawful),
            key=lambda x: -1.0 if x is None else x.rate)
    if v is not None and v.stable:
        return
    where = p.get("parameter_sources", {}).get("contact_moment")
    if v is None:
        # every sphere of the string hands its kinetic energy to the continuum (r̂ = 1 on a full
        # overlap): no periodic cell has a mass of its own, so no growth rate is defined, but the
        # printed law's tangent is still not symmetric (not a potential): the motion it drives
        # through the continuum's mass is not conservative either (decision DY-15)
        what = ("the printed moment law (contact_moment = seed) is not conservative under transverse or "
                f"rotational motion ({motion}): its contact tangent is not symmetric; no growth rate is defined "
                f"here (r-hat = {float(p.get('rhat', 0.0)):g}: the spheres carry no mass of their own)")
    else:
        p["flutter_rate"] = v.rate
        cell = "the string's periodic cell" if v.weights == (1.0, 1.0, 1.0) and v.mass_weight == 1.0 else \
            f"the overlap's periodic cell (contact weights {', '.join(f'{w:g}' for w in v.weights)})"
        what = (f"the printed moment law (contact_moment = seed) flutters in dynamics with transverse or "
                f"rotational motion ({motion}): linearised at the run's overlap {dn:.3g} m, {cell} has complex "
                f"omega^2, {rate_text(v)}")
    if p.get("allow_flutter"):
        p["contact_moment_reason"] = f"{what}; kept: allow_flutter"
        return
    if where is not None:
        grows = ", so every transverse motion explodes" if v is not None else ""
        raise SceneError(f"{where}: contact_moment = 'seed' is refused for this dynamic run: {what}{grows}; allowed: -contact_moment consistent (rigid-rotation "
                         "invariant, conservative), or -allow_flutter for dynamic relaxation with the printed law "
                         "(damped by -ts_alpha_radius < 1)")
    p["contact_moment"] = "consistent"
    p["contact_moment_requested"] = f"seed (preset {p.get('scene')!r})"
    p["contact_moment_reason"] = f"{what}; this run uses contact_moment = consistent instead"
    for r in lawful:
        r.law = dataclasses.replace(r.law, moment_law="consistent")
    say(notify, f"note: {what}; this dynamic run uses contact_moment = consistent instead (the preset's "
                "seed is not typed: give -contact_moment seed -allow_flutter for dynamic relaxation with it)")


def say(notify, line: str) -> None:
    if notify is not None:
        notify(line)
    else:
        warnings.warn(line, UserWarning, stacklevel=4)


def integrator_note(integ, notify=None) -> None:
    """With ``-allow_flutter`` and the printed law: once the TS is configured, the largest
    per-step amplification of the integrator over the fluttering modes of the periodic cell
    (at the chain's wavenumbers π/(2N_c) … π), against the exact e^{Δt/τ}: why a dynamic
    relaxation converges (ρ < 1) or why it will not.  Recorded in the run's parameters."""
    p, pb = integ.p, integ.pb
    if not p.get("allow_flutter") or pb.law is None or pb.law.moment_law != "seed" or pb.Nc < 1:
        return
    if not transverse_motion(p):
        return
    mass = integ.mass
    m, _, inertia = mass.sphere
    if mass.particle.shape[0] == pb.Np:
        with np.errstate(divide="ignore", invalid="ignore"):
            mw = np.where(mass.particle_unweighted[:, 0] > 0, mass.particle[:, 0] / mass.particle_unweighted[:, 0], 0.0)
    else:  # (a rank's part's masses: the weights of every sphere, eqs. 110-111)
        mw = particle_mass_weights(pb.layout, p.get("rhat", 0.0))
    law = pb.law
    dn = max(integ.overlap, 1e-300)
    found = [(w, x) for w, x in cells(pb.layout, pb.qhat, mw)]
    qd = np.linspace(np.pi / (2.0 * max(pb.Nc, 1)), np.pi, 2049)
    worst, rate = 0.0, 0.0
    for w, x in found:
        w2 = bloch_omega2(law, m, inertia, dn, qd, w, x).ravel()
        g = growth_rates(w2[None])[0]
        flutter = w2[g > 0.0]
        if not flutter.size:
            continue
        rate = max(rate, float(g.max()))
        dt = integ.ts.getTimeStep()
        rho = alpha2_radius(flutter, dt, integ.alpha, integ.damping) if integ.explicit is None else \
            verlet_radius(flutter, dt, integ.damping)
        worst = max(worst, float(rho.max()))
    if rate == 0.0:
        return
    dt = integ.ts.getTimeStep()
    kind = "generalized-alpha" if integ.explicit is None else "velocity Verlet"
    am, af = integ.alpha[0], integ.alpha[1]
    rho_inf = (2.0 - am) / (1.0 + am) if integ.explicit is None else float("nan")
    step = f"dt = {dt:.3g} s" + (f", rho_inf = {rho_inf:.3g} (alpha_m = {am:.3g}, alpha_f = {af:.3g})"
                                  if integ.explicit is None else "") + f", damping {integ.damping:g} 1/s"
    exact = rate * dt
    grow = f"e^{exact:.3g}" if exact < 700 else f"10^{exact / np.log(10):.3g}"
    if worst < 1.0:
        line = (f"allow_flutter: the printed moment law flutters ({rate_text_v(rate)}), exactly a growth of {grow} "
                f"per step, but {kind} at {step} multiplies the fluttering modes by at most {worst:.4g} per step "
                "(< 1): they are damped, so the run can converge (dynamic relaxation)")
    else:
        line = (f"allow_flutter: the printed moment law flutters ({rate_text_v(rate)}); {kind} at {step} "
                f"multiplies the fluttering modes by up to {worst:.6g} per step (>= 1): they are not damped and "
                "will grow (expect the energy-growth stop); -ts_alpha_radius < 1 with a step dt >> tau damps them")
    p["flutter_rate"] = rate
    p["flutter_step_amplification"] = worst
    p["flutter_note"] = line
    say(notify, line)


def rate_text_v(rate: float) -> str:
    return f"growth rate 1/tau = {rate:.3g} 1/s, e-folding in {1e9 / rate:.3g} ns"


# ------------------------------------------------------------------------------ the growth guard
def nonconservative_reasons(pb, p: dict) -> list[str]:
    """Why the motion of a dynamic run does not conserve T + U - W_ext + D (up to the
    integrator); empty when it does: axial motion always; transverse motion with the consistent
    moment law (or no contacts), a symmetric element (``beam_form = symmetric``) with
    q̄_v = q̄_θ (or no FE), and q̂_v = q̂_θ in a coupled scene (unequal row weights make the
    weighted tangent non-symmetric)."""
    if not transverse_motion(p):
        return []
    why = []
    if pb.law is not None and pb.Nc and pb.law.moment_law != "consistent":
        why.append("the printed moment law")
    if pb.Ne and pb.beam_form != "symmetric":
        why.append("the printed element's theta equation (beam_form seed)")
    if pb.Ne and pb.qbar[1] != pb.qbar[2]:
        why.append(f"q-bar_v = {pb.qbar[1]:g} != q-bar_theta = {pb.qbar[2]:g}")
    if pb.coupled and pb.qhat[1] != pb.qhat[2]:
        why.append(f"q-hat_v = {pb.qhat[1]:g} != q-hat_theta = {pb.qhat[2]:g}")
    return why


def conservative(pb, p: dict) -> bool:
    """Whether T + U - W_ext + D is a conserved quantity of the run (`nonconservative_reasons`)."""
    return not nonconservative_reasons(pb, p)


class GrowthGuard:
    """T + U + D - W_ext - (T + U)(0) > `GROWTH_TOL` × (energy put in) ends the run: the energy put
    in is the larger of the initial packet's (kinetic + elastic above the preload's tangent plane)
    and |W_ext|.  Checked every ``every`` steps (≤ 10, so that no growth overflows between
    checks) and at every stored frame, before the validity check (whose refusal it would
    otherwise be mistaken for)."""

    def __init__(self, recorder, tol: float | None = None):
        self.rec = recorder
        self.conservative = conservative(recorder.pb, recorder.p)
        if tol is None:
            tol = GROWTH_TOL_NONCONSERVATIVE if not self.conservative else \
                GROWTH_TOL if recorder.run.explicit is None and recorder.p.get("preload") else GROWTH_TOL_EXPLICIT
        self.tol = float(tol)
        self.every = max(1, min(int(recorder.every), 10))
        self.E0 = self.E_in = None

    def nonconservative_note(self) -> str:
        """The summary's line for a model whose T + U + D - W_ext is not conserved (`conservative`)."""
        why = ", ".join(nonconservative_reasons(self.rec.pb, self.rec.p))
        return (f"this model is not conservative under transverse motion ({why}): the energy balance T+U+D-W "
                "is not a conservation law here and may swing; only growth beyond "
                f"{self.tol:g} times the energy put in stops the run (-contact_moment consistent, -beam_form "
                "symmetric and equal v/theta weights make it one)")

    def start(self, frame) -> None:
        self.E0 = float(frame.kinetic.sum() + frame.potential.sum())
        exc = 0.0 if frame.excess is None else float(frame.excess.sum())
        self.E_in = float(frame.kinetic.sum()) + max(exc, 0.0)

    def check(self, k, t, x, v, U) -> GrowingMotionError | None:
        rec = self.rec
        pb = rec.pb
        kin = rec.kinematics(x, U)
        T = float(rec.energies.kinetic(v).sum())
        Up = float(rec.energies.potential(x, kin).sum())
        W, D = float(rec.book.work.sum()), float(rec.book.dissipated.sum())
        e = T + Up + D - W - self.E0
        scale = max(self.E_in, abs(W), 1e-300)
        # (a run at rest: e is the round-off of T + U, sums of O(U(0)) numbers)
        if np.isfinite(e) and (e <= self.tol * scale or e <= 1e-8 * abs(self.E0)):
            return None
        grown = "beyond every float" if not np.isfinite(e) else f"{e / scale:.3g} times"
        law = getattr(pb.law, "moment_law", None)
        hint = ""
        if law == "seed" and transverse_motion(rec.p):
            hint = ("; the printed moment law flutters under transverse motion (-contact_moment consistent, or "
                    "-ts_alpha_radius < 1 with a large step for dynamic relaxation)")
        return GrowingMotionError(
            f"the motion is growing without a source: at time step {k} (t = {t:.6g} s) the energy T + U + D - W_ext "
            f"has grown by {grown} the energy put in ({scale:.3g} J; tolerance {self.tol:g}), kinetic energy "
            f"{T:.3g} J{hint}; the run is stopped whatever -allow_large_deformation says",
            step=k, time=t, ratio=e / scale if np.isfinite(e) else np.inf)


# ------------------------------------------------------------------------ what a failure means
def step_load(p: dict) -> bool:
    """The loads act as a step at t = 0 on an unloaded chain (no -preload, no ramp)."""
    return bool(p.get("dynamics")) and not p.get("preload") and p.get("load_history", "step") == "step" \
        and (p.get("Fx", 0.0) != 0.0 or p.get("Fy", 0.0) != 0.0 or p.get("M", 0.0) != 0.0)


def explain_failure(exc, p: dict):
    """Add the cause and the remedy to the error of a dynamic run whose loads are a step on an
    unloaded chain: a solver failure at the first steps (a transverse step load on spheres with
    no overlap, hence no tangential stiffness), a validity refusal (the dynamic overshoot of a
    suddenly applied load).  Returns ``exc`` (its message extended)."""

    if not step_load(p) or "particles" not in p:
        return exc
    remedy = ("give -preload (start at rest from the static solution under Fx) or -load_history ramp -load_time T "
              "(T several transit times)")
    if isinstance(exc, ValidityError):
        why = (f"; the loads (Fx = {p['Fx']:g} N, Fy = {p['Fy']:g} N) are applied as a step at t = 0 without "
               f"-preload, and the dynamic response of a suddenly applied load overshoots the static one")
        if exc.quantity == "overlap/radius" and p.get("Fx", 0.0) > 0.0:

            static = float(law_of(p).overlap_for_force(p["Fx"])) / p["de_radius"]
            why += f" (static overlap/radius under Fx: {static:.3g})"
        exc.args = (f"{exc}{why}: {remedy}",)
    elif isinstance(exc, (ConvergenceError, GrowingMotionError)) and (p.get("Fy", 0.0) != 0.0 or p.get("M", 0.0) != 0.0):
        exc.args = (f"{exc}; cause: Fy = {p['Fy']:g} N, M = {p.get('M', 0.0):g} N*m applied as a step at t = 0 to "
                    "a chain with no axial preload: the contacts have no overlap yet, so no tangential stiffness "
                    f"resists the transverse load; {remedy}",)
    elif isinstance(exc, GrowingMotionError):
        exc.args = (f"{exc}; cause: the loads are applied as a step at t = 0 to a chain with no axial preload (a "
                    f"Hertz impact the step does not resolve); {remedy}",)
    return exc


__all__ = ["GROWTH_TOL", "GROWTH_TOL_EXPLICIT", "GROWTH_TOL_NONCONSERVATIVE", "conservative",
           "nonconservative_reasons", "Verdict", "cell_tangent", "bloch_symbol", "bloch_omega2",
           "growth_rates", "verdict", "cells", "scene_verdict", "alpha2_radius", "verlet_radius",
           "transverse_motion", "choose_moment_law", "integrator_note", "GrowthGuard", "explain_failure",
           "step_load", "rate_text", "say", "rate_text_v"]
