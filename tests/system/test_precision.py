"""The base + increment scheme (`mpdem_petsc.system.precision`) and the diagnosis of the last
residual (`CoupledProblem.worst_contact`, `median_overlap`)."""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.system.problem import CoupledProblem

from dense import dense_L

R = 0.005
LAW = HertzMindlin(E=29e9, nu=0.25, radius=R, B=50.0)
D0 = 1e-5  # an overlap of the size 10 kN gives on these spheres (m)


def string(N):
    lay = Layout(xp=2 * R * np.arange(N), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    return CoupledProblem(lay, LAW, None)


def _kin(P):
    return np.stack(LAW.kinematics(P[:-1], P[1:]))


def test_overlaps_are_as_accurate_as_the_increment_far_from_the_origin():
    """The float64 fact the scheme exists for: displaced by 10⁶ overlaps, absolute positions
    resolve an overlap only to ~1e-10 relative (the ulp of 10⁶ δn), while base overlaps
    stored exactly plus the increment's own differences keep it to round-off of δn."""
    N = 101
    pb = string(N)
    rng = np.random.default_rng(2)
    x = np.zeros(pb.n)
    x[0 : pb.nP : 3] = 1e6 * D0 + D0 * np.arange(N - 1, -1, -1)  # overlaps D0, far from 0
    pb.set_base_overlaps(x, np.full(pb.Nc, D0))
    w = 1e-3 * D0 * rng.standard_normal(pb.n)
    w[pb.nP - 3 :] = 0.0  # the fixed sphere
    exact = D0 + (w[0 : pb.nP - 3 : 3] - w[3 : pb.nP : 3])  # the increment's differences are exact here
    X = pb.create_vec()
    X.setArray(pb.to_storage(w))
    incremental = pb.state.kinematics(X).dn
    absolute = (x + w)[0 : pb.nP - 3 : 3] - (x + w)[3 : pb.nP : 3]
    assert np.max(np.abs(incremental - exact)) <= 4 * np.finfo(float).eps * D0
    assert np.max(np.abs(absolute - exact)) > 1e-12 * D0  # what the base avoids
    X.destroy()
    pb.destroy()


def test_rebase_accumulates_the_increments_and_restore_undoes_it():
    """reset(x): the base's contact quantities are those of x; rebase(w): they grow by those
    of w (not recomputed from x + w), base_x by w; L·base follows; a snapshot restores all."""
    pb = string(7)
    rng = np.random.default_rng(3)
    x = D0 * rng.standard_normal(pb.n)
    w1, w2 = (1e-2 * D0 * rng.standard_normal(pb.n) for _ in range(2))
    pb.reset_base(x)
    np.testing.assert_array_equal(pb.base_kin, _kin(pb.particles(x)))
    saved = pb.base_state()
    pb.rebase(w1)
    pb.rebase(w2)
    ref = _kin(pb.particles(x)) + _kin(pb.particles(w1)) + _kin(pb.particles(w2))
    np.testing.assert_allclose(pb.base_kin, ref, rtol=0, atol=1e-15 * D0)
    np.testing.assert_allclose(pb.base_x, x + w1 + w2, rtol=0, atol=1e-15 * D0)
    Lb = dense_L(pb) @ pb.to_storage(pb.base_x)
    np.testing.assert_allclose(pb.L_base, Lb, rtol=0, atol=1e-13 * pb.ks * D0)
    pb.restore_base(saved)
    for a, b in zip(pb.base_state(), saved):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pb.base_s, pb.to_storage(x))
    pb.destroy()


def test_worst_contact_and_median_overlap_of_the_last_residual():
    """Overlaps (4, 1, 3, 2, 5)·D0 set as the base: after one residual the smallest is contact
    2 (1-based) and the median is 3·D0; before any residual there is none."""
    pb = string(6)
    assert pb.worst_contact() is None and pb.median_overlap() is None
    dn = D0 * np.array([4.0, 1.0, 3.0, 2.0, 5.0])
    x = np.zeros(pb.n)
    x[0 : pb.nP : 3] = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])
    pb.set_base_overlaps(x, dn)
    pb.set_load([1e4, 0.0, 0.0])
    X, F = pb.create_vec(), pb.create_vec()
    X.set(0.0)
    pb.formFunction(None, X, F)
    contact, overlap = pb.worst_contact()
    assert contact == 2 and overlap == D0
    assert pb.median_overlap() == 3 * D0
    X.destroy()
    F.destroy()
    pb.destroy()


def test_linear_rows_of_the_base_are_the_difference_rows():
    """L·base is formed in difference coordinates (`system.differencerows.DifferenceRows`, issue 20 item
    6): at a base of 10³ m (a far-travelled chain) it is that evaluation to the ~1e-19 of the
    float64 pair it is kept in, and it is L (its own contributions summed in extended
    precision) to round-off of L's entries, ~1e-15 of the row's terms |L||x|.  What it avoids, the rounded
    entries' response to a rigid motion, is tests/system/test_rigid_rows.py's."""
    from mpdem_petsc.model.element import MicropolarSection

    LD = np.longdouble
    lay = Layout(xp=2 * R * np.arange(41), radius=R, nodes=np.linspace(0.0, 0.4, 9))
    pb = CoupledProblem(lay, LAW, MicropolarSection(E=10e9, nu=0.3, radius=R), qhat=(0.3, 0.3, 0.3))
    rng = np.random.default_rng(5)
    x = 1e3 * (1.0 + 1e-3 * rng.standard_normal(pb.n))
    pb.reset_base(x)
    mine = np.empty(pb.n, dtype=LD)
    mine[pb.perm] = pb.difference_rows.apply(x)  # storage order, kept extended
    scale = pb.ks * 1e3
    assert np.max(np.abs(pb.L_base - mine)) <= 1e-18 * scale
    T = pb.L_triplets
    exact = np.zeros(pb.n, dtype=LD)
    np.add.at(exact, T.rows, T.vals.astype(LD) * x.astype(LD)[T.cols])
    size = np.zeros(pb.n)
    np.add.at(size, T.rows, np.abs(T.vals * x[T.cols]))
    exact_s, size_s = np.empty(pb.n, dtype=LD), np.empty(pb.n)
    exact_s[pb.perm], size_s[pb.perm] = exact, size
    assert np.all(np.abs(pb.L_base - exact_s) <= 1e-14 * size_s)
    pb.destroy()
