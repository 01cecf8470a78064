"""The 1D micropolar mixed finite element of report §2.2 (Timoshenko kinematics with stretch).

Fields (eq. 8): axial stretch u, transverse displacement v, micro-rotation θ = φ_3.
Interpolation (eqs. 52-53): u and θ linear on the two corner nodes, v quadratic on the two
corner nodes and the middle node ξ = 0.  Eq. 53 is printed with a typo; the derivative of
N^v = [ξ(ξ-1)/2, ξ(ξ+1)/2, 1-ξ²] is B^v = (2/h)[ξ-1/2, ξ+1/2, -2ξ].

Element dof order.  Eq. 41 orders the element dofs by field (block order
[u1, u2, v1, v2, v3, θ1, θ2]); §2.4.3 (the matrix N^α_QD̂) orders them by node
([u1, v1, θ1, v3, u2, v2, θ2]).  We use the nodal order of §2.4.3 everywhere: global dof
4e + k is local dof k of element e, so corner node a owns dofs 4a, 4a+1, 4a+2 (u, v, θ) and
the middle node of element e owns dof 4e+3 (v).  A mesh of Ne elements has 4 Ne + 3 dofs.

Stiffness (eqs. 54-58; eq. 51 for the block signs).  With the circular section Q = 0:

    k^uu   = (A/h)(λ+2μ+κ) [[1,-1],[-1,1]]                              (54)
    k^vv   = (2A/h)(μ+κ) [[7/6,1/6,-4/3],[1/6,7/6,-4/3],[-4/3,-4/3,8/3]]  (55)
    k^vθ   = (A/2)(μ+κ) [[-5/3,-1/3],[1/3,5/3],[4/3,-4/3]]               (56)
    k^θv   = (A/2)κ     (k^vθ)ᵀ/(μ+κ)                                    (56)
    k^θθ1  = (I/h)(λ+2μ+κ) [[1,-1],[-1,1]],  k^θθ2 = (A/h)γ [[1,-1],[-1,1]]  (57)
    k^θθ3  = (A h/6)κ [[2,1],[1,2]]                                       (58)

    k^e = [[k^uu, 0, 0], [0, k^vv, -k^vθ], [0, -k^θv, k^θθ1 + k^θθ2 + k^θθ3]]   (51)

These are the *fully* integrated matrices of the Galerkin form (eqs. 39-40): a 2-point
Gauss rule integrates every product exactly (see `element_stiffness_quadrature`, which the
tests compare against these closed forms).

Two forms of the θ equation (see docs/theory/formulation.md and docs/design/decisions/formulation.md):
  * ``seed`` (default): as printed.  Eqs. 30-31 drop w_{1,2}σ_21, so the θ equation carries
    κA(θ - v_,x) (eq. 37) and K^D is unsymmetric.
  * ``symmetric``: the dropped term kept, the θ equation carries (μ+κ)A(θ - v_,x); this is
    the classical Timoshenko beam with shear stiffness (μ+κ)A and K^D is symmetric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MicropolarSection", "check_form", "shape_u", "shape_v", "grad_u", "grad_v", "element_stiffness",
           "element_stiffness_quadrature", "element_dofs", "dof_field", "n_fe_dofs", "BEAM_FORMS",
           "BLOCK_TO_NODAL", "LOCAL_FIELD"]

BEAM_FORMS = ("seed", "symmetric")

#: Permutation from the block order of eq. 41 to the nodal order of §2.4.3:
#: block dof i is nodal dof BLOCK_TO_NODAL[i].
BLOCK_TO_NODAL = np.array([0, 4, 1, 5, 3, 2, 6])

#: Field of each local (nodal-order) element dof: 0 = u, 1 = v, 2 = θ.
LOCAL_FIELD = np.array([0, 1, 2, 1, 0, 1, 2])


@dataclass(frozen=True)
class MicropolarSection:
    """Micropolar material and circular cross-section (report §2.2.4, eq. 59).

    λ and μ follow eq. 59 (the report stresses they are *not* the Lamé parameters of the
    micropolar solid), κ = kappa_ratio·μ, γ = gamma_factor·ℓ²·μ, A = πR², I = πR⁴/4, Q = 0.
    """

    E: float
    nu: float
    radius: float
    kappa_ratio: float = 0.1
    gamma_factor: float = 0.05
    ell: float = 0.01

    @property
    def lam(self) -> float:
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def mu(self) -> float:
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def kappa(self) -> float:
        return self.kappa_ratio * self.mu

    @property
    def gamma(self) -> float:
        return self.gamma_factor * self.ell**2 * self.mu

    @property
    def area(self) -> float:
        return np.pi * self.radius**2

    @property
    def inertia(self) -> float:
        return 0.25 * np.pi * self.radius**4

    @property
    def axial_modulus(self) -> float:
        """λ + 2μ + κ, the modulus of σ_11 (eq. 12) used for stretch and bending (eq. 31)."""
        return self.lam + 2.0 * self.mu + self.kappa

    @property
    def EA(self) -> float:
        """Axial stiffness (λ+2μ+κ)A."""
        return self.axial_modulus * self.area

    @property
    def GA(self) -> float:
        """Shear stiffness (μ+κ)A of the v equation (eq. 15)."""
        return (self.mu + self.kappa) * self.area

    @property
    def DI(self) -> float:
        """Bending + couple-stress stiffness (λ+2μ+κ)I + γA of the θ equation."""
        return self.axial_modulus * self.inertia + self.gamma * self.area

    def theta_shear_modulus(self, form: str) -> float:
        """Modulus of the θ-equation shear term: κ (seed, eq. 37) or μ+κ (symmetric)."""
        check_form(form)
        return self.kappa if form == "seed" else self.mu + self.kappa


def check_form(form: str) -> None:
    if form not in BEAM_FORMS:
        raise ValueError(f"beam_form must be one of {BEAM_FORMS}, got {form!r}")


# --------------------------------------------------------------------------------------
# Shape functions (eqs. 52-53)
# --------------------------------------------------------------------------------------
def shape_u(xi):
    """N^u = N^θ = ½[1-ξ, 1+ξ] (eq. 52), shape (..., 2)."""
    xi = np.asarray(xi, dtype=float)
    return 0.5 * np.stack([1.0 - xi, 1.0 + xi], axis=-1)


def shape_v(xi):
    """N^v = [ξ(ξ-1)/2, ξ(ξ+1)/2, 1-ξ²] (eq. 53): corner 1, corner 2, middle; shape (..., 3)."""
    xi = np.asarray(xi, dtype=float)
    return np.stack([0.5 * xi * (xi - 1.0), 0.5 * xi * (xi + 1.0), 1.0 - xi**2], axis=-1)


def grad_u(xi, h):
    """B^u = B^θ = (1/h)[-1, 1] (eq. 52)."""
    xi = np.asarray(xi, dtype=float)
    one = np.ones_like(xi)
    return np.stack([-one, one], axis=-1) / np.asarray(h)[..., None]


def grad_v(xi, h):
    """B^v = (2/h)[ξ-½, ξ+½, -2ξ] (eq. 53, typo mended)."""
    xi = np.asarray(xi, dtype=float)
    return (2.0 / np.asarray(h)[..., None]) * np.stack([xi - 0.5, xi + 0.5, -2.0 * xi], axis=-1)


# --------------------------------------------------------------------------------------
# Element stiffness: closed forms (eqs. 54-58) and quadrature of the weak form (eqs. 39-40)
# --------------------------------------------------------------------------------------
_K2 = np.array([[1.0, -1.0], [-1.0, 1.0]])
_KVV = np.array([[7 / 6, 1 / 6, -4 / 3], [1 / 6, 7 / 6, -4 / 3], [-4 / 3, -4 / 3, 8 / 3]])
_KVT = np.array([[-5 / 3, -1 / 3], [1 / 3, 5 / 3], [4 / 3, -4 / 3]])
_M2 = np.array([[2.0, 1.0], [1.0, 2.0]])


def _block_to_nodal(kb):
    """Reorder (..., 7, 7) block-order matrices (eq. 41) to the nodal order of §2.4.3."""
    kn = np.zeros_like(kb)
    p = BLOCK_TO_NODAL
    kn[..., p[:, None], p[None, :]] = kb
    return kn


def element_stiffness(sec: MicropolarSection, h, form: str = "seed"):
    """Closed-form element stiffness of eqs. 54-58 for element lengths ``h``.

    Returns an array (Ne, 7, 7) in the nodal dof order [u1, v1, θ1, v3, u2, v2, θ2].
    """
    check_form(form)
    h = np.atleast_1d(np.asarray(h, dtype=float))
    A, I = sec.area, sec.inertia
    G = sec.mu + sec.kappa
    kth = sec.theta_shear_modulus(form)
    kb = np.zeros((h.size, 7, 7))
    hh = h[:, None, None]
    kb[:, 0:2, 0:2] = (A / hh) * sec.axial_modulus * _K2  # k^uu (54)
    kb[:, 2:5, 2:5] = (2.0 * A / hh) * G * _KVV  # k^vv (55)
    kb[:, 2:5, 5:7] = -(A / 2.0) * G * _KVT  # -k^vθ (56)
    kb[:, 5:7, 2:5] = -(A / 2.0) * kth * _KVT.T  # -k^θv (56)
    kb[:, 5:7, 5:7] = ((I / hh) * sec.axial_modulus + (A / hh) * sec.gamma) * _K2 + (
        A * hh / 6.0
    ) * kth * _M2  # k^θθ1 + k^θθ2 (57) + k^θθ3 (58)
    return _block_to_nodal(kb)


def element_stiffness_quadrature(sec: MicropolarSection, h, form: str = "seed", npoints: int = 3):
    """Element stiffness by Gauss quadrature of the Galerkin form, eqs. 39-40 (Q = 0).

    An independent route to eqs. 54-58: integrates δu_,x(λ+2μ+κ)A u_,x, δv_,x(μ+κ)A(v_,x-θ),
    δθ_,x[(λ+2μ+κ)I + γA]θ_,x and δθ κ_θ A(θ - v_,x) with ``npoints`` Gauss points.
    """
    check_form(form)
    h = np.atleast_1d(np.asarray(h, dtype=float))
    xg, wg = np.polynomial.legendre.leggauss(npoints)
    A = sec.area
    G = sec.mu + sec.kappa
    kth = sec.theta_shear_modulus(form)
    kb = np.zeros((h.size, 7, 7))
    for xi, w in zip(xg, wg):
        jac = 0.5 * h[:, None, None] * w  # dx = (h/2) dξ
        Nu = shape_u(xi)
        Bu = grad_u(np.full(h.size, xi), h)
        Bv = grad_v(np.full(h.size, xi), h)
        # stretch
        kb[:, 0:2, 0:2] += jac * sec.EA * Bu[:, :, None] * Bu[:, None, :]
        # v equation: (μ+κ)A ∫ Bvᵀ (Bv dy - Nθ dθ)
        kb[:, 2:5, 2:5] += jac * G * A * Bv[:, :, None] * Bv[:, None, :]
        kb[:, 2:5, 5:7] += -jac * G * A * Bv[:, :, None] * Nu[None, None, :]
        # θ equation: ∫ Bθᵀ DI Bθ + kθ A Nθᵀ (Nθ dθ - Bv dy)
        kb[:, 5:7, 5:7] += jac * sec.DI * Bu[:, :, None] * Bu[:, None, :]
        kb[:, 5:7, 5:7] += jac * kth * A * Nu[None, :, None] * Nu[None, None, :]
        kb[:, 5:7, 2:5] += -jac * kth * A * Nu[None, :, None] * Bv[:, None, :]
    return _block_to_nodal(kb)


def element_dofs(n_elements: int):
    """Global dofs (Ne, 7) of each element in nodal order: 4e + [0..6]."""
    return 4 * np.arange(n_elements)[:, None] + np.arange(7)[None, :]


def dof_field(n_dofs: int):
    """Field (0 = u, 1 = v, 2 = θ) of every global FE dof."""
    return np.array([0, 1, 2, 1])[np.arange(n_dofs) % 4]


def n_fe_dofs(n_elements: int) -> int:
    return 4 * n_elements + 3
