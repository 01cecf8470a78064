"""Closed-form solutions used to verify the models (docs/theory/verification.md derives them).

Cantilever (§2.2, statics of eqs. 39-40 with Q = 0), clamped at x = L, loaded at x = 0 by an
axial force Fx, a transverse force Fy and a moment M conjugate to θ.  Integrating by parts:

    (EA u')' = 0,             -EA u'(0) = Fx          ⇒ u = Fx (L - x)/EA
    (GA (v' - θ))' = 0,       -GA (v' - θ)(0) = Fy     ⇒ θ - v' = s := Fy/GA
    -(DI θ')' + k_θ A (θ - v') = 0,  -DI θ'(0) = M    ⇒ θ'' = c := k_θ A s / DI

with EA = (λ+2μ+κ)A, GA = (μ+κ)A, DI = (λ+2μ+κ)I + γA and k_θ = κ (seed form, eq. 37) or
μ+κ (symmetric form).  With θ(L) = v(L) = u(L) = 0:

    θ(x) = (c/2)(x² - L²) - (M/DI)(x - L)
    v(x) = Φ(x) - Φ(L),  Φ(t) = (c/2)(t³/3 - L² t) - (M/DI)(t²/2 - L t) - s t

FE error (uniform or not): the v equation makes the FE shear strain exact (v_h' - θ_h = -s),
the θ equation is then a 1D Poisson problem with linear elements, whose nodal values are exact;
u is exact everywhere.  v_h differs from v by the integral of the θ interpolation error:

    v_h(x_j) - v(x_j) = -(c/12) Σ_{elements right of x_j} h_e³      (tip: -c L h²/12, uniform)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection

__all__ = ["CantileverSolution", "StringSolution"]


@dataclass(frozen=True)
class CantileverSolution:
    section: MicropolarSection
    L: float
    Fx: float
    Fy: float
    M: float = 0.0
    form: str = "seed"

    @property
    def s(self) -> float:
        return self.Fy / self.section.GA

    @property
    def c(self) -> float:
        return self.section.theta_shear_modulus(self.form) * self.section.area * self.s / self.section.DI

    def u(self, x):
        return self.Fx * (self.L - np.asarray(x, float)) / self.section.EA

    def theta(self, x):
        x = np.asarray(x, float)
        return 0.5 * self.c * (x**2 - self.L**2) - (self.M / self.section.DI) * (x - self.L)

    def _phi(self, t):
        L, c, s, m = self.L, self.c, self.s, self.M / self.section.DI
        return 0.5 * c * (t**3 / 3.0 - L**2 * t) - m * (0.5 * t**2 - L * t) - s * t

    def v(self, x):
        x = np.asarray(x, float)
        return self._phi(x) - self._phi(self.L)

    def tip_v_error(self, h):
        """v_h(0) - v(0) of the mixed element: -(c/12) Σ h_e³ (exact, see module docstring)."""
        return -(self.c / 12.0) * float(np.sum(np.asarray(h, float) ** 3))

    def nodal_v_error(self, nodes):
        """v_h(x_j) - v(x_j) at every corner node."""
        h3 = np.diff(nodes) ** 3
        right = np.concatenate([np.cumsum(h3[::-1])[::-1], [0.0]])
        return -(self.c / 12.0) * right


@dataclass(frozen=True)
class StringSolution:
    """Closed form of the glued Hertz string: N spheres, sphere N fixed, end loads on sphere 1.

    Statically determinate: every contact carries f_x = Fx, f_y = Fy and (seed) f_ω = M,
    (consistent) the moment balance of each sphere.  Derivation in docs/theory/verification.md.
    """

    law: HertzMindlin
    n: int
    Fx: float
    Fy: float = 0.0
    M: float = 0.0

    @property
    def overlap(self) -> float:
        """δn = (3 Fx / (4 E0 √R0))^{2/3} at every contact."""
        return float(self.law.overlap_for_force(self.Fx))

    def qx(self):
        """Axial displacement of every sphere: (N - i) δn for sphere i = 1..N."""
        return self.overlap * np.arange(self.n - 1, -1, -1, dtype=float)

    def rotations(self):
        """ω of every sphere (sphere N fixed)."""
        law, R, n = self.law, self.law.radius, self.n
        kr = law.k_roll
        nc = n - 1
        if law.moment_law == "seed":
            # f_ω = k_r(ω_i + ω_{i+1}) + R Fy = M at every contact
            s = (self.M - R * self.Fy) / kr  # ω_i + ω_{i+1}, and ω_N = 0: alternating
            return s * ((n - 1 - np.arange(n)) % 2)
        # consistent: sphere i moment: k_r(Δ_i - Δ_{i-1}) + 2R Fy = 0, sphere 1: k_r Δ_1 + R Fy = M
        delta = (self.M - R * self.Fy - 2.0 * R * self.Fy * np.arange(nc)) / kr  # ω_i - ω_{i+1}
        w = np.concatenate([np.cumsum(delta[::-1])[::-1], [0.0]])
        return w

    def qy(self):
        law, R = self.law, self.law.radius
        kt = float(law.tangential_stiffness(self.overlap))
        w = self.rotations()
        dqy = self.Fy / kt - R * (w[:-1] + w[1:])  # q_y,i - q_y,i+1
        return np.concatenate([np.cumsum(dqy[::-1])[::-1], [0.0]])
