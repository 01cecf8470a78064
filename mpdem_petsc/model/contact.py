"""Glued Hertz–Mindlin contact between equal spheres (report §2.3, eqs. 60-66).

Contact ε joins sphere α (left) and sphere β (right) of the string; each sphere carries
(q_x, q_y, ω).  With the relative kinematics

    δn = q_x^α - q_x^β                          (eq. 60, > 0 in compression)
    δt = q_y^α - q_y^β + R(ω^α + ω^β)            (eq. 61)

the contact forces are

    f_x = (4/3) E0 √R0 δn^{3/2},  E0 = E/(2(1-ν²)), R0 = R/2            (60)
    f_y = 4μ a δt / (2-ν),       μ = E/(2(1+ν))                          (61)
    f_ω = B 4μ/(2-ν) R^{5/2} (ω^α + ω^β) + R f_y                          (66)

and f^INT,ε = [f_x, f_y, f_ω, -f_x, -f_y, -f_ω] on (α, β) (eq. 62).  "Glued" means no
sliding: f_y is the full elastic Mindlin force (no Coulomb cap).

The tangent printed in eq. 64 is wrong (∂δt/∂q misses the R's, and the first term of ∂f_y/∂q
misses δt).  `HertzMindlin.tangent` is the consistent derivative of the forces above; the tests
check it against central finite differences.

Variants (docs/theory/formulation.md; decisions in docs/design/decisions/formulation.md):
  * ``radius``: ``seed`` a = δn^½ as printed; ``mindlin`` a = (R0 δn)^½.
  * ``moment``: ``seed`` as printed (β gets -f_ω, the rolling term acts on ω^α + ω^β and so
    resists a rigid rotation); ``consistent`` f_ω^α = k_r(ω^α - ω^β) + R f_y,
    f_ω^β = -k_r(ω^α - ω^β) + R f_y, which is invariant under a rigid rotation.

Hertz is undefined for δn ≤ 0 and carries no tension; callers must never evaluate it there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HertzMindlin", "CONTACT_RADII", "CONTACT_MOMENTS", "TANGENT_ROW", "TANGENT_COL"]

CONTACT_RADII = ("seed", "mindlin")
CONTACT_MOMENTS = ("seed", "consistent")

#: row (force component) and column (particle dof of α then β) of each of the 28 tangent
#: entries that are not identically zero (`HertzMindlin.tangent_entries`): f_x^α on (q_x^α,
#: q_x^β), f_y^α and f_ω^α on all six, then the same for β
TANGENT_ROW = np.repeat(np.arange(6), [2, 6, 6, 2, 6, 6])
TANGENT_COL = np.concatenate([[0, 3], np.arange(6), np.arange(6)] * 2)


@dataclass(frozen=True)
class HertzMindlin:
    """Material, geometry and variant of the contact law; all SI units."""

    E: float
    nu: float
    radius: float
    B: float = 50.0
    radius_law: str = "seed"
    moment_law: str = "seed"

    def __post_init__(self):
        if self.radius_law not in CONTACT_RADII:
            raise ValueError(f"radius_law (option -contact_radius) must be one of {CONTACT_RADII}, got {self.radius_law!r}")
        if self.moment_law not in CONTACT_MOMENTS:
            raise ValueError(f"moment_law (option -contact_moment) must be one of {CONTACT_MOMENTS}, got {self.moment_law!r}")

    @property
    def E0(self) -> float:
        return self.E / (2.0 * (1.0 - self.nu**2))

    @property
    def R0(self) -> float:
        return 0.5 * self.radius

    @property
    def mu(self) -> float:
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def k0(self) -> float:
        """4μ/(2-ν): the tangential stiffness per unit contact radius (eq. 61)."""
        return 4.0 * self.mu / (2.0 - self.nu)

    @property
    def k_roll(self) -> float:
        """Rotational stiffness B·4μ/(2-ν)·R^{5/2} of eq. 66."""
        return self.B * self.k0 * self.radius**2.5

    @property
    def dt_dq(self) -> np.ndarray:
        """∂δt/∂q^ε = [0, 1, R, 0, -1, R] (eq. 64 mended)."""
        R = self.radius
        return np.array([0.0, 1.0, R, 0.0, -1.0, R])

    # ---------------------------------------------------------------- closed forms
    def normal_force(self, dn):
        return (4.0 / 3.0) * self.E0 * np.sqrt(self.R0) * np.asarray(dn) ** 1.5

    def overlap_for_force(self, fx):
        """δn with f_x(δn) = fx: (3 fx / (4 E0 √R0))^{2/3}."""
        return (3.0 * np.asarray(fx, dtype=float) / (4.0 * self.E0 * np.sqrt(self.R0))) ** (2.0 / 3.0)

    def contact_radius(self, dn):
        dn = np.asarray(dn, dtype=float)
        return np.sqrt(dn) if self.radius_law == "seed" else np.sqrt(self.R0 * dn)

    def tangential_stiffness(self, dn):
        """k_t = 4μa/(2-ν) = ∂f_y/∂δt at overlap dn."""
        return self.k0 * self.contact_radius(dn)

    # ---------------------------------------------------------------- forces and tangent
    def forces(self, dn, dt, wsum, wdiff):
        """Contact forces f^INT,ε, shape (Nc, 6), from the relative kinematics.

        ``wsum`` = ω^α + ω^β and ``wdiff`` = ω^α - ω^β per contact.  δn must be > 0.
        """
        return self.force_rows(dn, dt, wsum, wdiff).T.copy()

    def force_rows(self, dn, dt, wsum, wdiff, out=None):
        """The same forces as rows, shape (6, Nc) (each component contiguous); into ``out``
        (a (6, Nc) float array, e.g. a residual's work array) when given: the same numbers,
        bit for bit, without a temporary of length Nc."""
        R = self.radius
        f = np.empty((6, np.size(dn))) if out is None else out
        # f_x = ((4/3) E0 √R0) δn^{3/2} (the scalar first, as `normal_force`)
        fx = np.power(dn, 1.5, out=f[0])
        fx *= (4.0 / 3.0) * self.E0 * np.sqrt(self.R0)
        # f_y = (k0 a) δt (as `tangential_stiffness`)
        fy = f[1]
        if self.radius_law == "seed":
            np.sqrt(dn, out=fy)
        else:
            np.multiply(self.R0, dn, out=fy)
            np.sqrt(fy, out=fy)
        np.multiply(self.k0, fy, out=fy)
        fy *= dt
        np.multiply(R, fy, out=f[5])  # R f_y
        if self.moment_law == "seed":
            fw = np.multiply(self.k_roll, wsum, out=f[2])
            fw += f[5]  # k_r(ω^α+ω^β) + R f_y
            np.negative(fw, out=f[5])
        else:  # f_ω^α = k_r(ω^α-ω^β) + R f_y, f_ω^β = R f_y - k_r(ω^α-ω^β) (f[3] as scratch)
            np.multiply(self.k_roll, wdiff, out=f[2])
            np.multiply(self.k_roll, wdiff, out=f[3])
            f[2] += f[5]
            f[5] -= f[3]
        np.negative(fx, out=f[3])
        np.negative(fy, out=f[4])
        return f

    def tangent_entries(self, dn, dt, out=None):
        """The entries of the consistent tangent ∂f^INT,ε/∂q^ε (eqs. 63-65, mended) that are not
        identically zero, shape (28, Nc): row k is entry (`TANGENT_ROW`[k], `TANGENT_COL`[k])
        of every contact (f_x depends on δn alone: 2 columns; f_y and f_ω on all 6).  The
        Jacobian is assembled from these; `tangent` is the same numbers as a (Nc, 6, 6)."""
        R = self.radius
        dn = np.asarray(dn, dtype=float)
        dt = np.asarray(dt, dtype=float)
        sq = np.sqrt(dn)
        a = self.contact_radius(dn)
        da = (0.5 / sq) if self.radius_law == "seed" else (0.5 * np.sqrt(self.R0) / sq)
        k = np.empty((28, dn.size)) if out is None else out
        dfx = np.multiply(2.0 * self.E0 * np.sqrt(self.R0), sq, out=k[0])  # ∂f_x/∂δn (63)
        np.negative(dfx, out=k[1])
        # ∂f_y/∂q = k0 (da δt ∂δn/∂q + a ∂δt/∂q), ∂δn/∂q = [1,0,0,-1,0,0], ∂δt/∂q = [0,1,R,0,-1,R]
        y0 = np.multiply(self.k0, da * dt, out=k[2])
        y1 = np.multiply(self.k0, a, out=k[3])
        y2 = np.multiply(self.k0, a * R, out=k[4])
        np.negative(y0, out=k[5])
        np.negative(y1, out=k[6])
        k[7] = y2
        # ∂f_ω/∂q = k_r ∂(ω sum or difference)/∂q + R ∂f_y/∂q (65)
        kr = self.k_roll
        np.multiply(R, k[2:8], out=k[8:14])
        ry2 = k[10].copy()
        k[10] += kr
        k[13] = ry2 + kr if self.moment_law == "seed" else (-kr) + ry2
        np.negative(k[0:2], out=k[14:16])  # β: -f_x
        np.negative(k[2:8], out=k[16:22])  # β: -f_y
        if self.moment_law == "seed":
            np.negative(k[8:14], out=k[22:28])  # β: -f_ω
        else:  # f_ω^β = -k_r(ω^α - ω^β) + R f_y
            k[22:28] = k[8:14]
            k[24] = (-kr) + ry2
            k[27] = kr + ry2
        return k

    def tangent(self, dn, dt):
        """Consistent tangent ∂f^INT,ε/∂q^ε, shape (Nc, 6, 6) (eqs. 63-65, mended): the
        `tangent_entries` in place, zeros elsewhere."""
        e = self.tangent_entries(dn, dt)
        k = np.zeros((e.shape[1], 6, 6))
        k[:, TANGENT_ROW, TANGENT_COL] = e.T
        return k

    def kinematics(self, qa, qb, out=None):
        """(δn, δt, ω^α+ω^β, ω^α-ω^β) from the (Nc, 3) states of the two spheres; into the rows
        of ``out`` ((4, Nc) float) when given (the same numbers, no temporary)."""
        qa = np.asarray(qa, dtype=float)
        qb = np.asarray(qb, dtype=float)
        if out is not None:
            dn, dt, wsum, wdiff = out
            np.subtract(qa[:, 0], qb[:, 0], out=dn)
            np.add(qa[:, 2], qb[:, 2], out=wsum)
            np.multiply(self.radius, wsum, out=wdiff)  # (wdiff as scratch: R(ω^α+ω^β))
            np.subtract(qa[:, 1], qb[:, 1], out=dt)
            dt += wdiff
            np.subtract(qa[:, 2], qb[:, 2], out=wdiff)
            return dn, dt, wsum, wdiff
        dn = qa[:, 0] - qb[:, 0]
        wsum = qa[:, 2] + qb[:, 2]
        dt = qa[:, 1] - qb[:, 1] + self.radius * wsum
        return dn, dt, wsum, qa[:, 2] - qb[:, 2]
