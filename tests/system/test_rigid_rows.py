"""Issue 20, item 6: every linear row of the augmented system gives zero force for a rigid
translation plus a rigid rotation of the base state, to round-off.

The state: every sphere (q_x, q_y, ω) = (c_x, c_y + φx, φ), every node (u, v, θ) =
(c_x, c_y + φX, φ), Z = 0, on a layout whose positions are dyadic (R = 2⁻⁸ m) so that the
rigid state is exact in float64 (an inexact state would itself carry ~1e-16·|x| of strain).
The elements (eqs. 54-58, both beam forms), the projection (eq. 81) and the ghost rows
(eq. 78) annihilate it in exact arithmetic; the only rows that do not are the boundary
conditions (k_s P of the fixed sphere, k_s Ď of the clamped node), which must be k_s times
the value, and the projection rows of the element holding a clamped node (the projection
takes that node as zero).  Measured through the problem's residual: its linear rows at the base
(`CoupledProblem.L_base`, what `formFunction` adds to the increment's L·w).

Tolerance: a few float64 ulps of the 10 kN the scenes apply (4ε·10⁴ N ≈ 9e-12 N a row).
The rounded entries of L (each element's k_e, shape functions at a ξ formed from absolute
positions) leave ~ε·|L||x| ≈ 1e-8 N a row at these positions (~16 m): coherent along the
chain, that was the whole error of the full overlap's q_y at 10⁴-10⁶ spheres."""

import numpy as np
import pytest

from mpdem_petsc.scene import geometry as layouts
from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.regions import FE_CLAMPED, FIXED, Layout
from mpdem_petsc.system.problem import CoupledProblem

R = 2.0**-8
N = 2001
LAW = HertzMindlin(E=29e9, nu=0.25, radius=R, B=50.0)
SEC = MicropolarSection(E=29e9, nu=0.25, radius=R, kappa_ratio=0.1, gamma_factor=400.0, ell=0.01)
QBAR, QHAT = (0.077, 5.5, 1.0), (0.65, 0.5, 0.5)
CX, CY, PHI = 0.5, 0.25, 2.0**-6  # translation (m) and rotation (rad): exact sums with φx


def _layout(kind):
    D = 2 * R
    xp = D * np.arange(N)
    if kind == "full":  # 5 spacings an element, the last sphere on the clamp
        return Layout(xp=xp, radius=R, nodes=5 * D * np.arange((N - 1) // 5 + 1), fe_radius=R)
    if kind == "partial":  # §2.4.4's layout at the end of a long string: large absolute positions
        b = layouts.partial(N, R)
        return Layout(xp=xp, radius=R, nodes=b.mesh_start + 4 * D * np.arange(5), hat_end=b.hat_end,
                      tilde_end=b.tilde_end, fe_radius=R)
    return Layout(xp=np.zeros(0), radius=R, nodes=5 * D * np.arange((N - 1) // 5 + 1), coupled=False)


def _rigid(pb, lay):
    x = np.zeros(pb.n)
    P = x[: pb.nP].reshape(-1, 3)
    P[:, 0], P[:, 1], P[:, 2] = CX, CY + PHI * lay.xp, PHI
    if pb.Ne:
        D = x[pb.oD : pb.oZ]
        X = np.empty(pb.nD)
        for k in range(3):
            X[k::4] = lay.nodes
        X[3::4] = lay.nodes[:-1] + 0.5 * np.diff(lay.nodes)  # exact: dyadic
        D[0::4], D[1::4], D[2::4], D[3::4] = CX, CY + PHI * X[1::4], PHI, CY + PHI * X[3::4]
        assert np.all(D[1::4] - CY == PHI * X[1::4])  # the state is exact
    return x


@pytest.mark.parametrize("kind", ["full", "partial", "beam"])
@pytest.mark.parametrize("form", ["seed", "symmetric"])
def test_rigid_motion_of_the_base_gives_no_linear_row_force(kind, form):
    lay = _layout(kind)
    law = LAW if lay.n_particles else None
    pb = CoupledProblem(lay, law, SEC, beam_form=form, qbar=QBAR, qhat=QHAT if lay.coupled else (0, 0, 0))
    x = _rigid(pb, lay)
    pb.reset_base(x)
    r = np.empty(pb.n, dtype=np.longdouble)
    r[:] = pb.L_base[pb.perm]  # logical order
    bc = np.zeros(pb.n, dtype=bool)
    bc[: pb.nP] = pb.pdof_role == FIXED
    if pb.Ne:
        bc[pb.oD : pb.oZ] = pb.fe_role == FE_CLAMPED
    assert bc.any()
    np.testing.assert_allclose(r[bc].astype(float), pb.ks * x[bc], rtol=1e-15)
    if pb.coupled:
        # the projection takes the clamped node as zero whatever the state (it is not a D̂
        # dof): the D̂ rows of the element holding it see the rigid value there as a jump
        near = pb.oD + pb.dofmap.hat_dofs[pb.dofmap.hat_dofs >= 4 * (pb.Ne - 1)] if lay.particle_role[-1] == FIXED \
            else np.zeros(0, dtype=int)
        bc[near] = True
    tol = 4 * np.finfo(float).eps * 1e4
    worst = float(np.max(np.abs(r[~bc])))
    assert worst <= tol, f"{kind}/{form}: rigid motion leaves {worst:.3g} N in a linear row (tolerance {tol:.2g} N)"
    pb.destroy()


@pytest.mark.parametrize("kind", ["full", "partial", "beam"])
def test_difference_rows_are_the_linear_rows(kind):
    """The difference-coordinate evaluation is L: at a random state it equals L's own
    contributions summed in extended precision to round-off of |L||x|."""
    lay = _layout(kind)
    law = LAW if lay.n_particles else None
    pb = CoupledProblem(lay, law, SEC, qbar=QBAR, qhat=QHAT if lay.coupled else (0, 0, 0))
    rng = np.random.default_rng(7)
    x = rng.standard_normal(pb.n)
    T = pb.L_triplets
    LD = np.longdouble
    exact = np.zeros(pb.n, dtype=LD)
    np.add.at(exact, T.rows, T.vals.astype(LD) * x.astype(LD)[T.cols])
    absL = np.zeros(pb.n)
    np.add.at(absL, T.rows, np.abs(T.vals * x[T.cols]))
    got = pb.difference_rows.apply(x)
    assert np.max(np.abs(got - exact).astype(float) / np.maximum(absL, 1e-300)) <= 1e-14
    pb.destroy()
