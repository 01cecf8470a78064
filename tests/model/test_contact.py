"""Verification of the glued Hertz–Mindlin string (report ARL-CR-0710 §2.3, eqs. 60-67).

Every asserted number comes from the printed force laws (eqs. 60, 61, 66), finite
differences, a closed form derived here (statically determinate string), a conservation law
(force / moment balance) or Newton's convergence theory.  Material of §2.4.3:
E = 29 GPa, ν = 0.25, R = 0.5 cm, B = 50; loads Fx = Fy = 10 kN.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection, dof_field
from mpdem_petsc.model.exact import StringSolution
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.static.solver import EARLY_POLISH, Solver
from mpdem_petsc.solvers.loadpath import load_path

from dense import dense_jacobian, dense_residual

E, NU, R, B = 29e9, 0.25, 0.005, 50.0
FX, FY = 1e4, 1e4
VARIANTS = list(itertools.product(("seed", "mindlin"), ("seed", "consistent")))

# independent constants of eqs. 60-61, 66
E0 = E / (2 * (1 - NU**2))
R0 = R / 2
MU = E / (2 * (1 + NU))
K0 = 4 * MU / (2 - NU)
KROLL = B * K0 * R**2.5


def law_of(radius_law, moment_law):
    return HertzMindlin(E=E, nu=NU, radius=R, B=B, radius_law=radius_law, moment_law=moment_law)


def overlap(F):
    """δn with (4/3) E0 √R0 δn^{3/2} = F (eq. 60 inverted)."""
    return (3 * F / (4 * E0 * np.sqrt(R0))) ** (2 / 3)


D0 = overlap(FX)


def forces_by_hand(q, radius_law, moment_law):
    """f^INT,ε of one contact straight from eqs. 60, 61, 62, 66 (+ the consistent variant)."""
    qxa, qya, wa, qxb, qyb, wb = q
    dn = qxa - qxb
    dt = qya - qyb + R * (wa + wb)
    a = np.sqrt(dn) if radius_law == "seed" else np.sqrt(R0 * dn)
    fx = 4 / 3 * E0 * np.sqrt(R0) * dn**1.5
    fy = K0 * a * dt
    if moment_law == "seed":
        fw = KROLL * (wa + wb) + R * fy
        return np.array([fx, fy, fw, -fx, -fy, -fw])
    roll = KROLL * (wa - wb)
    return np.array([fx, fy, roll + R * fy, -fx, -fy, -roll + R * fy])


def contact_force(law, q):
    q = np.asarray(q, float)
    return law.forces(*law.kinematics(q[None, :3], q[None, 3:]))[0]


def contact_tangent(law, q):
    dn, dt, _, _ = law.kinematics(q[None, :3], q[None, 3:])
    return law.tangent(dn, dt)[0]


STEP = np.array([D0, D0, D0 / R, D0, D0, D0 / R])  # natural scale of each contact dof


def fd_jacobian(fun, q, steps):
    cols = []
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = steps[j]
        cols.append((fun(q + dq) - fun(q - dq)) / (2 * steps[j]))
    return np.array(cols).T


def entrywise_rel_err(K, Kfd, floor=1e-6):
    """max |K - Kfd| / max(|K_ij|, floor·max_i|K_ij|): relative entry by entry, with a floor
    (a fraction of the column's largest entry) for entries that vanish or nearly do."""
    floor = floor * np.max(np.abs(K), axis=0, keepdims=True)
    return float(np.max(np.abs(K - Kfd) / np.maximum(np.abs(K), floor)))


def random_states(n, seed=0):
    """Admissible contact states: δn ∈ [0.1, 3]·δn(10 kN) > 0, tangential slips and
    rotations of the size the string reaches (δt ~ ±0.3 δn)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        qxb = rng.uniform(-2, 2) * D0
        dn = rng.uniform(0.1, 3.0) * D0
        qya, qyb = rng.uniform(-0.3, 0.3, 2) * D0
        wa, wb = rng.uniform(-0.3, 0.3, 2) * D0 / R
        out.append(np.array([qxb + dn, qya, wa, qxb, qyb, wb]))
    return out


# =======================================================================================
# 0. the force law is eqs. 60, 61, 66 as printed
# =======================================================================================
@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_forces_match_printed_equations(radius_law, moment_law):
    law = law_of(radius_law, moment_law)
    for q in random_states(6, seed=1):
        np.testing.assert_allclose(contact_force(law, q), forces_by_hand(q, radius_law, moment_law), rtol=1e-13,
                                   atol=1e-13 * FX)
    assert law.overlap_for_force(FX) == pytest.approx(D0, rel=1e-14)
    assert law.normal_force(D0) == pytest.approx(FX, rel=1e-14)


# =======================================================================================
# 1. consistent tangent vs central finite differences
# =======================================================================================
@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_tangent_matches_finite_differences(radius_law, moment_law):
    law = law_of(radius_law, moment_law)
    for q in random_states(8, seed=2):
        K = contact_tangent(law, q)
        Kfd = fd_jacobian(lambda z: contact_force(law, z), q, 1e-5 * STEP)
        assert entrywise_rel_err(K, Kfd) < 1e-6


@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_tangent_invariances_and_symmetry(radius_law, moment_law):
    """Rigid translations in x and y leave the forces unchanged (K·t = 0, both laws); a rigid
    rotation (qy = φx, ω = φ, x_β - x_α = 2R) does so only for the consistent law.  At fixed
    contact radius the consistent law derives from the potential ½k_t δt² + ½k_r(ω^α-ω^β)², so
    its (qy, ω) block is symmetric; the seed law's is not."""
    law = law_of(radius_law, moment_law)
    tx = np.array([1.0, 0, 0, 1, 0, 0])
    ty = np.array([0.0, 1, 0, 0, 1, 0])
    rot = np.array([0.0, 0.0, 1.0, 0.0, 2 * R, 1.0])  # α at x = 0, β at x = 2R
    yw = [1, 2, 4, 5]
    for q in random_states(4, seed=3):
        K = contact_tangent(law, q)
        scale = np.max(np.abs(K), axis=1)
        assert np.all(np.abs(K @ tx) <= 1e-12 * scale)
        assert np.all(np.abs(K @ ty) <= 1e-12 * scale)
        Kyw = K[np.ix_(yw, yw)]
        if moment_law == "consistent":
            assert np.all(np.abs(K @ rot) <= 1e-12 * scale)
            np.testing.assert_allclose(Kyw, Kyw.T, rtol=1e-12, atol=1e-14 * np.max(np.abs(Kyw)))
        else:
            # K·rot = 2 k_r on the ω rows (the rolling term resists a rigid rotation)
            np.testing.assert_allclose((K @ rot)[[2, 5]], [2 * KROLL, -2 * KROLL], rtol=1e-9)
            assert np.max(np.abs(Kyw - Kyw.T)) > 1e-3 * np.max(np.abs(Kyw))


# =======================================================================================
# 2. the printed eq. 64 tangent is wrong
# =======================================================================================
def printed_eq64_row_y(q, with_dt=False, with_R=False):
    """∂f_y/∂q of eq. 64 as printed (seed radius a = √δn): 4μ/(2-ν)(1/(2√δn)∂δn/∂q +
    √δn ∂δt/∂q) with ∂δt/∂q = [0,1,1,0,-1,1].  The flags mend one typo at a time."""
    dn = q[0] - q[3]
    dt = q[1] - q[4] + R * (q[2] + q[5])
    ddn = np.array([1.0, 0, 0, -1, 0, 0])
    rr = R if with_R else 1.0
    ddt = np.array([0.0, 1, rr, 0, -1, rr])
    first = (dt if with_dt else 1.0) / (2 * np.sqrt(dn))
    return K0 * (first * ddn + np.sqrt(dn) * ddt)


def test_printed_eq64_tangent_differs_from_finite_differences():
    law = law_of("seed", "seed")
    for q in random_states(6, seed=4):
        fd_row = fd_jacobian(lambda z: contact_force(law, z), q, 1e-5 * STEP)[1]
        K = contact_tangent(law, q)

        def rel(row):
            return np.max(np.abs(row - fd_row)) / np.max(np.abs(fd_row))

        assert rel(K[1]) < 1e-6  # the mended tangent is right
        assert rel(printed_eq64_row_y(q, with_dt=True, with_R=True)) < 1e-6  # both typos mended = ours
        assert rel(printed_eq64_row_y(q)) > 1.0  # as printed: wrong by orders of magnitude
        assert rel(printed_eq64_row_y(q, with_dt=True)) > 0.5  # ∂δt/∂ω = 1 instead of R: (1-R)/1
        assert rel(printed_eq64_row_y(q, with_R=True)) > 1.0  # first term misses δt


# =======================================================================================
# 3. rigid rotation of the whole string
# =======================================================================================
def rigid_rotation_state(N, phi):
    x = 2 * R * np.arange(N)  # touching spheres
    P = np.zeros((N, 3))
    P[:, 0] = D0 * np.arange(N - 1, -1, -1)  # uniform overlap δn(10 kN)
    P[:, 1] = phi * x
    P[:, 2] = phi
    return P


@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_rigid_rotation_invariance(radius_law, moment_law):
    """qy = φx, ω = φ: δt = -2Rφ + 2Rφ = 0, so f_y = 0 for both laws.  The consistent law's
    rolling term k_r(ω^α - ω^β) vanishes too; the seed law's k_r(ω^α + ω^β) = 2k_rφ does not,
    and puts ±2k_rφ on the end spheres of the string (it cancels on interior spheres)."""
    N, phi = 6, 1e-3
    law = law_of(radius_law, moment_law)
    P = rigid_rotation_state(N, phi)
    f = law.forces(*law.kinematics(P[:-1], P[1:]))
    ft_scale = K0 * np.sqrt(D0) * R * phi  # the f_y a wrong sign convention would give (≥)
    np.testing.assert_allclose(f[:, 0], FX, rtol=1e-12)
    np.testing.assert_allclose(f[:, 3], -FX, rtol=1e-12)
    assert np.all(np.abs(f[:, [1, 4]]) <= 1e-10 * ft_scale)
    st = Layout(xp=2 * R * np.arange(N), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    pb = CoupledProblem(st, law, None)
    x = np.zeros(pb.n)
    x[: pb.nP] = P.ravel()
    F = pb.weighted_de_force(x)
    moment_scale = R * ft_scale + KROLL * phi
    if moment_law == "consistent":
        assert np.all(np.abs(f[:, [2, 5]]) <= 1e-10 * moment_scale)
        assert np.all(np.abs(F[:, 2]) <= 1e-10 * moment_scale)
    else:
        np.testing.assert_allclose(f[:, 2], 2 * KROLL * phi, rtol=1e-10)
        np.testing.assert_allclose(f[:, 5], -2 * KROLL * phi, rtol=1e-10)
        expected = np.zeros(N)
        expected[0], expected[-1] = 2 * KROLL * phi, -2 * KROLL * phi
        np.testing.assert_allclose(F[:, 2], expected, rtol=1e-10, atol=1e-10 * moment_scale)
    assert np.all(np.abs(F[:, 1]) <= 1e-10 * ft_scale)


@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_angular_momentum_balance_of_a_contact(radius_law, moment_law):
    """Σ over the pair of (x f_y + f_ω) with x_β - x_α = 2R: 0 for the consistent law
    (action = reaction, moments included); -2R f_y for the seed law (β gets -f_ω)."""
    law = law_of(radius_law, moment_law)
    for q in random_states(5, seed=5):
        f = contact_force(law, q)
        m = 0.0 * f[1] + 2 * R * f[4] + f[2] + f[5]
        assert f[0] + f[3] == 0.0 and f[1] + f[4] == 0.0
        if moment_law == "consistent":
            assert abs(m) <= 1e-12 * (abs(R * f[1]) + abs(f[2]))
        else:
            assert m == pytest.approx(-2 * R * f[1], rel=1e-10)


# =======================================================================================
# 4. the string under end loads: closed forms
# =======================================================================================
def string_problem(N, law):
    st = Layout(xp=2 * R * np.arange(N), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    return CoupledProblem(st, law, None)


def sphere_forces(law, P):
    """Σ_ε A_ε f^INT,ε per sphere (eq. 67), assembled here independently of the problem."""
    f = law.forces(*law.kinematics(P[:-1], P[1:]))
    F = np.zeros_like(P)
    F[:-1] += f[:, :3]
    F[1:] += f[:, 3:]
    return F


@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
@pytest.mark.parametrize("N", [2, 5, 21])
@pytest.mark.parametrize("M", [0.0, 30.0])
def test_string_closed_form(radius_law, moment_law, N, M):
    """Statically determinate: every contact carries f_x = Fx and f_y = Fy, so δn = d =
    (3Fx/(4E0√R0))^{2/3} everywhere and the tip shortens by (N-1)d; the rotations follow from
    the moment balance of each sphere (StringSolution), which we check by equilibrium here."""
    law = law_of(radius_law, moment_law)
    ex = StringSolution(law, N, FX, FY, M)
    # the closed form is an equilibrium state: loads on sphere 1, nothing on 2..N-1
    Pex = np.column_stack([ex.qx(), ex.qy(), ex.rotations()])
    Fex = sphere_forces(law, Pex)
    np.testing.assert_allclose(Fex[0], [FX, FY, M], rtol=1e-9, atol=1e-9 * R * FY)
    scale = np.array([FX, FY, R * FY])
    assert np.all(np.abs(Fex[1:-1]) <= 1e-9 * scale)
    assert ex.overlap == pytest.approx(D0, rel=1e-13)
    # the solver
    pb = string_problem(N, law)
    res = Solver(pb).solve(load_path(FX, FY, M, steps=2))
    assert res.complete
    P = pb.particles(res.steps[-1].x)
    dn = P[:-1, 0] - P[1:, 0]
    np.testing.assert_allclose(dn, D0, rtol=1e-10)
    assert P[0, 0] - P[-1, 0] == pytest.approx((N - 1) * D0, rel=1e-10)
    np.testing.assert_array_equal(P[-1], 0.0)  # sphere N fixed
    # δt = Fy / k_t with k_t = 4μa/(2-ν)
    a = np.sqrt(D0) if radius_law == "seed" else np.sqrt(R0 * D0)
    dt = P[:-1, 1] - P[1:, 1] + R * (P[:-1, 2] + P[1:, 2])
    np.testing.assert_allclose(dt, FY / (K0 * a), rtol=1e-9)
    np.testing.assert_allclose(P[:, 1], ex.qy(), rtol=0, atol=1e-9 * np.max(np.abs(ex.qy())))
    np.testing.assert_allclose(P[:, 2], ex.rotations(), rtol=0, atol=1e-9 * np.max(np.abs(ex.rotations())))


def test_string_rotations_by_hand():
    """Two spheres: ω_1 from the moment balance of sphere 1 alone, either law:
    seed k_r(ω_1 + 0) + R Fy = M, consistent k_r(ω_1 - 0) + R Fy = M.
    Three spheres, consistent: Δ_2 = Δ_1 - 2R Fy/k_r.  Seed, five spheres: ω_i + ω_{i+1} =
    (M - R Fy)/k_r on every contact and ω_5 = 0, so ω = [0, d, 0, d, 0] — the ratcheting
    alternation of the report (sphere 1 does not rotate when N is odd)."""
    M = 30.0
    for ml in ("seed", "consistent"):
        w = StringSolution(law_of("seed", ml), 2, FX, FY, M).rotations()
        np.testing.assert_allclose(w, [(M - R * FY) / KROLL, 0.0], rtol=1e-13)
    d1 = (M - R * FY) / KROLL
    w = StringSolution(law_of("seed", "consistent"), 3, FX, FY, M).rotations()
    np.testing.assert_allclose(w, [d1 + (d1 - 2 * R * FY / KROLL), d1 - 2 * R * FY / KROLL, 0.0], rtol=1e-12)
    w = StringSolution(law_of("seed", "seed"), 5, FX, FY, M).rotations()
    np.testing.assert_allclose(w, [0, d1, 0, d1, 0], rtol=1e-13)
    w = StringSolution(law_of("seed", "seed"), 4, FX, FY, M).rotations()
    np.testing.assert_allclose(w, [d1, 0, d1, 0], rtol=1e-13)


# =======================================================================================
# 5. Jacobian of the coupled problem vs finite differences of its residual
# =======================================================================================
def _state_scales(pb):
    """Natural size of every logical unknown: δn(10 kN) for lengths, δn/R for rotations."""
    n = pb.n
    rot = np.zeros(n, bool)
    rot[: pb.nP] = (np.arange(pb.nP) % 3) == 2
    if pb.nD:
        fld = dof_field(pb.nD)
        rot[pb.oD : pb.oZ] = fld == 2
        rot[pb.oZ :] = fld[pb.hat_dofs] == 2
    return np.where(rot, D0 / R, D0)


def _check_problem_jacobian(pb, x):
    r = dense_residual(pb, x)
    assert r is not None
    J = dense_jacobian(pb, x)
    # central differences: truncation ~ (step/δn)² ≈ 1e-8, round-off ~ eps·|terms of R|/step
    steps = 1e-4 * _state_scales(pb)
    Jfd = fd_jacobian(lambda z: dense_residual(pb, z), x, steps)
    colmax = np.max(np.abs(J), axis=0)
    assert np.all(colmax > 0.0)  # no empty column: every unknown enters some equation
    err = np.max(np.abs(J - Jfd), axis=0) / colmax
    assert np.max(err) < 1e-7, np.argmax(err)
    assert entrywise_rel_err(J, Jfd, floor=1e-5) < 1e-5
    return J


@pytest.mark.parametrize("radius_law,moment_law", VARIANTS)
def test_string_problem_jacobian_finite_differences(radius_law, moment_law):
    N = 7
    law = law_of(radius_law, moment_law)
    pb = string_problem(N, law)
    res = Solver(pb).solve(load_path(FX, FY, 0.0, steps=1))
    x = res.steps[-1].x.copy()
    rng = np.random.default_rng(6)
    x += 0.05 * rng.standard_normal(x.size) * _state_scales(pb)  # near, not at, the solution
    _check_problem_jacobian(pb, x)


@pytest.mark.parametrize("moment_law", ["seed", "consistent"])
def test_coupled_problem_jacobian_finite_differences(moment_law):
    """The partial-overlap layout of docs/theory/formulation.md (11 spheres at 0..10 cm, 4 elements of
    4 cm from 4 to 20 cm, B̂ = [4,8], B̃ = [8,12] cm): free, prescribed-region and ghost
    particles, prescribed nodes and multipliers all enter the Jacobian."""
    law = law_of("seed", moment_law)
    sec = MicropolarSection(E=10e9, nu=0.3, radius=R)
    lay = Layout(xp=0.01 * np.arange(11), radius=R, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08,
                 tilde_end=0.12)
    pb = CoupledProblem(lay, law, sec, qbar=(0.0195, 0.5, 0.5), qhat=(0.5, 0.5, 0.5))
    assert pb.nZ > 0 and np.any(lay.particle_role == 2)  # coupled, with ghosts
    res = Solver(pb, allow_large_deformation=True).solve(load_path(FX, FY, 0.0, steps=1))
    x = res.steps[-1].x.copy()
    rng = np.random.default_rng(8)
    x += 0.05 * rng.standard_normal(x.size) * _state_scales(pb)
    _check_problem_jacobian(pb, x)


def _snes_residual(pb, ws):
    X, F = pb.create_vec(), pb.create_vec()
    X.setArray(ws)
    pb.formFunction(None, X, F)
    return F.getArray().copy()


def _snes_jacobian(pb, ws):
    X = pb.create_vec()
    X.setArray(ws)
    J = pb.create_jacobian()
    pb.formJacobian(None, X, J, J)
    indptr, indices, data = J.getValuesCSR()
    A = np.zeros((pb.n, pb.n))
    A[np.repeat(np.arange(pb.n), np.diff(indptr)), indices] = data
    J.destroy()
    return A


@pytest.mark.parametrize("coupled", [False, True])
def test_snes_callbacks_jacobian_finite_differences(coupled):
    """The callbacks SNES actually calls (formFunction / formJacobian, storage order, state
    taken relative to the last converged step) agree with residual() at the same full state,
    and their Jacobian is the central-difference derivative of their residual."""
    law = law_of("mindlin", "consistent")
    if coupled:
        sec = MicropolarSection(E=10e9, nu=0.3, radius=R)
        lay = Layout(xp=0.01 * np.arange(11), radius=R, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08,
                     tilde_end=0.12)
        pb = CoupledProblem(lay, law, sec, qbar=(0.0195, 0.5, 0.5), qhat=(0.5, 0.5, 0.5))
    else:
        pb = string_problem(7, law)
    res = Solver(pb, allow_large_deformation=True).solve(load_path(FX, FY, 0.0, steps=1))
    x_last = res.steps[-1].x.copy()
    rng = np.random.default_rng(9)
    w = 0.05 * rng.standard_normal(pb.n) * _state_scales(pb)  # logical increment
    for frac in (1.0, 1e-3):  # the same full state by both routes, near and far
        r_snes = pb.to_logical(_snes_residual(pb, pb.to_storage(frac * w)))
        r_full = dense_residual(pb, x_last + frac * w)
        scale = np.max(np.abs(r_full))
        assert scale > 1e-2 * frac * FX  # the increment does load the residual
        np.testing.assert_allclose(r_snes, r_full, rtol=0, atol=1e-9 * scale)
    ws = pb.to_storage(w)
    J = _snes_jacobian(pb, ws)  # storage order
    np.testing.assert_allclose(J[np.ix_(pb.perm, pb.perm)], dense_jacobian(pb, x_last + w), rtol=0,
                               atol=1e-9 * np.max(np.abs(J)))
    steps = 1e-4 * pb.to_storage(_state_scales(pb))
    Jfd = fd_jacobian(lambda z: _snes_residual(pb, z), ws, steps)
    err = np.max(np.abs(J - Jfd), axis=0) / np.max(np.abs(J), axis=0)
    assert np.max(err) < 1e-7


# =======================================================================================
# 6. Newton converges quadratically, with the residuals Newton's theory predicts
# =======================================================================================
def _newton_iterates(d, n):
    """The scalar Newton iterates of g(δ) = C δ^{3/2} - Fx from δ = d: (|g|, δ) of each."""
    C = 4 / 3 * E0 * np.sqrt(R0)
    res, ds = [], []
    for _ in range(n):
        g = C * d**1.5 - FX
        res.append(abs(g))
        ds.append(d)
        d -= g / (1.5 * C * np.sqrt(d))
    return np.array(res), np.array(ds)


def _string_two_steps(petsc=None):
    """The 9-sphere string, Fx then Fy in two increments each, with PETSc options ``petsc``."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    for k, v in (petsc or {}).items():
        opts.setValue("tq_" + k, v)
    try:
        pb = string_problem(9, law_of("seed", "seed"))
        s = Solver(pb, options_prefix="tq_")
        res = s.solve(load_path(FX, FY, 0.0, steps=2))
    finally:
        for k in petsc or {}:
            opts.delValue("tq_" + k)
    return pb, s, res


def test_newton_quadratic_convergence():
    """Fx in two increments: step 2 starts at δ0 = δn(Fx/2) on every contact.  All contacts stay
    equal, and the only nonzero residual is g(δ) = C δ^{3/2} - Fx on sphere 1 (C = 4/3 E0√R0),
    so SNES's residual norms are the Newton iterates of this scalar equation, and
    r_{k+1}/r_k² → g''/(2g'²) = 1/(6 Fx).  Run with -snes_lag_jacobian 1 (PETSc's lag, which
    wins over the default reuse of factorizations): a fresh Jacobian at every iteration."""
    pb, s, res = _string_two_steps({"snes_lag_jacobian": 1})
    assert res.complete and not s.reuse_jacobian
    hist = np.asarray(res.steps[1].history)
    np.testing.assert_allclose(res.steps[1].load, [FX, 0, 0])
    pred = _newton_iterates(overlap(FX / 2), hist.size)[0]  # scalar Newton prediction
    floor = 1e-8 * FX  # below this the residual is round-off
    use = pred > floor
    assert use.sum() >= 4
    np.testing.assert_allclose(hist[use], pred[use], rtol=1e-6)
    assert hist[-1] <= 1e-10 * FX and use[-1] == False  # noqa: E712  converged to round-off
    r = hist[use]
    order = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert np.all((order > 1.8) & (order < 2.5)), order
    assert abs(order[-1] - 2.0) < 0.05, order
    assert r[-1] / r[-2] ** 2 == pytest.approx(1 / (6 * FX), rel=0.02)
    # the Fy step is linear in (qy, ω) at fixed δn: exact tangent → one Newton iteration
    for step in res.steps[2:]:
        assert step.iterations == 1 and step.jacobians == 1
    s.destroy()
    pb.destroy()


def test_reused_factorization_contracts_as_the_chord_theory_predicts():
    """The default reuse on the string of the previous test.  Step 2 (Fx) is Newton from
    δn(Fx/2) (its residuals the scalar Newton iterates, fresh Jacobians) until ‖R‖ ≤ 1e-5‖R₀‖,
    then a polish with the last factorization.  The Fy steps take no Jacobian at all: they
    reuse that one, evaluated at the Newton iterate δ_J ≠ δ* (the converged overlap).  Fy is
    carried by the tangential springs k_t = k0·a(δn) ∝ √δn (a = √(Rδn)), linear at fixed δn,
    so a chord step with k_t(δ_J) leaves 1 - k_t(δ*)/k_t(δ_J) = 1 - √(δ*/δ_J) of the
    residual, at every iteration (before: 1 Newton iteration and 1 Jacobian per step)."""
    pb, s, res = _string_two_steps()
    assert res.complete and s.reuse_jacobian
    ax = res.steps[1]
    nj = ax.jacobians
    pred, ds = _newton_iterates(overlap(FX / 2), nj + 1)
    newton = np.asarray(ax.history[: nj + 1])
    np.testing.assert_allclose(newton, pred, rtol=1e-6)  # Newton's own iterates
    assert newton[-1] <= EARLY_POLISH * newton[0] < newton[-2]  # stopped for the polish there
    assert ax.history[-1] <= 5e-11 * np.hypot(FX, FY)
    d_star, d_J = overlap(FX), ds[nj - 1]  # the last Jacobian's overlap
    rho = 1 - np.sqrt(d_star / d_J)
    assert 1e-5 < rho < 1e-2
    for step in res.steps[2:]:
        assert step.jacobians == 0 and step.iterations >= 2
        h = np.asarray(step.history)
        ratios = h[1:] / h[:-1]
        chord = ratios[ratios < 0.5]  # (the polish restarts from the same state: ratio ≈ 1)
        assert chord.size == step.iterations
        np.testing.assert_allclose(chord, rho, rtol=1e-4)
        assert h[-1] <= 5e-11 * np.hypot(FX, FY)
    s.destroy()
    pb.destroy()
