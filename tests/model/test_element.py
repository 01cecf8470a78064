"""Verification of the 1D micropolar mixed element (report ARL-CR-0710 §2.2, eqs. 39-59).

Every asserted number comes from the weak form (eqs. 39-40), the printed closed forms
(eqs. 54-58), a closed-form cantilever solution derived here, a conservation law (global
force/moment balance) or a finite-difference check.  The section is the report's (§2.2.4):
E = 10 GPa, ν = 0.3, R = 0.5 cm, κ = 0.1 μ, γ = 0.05 ℓ² μ, ℓ = 1 cm, L = 20 cm, F = 1 kN.

Local nodal dof order (§2.4.3): [u1, v1, θ1, v3, u2, v2, θ2] (v3 = middle node).
Block order (eq. 41):           [u1, u2, v1, v2, v3, θ1, θ2].
"""

from __future__ import annotations

import numpy as np
import pytest

from mpdem_petsc.model.element import (
    MicropolarSection,
    element_dofs,
    element_stiffness,
    element_stiffness_quadrature,
)
from mpdem_petsc.model.exact import CantileverSolution
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.static.solver import Solver
from mpdem_petsc.solvers.loadpath import load_path

from dense import dense_jacobian, dense_residual

FORMS = ("seed", "symmetric")
E, NU, RADIUS = 10e9, 0.3, 0.005
L = 0.2
FX, FY = 1e3, 1e3
SEC = MicropolarSection(E=E, nu=NU, radius=RADIUS)
EPS = np.finfo(float).eps

# ---------------------------------------------------------------------------------------
# Independent material constants (eq. 59 and §2.2.4), not read from MicropolarSection
# ---------------------------------------------------------------------------------------
LAM = E * NU / ((1 + NU) * (1 - 2 * NU))
MU = E / (2 * (1 + NU))
KAPPA = 0.1 * MU
GAMMA = 0.05 * 0.01**2 * MU
AREA = np.pi * RADIUS**2
INERTIA = np.pi * RADIUS**4 / 4
AXMOD = LAM + 2 * MU + KAPPA  # modulus of σ11 (eqs. 12, 31)
GA = (MU + KAPPA) * AREA  # shear stiffness of the v equation (eq. 31)
DI = AXMOD * INERTIA + GAMMA * AREA  # bending + couple stress (eqs. 31, 36)


def k_theta(form):
    """Modulus of the θ-equation shear term: κ as printed (eq. 37), μ+κ when symmetric."""
    return KAPPA if form == "seed" else MU + KAPPA


# nodal-order positions of the fields inside one element
IU = [0, 4]  # u1, u2
IV = [1, 5, 3]  # v1, v2, v3 (the printed order of eq. 55: corner 1, corner 2, middle)
IT = [2, 6]  # θ1, θ2
BLOCKS = {"u": IU, "v": IV, "t": IT}


# ---------------------------------------------------------------------------------------
# Helpers: shape functions written from eqs. 52-53, weak form, assembly, exact solution
# ---------------------------------------------------------------------------------------
def _N_lin(xi):
    return np.array([(1 - xi) / 2, (1 + xi) / 2])


def _N_quad(xi):
    return np.array([xi * (xi - 1) / 2, xi * (xi + 1) / 2, 1 - xi**2])


def _dN_quad(xi, h):  # d/dx of N^v (eq. 53 with the typo mended: second entry ξ + 1/2)
    return (2 / h) * np.array([xi - 0.5, xi + 0.5, -2 * xi])


def weak_form_matrix(h, form, npoints):
    """Element matrix of eqs. 39-40 (Q = 0, statics) by an npoints Gauss rule, in the
    local nodal order.  Written from the weak form alone, independently of the package:

        δu_,x AXMOD·A u_,x + δv_,x (μ+κ)A (v_,x - θ) + δθ_,x DI θ_,x + δθ kθ A (θ - v_,x)
    """
    xg, wg = np.polynomial.legendre.leggauss(npoints)
    k = np.zeros((7, 7))
    for xi, w in zip(xg, wg):
        dx = 0.5 * h * w
        Nl, dNl = _N_lin(xi), np.array([-1.0, 1.0]) / h
        Bv = _dN_quad(xi, h)
        k[np.ix_(IU, IU)] += dx * AXMOD * AREA * np.outer(dNl, dNl)
        k[np.ix_(IV, IV)] += dx * GA * np.outer(Bv, Bv)
        k[np.ix_(IV, IT)] -= dx * GA * np.outer(Bv, Nl)
        k[np.ix_(IT, IT)] += dx * (DI * np.outer(dNl, dNl) + k_theta(form) * AREA * np.outer(Nl, Nl))
        k[np.ix_(IT, IV)] -= dx * k_theta(form) * AREA * np.outer(Nl, Bv)
    return k


def assert_blockwise_close(a, b, rtol):
    """Every field block of a equals that of b to rtol of the block's largest entry; blocks
    that are zero in a are exactly zero in b."""
    for ri in BLOCKS.values():
        for ci in BLOCKS.values():
            A, B = a[np.ix_(ri, ci)], b[np.ix_(ri, ci)]
            scale = np.max(np.abs(A))
            if scale == 0.0:
                assert np.all(B == 0.0)
            else:
                assert np.max(np.abs(A - B)) <= rtol * scale, (ri, ci, A, B)


def blockwise_rel_diff(a, b, ri, ci):
    A, B = a[np.ix_(ri, ci)], b[np.ix_(ri, ci)]
    return np.max(np.abs(A - B)) / np.max(np.abs(A))


def assemble_full(nodes, form):
    """Unconstrained global stiffness (4Ne+3)² from element_stiffness and element_dofs."""
    Ne = nodes.size - 1
    ke = element_stiffness(SEC, np.diff(nodes), form)
    dofs = element_dofs(Ne)
    n = 4 * Ne + 3
    K = np.zeros((n, n))
    np.add.at(K, (dofs[:, :, None], dofs[:, None, :]), ke)
    return K


class Exact:
    """Cantilever clamped at x = L, loaded at x = 0 by (Fx, Fy, M) — derived independently:

    EA u'' = 0, -EA u'(0) = Fx          → u = Fx (L - x)/EA
    (GA(v' - θ))' = 0, -GA(v'-θ)(0) = Fy → v' - θ = -s, s = Fy/GA
    DI θ'' = kθ A (θ - v') = kθ A s      → θ = (c/2)(x² - L²) - (M/DI)(x - L), c = kθ A s/DI
    -DI θ'(0) = M,  u(L) = v(L) = θ(L) = 0.
    """

    def __init__(self, Fx, Fy, M, form):
        self.Fx, self.Fy, self.M = Fx, Fy, M
        self.s = Fy / GA
        self.c = k_theta(form) * AREA * self.s / DI
        self.m = M / DI

    def u(self, x):
        return self.Fx * (L - x) / (AXMOD * AREA)

    def theta(self, x):
        return 0.5 * self.c * (x**2 - L**2) - self.m * (x - L)

    def dtheta(self, x):
        return self.c * x - self.m

    def _P(self, t):  # v' = θ - s  →  v = ∫θ - s t
        return 0.5 * self.c * (t**3 / 3 - L**2 * t) - self.m * (t**2 / 2 - L * t) - self.s * t

    def v(self, x):
        return self._P(x) - self._P(L)


def solve_beam(Ne, form, Fx, Fy, M, nodes=None):
    nodes = np.linspace(0.0, L, Ne + 1) if nodes is None else nodes
    lay = Layout(xp=np.zeros(0), radius=RADIUS, nodes=nodes, coupled=False)
    pb = CoupledProblem(lay, None, SEC, beam_form=form)
    # the linear element against its exact linear solution, also beyond small rotations
    res = Solver(pb, allow_large_deformation=True).solve(load_path(Fx, Fy, M, steps=1))
    assert res.complete
    _, D, _ = pb.split(res.steps[-1].x)
    return nodes, D, pb, res


# =======================================================================================
# 1. closed forms (eqs. 54-58) = fully integrated weak form
# =======================================================================================
H_VALUES = [1e-3, 0.01, 0.04, 0.2, 1.5]


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("npoints", [2, 3, 5])
def test_closed_form_equals_gauss_quadrature(form, npoints):
    """Every integrand of eqs. 39-40 is at most quadratic in ξ, so a ≥2-point Gauss rule is
    exact: the closed forms must agree with it to round-off, for every h."""
    h = np.array(H_VALUES)
    kc = element_stiffness(SEC, h, form)
    kq = element_stiffness_quadrature(SEC, h, form, npoints=npoints)
    for e, he in enumerate(h):
        kw = weak_form_matrix(he, form, npoints)  # independent of the package
        assert_blockwise_close(kw, kc[e], 1e-12)
        assert_blockwise_close(kw, kq[e], 1e-12)


@pytest.mark.parametrize("form", FORMS)
def test_one_point_rule_does_not_reproduce_closed_form(form):
    """Eqs. 54-58 are *fully* integrated, not reduced: a 1-point rule (exact only for linear
    integrands) reproduces the constant-integrand axial block but not the v, θ blocks."""
    for h in H_VALUES:
        kc = element_stiffness(SEC, h, form)[0]
        k1 = element_stiffness_quadrature(SEC, h, form, npoints=1)[0]
        k1w = weak_form_matrix(h, form, 1)
        assert_blockwise_close(k1w, k1, 1e-12)  # same 1-point rule, same result
        # u_,x u_,x is constant: exact with one point
        assert blockwise_rel_diff(kc, k1, IU, IU) <= 1e-13
        # 1-point k^vv = (2A/h)(μ+κ)[[1/2,-1/2,0],...]: k^vv[v3,v3] = 0 instead of 8/3 → O(1) error
        assert blockwise_rel_diff(kc, k1, IV, IV) > 0.5
        assert blockwise_rel_diff(kc, k1, IV, IT) > 0.1
        # k^θθ3 with one point: (Ah/4)kθ[[1,1],[1,1]] instead of (Ah/6)kθ[[2,1],[1,2]]
        d_tt = np.abs(kc[np.ix_(IT, IT)] - k1[np.ix_(IT, IT)])
        expected = k_theta(form) * AREA * h * np.array([[1 / 12, 1 / 12], [1 / 12, 1 / 12]])
        np.testing.assert_allclose(d_tt, expected, rtol=1e-9, atol=1e-12 * np.max(np.abs(kc[np.ix_(IT, IT)])))


# =======================================================================================
# 2. hand-checked entries of the printed eqs. 54-58, mapped to the nodal order
# =======================================================================================
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("h", [0.04, 0.5])
def test_entries_by_hand_from_printed_equations(form, h):
    k = element_stiffness(SEC, h, form)[0]
    kt = k_theta(form)
    # nodal positions: u1=0, v1=1, θ1=2, v3=3, u2=4, v2=5, θ2=6
    by_hand = {
        (0, 0): (AREA / h) * AXMOD,  # k^uu[0,0] (54)
        (0, 4): -(AREA / h) * AXMOD,  # k^uu[0,1]
        (1, 1): (2 * AREA / h) * (MU + KAPPA) * 7 / 6,  # k^vv[0,0] (55)
        (1, 5): (2 * AREA / h) * (MU + KAPPA) * 1 / 6,  # k^vv[0,1]
        (1, 3): (2 * AREA / h) * (MU + KAPPA) * -4 / 3,  # k^vv[0,2]
        (3, 3): (2 * AREA / h) * (MU + KAPPA) * 8 / 3,  # k^vv[2,2]
        # K^D block is -k^vθ (eq. 51), k^vθ = (A/2)(μ+κ)[[-5/3,-1/3],[1/3,5/3],[4/3,-4/3]] (56)
        (1, 2): -(AREA / 2) * (MU + KAPPA) * -5 / 3,
        (1, 6): -(AREA / 2) * (MU + KAPPA) * -1 / 3,
        (5, 2): -(AREA / 2) * (MU + KAPPA) * 1 / 3,
        (3, 6): -(AREA / 2) * (MU + KAPPA) * -4 / 3,
        # -k^θv, k^θv = (A/2)κ[[-5/3,1/3,4/3],[-1/3,5/3,-4/3]] as printed (κ → μ+κ if symmetric)
        (2, 1): -(AREA / 2) * kt * -5 / 3,
        (2, 5): -(AREA / 2) * kt * 1 / 3,
        (6, 3): -(AREA / 2) * kt * -4 / 3,
        # k^θθ1 + k^θθ2 + k^θθ3 (57, 58)
        (2, 2): (INERTIA / h) * AXMOD + (AREA / h) * GAMMA + (AREA * h / 6) * kt * 2,
        (2, 6): -(INERTIA / h) * AXMOD - (AREA / h) * GAMMA + (AREA * h / 6) * kt * 1,
        # k^uθ = k^θu = 0 (54), u ⟂ v
        (0, 2): 0.0,
        (0, 1): 0.0,
        (4, 3): 0.0,
    }
    for (i, j), val in by_hand.items():
        assert k[i, j] == pytest.approx(val, rel=1e-13, abs=0.0), (i, j)


# =======================================================================================
# 3. symmetry: the symmetric form is symmetric; the seed form differs by κ vs μ+κ only
# =======================================================================================
@pytest.mark.parametrize("h", [0.01, 0.04, 0.3])
def test_symmetry_of_the_two_forms(h):
    ks = element_stiffness(SEC, h, "symmetric")[0]
    kd = element_stiffness(SEC, h, "seed")[0]
    np.testing.assert_allclose(ks, ks.T, rtol=0, atol=1e-14 * np.max(np.abs(ks)))
    skew = kd - kd.T
    assert np.max(np.abs(skew[np.ix_(IV, IT)])) > 1e-3 * np.max(np.abs(kd[np.ix_(IV, IT)]))
    # the two forms agree except in the θ rows' shear terms, which scale by κ/(μ+κ)
    other = [0, 1, 3, 4, 5]
    np.testing.assert_array_equal(kd[other, :], ks[other, :])
    np.testing.assert_allclose(kd[np.ix_(IT, IV)], (KAPPA / (MU + KAPPA)) * ks[np.ix_(IT, IV)], rtol=1e-13)
    bend = ((INERTIA / h) * AXMOD + (AREA / h) * GAMMA) * np.array([[1.0, -1.0], [-1.0, 1.0]])
    np.testing.assert_allclose(
        kd[np.ix_(IT, IT)] - bend, (KAPPA / (MU + KAPPA)) * (ks[np.ix_(IT, IT)] - bend), rtol=1e-10
    )
    # the seed θv block is exactly -(A/2)κ(k^vθ shape)ᵀ: the transpose of the v rows' block ×κ/(μ+κ)
    np.testing.assert_allclose(kd[np.ix_(IT, IV)], (KAPPA / (MU + KAPPA)) * kd[np.ix_(IV, IT)].T, rtol=1e-13)


# =======================================================================================
# 4. rigid-body modes
# =======================================================================================
def _rigid_modes(h):
    x = np.array([0.0, 0.0, 0.0, h / 2, h, h, h])  # position of each local dof
    tu = np.array([1.0, 0, 0, 0, 1, 0, 0])
    tv = np.array([0.0, 1, 0, 1, 0, 1, 0])
    rot = np.where([0, 1, 0, 1, 0, 1, 0], x, 0.0) + np.array([0.0, 0, 1, 0, 0, 0, 1])  # v = φx, θ = φ
    return tu, tv, rot


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("h", [0.01, 0.04, 0.5])
def test_rigid_body_modes(form, h):
    """Translations in u and v and the rigid rotation (v = φx, θ = φ: v_,x - θ = 0 and θ_,x = 0)
    carry no strain, so K·mode = 0 in *both* forms; the nullspace is exactly these 3 modes."""
    k = element_stiffness(SEC, h, form)[0]
    scale = np.max(np.abs(k))
    tu, tv, rot = _rigid_modes(h)
    for mode in (tu, tv, rot):
        f = k @ mode
        assert np.max(np.abs(f)) <= 1e-12 * scale * max(1.0, h)
    # rank 4: three zero singular values, the fourth clearly nonzero
    sv = np.linalg.svd(k, compute_uv=False)
    assert np.all(sv[-3:] <= 1e-12 * sv[0])
    assert sv[-4] > 1e-9 * sv[0]
    # a non-rigid state (θ = φ with v = 0: shear strain -φ) is loaded: the test can fail
    shear = np.array([0.0, 0, 1, 0, 0, 0, 1])
    assert np.max(np.abs(k @ shear)) > 1e-6 * scale * h


@pytest.mark.parametrize("h", [0.01, 0.04, 0.5])
def test_seed_form_forces_violate_moment_balance(h):
    """What happens in the seed form: the rigid rotation is a *right* null vector (no force) but
    not a left one.  The virtual work of any element force K d on a rigid rotation is

        δW = ∫ [1·(μ+κ)A(v'-θ) + 1·κA(θ - v')] dx = μA ∫ (v_h' - θ_h) dx
           = μA [(v2 - v1) - h(θ1 + θ2)/2]

    (the couple of the dropped w_{1,2}σ_21 term, eqs. 30-31), and 0 in the symmetric form."""
    rng = np.random.default_rng(7)
    _, _, rot = _rigid_modes(h)
    ks = element_stiffness(SEC, h, "symmetric")[0]
    kd = element_stiffness(SEC, h, "seed")[0]
    for _ in range(5):
        d = rng.standard_normal(7) * np.array([1e-3, 1e-3, 1e-2, 1e-3, 1e-3, 1e-3, 1e-2])
        fs, fd = ks @ d, kd @ d
        assert abs(rot @ fs) <= 1e-12 * np.abs(rot) @ np.abs(fs)
        expected = MU * AREA * ((d[5] - d[1]) - 0.5 * h * (d[2] + d[6]))
        assert rot @ fd == pytest.approx(expected, rel=1e-9, abs=1e-12 * np.abs(rot) @ np.abs(fd))


# =======================================================================================
# 5. cantilever: FE vs the closed-form solution, errors and rates
# =======================================================================================
NE_LIST = (2, 5, 10, 20, 40, 80)


def test_exact_solution_satisfies_strong_form():
    """The closed form (ours and exact.CantileverSolution) solves the ODEs and BCs."""
    for form in FORMS:
        for M in (0.0, 7.0):
            ex = Exact(FX, FY, M, form)
            cs = CantileverSolution(SEC, L, FX, FY, M, form)
            x = np.linspace(0, L, 9)
            np.testing.assert_allclose(cs.u(x), ex.u(x), rtol=1e-13, atol=1e-16)
            np.testing.assert_allclose(cs.theta(x), ex.theta(x), rtol=1e-12, atol=1e-14 * np.max(np.abs(ex.theta(x))))
            np.testing.assert_allclose(cs.v(x), ex.v(x), rtol=1e-12, atol=1e-14 * np.max(np.abs(ex.v(x))))
            # polynomials: recover exactly with a degree-3 fit, differentiate
            pv = np.polynomial.Polynomial.fit(x, cs.v(x), 3)
            pt = np.polynomial.Polynomial.fit(x, cs.theta(x), 3)
            pu = np.polynomial.Polynomial.fit(x, cs.u(x), 1)
            s = FY / GA
            np.testing.assert_allclose(pv.deriv()(x) - pt(x), -s, rtol=1e-8)  # GA(v'-θ) = -Fy
            np.testing.assert_allclose(DI * pt.deriv(2)(x), k_theta(form) * AREA * s, rtol=1e-8)
            assert -DI * pt.deriv()(0.0) == pytest.approx(M, abs=1e-8 * FY * L)
            assert -AXMOD * AREA * pu.deriv()(0.0) == pytest.approx(FX, rel=1e-10)
            for f in (cs.u, cs.v, cs.theta):
                assert abs(float(f(L))) <= 1e-15


def _l2_errors(nodes, D, ex):
    """L2 errors of θ_h (linear) and v_h (quadratic, with the middle node) vs exact."""
    xg, wg = np.polynomial.legendre.leggauss(6)  # exact for the degree-6 integrands
    a, b = nodes[:-1], nodes[1:]
    h = b - a
    x = 0.5 * (a + b)[:, None] + 0.5 * h[:, None] * xg[None, :]
    w = 0.5 * h[:, None] * wg[None, :]
    Ne = h.size
    e = np.arange(Ne)
    th1, th2 = D[4 * e + 2], D[4 * e + 6]
    v1, v2, v3 = D[4 * e + 1], D[4 * e + 5], D[4 * e + 3]
    Nl = _N_lin(xg)  # (2, ng)
    Nq = _N_quad(xg)  # (3, ng)
    th_h = th1[:, None] * Nl[0] + th2[:, None] * Nl[1]
    v_h = v1[:, None] * Nq[0] + v2[:, None] * Nq[1] + v3[:, None] * Nq[2]
    et = np.sqrt(np.sum(w * (th_h - ex.theta(x)) ** 2))
    ev = np.sqrt(np.sum(w * (v_h - ex.v(x)) ** 2))
    return et, ev


@pytest.fixture(scope="module")
def cantilever_runs():
    out = {}
    for form in FORMS:
        for Ne in NE_LIST:
            nodes, D, _, _ = solve_beam(Ne, form, FX, FY, 0.0)
            out[form, Ne] = (nodes, D)
    return out


@pytest.mark.parametrize("form", FORMS)
def test_cantilever_nodal_values_and_tip_error(form, cantilever_runs):
    """u and θ are nodally exact; the tip deflection error is exactly -c L h²/12 (the
    integral of the θ interpolation error (c/2)(x-a)(x-b) over the mesh), so the rate is 2.

    Round-off floor: the FE solve carries a relative round-off ~1e-10·|v| at Ne = 80 (checked
    against an 80-bit solve while writing this test), so the tip-error comparison allows
    1e-6·|e| + 2e-9·|v(0)|; for Ne ≤ 20 this is still a ≤ 3e-6 relative check of e."""
    ex = Exact(FX, FY, 0.0, form)
    cs = CantileverSolution(SEC, L, FX, FY, 0.0, form)
    errs, hs, tols = [], [], []
    for Ne in NE_LIST:
        nodes, D = cantilever_runs[form, Ne]
        h = L / Ne
        u, v, th = D[0::4], D[1::4], D[2::4]
        np.testing.assert_allclose(u, ex.u(nodes), rtol=1e-12, atol=1e-12 * ex.u(0.0))
        thmax = np.max(np.abs(ex.theta(nodes)))
        assert np.max(np.abs(th - ex.theta(nodes))) <= 1e-9 * thmax
        # tip error: closed form -c L h²/12 (ours) and CantileverSolution.tip_v_error
        e_pred = -ex.c * L * h**2 / 12
        assert cs.tip_v_error(np.diff(nodes)) == pytest.approx(e_pred, rel=1e-12)
        e_obs = v[0] - ex.v(0.0)
        tol = 1e-6 * abs(e_pred) + 2e-9 * abs(ex.v(0.0))
        assert abs(e_obs - e_pred) <= tol, (Ne, e_obs, e_pred)
        # nodal error at every corner node: -(c/12) h² (L - x_j)
        np.testing.assert_allclose(
            v - ex.v(nodes), -(ex.c / 12) * h**2 * (L - nodes), rtol=0, atol=tol
        )
        np.testing.assert_allclose(cs.nodal_v_error(nodes), -(ex.c / 12) * h**2 * (L - nodes), rtol=1e-12,
                                   atol=1e-14 * abs(e_pred))
        errs.append(abs(e_obs))
        hs.append(h)
        tols.append(tol)
    errs, hs, tols = map(np.array, (errs, hs, tols))
    rates = np.log(errs[:-1] / errs[1:]) / np.log(hs[:-1] / hs[1:])
    rate_tol = 1e-6 + (tols[:-1] / errs[:-1] + tols[1:] / errs[1:]) / np.log(hs[:-1] / hs[1:])
    assert np.all(np.abs(rates - 2.0) <= rate_tol), (rates, rate_tol)
    # the first pairs are not round-off limited: the brief's ±1e-6 holds there
    assert np.all(np.abs(rates[:2] - 2.0) <= 1e-6), rates


@pytest.mark.parametrize("form", FORMS)
def test_cantilever_l2_errors_and_rates(form, cantilever_runs):
    """θ: nodally exact linear interpolant of a quadratic → ‖e_θ‖ = |c|/2·sqrt(Σh⁵/30), rate 2.
    v: dominated by the accumulated nodal error -(c/12)h²(L-x) → rate 2."""
    ex = Exact(FX, FY, 0.0, form)
    et, ev, hs = [], [], []
    for Ne in NE_LIST:
        nodes, D = cantilever_runs[form, Ne]
        a, b = _l2_errors(nodes, D, ex)
        h = L / Ne
        assert a == pytest.approx(0.5 * abs(ex.c) * np.sqrt(L * h**4 / 30), rel=1e-3)
        et.append(a)
        ev.append(b)
        hs.append(h)
    et, ev, hs = map(np.array, (et, ev, hs))
    lr = np.log(hs[:-1] / hs[1:])
    rt = np.log(et[:-1] / et[1:]) / lr
    rv = np.log(ev[:-1] / ev[1:]) / lr
    assert np.all(np.abs(rt - 2.0) <= 0.05), rt
    assert np.all(np.abs(rv - 2.0) <= 0.05), rv


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("Ne", [1, 3, 10])
def test_pure_end_moment_is_exact_everywhere(form, Ne):
    """Fy = 0: s = c = 0, θ is linear and v quadratic — in the FE spaces, so the FE solution is
    the exact one at corner *and* middle nodes, on uniform and non-uniform meshes."""
    M = 5.0
    ex = Exact(FX, 0.0, M, form)
    rng = np.random.default_rng(Ne)
    inner = np.sort(rng.uniform(0.05 * L, 0.95 * L, Ne - 1))
    for nodes in (np.linspace(0, L, Ne + 1), np.concatenate([[0.0], inner, [L]])):
        nodes, D, _, _ = solve_beam(Ne, form, FX, 0.0, M, nodes=nodes)
        mid = 0.5 * (nodes[:-1] + nodes[1:])
        vmax = np.max(np.abs(ex.v(nodes)))
        np.testing.assert_allclose(D[0::4], ex.u(nodes), rtol=1e-12, atol=1e-12 * ex.u(0.0))
        np.testing.assert_allclose(D[1::4], ex.v(nodes), rtol=0, atol=1e-10 * vmax)
        np.testing.assert_allclose(D[3::4][: Ne], ex.v(mid), rtol=0, atol=1e-10 * vmax)
        np.testing.assert_allclose(D[2::4], ex.theta(nodes), rtol=0, atol=1e-10 * np.max(np.abs(ex.theta(nodes))))
        assert abs(D[1]) > 1e-3 * L * abs(ex.theta(0.0))  # the moment does bend the beam


# =======================================================================================
# 6. global equilibrium at the clamp
# =======================================================================================
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("Ne", [2, 5, 20])
def test_global_equilibrium_reactions(form, Ne):
    """With the unconstrained K (rebuilt from element_stiffness), K D = F_ext + R.

    Force balance: R_u = -Fx, R_v = -Fy.  Moment balance (rigid rotation v = x, θ = 1 as the
    virtual displacement): M - L Fy + R_θ = δW, with δW = 0 (symmetric) and
    δW = μA∫(v_h' - θ_h) = -μ/(μ+κ)·Fy·L (seed; the FE shear strain is exactly -Fy/GA), so
    R_θ = kθ/(μ+κ)·Fy·L - M, which is also the exact end flux DI θ'(L)."""
    M = 3.0
    nodes, D, _, _ = solve_beam(Ne, form, FX, FY, M)
    K = assemble_full(nodes, form)
    f = K @ D
    n = D.size
    uN, vN, tN = n - 3, n - 2, n - 1
    np.testing.assert_array_equal(D[[uN, vN, tN]], 0.0)
    F = np.zeros(n)
    F[:3] = FX, FY, M
    Fscale = np.abs(K) @ np.abs(D)
    free = np.arange(n - 3)
    assert np.all(np.abs(f[free] - F[free]) <= 1e-9 * Fscale[free] + 1e-9 * FY)
    assert f[uN] == pytest.approx(-FX, rel=1e-9)
    assert f[vN] == pytest.approx(-FY, rel=1e-9)
    R_theta = k_theta(form) / (MU + KAPPA) * FY * L - M
    assert f[tN] == pytest.approx(R_theta, rel=1e-8)
    assert f[tN] == pytest.approx(DI * Exact(FX, FY, M, form).dtheta(L), rel=1e-8)
    # the FE shear strain is exact: v_h' - θ_h = -Fy/GA pointwise (check at the element ends)
    h = np.diff(nodes)
    e = np.arange(Ne)
    v1, v2, v3 = D[4 * e + 1], D[4 * e + 5], D[4 * e + 3]
    for xi, th in ((-1.0, D[4 * e + 2]), (1.0, D[4 * e + 6])):
        dv = (2 / h) * ((xi - 0.5) * v1 + (xi + 0.5) * v2 - 2 * xi * v3)
        np.testing.assert_allclose(dv - th, -FY / GA, rtol=1e-6)


# =======================================================================================
# 7. Jacobian of the beam problem vs finite differences of the residual
# =======================================================================================
@pytest.mark.parametrize("form", FORMS)
def test_beam_jacobian_finite_differences(form):
    Ne = 5
    nodes, D, pb, res = solve_beam(Ne, form, FX, FY, 2.0)
    x = res.steps[-1].x.copy()
    J = dense_jacobian(pb, x)
    r0 = dense_residual(pb, x)
    assert np.linalg.norm(r0) <= 1e-9 * np.linalg.norm([FX, FY])  # x solves the last step
    n = x.size
    typ = np.where(np.arange(n) % 4 == 2, 1e-2, 1e-3)  # rad for θ, m for u, v
    Jfd = np.zeros_like(J)
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = typ[j]
        Jfd[:, j] = (dense_residual(pb, x + dx) - dense_residual(pb, x - dx)) / (2 * typ[j])
    for j in range(n):
        colscale = np.max(np.abs(J[:, j]))
        assert colscale > 0.0
        assert np.max(np.abs(J[:, j] - Jfd[:, j])) <= 1e-7 * colscale, j
    # and it is the assembled K on the free rows, k_s·I on the clamped rows
    K = assemble_full(nodes, form)
    free = np.arange(n - 3)
    np.testing.assert_allclose(J[free, :], K[free, :], rtol=1e-13, atol=1e-13 * np.max(np.abs(K)))
    np.testing.assert_allclose(J[n - 3 :, n - 3 :], pb.ks * np.eye(3), rtol=1e-14)
    np.testing.assert_array_equal(J[n - 3 :, : n - 3], 0.0)
