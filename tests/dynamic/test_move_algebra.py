"""The move algebra of the moving window (issue 24, `dynamic.move`; docs/design/moving-window.md §3,
test 1 of §6): §3.1's experiment rebuilt here as assertions.

The independent computation is the test's own tiny linear chain and bar: a chain of mass m = 1,
spring k = 1, spacing D = 1, and the bar calibrated to it (EA = kD, ρA = m/D, c = 1), nodes on the
sphere centres every s = 4 spacings (h = 4D), 40 elements; the end spheres of a region count half.
Its pulse is §3.1's right-going compressive strain ε = −a·g(1 + ½cos k(x − x₀)), g a Gaussian of
σ = λ, v = −c ε.  The FE interpolation is checked against ``np.interp`` and the projection against
``np.linalg.lstsq`` of that interpolation; energies and momenta are written out from their
definitions (trapezoid with end spheres halved, consistent mass ρAh/6[2 1; 1 2], lumped ρAh/2).
Every asserted number is a closed form (the trapezoid identity, Pythagoras, P1 = 1) or one of
these independent computations.  Numpy only, well under a second.
"""

import numpy as np
import pytest

from mpdem_petsc.dynamic import move

D, M1, K1, S, NE = 1.0, 1.0, 1.0, 4, 40
H = S * D
EA, RHOA, C = K1 * D, M1 / D, D * np.sqrt(K1 / M1)
RATIOS = (4, 6, 10, 20)


def _strain(x, lam, x0, a=1e-3):
    g = np.exp(-0.5 * ((x - x0) / lam) ** 2)
    return -a * g * (1.0 + 0.5 * np.cos(2 * np.pi / lam * (x - x0)))


def _bar(ratio, n_el=NE):
    """Sphere centres, nodes, the chain's own u_i (springs holding D·ε at their midpoints), v_i."""
    lam = ratio * H
    xs = np.arange(n_el * S + 1) * D
    xn = xs[::S]
    x0 = 0.5 * xs[-1]
    u = np.concatenate([[0.0], np.cumsum(D * _strain(xs[:-1] + 0.5 * D, lam, x0))])
    v = -C * _strain(xs, lam, x0)
    return xs, xn, u, v


def _weights(n):
    w = np.ones(n)
    w[0] = w[-1] = 0.5
    return w


def _consistent(n_nodes):
    m = np.zeros((n_nodes, n_nodes))
    for e in range(n_nodes - 1):
        m[e:e + 2, e:e + 2] += RHOA * H / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    return m


def _lumped(n_nodes):
    return np.diag(RHOA * H * _weights(n_nodes))


def _n_independent(xn, xs):
    """N column by column: the piecewise-linear interpolant of each unit nodal vector."""
    return np.stack([np.interp(xs, xn, e) for e in np.eye(len(xn))], axis=1)


@pytest.mark.parametrize("ratio", RATIOS)
def test_interpolation_conserves_momentum_and_linear_strain_energy(ratio):
    xs, xn, u, v = _bar(ratio)
    d, dd = u[::S], v[::S]
    q, qd = move.interpolate(xn, np.stack([d, dd], axis=1), xs).T
    assert np.allclose(q, np.interp(xs, xn, d), rtol=0, atol=1e-15 * np.abs(d).max())
    assert np.allclose(qd, np.interp(xs, xn, dd), rtol=0, atol=1e-15 * np.abs(dd).max())
    w = _weights(len(xs))
    p_chain = M1 * w @ qd
    for mass in (_consistent(len(xn)), _lumped(len(xn))):
        p_fe = np.ones(len(xn)) @ mass @ dd
        assert abs(p_chain / p_fe - 1.0) <= 1e-14
    u_chain = 0.5 * K1 * np.sum(np.diff(q) ** 2)
    u_fe = 0.5 * EA * np.sum((np.diff(d) / H) ** 2) * H
    assert abs(u_chain / u_fe - 1.0) <= 1e-14


@pytest.mark.parametrize("ratio", RATIOS)
def test_kinetic_energy_the_trapezoid_identity(ratio):
    """T_chain − T_cons = (ρA D²/12h)Σ(Δḋ_e)² ≥ 0 and T_lump − T_cons = (h/D)²(T_chain − T_cons)."""
    xs, xn, _, v = _bar(ratio)
    dd = v[::S]
    qd = move.interpolate(xn, dd, xs)
    t_chain = 0.5 * M1 * _weights(len(xs)) @ qd**2
    t_cons = 0.5 * dd @ _consistent(len(xn)) @ dd
    t_lump = 0.5 * dd @ _lumped(len(xn)) @ dd
    excess = RHOA * D**2 / (12.0 * H) * np.sum(np.diff(dd) ** 2)
    assert excess > 0
    assert abs((t_chain - t_cons) / excess - 1.0) <= 1e-10
    assert abs((t_lump - t_cons) / ((H / D) ** 2 * (t_chain - t_cons)) - 1.0) <= 1e-10
    assert t_cons < t_chain < t_lump


@pytest.mark.parametrize("ratio", RATIOS)
def test_isolated_reset_momentum_and_kinetic_energy(ratio):
    xs, xn, _, v = _bar(ratio)
    w = _weights(len(xs))
    n = _n_independent(xn, xs)
    d_eq81 = move.project(xn, v, xs)
    assert np.allclose(d_eq81, np.linalg.lstsq(n, v, rcond=None)[0], rtol=0, atol=1e-13 * np.abs(v).max())
    sw = np.sqrt(w)
    d_w = move.project(xn, v, xs, weights=w)
    assert np.allclose(d_w, np.linalg.lstsq(n * sw[:, None], sw * v, rcond=None)[0],
                       rtol=0, atol=1e-13 * np.abs(v).max())
    pv, pwv = move.reset(xn, v, xs), move.reset(xn, v, xs, weights=w)
    scale = np.abs(v).sum()
    assert abs(pv.sum() - v.sum()) <= 1e-14 * scale          # P symmetric, P1 = 1
    assert abs(w @ pwv - w @ v) <= 1e-14 * scale              # P_w W-self-adjoint, P_w 1 = 1
    # neither gains kinetic energy: P orthogonal (Σv²), P_w W-orthogonal (Pythagoras, ½m‖(I−P_w)v‖²_W)
    assert pv @ pv <= v @ v
    t, t_w = 0.5 * M1 * w @ v**2, 0.5 * M1 * w @ pwv**2
    assert t_w <= t
    assert abs((t - t_w) - 0.5 * M1 * w @ (v - pwv) ** 2) <= 1e-14 * t
    # eq. 81's P (the coupling's) with the end spheres' half weights: the momentum wᵀv is not kept,
    # the defect O(the end spheres), §3.4's bound 1.5e-5 isolated; its W-weighted T fell here too
    assert 0 < abs(w @ pv - w @ v) <= 1.5e-5 * abs(w @ v)
    assert w @ pv**2 <= w @ v**2


@pytest.mark.parametrize("ratio", RATIOS)
def test_ghosts_freed_and_a_field_of_the_elements_are_fixed_points(ratio):
    """B̃ → B̂: eq. 81 returns the FE field the ghosts hold (M⁻¹NᵀN = I); the reset keeps it."""
    xs, xn, u, v = _bar(ratio)
    d = np.stack([u[::S], v[::S]], axis=1)
    q = move.interpolate(xn, d, xs)
    for wts in (None, _weights(len(xs))):
        assert np.allclose(move.project(xn, q, xs, weights=wts), d, rtol=0, atol=1e-14 * np.abs(d).max())
        assert np.allclose(move.reset(xn, q, xs, weights=wts), q, rtol=0, atol=1e-14 * np.abs(q).max())


@pytest.mark.parametrize("m", (1, 2, 4))
def test_refinement_is_exact_and_coarsening_its_inverse(m):
    xs, xn, u, v = _bar(6)
    d = np.stack([u[::S], v[::S]], axis=1)
    xf, df = move.refine(xn, d, m)
    assert len(xf) == m * (len(xn) - 1) + 1
    assert np.allclose(xf, np.linspace(xn[0], xn[-1], len(xf)), rtol=0, atol=1e-13)
    scale = np.abs(d).max()
    assert np.allclose(move.interpolate(xf, df, xs), move.interpolate(xn, d, xs), rtol=0, atol=1e-15 * scale)
    xc, dc = move.coarsen(xf, df, m)
    assert np.array_equal(xc, xn) and np.array_equal(dc, d)
    with pytest.raises(ValueError):
        move.coarsen(xn, d[:, 0], 7)


def test_join_carries_values_by_global_name():
    old = np.array([10, 11, 12, 13, 14])
    vals = np.array([[1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [4.0, -4.0], [5.0, -5.0]])
    new = np.array([12, 13, 14, 15, 16])
    out, carried = move.join(old[::-1], vals[::-1], new)
    assert carried.tolist() == [True, True, True, False, False]
    assert np.array_equal(out[:3], vals[2:]) and np.all(out[3:] == 0.0)
    back, _ = move.join(new, out, old, fill=np.nan)
    assert np.array_equal(back[2:], vals[2:]) and np.all(np.isnan(back[:2]))
    with pytest.raises(ValueError):
        move.join([1, 1], [0.0, 0.0], [1])


def _in_place(ratio, dist, field=None):
    """A B̂ block of 2 elements inside a long chain reset to P_w (u and v), the pulse centre
    ``dist`` σ past the block's right end: (ΔE/E, Δp/p) of the whole chain."""
    lam = ratio * H
    xs = np.arange(1201) * D
    b0 = 400
    blk = slice(b0, b0 + 2 * S + 1)
    x0 = xs[blk][-1] + dist * lam
    if field is None:
        u = np.concatenate([[0.0], np.cumsum(D * _strain(xs[:-1] + 0.5 * D, lam, x0))])
        v = -C * _strain(xs, lam, x0)
    else:
        u, v = field(xs)
    energy = lambda u, v: 0.5 * M1 * v @ v + 0.5 * K1 * np.sum(np.diff(u) ** 2)  # noqa: E731
    xb, xn = xs[blk], xs[blk][::S]
    w = _weights(len(xb))
    u2, v2 = u.copy(), v.copy()
    u2[blk], v2[blk] = move.reset(xn, np.stack([u[blk], v[blk]], axis=1), xb, weights=w).T
    e0 = energy(u, v)
    return (energy(u2, v2) - e0) / e0, (v2.sum() - v.sum()) / v.sum()


@pytest.mark.parametrize("ratio", (1, 4, 10))
def test_in_place_reset_decays_with_the_pulse_distance(ratio):
    de, dp = np.abs(np.array([_in_place(ratio, dist) for dist in (2, 3, 4, 6)])).T
    assert np.all(np.diff(de) < 0) and np.all(np.diff(dp) < 0)
    # the error is the field's departure from linear in the block: at 6σ the envelope is
    # e^{-18} ≈ 1.5e-8 of its peak, momentum linear in it, energy quadratic
    assert dp[-1] < 1.5e-8 and de[-1] < 1e-14


def test_in_place_reset_of_a_linear_field_changes_nothing():
    """§4: a field the elements hold (uniform strain and a linear velocity) is a fixed point."""
    de, dp = _in_place(4, 0, field=lambda x: (1e-3 * x + 0.2, 1e-4 * (x - 300.0) + 0.5))
    assert abs(de) <= 1e-14 and abs(dp) <= 1e-14
