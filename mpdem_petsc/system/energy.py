"""Energies of a dynamic state, by model (DE, FE) and region (B^DE, B̂, B̃, B̄) (report eqs.
91-95, 110-121), and the discrete work and dissipation of a time step.

Kinetic energy (eqs. 91-93 with the partition of eqs. 110-113, `system.mass.MassModel`):

    T = Σ_p ½ m_w,p v_p²  (every particle dof: free, ghost; region of its centroid)
      + Σ_e ½ v_eᵀ m_w,e v_e  (region of the element)

Potential energy (eqs. 91-94 with the partition of eqs. 114-121): the contact energies of
`model.opening.OpeningHertzMindlin.energy_parts` (normal, tangential, rolling) weighted per
component by the contact weights (1, or 1 - q̂_c in the overlap; region of the contact
point), and ½ d_eᵀ k_w,e d_e of every element (K_w: region weight and q̄ rows, `system.problem`).
With the unsymmetric K^D of the printed θ equation, or q̄_v ≠ q̄_θ, ½dᵀK_w d is the energy of
its symmetric part: the FE is then not conservative either (`model.opening` for the contacts).

Work and dissipation of a step t₀ → t₁ of the generalized-α method (stage weight α_f):

    W_ext += (x₁ - x₀)·F_ext(t₀ + α_f Δt)          D += a (x₁ - x₀)ᵀ M (v₀ + α_f(v₁ - v₀))

With α_m = α_f = ½ (ρ∞ = 1, the trapezoidal rule) the stage equation M ā = F_ext - F_int(x̄)
- aMv̄ makes ΔT = (x₁ - x₀)ᵀMā exactly, so T + (W_int) - W_ext + D is conserved to round-off
and T + U - W_ext + D to the quadrature error of ∫F_int·dx (zero for a linear system).
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.regions import Layout
from mpdem_petsc.system.mass import MassModel, particle_regions
from mpdem_petsc.system.window import RankWindow

N_REGIONS = 4
MODELS = ("DE", "FE")


class Energies:
    """Kinetic and potential energies of states of one problem, (2, 4) arrays: model (DE,
    FE) × region (B^DE, B̂, B̃, B̄).  The states are a rank's window (`system.window.RankWindow`:
    every P and Ď unknown in serial); each energy is the sum over the rank's own particles,
    contacts and elements, and the whole system's one allreduce of those (2, 4) sums (a
    collective call on several ranks).  ``mass`` and ``K_blocks`` (dofs (n, 7), kw (n, 7, 7))
    may be a rank's part's (`system.mass.mass_model`'s ``part``, the problem's ``K_local``):
    they must hold the window's own elements and particles."""

    def __init__(self, layout: Layout, mass: MassModel, law, qhat, K_blocks, window: RankWindow | None = None):
        self.layout, self.mass, self.law = layout, mass, law
        self.Np, self.Ne = layout.n_particles, layout.n_elements
        self.w = w = window if window is not None else RankWindow(self.Np, self.Ne)
        self.nP = 3 * self.Np
        self.nD = 4 * self.Ne + 3 if self.Ne else 0
        (i0, i1), (c0, c1), (e0, e1) = w.particles, w.contacts, w.elements
        self.p_region = particle_regions(layout, (i0, i1))
        self.mp = mass.particle[i0 - mass.p0 : i1 - mass.p0] if self.Np else mass.particle
        self.c_region = layout.contact_region_in(c0, c1)  # (by range: no global array)
        self.c_weight = layout.contact_weights(qhat, c0, c1) if self.Np > 1 else np.zeros((0, 3))
        #: the own contacts' particles (α, β) as rows of the window's particles
        self._ca, self._cb = slice(c0 - i0, c1 - i0), slice(c0 - i0 + 1, c1 - i0 + 1)
        self.e_region = layout.element_region_in(e0, e1)
        self.edofs = w.element_dofs() if self.Ne else None
        self.me = mass.blocks[e0 - mass.e0 : e1 - mass.e0] if self.Ne else None
        self.kw = None
        if self.Ne and K_blocks is not None:
            dofs, kw = K_blocks
            k0 = int(dofs[0, 0]) // 4 if dofs.size else 0
            self.kw = kw[e0 - k0 : e1 - k0]
        self.K_blocks = K_blocks
        self._ref = None

    def set_reference(self, x0, kinematics0=None):
        """The state the excess energies are measured from (the preloaded one; a window state)."""
        x0 = np.asarray(x0, dtype=float).copy()
        self._ref = (x0, self._kin(x0, kinematics0))

    def _contacts(self) -> bool:
        c0, c1 = self.w.contacts
        return self.Np > 1 and self.law is not None and c1 > c0

    def _kin(self, x, kinematics):
        if kinematics is not None or not self._contacts():
            return kinematics
        P = self.w.P(x)
        return self.law.kinematics(P[self._ca], P[self._cb])

    def potential_excess(self, x, kinematics=None) -> np.ndarray:
        """(2, 4) elastic energy above the tangent plane at the reference state (`set_reference`):
        the energy of a wave on a preload, local to contacts and elements (their sum is
        U - U₀ minus the work of the reference forces, i.e. of the preload)."""
        out = np.zeros((2, N_REGIONS))
        x = np.asarray(x, dtype=float)
        x0, kin0 = self._ref
        if self._contacts():
            parts = self.law.excess_parts(self._kin(x, kinematics), kin0)
            out[0] = self._by_region(np.einsum("cn,nc->n", parts, self.c_weight), self.c_region)
        if self.kw is not None and self.kw.size:
            d = self.w.D(x - x0)[self.edofs]
            out[1] = self._by_region(0.5 * np.einsum("ea,eab,eb->e", d, self.kw, d), self.e_region)
        return self.w.sum(out)

    def _by_region(self, values, region) -> np.ndarray:
        return np.bincount(region, weights=values, minlength=N_REGIONS)[:N_REGIONS]

    def kinetic(self, v) -> np.ndarray:
        """(2, 4) kinetic energies of the (window) velocity v."""
        out = np.zeros((2, N_REGIONS))
        v = np.asarray(v, dtype=float)
        i0, i1 = self.w.particles
        if i1 > i0:
            tp = 0.5 * (self.mp * self.w.P(v)[: i1 - i0] ** 2).sum(axis=1)
            out[0] = self._by_region(tp, self.p_region)
        if self.Ne and self.me.size:
            ve = self.w.D(v)[self.edofs]
            te = 0.5 * np.einsum("ea,eab,eb->e", ve, self.me, ve)
            out[1] = self._by_region(te, self.e_region)
        return self.w.sum(out)

    def potential(self, x, kinematics=None) -> np.ndarray:
        """(2, 4) potential energies of the (window) state x; ``kinematics`` (dn, dt, wsum,
        wdiff) of every own contact, when known more accurately than from x (`system.precision`)."""
        out = np.zeros((2, N_REGIONS))
        x = np.asarray(x, dtype=float)
        if self._contacts():
            if kinematics is None:
                kinematics = self._kin(x, None)
            parts = self.law.energy_parts(*kinematics)  # (3, Nc)
            uc = np.einsum("cn,nc->n", parts, self.c_weight)
            out[0] = self._by_region(uc, self.c_region)
        if self.kw is not None and self.kw.size:
            d = self.w.D(x)[self.edofs]
            ue = 0.5 * np.einsum("ea,eab,eb->e", d, self.kw, d)
            out[1] = self._by_region(ue, self.e_region)
        return self.w.sum(out)

    def mass_work(self, dx, va) -> np.ndarray:
        """(2,) dxᵀ M va by model (window states): the whole system's, summed over the own
        particles and elements on several ranks (`EnergyBook.step`'s dissipation)."""
        out = np.zeros(2)
        i0, i1 = self.w.particles
        if i1 > i0:
            n = 3 * (i1 - i0)
            out[0] = float(np.asarray(dx)[:n] @ (self.mp.ravel() * np.asarray(va)[:n]))
        if self.Ne and self.me.size:
            de, ve = self.w.D(dx)[self.edofs], self.w.D(va)[self.edofs]
            out[1] = float(np.einsum("ea,eab,eb->", de, self.me, ve))
        return self.w.sum(out)


class EnergyBook:
    """The running external work and dissipation of a run, by model (module docstring).  The
    states are a rank's window (``window``, `system.window.RankWindow`; the whole in serial):
    the load's work is added by the rank that owns the loaded particle (or node) and summed."""

    def __init__(self, nP: int, load_dofs, load_model: int, window: RankWindow | None = None):
        self.nP = nP
        self.load_dofs = np.asarray(load_dofs)
        self.load_model = load_model  # 0: the load acts on a particle, 1: on an FE node
        self.window = window
        #: the load dofs' positions in the window (None on a rank that does not own them)
        self.load_pos = self.load_dofs
        if window is not None and not window.whole:
            pos = window.position(self.load_dofs)
            lo, hi = window.particles if load_model == 0 else window.nodes
            self.load_pos = pos if lo <= 0 < hi and (pos >= 0).all() else None
        self.work = np.zeros(2)
        self.dissipated = np.zeros(2)

    def _sum(self, a):
        return a if self.window is None or self.window.whole else self.window.sum(a)

    def load_values(self, x) -> np.ndarray:
        """x at the load dofs (zeros on a rank that does not own them)."""
        return np.asarray(x)[self.load_pos] if self.load_pos is not None else np.zeros(self.load_dofs.size)

    def work_step(self, xl0, xl1, load_a):
        """The external work of a step from the load dofs' values alone (`load_values` before
        and after): the same number as `step`'s without the whole state."""
        dw = float((np.asarray(xl1) - np.asarray(xl0)) @ load_a) if self.load_pos is not None else 0.0
        self.work[self.load_model] += self._sum(dw)

    def step(self, x0, x1, v0, v1, load_a, alpha_f, damping, mass: MassModel, nD: int, energies=None):
        """Add the work and dissipation of one step (window states, the load at the stage); on
        several ranks the dissipation's sums over the own entities (``energies.mass_work``)."""
        dx = np.asarray(x1) - np.asarray(x0)
        dw = float(dx[self.load_pos] @ load_a) if self.load_pos is not None else 0.0
        self.work[self.load_model] += self._sum(dw)
        if damping:
            va = np.asarray(v0) + alpha_f * (np.asarray(v1) - np.asarray(v0))
            if self.window is not None and not self.window.whole:
                self.dissipated += damping * energies.mass_work(dx, va)
                return
            mv = mass.times(va, self.nP, nD)
            self.dissipated[0] += damping * float(dx[: self.nP] @ mv[: self.nP])
            self.dissipated[1] += damping * float(dx[self.nP : self.nP + nD] @ mv[self.nP : self.nP + nD])


__all__ = ["Energies", "EnergyBook", "N_REGIONS", "MODELS"]
