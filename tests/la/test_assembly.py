"""The sparse assembly (`mpdem_petsc.la.aij`, the problem's L and J) against independent
computations: a dictionary of (row, col) sums, dense matrices, finite differences of the
contact law and numpy's dense solve."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from petsc4py import PETSc

from mpdem_petsc.la import aij as assembly
from mpdem_petsc.system import contactmap
from mpdem_petsc.la.aij import csr_pattern
from mpdem_petsc.model.contact import TANGENT_COL, TANGENT_ROW, HertzMindlin
from mpdem_petsc.system.contactmap import Kinematics
from mpdem_petsc.system.dofmap import DofMap
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.system.operators import normal_matrix_triplets, projection_normal_triplets, projection_triplets
from mpdem_petsc.model.regions import R_HAT, Layout
from mpdem_petsc.system.problem import CoupledProblem

from dense import dense_L, dense_jacobian, dense_mat, dense_triplets

R = 0.005
LAW = HertzMindlin(E=29e9, nu=0.25, radius=R, B=50.0, radius_law="mindlin", moment_law="consistent")
SEC = MicropolarSection(E=10e9, nu=0.3, radius=R)


def partial_problem():
    """The partial overlap of docs/theory/formulation.md: free, B̂, ghost particles; free,
    prescribed and clamped FE dofs (every kind of contact row)."""
    lay = Layout(xp=0.01 * np.arange(11), radius=R, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08, tilde_end=0.12)
    return CoupledProblem(lay, LAW, SEC, qbar=(0.5, 0.7, 0.9), qhat=(0.3, 0.4, 0.5))


def string_problem(n=6):
    lay = Layout(xp=2 * R * np.arange(n), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    return CoupledProblem(lay, LAW, None)


def generic_state(pb, seed):
    """Every contact compressed (δn ∈ [0.5, 1.5]·1e-5 m), with slips and rotations: no
    tangent entry vanishes by accident."""
    rng = np.random.default_rng(seed)
    x = 1e-6 * rng.standard_normal(pb.n)
    dn = 1e-5 * rng.uniform(0.5, 1.5, pb.Np - 1)
    x[0 : pb.nP : 3] = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])
    x[2 : pb.nP : 3] *= 1.0 / R
    return x


# ---------------------------------------------------------------------------- csr_pattern
@pytest.mark.parametrize("chunk,key_bits", [(1 << 17, 64), (5, 64), (1, 64), (7, 24)])
def test_csr_pattern_is_the_sorted_unique_pattern_with_its_sums(monkeypatch, chunk, key_bits):
    """Random contributions (repeats, empty blocks, a row offset): the pattern is the sorted
    set of (row, col), the kept contributions' slots point at their own (row, col) in slot
    order, and the sums are those of a dictionary; with tiny chunks (runs of equal keys
    across chunk boundaries) and with keys too long for the packed sort (the argsort)."""
    monkeypatch.setattr(assembly, "_CHUNK", chunk)
    monkeypatch.setattr(assembly, "_KEY_BITS", key_bits)
    rng = np.random.default_rng(chunk + key_bits)
    for trial in range(25):
        n, row0 = int(rng.integers(1, 30)), int(rng.integers(0, 8))
        blocks = [(rng.integers(0, n, m), rng.integers(0, n + row0 + 4, m)) for m in rng.integers(0, 40, 3)]
        r = np.concatenate([b[0] for b in blocks])
        c = np.concatenate([b[1] for b in blocks])
        if not r.size:
            continue
        nv, keep = int(rng.integers(0, r.size + 1)), int(rng.integers(0, r.size + 1))
        vals = rng.standard_normal(nv)
        pat = csr_pattern(list(blocks), n, row0, values=vals, keep_from=keep)
        ref: dict = {}
        for t, key in enumerate(zip(r.tolist(), c.tolist())):
            ref.setdefault(key, [])
            if t < nv:
                ref[key].append(vals[t])
        keys = sorted(ref)
        rows = np.repeat(np.arange(n), np.diff(pat.indptr))
        assert list(zip(rows.tolist(), pat.indices.tolist())) == keys
        slot = pat.slots()
        np.testing.assert_array_equal(rows[slot], r[keep:])
        np.testing.assert_array_equal(pat.indices[slot], c[keep:])
        assert np.all(np.diff(pat.order_slot) >= 0)
        np.testing.assert_array_equal(pat.covered, [bool(ref[k]) for k in keys])
        np.testing.assert_allclose(pat.summed, [sum(ref[k]) for k in keys], rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("chunk,key_bits", [(1 << 17, 64), (3, 64), (1, 64), (7, 24)])
def test_csr_pattern_sums_are_exact_to_extended_precision(monkeypatch, chunk, key_bits):
    """summed + summed_lo is each slot's exact sum (fractions.Fraction) to the extended
    precision of its terms (2⁻⁶³·Σ|terms| a term), also where a slot's run of terms crosses
    chunk boundaries; summed alone is within an ulp of it.  Terms spread over 16 decades and
    a cancelling pair (1 + 2⁻⁴⁰, -1) make float64 sums lose digits: what summed_lo keeps."""
    from fractions import Fraction

    monkeypatch.setattr(assembly, "_CHUNK", chunk)
    monkeypatch.setattr(assembly, "_KEY_BITS", key_bits)
    rng = np.random.default_rng(7 * chunk + key_bits)
    lost = 0.0
    for trial in range(20):
        n = int(rng.integers(1, 6))
        m = int(rng.integers(1, 60))
        r, c = rng.integers(0, n, m), rng.integers(0, n, m)
        vals = rng.standard_normal(m) * 10.0 ** rng.integers(-8, 8, m)
        if m >= 2:
            vals[:2] = 1.0 + 2.0**-40, -1.0
            r[1], c[1] = r[0], c[0]
        pat = csr_pattern([(r, c)], n, values=vals)
        rows = np.repeat(np.arange(n), np.diff(pat.indptr))
        for s_, (i, j) in enumerate(zip(rows, pat.indices)):
            terms = vals[(r == i) & (c == j)]
            exact = sum((Fraction(float(t)) for t in terms), Fraction(0))
            total = Fraction(float(pat.summed[s_])) + Fraction(float(pat.summed_lo[s_]))
            bound = 2.0**-63 * terms.size * float(np.sum(np.abs(terms)))
            assert abs(float(total - exact)) <= bound, (terms, pat.summed[s_], pat.summed_lo[s_])
            assert abs(float(pat.summed[s_]) - float(exact)) <= np.spacing(abs(float(exact))) + bound
            lost = max(lost, abs(float(Fraction(float(np.sum(terms))) - exact)) / (float(np.sum(np.abs(terms))) or 1))
    assert lost > 1e-17  # float64 sums of these terms do lose digits: the test can fail


def test_pattern_part_is_the_covered_rows():
    rng = np.random.default_rng(3)
    r, c = rng.integers(0, 20, 300), rng.integers(0, 20, 300)
    pat = csr_pattern([(r, c)], 20, values=np.ones(120))
    sub, pos = pat.part(pat.covered)
    dense = np.zeros((20, 20), bool)
    dense[r[:120], c[:120]] = True
    np.testing.assert_array_equal(dense_triplets((np.repeat(np.arange(20), np.diff(sub.indptr)), sub.indices,
                                                  np.ones(sub.indices.size)), (20, 20)) > 0, dense)
    np.testing.assert_array_equal(pat.indices[pos], sub.indices)


# ---------------------------------------------------------------------------- contact tangent
@pytest.mark.parametrize("radius_law,moment_law", list(itertools.product(("seed", "mindlin"), ("seed", "consistent"))))
def test_the_28_tangent_entries_are_every_entry_that_is_not_zero(radius_law, moment_law):
    """Central differences of the contact forces (eqs. 60-62, 66) vanish exactly outside the
    28 entries the Jacobian stores (f_x does not depend on q_y, ω) and match them inside."""
    law = dataclasses.replace(LAW, radius_law=radius_law, moment_law=moment_law)
    rng = np.random.default_rng(1)
    d0 = 1e-5
    for _ in range(5):
        q = np.array([d0 * rng.uniform(0.5, 2.0), 0.3 * d0 * rng.standard_normal(), 0.3 * d0 / R * rng.standard_normal(),
                      0.0, 0.3 * d0 * rng.standard_normal(), 0.3 * d0 / R * rng.standard_normal()])
        step = np.array([d0, d0, d0 / R, d0, d0, d0 / R]) * 1e-4

        def force(z):
            return law.forces(*law.kinematics(z[None, :3], z[None, 3:]))[0]

        fd = np.array([(force(q + s) - force(q - s)) / (2 * s[j]) for j, s in enumerate(np.diag(step))]).T
        stored = np.zeros((6, 6), bool)
        stored[TANGENT_ROW, TANGENT_COL] = True
        assert np.all(fd[~stored] == 0.0)
        dn, dt, _, _ = law.kinematics(q[None, :3], q[None, 3:])
        e = law.tangent_entries(dn, dt)[:, 0]
        scale = np.max(np.abs(fd), axis=1)[TANGENT_ROW]
        assert np.max(np.abs(e - fd[TANGENT_ROW, TANGENT_COL]) / scale) < 1e-7


# ---------------------------------------------------------------------------- the problem's J
@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_jacobian_stores_exactly_its_nonzero_entries_and_L(make):
    """At a generic state the Jacobian's pattern is its nonzero entries and L's pattern: no
    structural zero of the contact tangent (a 6×6 block per contact would hold 8).  (L keeps
    the entries its sum cancels: K_w's (v, θ) at a node between equal elements.)"""
    pb = make()
    inv = np.argsort(pb.perm)  # storage → logical
    J = dense_jacobian(pb, generic_state(pb, 4))[np.ix_(inv, inv)]  # storage order
    A = pb.create_jacobian()
    stored = dense_mat(A) != 0.0
    ai, aj, _ = A.getValuesCSR()
    stored[np.repeat(np.arange(pb.n), np.diff(ai)), aj] = True
    L = np.zeros((pb.n, pb.n), bool)
    L[np.repeat(np.arange(pb.n), np.diff(pb.Lop.indptr)), pb.Lop.indices] = True
    np.testing.assert_array_equal(stored, (J != 0.0) | L)
    A.destroy()
    pb.destroy()


@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_a_refilled_jacobian_is_factored_again(make):
    """formJacobian writes the values in place: a KSP with LU on that matrix solves with the
    Jacobian of the state of the last call (numpy's dense solve of the dense Jacobian)."""
    pb = make()
    A = pb.create_jacobian()
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorOrdering("natural")
    b, y = A.createVecLeft(), A.createVecRight()
    rhs = np.random.default_rng(2).standard_normal(pb.n)
    b.setArray(rhs)
    X = pb.create_vec()
    X.set(0.0)
    for seed in (5, 6):
        x = generic_state(pb, seed)
        pb.reset_base(x)
        pb.formJacobian(None, X, A, A)
        ksp.solve(b, y)
        Jd = dense_jacobian(pb, x)[np.ix_(np.argsort(pb.perm), np.argsort(pb.perm))]  # storage order
        np.testing.assert_allclose(y.getArray(), np.linalg.solve(Jd, rhs), rtol=1e-9, atol=0)
    for o in (ksp, b, y, X, A):
        o.destroy()
    pb.destroy()


def test_the_jacobian_refuses_a_matrix_it_did_not_make():
    pb = string_problem()
    A = pb.create_jacobian()
    other = A.duplicate(copy=True)
    X = pb.create_vec()
    X.set(0.0)
    pb.reset_base(generic_state(pb, 1))
    with pytest.raises(ValueError, match="create_jacobian"):
        pb.formJacobian(None, X, other, other)
    for o in (A, other, X):
        o.destroy()
    pb.destroy()


def test_contact_kinematics_from_slices_equal_the_indexed_ones():
    """Serial: the contacts' values are one run of particles, read as two slices; the same
    numbers as through explicit α/β index arrays and as from the full state."""
    pb = partial_problem()
    loc = pb.contacts
    assert loc.consecutive
    x = generic_state(pb, 7)
    g = pb.to_storage(x)[loc.gathered]
    indexed = dataclasses.replace(loc, consecutive=False, alpha_index=loc.alpha, beta_index=loc.beta)
    np.testing.assert_array_equal(loc.kinematics_gathered(pb.law, g), indexed.kinematics_gathered(pb.law, g))
    np.testing.assert_array_equal(loc.kinematics_gathered(pb.law, g), loc.kinematics_full(pb.law, pb.particles(x)))
    k = Kinematics(*loc.kinematics_full(pb.law, pb.particles(x)))
    assert np.all(k.dn > 0)
    pb.destroy()


# ---------------------------------------------------------------------------- operators
def test_normal_matrix_element_by_element_is_NtN_with_one_entry_per_element_pair():
    """Ten free particles per B̂ element: M = N_QD̂ᵀ N_QD̂ (dense product), with at most 17
    triplets per element (u 2×2, v 3×3, θ 2×2) where the particle pairs give 17 per particle."""
    nodes = np.linspace(0.0, 0.5, 6)
    lay = Layout(xp=0.005 + 0.01 * np.arange(50), radius=R, nodes=nodes, hat_end=0.5, tilde_end=0.5)
    dm = DofMap(lay)
    Nt = projection_triplets(lay, dm.zidx)
    N = dense_triplets(Nt, (dm.nP, dm.nZ))
    Mt = projection_normal_triplets(lay, dm.zidx)
    n_hat = int(np.sum(lay.element_region == R_HAT))
    assert Mt.rows.size <= 17 * n_hat < normal_matrix_triplets(*Nt).rows.size
    np.testing.assert_allclose(dense_triplets(Mt, (dm.nZ, dm.nZ)), N.T @ N, rtol=1e-13, atol=1e-15)


def test_fe_force_is_the_assembled_stiffness_times_the_dofs():
    pb = partial_problem()
    D = np.random.default_rng(8).standard_normal(pb.nD)
    K = dense_triplets(pb.K_triplets, (pb.nD, pb.nD))
    np.testing.assert_allclose(pb.fe_force(D), K @ D, rtol=1e-12, atol=1e-12 * np.max(np.abs(K @ D)))
    pb.destroy()


@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_every_new_jacobian_starts_as_L(make):
    """The first Jacobian takes the set-up's values, later ones copy the first's L part: a
    Jacobian made after another was filled is L (dense, storage order), its contact slots 0."""
    pb = make()
    A = pb.create_jacobian()
    np.testing.assert_array_equal(dense_mat(A), dense_L(pb))
    X = pb.create_vec()
    X.set(0.0)
    pb.reset_base(generic_state(pb, 9))
    pb.formJacobian(None, X, A, A)
    B = pb.create_jacobian()
    np.testing.assert_array_equal(dense_mat(B), dense_L(pb))
    assert np.any(dense_mat(A) != dense_L(pb))
    for o in (A, B, X):
        o.destroy()
    pb.destroy()


@pytest.mark.parametrize("block", [1, 2, 3])
@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_jacobian_refill_by_blocks_of_contacts(monkeypatch, make, block):
    """The refill works blocks of contacts (a particle's two contacts may lie in two
    blocks): the same Jacobian, bit for bit, with blocks of 1, 2, 3 contacts as with one."""
    x = None
    out = []
    for b in (block, 1 << 20):
        monkeypatch.setattr(contactmap, "_BLOCK", b)
        pb = make()
        x = generic_state(pb, 11) if x is None else x
        out.append(dense_jacobian(pb, x))
        assert pb.cjac.block == b
        pb.destroy()
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_contact_residual_by_components_is_the_entry_sum(make):
    """The residual's contact part from the per-component rows (forces as (6, nl) rows) is,
    bit for bit, the sum over the map's entries (`LocalContacts.residual`)."""
    pb = make()
    x = generic_state(pb, 12)
    k = Kinematics(*pb.contacts.kinematics_full(pb.law, pb.particles(x)))
    f = pb.law.forces(k.dn, k.dt, k.wsum, k.wdiff)
    np.testing.assert_array_equal(f, pb.law.force_rows(k.dn, k.dt, k.wsum, k.wdiff).T)
    np.testing.assert_array_equal(pb.cjac.residual(pb.law, k), pb.contacts.residual(f))
    pb.destroy()


@pytest.mark.parametrize("make", [partial_problem, string_problem])
def test_missing_direct_entries_counted_either_way(monkeypatch, make):
    """The contributions skip the missing direct entries (a fixed or ghost particle's
    components); counted one by one or by a binary search, the same Jacobian bit for bit."""
    out = []
    for few in (0, 1 << 20):
        monkeypatch.setattr(contactmap, "_FEW_MISSING", few)
        pb = make()
        assert pb.cjac.n_direct < 28 * pb.cjac.nl  # there are missing entries
        out.append(dense_jacobian(pb, generic_state(pb, 13)))
        pb.destroy()
    np.testing.assert_array_equal(out[0], out[1])
