"""Hertz–Mindlin contacts that may open (dynamics): no force at δn ≤ 0.

A static load that needs tension is an error (`solvers.diagnosis.ContactOpeningError`); in time a
sphere may bounce off its neighbour (the tail of a solitary wave in an uncompressed chain, a
tensile reflection): the contact is lost, it carries nothing — normal, tangential and
rolling parts alike — and its tangent is zero.  At δn > 0 the forces and the tangent are
exactly `model.contact.HertzMindlin`'s (eqs. 60-66); the normal force (4/3)E₀√R₀ δn₊^{3/2} and its
derivative are continuous through δn = 0.

The elastic energy of a contact (for the energy balance, `system.energy`):

    U = (8/15) E₀ √R₀ δn₊^{5/2}  +  ½ k₀ a(δn₊) δt²  +  ½ k_r w²

(w = ω^α + ω^β for the printed moment law, ω^α - ω^β for the consistent one).  Its first term
is the exact potential of f_x; the other two are the potentials of f_y and of the rolling
moment at fixed δn.  The laws are not conservative in general — the tangential force's
stiffness k₀a(δn) changes with δn, and the printed moment law puts -R f_y on sphere β where a
potential would put +R f_y — so U is a state function that measures the stored energy, and
the energy balance closes only for axial motion or the consistent law at fixed overlap.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mpdem_petsc.model.contact import HertzMindlin


@dataclass(frozen=True)
class OpeningHertzMindlin(HertzMindlin):
    """`HertzMindlin` whose contacts carry nothing at δn ≤ 0 (module docstring)."""

    @classmethod
    def of(cls, law: HertzMindlin) -> "OpeningHertzMindlin":
        return law if isinstance(law, cls) else cls(**asdict(law))

    def force_rows(self, dn, dt, wsum, wdiff, out=None):
        dn = np.asarray(dn, dtype=float)
        if not dn.size or dn.min() > 0.0:  # every contact closed (a NaN is not: min is NaN)
            return super().force_rows(dn, dt, wsum, wdiff, out=out)
        closed = dn > 0.0
        f = super().force_rows(np.where(closed, dn, 1.0), dt, wsum, wdiff, out=out)
        f[:, ~closed] = 0.0
        return f

    def tangent_entries(self, dn, dt, out=None):
        dn = np.asarray(dn, dtype=float)
        closed = dn > 0.0
        if closed.all():
            return super().tangent_entries(dn, dt, out=out)
        k = super().tangent_entries(np.where(closed, dn, 1.0), dt, out=out)
        k[:, ~closed] = 0.0
        return k

    def energy_parts(self, dn, dt, wsum, wdiff) -> np.ndarray:
        """(3, Nc) elastic energies (normal, tangential, rolling) of the module docstring."""
        dn = np.asarray(dn, dtype=float)
        dp = np.maximum(dn, 0.0)
        closed = dn > 0.0
        w = np.asarray(wsum if self.moment_law == "seed" else wdiff, dtype=float)
        out = np.empty((3, dn.size))
        out[0] = (8.0 / 15.0) * self.E0 * np.sqrt(self.R0) * dp**2.5
        out[1] = 0.5 * self.k0 * self.contact_radius(dp) * np.asarray(dt, float) ** 2
        out[2] = np.where(closed, 0.5 * self.k_roll * w * w, 0.0)
        return out

    def excess_parts(self, kin, ref) -> np.ndarray:
        """(3, Nc) energies above the tangent plane at the reference kinematics ``ref`` (the
        preloaded state): E(s) - E(s₀) - ∇E(s₀)·(s - s₀) for each part, s = (δn, δt, w) — the
        elastic energy a wave carries on top of a preload (quadratic for a small wave)."""
        dn, dt, ws, wd = (np.asarray(a, dtype=float) for a in kin)
        dn0, dt0, ws0, wd0 = (np.asarray(a, dtype=float) for a in ref)
        e, e0 = self.energy_parts(dn, dt, ws, wd), self.energy_parts(dn0, dt0, ws0, wd0)
        d0 = np.maximum(dn0, 0.0)
        closed0 = dn0 > 0.0
        w, w0 = (ws, ws0) if self.moment_law == "seed" else (wd, wd0)
        sq = np.sqrt(np.where(closed0, d0, 1.0))
        da = np.where(closed0, (0.5 / sq) if self.radius_law == "seed" else (0.5 * np.sqrt(self.R0) / sq), 0.0)
        grad_n = (4.0 / 3.0) * self.E0 * np.sqrt(self.R0) * d0**1.5
        kt0 = self.k0 * self.contact_radius(d0)
        out = e - e0
        out[0] -= grad_n * (dn - dn0)
        out[1] -= 0.5 * self.k0 * da * dt0**2 * (dn - dn0) + kt0 * dt0 * (dt - dt0)
        out[2] -= np.where(closed0, self.k_roll * w0, 0.0) * (w - w0)
        return out


__all__ = ["OpeningHertzMindlin"]
