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

N_REGIONS = 4
MODELS = ("DE", "FE")


class Energies:
    """Kinetic and potential energies of states of one problem, (2, 4) arrays: model (DE,
    FE) × region (B^DE, B̂, B̃, B̄)."""

    def __init__(self, layout: Layout, mass: MassModel, law, qhat, K_blocks):
        self.layout, self.mass, self.law = layout, mass, law
        self.Np, self.Ne = layout.n_particles, layout.n_elements
        self.nP = 3 * self.Np
        self.nD = 4 * self.Ne + 3 if self.Ne else 0
        self.p_region = particle_regions(layout)
        self.c_region = layout.contact_region
        self.c_weight = layout.contact_weights(qhat) if self.Np > 1 else np.zeros((0, 3))
        self.e_region = layout.element_region
        self.K_blocks = K_blocks
        self._ref = None

    def set_reference(self, x0, kinematics0=None):
        """The state the excess energies are measured from (the preloaded one)."""
        x0 = np.asarray(x0, dtype=float).copy()
        self._ref = (x0, self._kin(x0, kinematics0))

    def _kin(self, x, kinematics):
        if kinematics is not None or not (self.Np > 1 and self.law is not None):
            return kinematics
        P = np.asarray(x[: self.nP]).reshape(-1, 3)
        return self.law.kinematics(P[:-1], P[1:])

    def potential_excess(self, x, kinematics=None) -> np.ndarray:
        """(2, 4) elastic energy above the tangent plane at the reference state (`set_reference`):
        the energy of a wave on a preload, local to contacts and elements (their sum is
        U - U₀ minus the work of the reference forces, i.e. of the preload)."""
        out = np.zeros((2, N_REGIONS))
        x = np.asarray(x, dtype=float)
        x0, kin0 = self._ref
        if self.Np > 1 and self.law is not None:
            parts = self.law.excess_parts(self._kin(x, kinematics), kin0)
            out[0] = self._by_region(np.einsum("cn,nc->n", parts, self.c_weight), self.c_region)
        if self.Ne:
            dofs, kw = self.K_blocks
            d = (x - x0)[self.nP : self.nP + self.nD][dofs]
            out[1] = self._by_region(0.5 * np.einsum("ea,eab,eb->e", d, kw, d), self.e_region)
        return out

    def _by_region(self, values, region) -> np.ndarray:
        return np.bincount(region, weights=values, minlength=N_REGIONS)[:N_REGIONS]

    def kinetic(self, v) -> np.ndarray:
        """(2, 4) kinetic energies of the logical velocity v."""
        out = np.zeros((2, N_REGIONS))
        v = np.asarray(v, dtype=float)
        if self.Np:
            tp = 0.5 * (self.mass.particle * v[: self.nP].reshape(-1, 3) ** 2).sum(axis=1)
            out[0] = self._by_region(tp, self.p_region)
        if self.Ne:
            ve = v[self.nP : self.nP + self.nD][self.mass.dofs]
            te = 0.5 * np.einsum("ea,eab,eb->e", ve, self.mass.blocks, ve)
            out[1] = self._by_region(te, self.e_region)
        return out

    def potential(self, x, kinematics=None) -> np.ndarray:
        """(2, 4) potential energies of the logical state x; ``kinematics`` (dn, dt, wsum,
        wdiff) of every contact, when known more accurately than from x (`system.precision`)."""
        out = np.zeros((2, N_REGIONS))
        x = np.asarray(x, dtype=float)
        if self.Np > 1 and self.law is not None:
            if kinematics is None:
                P = x[: self.nP].reshape(-1, 3)
                kinematics = self.law.kinematics(P[:-1], P[1:])
            parts = self.law.energy_parts(*kinematics)  # (3, Nc)
            uc = np.einsum("cn,nc->n", parts, self.c_weight)
            out[0] = self._by_region(uc, self.c_region)
        if self.Ne:
            dofs, kw = self.K_blocks
            d = x[self.nP : self.nP + self.nD][dofs]
            ue = 0.5 * np.einsum("ea,eab,eb->e", d, kw, d)
            out[1] = self._by_region(ue, self.e_region)
        return out


class EnergyBook:
    """The running external work and dissipation of a run, by model (module docstring)."""

    def __init__(self, nP: int, load_dofs, load_model: int):
        self.nP = nP
        self.load_dofs = np.asarray(load_dofs)
        self.load_model = load_model  # 0: the load acts on a particle, 1: on an FE node
        self.work = np.zeros(2)
        self.dissipated = np.zeros(2)

    def work_step(self, xl0, xl1, load_a):
        """The external work of a step from the load dofs' values alone (x[load_dofs] before and
        after): the same number as `step`'s without the whole state."""
        self.work[self.load_model] += float((np.asarray(xl1) - np.asarray(xl0)) @ load_a)

    def step(self, x0, x1, v0, v1, load_a, alpha_f, damping, mass: MassModel, nD: int):
        """Add the work and dissipation of one step (logical states, the load at the stage)."""
        dx = np.asarray(x1) - np.asarray(x0)
        self.work[self.load_model] += float(dx[self.load_dofs] @ load_a)
        if damping:
            va = np.asarray(v0) + alpha_f * (np.asarray(v1) - np.asarray(v0))
            mv = mass.times(va, self.nP, nD)
            self.dissipated[0] += damping * float(dx[: self.nP] @ mv[: self.nP])
            self.dissipated[1] += damping * float(dx[self.nP : self.nP + nD] @ mv[self.nP : self.nP + nD])


__all__ = ["Energies", "EnergyBook", "N_REGIONS", "MODELS"]
