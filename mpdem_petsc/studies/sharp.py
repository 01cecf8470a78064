"""The sharp-interface baseline of the wave benchmark (issue 15): the string joined directly
to the calibrated rod, no overlap, linearised at the preload.

The spheres 1 … J of the wave scene's B^DE and the sphere J on x_m = mesh_start, then the
rod from x_m to the clamp: sphere J *is* the rod's first node (its q_x, q_y, ω are the node's
u, v, θ) and carries half its mass and rotary inertia (the other half of its cell is the
rod's), so mass per length is the same on both sides.  Contacts are their tangent at the
preload (`model.contact.HertzMindlin.tangent`, symmetric for the consistent moment law), elements
the calibrated K_w = q̄·K^e (eqs. 54-58) and m^e (eqs. 42-48).  M ẍ + K x = 0 is integrated
by the trapezoidal rule (Newmark β = ¼, γ = ½: what TSALPHA2 with ρ∞ = 1 does to a linear
system) with the scene's Δt and t_m, from the scene's packet; the energy left of x_m at t_m
over all of it is the baseline's reflected fraction.

For the axial wave and the lumped linear element the reflection has a closed form
(`closed_form_reflection`): a chain (spacing d, spring k, mass m) joined at a node of mass
m/2 + M/2 to a lattice (spacing h, spring K = k d/h, mass M = m h/d), a wave e^{i(pjd - ωt)}
reflects with amplitude

    R = (cos(pd/2) - cos(qh/2)) / (cos(pd/2) + cos(qh/2)),   ω = 2√(k/m) sin(pd/2) = 2√(K/M) sin(qh/2)

(the junction's equation of motion with both dispersion relations: k sin(pd)(1 - R) =
K sin(qh)(1 + R)); |R| = 1 beyond the lattice's cut-off ω > 2√(K/M).  For d ≪ h it is
tan²(qh/4) ≈ (kh)²/16 (the issue's estimate), for h = 4d to leading order (kh)²(1 - d²/h²)/16.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.model.chain import bloch_packet, chain_at_preload, spectrum_weights
from mpdem_petsc.model.element import LOCAL_FIELD, element_stiffness
from mpdem_petsc.model.inertia import element_mass
from mpdem_petsc.scene.runs import section_of
from mpdem_petsc.scene.wave import law_of_wave


def _coo(blocks, dofs):
    """Rows, cols, vals of element blocks (n, b, b) on global dofs (n, b)."""
    r = np.broadcast_to(dofs[:, :, None], blocks.shape).ravel()
    c = np.broadcast_to(dofs[:, None, :], blocks.shape).ravel()
    return r, c, blocks.ravel()


def sharp_system(p):
    """(K, M as (rows, cols, vals), the free dofs, J, n) of the sharp-interface model of wave
    scene ``p`` (module docstring); dofs: 3 per sphere 1 … J, then the rod's dofs after its
    first node."""
    law = law_of_wave(p)
    chain = chain_at_preload(law, p["de_rho"], p["Fx"])
    d, h = chain.d, p["wave"]["h"]
    J = int(round(p["mesh_start"] / d)) + 1
    Ne = int(round((p["mesh_end"] - p["mesh_start"]) / h))
    n = 3 * J + 4 * Ne
    # contacts 1 … J-1 (tangent at the preload)
    kc = law.tangent(np.full(J - 1, chain.overlap), np.zeros(J - 1))
    cd = 3 * np.arange(J - 1)[:, None] + np.arange(6)[None, :]
    # elements: local FE dof g → 3(J-1) + g (first node = sphere J) for g < 3, else 3J + g - 3
    sec = section_of(p)
    ke = element_stiffness(sec, np.full(Ne, h), p["beam_form"])
    ke = np.asarray(p["qbar"], dtype=float)[LOCAL_FIELD][None, :, None] * ke
    me = element_mass(sec, np.full(Ne, h), p["fe_rho"], p["fe_mass"] == "lumped")
    g = 4 * np.arange(Ne)[:, None] + np.arange(7)[None, :]
    ed = np.where(g < 3, 3 * (J - 1) + g, 3 * J + g - 3)
    K = [np.concatenate(a) for a in zip(_coo(kc, cd), _coo(ke, ed))]
    mp = np.tile([chain.m, chain.m, chain.Ip], J)
    mp[-3:] *= 0.5
    diag = np.arange(3 * J)
    M = [np.concatenate(a) for a in zip((diag, diag, mp), _coo(me, ed))]
    free = np.ones(n, dtype=bool)
    free[3 * J + 4 * Ne - 3 :] = False  # the clamped last node
    return K, M, free, J, n, chain


def _mat(coo, free, n):
    keep = free[coo[0]] & free[coo[1]]
    idx = np.cumsum(free) - 1
    m = int(free.sum())
    A = PETSc.Mat().createAIJ((m, m), comm=PETSc.COMM_SELF)
    A.setPreallocationCOO(idx[coo[0][keep]].astype(PETSc.IntType), idx[coo[1][keep]].astype(PETSc.IntType))
    A.setValuesCOO(coo[2][keep].astype(PETSc.ScalarType), addv=PETSc.InsertMode.ADD_VALUES)
    A.assemble()
    return A


def _solver(A):
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setOperators(A)
    configure_direct(ksp, "sharp")
    return ksp


def run_sharp(p) -> dict:
    """Integrate the sharp-interface model of wave scene ``p`` to its t_m: E_inc, E_refl, E_trans
    (J), their fractions, the energy balance of the trapezoidal rule and its time steps."""
    Kc, Mc, free, J, n, chain = sharp_system(p)
    K, M = _mat(Kc, free, n), _mat(Mc, free, n)
    dt, t_m = p["wave"]["dt"], p["wave"]["t_measure"]
    steps = int(np.ceil(t_m / dt - 1e-9))
    x = chain.d * np.arange(J - 1)
    disp, vel = bloch_packet(chain, p["pulse"], x, p["pulse_amplitude"], p["pulse_center"], p["pulse_width"],
                             p["pulse_wavelength"])
    u0, v0 = np.zeros(n), np.zeros(n)
    u0[: 3 * (J - 1)], v0[: 3 * (J - 1)] = disp.ravel(), vel.ravel()
    u, v, a, w, r = (K.createVecRight() for _ in range(5))
    u.setArray(u0[free])
    v.setArray(v0[free])
    S = M.copy()
    S.axpy(0.25 * dt * dt, K)
    ks, km = _solver(S), _solver(M)
    K.mult(u, w)
    w.scale(-1.0)
    km.solve(w, a)

    def energy(uu, vv):
        M.mult(vv, w)
        K.mult(uu, r)
        return 0.5 * (vv.dot(w) + uu.dot(r))

    E0 = energy(u, v)
    a_new = a.duplicate()
    for _ in range(steps):
        u.axpy(dt, v)
        u.axpy(0.25 * dt * dt, a)  # predictor
        K.mult(u, w)
        w.scale(-1.0)
        ks.solve(w, a_new)
        u.axpy(0.25 * dt * dt, a_new)
        v.axpy(0.5 * dt, a)
        v.axpy(0.5 * dt, a_new)
        a_new.copy(a)
    E1 = energy(u, v)
    ue, ve = np.zeros(n), np.zeros(n)
    ue[free], ve[free] = u.getArray(), v.getArray()
    refl = _chain_energy(Kc, Mc, ue, ve, J)
    for obj in (K, M, S, ks, km, u, v, a, a_new, w, r):
        obj.destroy()
    return dict(E_inc=E0, E_refl=refl, E_trans=E1 - refl, reflected=refl / E0, transmitted=(E1 - refl) / E0,
                balance=(E1 - E0) / E0, steps=steps, J=J)


def _chain_energy(Kc, Mc, u, v, J) -> float:
    """Energy of spheres 1 … J-1 and of the contacts 1 … J-1 (rows and columns below 3J-3 for
    the masses, the contact blocks — the first (J-1)·36 stiffness entries — whole)."""
    nc = 36 * (J - 1)
    r, c, k = (a[:nc] for a in Kc)
    e_k = 0.5 * float(np.sum(u[r] * k * u[c]))
    r, c, m = Mc
    left = (r < 3 * (J - 1)) & (c < 3 * (J - 1))
    return e_k + 0.5 * float(np.sum(v[r[left]] * m[left] * v[c[left]]))


def closed_form_reflection(p) -> dict | None:
    """The axial, lumped-mass sharp interface's reflected energy fraction (module docstring):
    at the carrier, and averaged over the packet's energy spectrum; with the small-kh estimate
    (kh)²/16 squared.  None for a transverse packet or a consistent mass (no closed form here)."""
    if p["pulse"] != "u" or p["fe_mass"] != "lumped":
        return None
    chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
    d, h = chain.d, p["wave"]["h"]
    x = d * np.arange(int(round(p["mesh_start"] / d)))
    k, share = spectrum_weights(chain, "u", x, p["pulse_center"], p["pulse_width"], p["pulse_wavelength"])

    def energy_fraction(kk):
        s = np.sin(0.5 * kk * d)
        sq = s * h / d  # sin(qh/2) = ω/(2√(K/M)) with √(K/M) = √(k/m)·d/h
        inside = sq < 1.0
        cq = np.sqrt(np.clip(1.0 - sq * sq, 0.0, 1.0))
        cp = np.cos(0.5 * kk * d)
        R = np.where(inside, (cp - cq) / (cp + cq), 1.0)
        return R * R

    k0 = 2 * np.pi / p["pulse_wavelength"]
    return dict(carrier=float(energy_fraction(np.array([k0]))[0]), packet=float(np.sum(share * energy_fraction(k))),
                small_kh=float(((k0 * h) ** 2 / 16.0) ** 2))


def rod_bands(p, kind: str, n: int = 400) -> list[tuple[float, float]]:
    """The frequency bands (rad/s, lowest first) of the wave scene's rod, infinite and
    periodic: the Bloch problem of one element (axial: u; transverse: v, θ and the middle
    node's v) with its calibrated K_w and mass, over qh ∈ (0, π]."""
    sec = section_of(p)
    h = p["wave"]["h"]
    ke = element_stiffness(sec, np.array([h]), p["beam_form"])[0]
    ke = np.asarray(p["qbar"], dtype=float)[LOCAL_FIELD][:, None] * ke
    me = element_mass(sec, np.array([h]), p["fe_rho"], p["fe_mass"] == "lumped")[0]
    # local dofs kept, and which cell dof (and shift to the next cell) each one is
    local, cell, nxt = ([0, 4], [0, 0], [0, 1]) if kind == "u" else ([1, 2, 3, 5, 6], [0, 1, 2, 0, 1], [0, 0, 0, 1, 1])
    K, M = ke[np.ix_(local, local)], me[np.ix_(local, local)]
    nc = max(cell) + 1
    out = []
    for q in np.linspace(np.pi / n, np.pi, n):
        T = np.zeros((len(local), nc), complex)
        T[np.arange(len(local)), cell] = np.exp(1j * q * np.asarray(nxt))
        w2 = np.linalg.eigvals(np.linalg.solve(T.conj().T @ M @ T, T.conj().T @ K @ T)).real
        out.append(np.sqrt(np.sort(np.abs(w2))))
    w = np.array(out)
    return [(float(w[:, i].min()), float(w[:, i].max())) for i in range(w.shape[1])]


__all__ = ["sharp_system", "run_sharp", "closed_form_reflection", "rod_bands"]
