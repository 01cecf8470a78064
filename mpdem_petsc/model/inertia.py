"""Mass and rotary inertia of one body: a sphere (report §2.3) and a micropolar rod element
(report eqs. 42-48, Q = 0), numpy only.

A sphere of radius R and density ρ has m = ρ(4/3)πR³ and I_p = (2/5)mR².  The rod's element mass
m^e couples u with u (linear shape functions), v with v (the quadratic Timoshenko field with its
middle node) and θ with θ; the micro-inertia per unit mass is j = ℓ²/10, the (2/5)R² of a
sphere of diameter ℓ.  `element_mass_quadrature` integrates the same m^e by Gauss quadrature
(an independent route, for the tests).  How these masses enter the coupled system (the
homogenised ⟨m^e⟩, the weights r̂, the augmented mass) is `mpdem_petsc.system.mass`.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.element import MicropolarSection, shape_u, shape_v

__all__ = ["FE_MASSES", "element_mass", "element_mass_quadrature", "micro_inertia", "row_sum_lumped",
           "sphere_mass", "LINEAR_BLOCK", "QUADRATIC_BLOCK", "U_DOFS", "V_DOFS", "T_DOFS"]


FE_MASSES = ("consistent", "lumped")
#: local (nodal-order) dofs of the u, v (corner 1, corner 2, middle) and θ blocks
U_DOFS, V_DOFS, T_DOFS = (0, 4), (1, 5, 3), (2, 6)


#: the element mass blocks per unit length and per h: linear (u, θ) and Timoshenko (v) fields
LINEAR_BLOCK = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0


QUADRATIC_BLOCK = np.array([[4.0, -1.0, 2.0], [-1.0, 4.0, 2.0], [2.0, 2.0, 16.0]]) / 30.0


def row_sum_lumped(me: np.ndarray) -> np.ndarray:
    """Row-sum lumping of a stack of 7×7 element mass matrices (`-fe_mass lumped`)."""
    out = np.zeros_like(me)
    k = np.arange(me.shape[-1])
    out[:, k, k] = me.sum(axis=2)
    return out


def sphere_mass(radius: float, rho: float) -> tuple[float, float]:
    """(m, I_p) of a sphere: m = ρ (4/3) π R³, I_p = (2/5) m R² (kg, kg·m²)."""
    m = rho * 4.0 / 3.0 * np.pi * radius**3
    return float(m), float(0.4 * m * radius**2)


def micro_inertia(section: MicropolarSection) -> float:
    """j = ℓ²/10 (m²): the (2/5)R² per unit mass of a sphere of diameter ℓ (module docstring)."""
    return float(section.ell**2 / 10.0)


def element_mass(section: MicropolarSection, h, rho: float, lumped: bool = False) -> np.ndarray:
    """Element mass m^e of eqs. 42-48 (Q = 0), (Ne, 7, 7) in the nodal dof order; ``lumped``:
    its row sums on the diagonal."""
    h = np.atleast_1d(np.asarray(h, dtype=float))
    A, I, j = section.area, section.inertia, micro_inertia(section)
    me = np.zeros((h.size, 7, 7))
    hh = h[:, None, None]
    for dofs, block, per_length in ((U_DOFS, LINEAR_BLOCK, rho * A), (V_DOFS, QUADRATIC_BLOCK, rho * A), (T_DOFS, LINEAR_BLOCK, rho * (I + A * j))):
        idx = np.array(dofs)
        me[:, idx[:, None], idx[None, :]] = per_length * hh * block
    return row_sum_lumped(me) if lumped else me


def element_mass_quadrature(section: MicropolarSection, h, rho: float, npoints: int = 3) -> np.ndarray:
    """The same m^e by Gauss quadrature of eqs. 42-48 (an independent route, for the tests)."""
    h = np.atleast_1d(np.asarray(h, dtype=float))
    xg, wg = np.polynomial.legendre.leggauss(npoints)
    A, I, j = section.area, section.inertia, micro_inertia(section)
    me = np.zeros((h.size, 7, 7))
    for xi, w in zip(xg, wg):
        jac = (0.5 * h * w)[:, None, None]
        for dofs, N, per_length in ((U_DOFS, shape_u(xi), rho * A), (V_DOFS, shape_v(xi), rho * A),
                                    (T_DOFS, shape_u(xi), rho * (I + A * j))):
            idx = np.array(dofs)
            me[:, idx[:, None], idx[None, :]] += jac * per_length * np.outer(N, N)[None]
    return me
