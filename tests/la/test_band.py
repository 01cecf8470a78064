"""The pattern from the band (`la.band.band_pattern`, no sort) against the generic sort
(`la.aij.csr_pattern`, the oracle): the same CSR pattern, the same L entries and rounding
errors, the same contact slots and the same refilled Jacobian, bit for bit, for every preset
and for random small full, partial and window layouts (serial; the parallel path keeps the
sort: tests/la/test_mpi.py)."""

from __future__ import annotations

import numpy as np
import pytest

from mpdem_petsc.la import band
from mpdem_petsc.la.aij import csr_pattern
from mpdem_petsc.la.band import band_pattern
from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.scene.files import SCENE_NAMES
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.system.contactmap import Kinematics
from mpdem_petsc.system.matrices import SystemMatrices
from mpdem_petsc.system.problem import CoupledProblem

R = 0.005
LAW = HertzMindlin(E=29e9, nu=0.25, radius=R, B=50.0, radius_law="mindlin", moment_law="consistent")
SEC = MicropolarSection(E=10e9, nu=0.3, radius=R)


def _build(monkeypatch, use_band, layout, law, section, beam_form="seed", qbar=(1.0, 1.0, 1.0), qhat=(0.0, 0.0, 0.0)):
    monkeypatch.setattr(SystemMatrices, "BAND", use_band)
    used = {}
    real = SystemMatrices._band

    def spy(self, *a):
        used["band"] = real(self, *a)
        return used["band"]

    monkeypatch.setattr(SystemMatrices, "_band", spy)
    pb = CoupledProblem(layout, law, section, beam_form, qbar, qhat)
    return pb, used.get("band") is not None


def _state(pb, seed):
    rng = np.random.default_rng(seed)
    x = 1e-6 * rng.standard_normal(pb.n)
    if pb.Np > 1:
        dn = 1e-5 * rng.uniform(0.5, 1.5, pb.Np - 1)
        x[0 : pb.nP : 3] = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])
    return x


def assert_same_system(monkeypatch, *args, **kw):
    """The two paths build the same matrices; the band path was taken."""
    new, took = _build(monkeypatch, True, *args, **kw)
    old, _ = _build(monkeypatch, False, *args, **kw)
    try:
        assert took, "the band path fell back to the sort"
        for a, b in zip(new.jacobian_pattern, old.jacobian_pattern):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        for a, b in zip(new.L_exact, old.L_exact):  # L's pattern, rounded entries, lost parts
            assert np.array_equal(a, b)
        if old.cjac is None:
            assert new.cjac is None
            return
        assert np.array_equal(np.sort(new.cjac.slots()), np.sort(old.cjac.slots()))
        P = new.particles(_state(old, 7))
        k = Kinematics(*new.law.kinematics(P[:-1], P[1:]))
        Jn, Jo = new.create_jacobian(), old.create_jacobian()
        assert np.array_equal(new.jacobian_values(Jn), old.jacobian_values(Jo))  # (L only)
        new.fill_jacobian(k, Jn)
        old.fill_jacobian(k, Jo)
        vn, vo = new.jacobian_values(Jn), old.jacobian_values(Jo)
        assert np.count_nonzero(vo) > np.count_nonzero(old.L_exact[2])  # the contacts were filled
        assert np.array_equal(vn, vo)
        # a second Jacobian (from the first one's values) is the same too
        J2n, J2o = new.create_jacobian(), old.create_jacobian()
        new.fill_jacobian(k, J2n)
        old.fill_jacobian(k, J2o)
        assert np.array_equal(new.jacobian_values(J2n), old.jacobian_values(J2o))
    finally:
        new.destroy()
        old.destroy()


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_every_preset_has_the_same_system_from_the_band(monkeypatch, name):
    for run in build_runs(resolve(name)):
        assert_same_system(monkeypatch, run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)


def random_layout(rng, kind: str) -> Layout:
    """A small random layout: elements of 3–5 diameters, particles a diameter apart (some
    exactly on nodes and mid-nodes: shape functions that vanish) or shifted at random."""
    ne = int(rng.integers(2, 7))
    h = 2 * R * int(rng.integers(3, 6))
    x0 = 2 * R * int(rng.integers(2, 6)) if kind == "window" else 0.0
    nodes = x0 + h * np.arange(ne + 1)
    kh = ne if kind == "full" else int(rng.integers(1, ne))
    kt = ne if kind == "full" else int(rng.integers(kh, ne + 1))
    end = nodes[kt]
    n = int(round(end / (2 * R))) + 1
    xp = 2 * R * np.arange(n)
    if rng.uniform() < 0.5:  # shifted centroids (still increasing, still inside)
        xp = xp + rng.uniform(0.0, 0.4 * R, n) * (xp < end - R)
    hat_end = None if kind == "full" else float(nodes[kh])
    tilde_end = None if kind == "full" else float(nodes[kt])
    return Layout(xp=xp, radius=R, nodes=nodes, hat_end=hat_end, tilde_end=tilde_end, fe_radius=4 * R)


@pytest.mark.parametrize("block", [4096, 5])
@pytest.mark.parametrize("kind", ["full", "partial", "window"])
@pytest.mark.parametrize("seed", range(6))
def test_random_layouts_have_the_same_system_from_the_band(monkeypatch, kind, seed, block):
    """(block 5: the refill's blocks of contacts are many, as at scale)"""
    from mpdem_petsc.system import contactmap

    monkeypatch.setattr(contactmap, "_BLOCK", block)
    rng = np.random.default_rng(100 * seed + len(kind))
    lay = random_layout(rng, kind)
    qhat = tuple(rng.choice([0.0, 0.3, 0.5], 3))  # q̂ = 0: B̂ element rows not assembled
    qbar = tuple(rng.uniform(0.5, 1.0, 3))
    form = str(rng.choice(["seed", "symmetric"]))
    assert_same_system(monkeypatch, lay, LAW, SEC, form, qbar, qhat)


@pytest.mark.parametrize("seed", range(4))
def test_band_pattern_is_csr_pattern_on_random_banded_blocks(seed):
    """Random contributions near the diagonal, with repeats, L values on a first part and
    the rest kept: the same pattern and sums, and the kept slots are `csr_pattern`'s."""
    rng = np.random.default_rng(seed)
    n, row0 = 50, int(rng.integers(0, 5))
    blocks = []
    for size in (200, 37, 500):
        r = rng.integers(0, n, size)
        c = np.clip(r + row0 + rng.integers(-6, 9, size), 0, n + 10)
        blocks.append((r, c))
    T = sum(b[0].size for b in blocks)
    nv, keep = 237, 200
    vals = rng.standard_normal(nv) * 10.0 ** rng.integers(-3, 3, nv)
    got = band_pattern(list(blocks), n, row0, values=vals, keep_from=keep)
    assert got is not None
    pat, kept = got
    ref = csr_pattern(list(blocks), n, row0, values=vals, keep_from=keep)
    for name in ("indptr", "indices", "summed", "summed_lo", "covered"):
        assert np.array_equal(getattr(pat, name), getattr(ref, name)), name
    assert kept.size == T - keep
    assert np.array_equal(kept, ref.slots())
    # and the slots are where the contributions are
    allr = np.concatenate([b[0] for b in blocks])[keep:]
    allc = np.concatenate([b[1] for b in blocks])[keep:]
    rows = np.searchsorted(pat.indptr, kept, side="right") - 1
    assert np.array_equal(rows, allr) and np.array_equal(pat.indices[kept], allc)


def test_a_band_too_sparse_is_left_to_the_sort(monkeypatch):
    monkeypatch.setattr(band, "MAX_FILL", 0)
    r = np.arange(3000)
    assert band_pattern([(r, np.where(r % 2, r, 5000))], 3000) is None


@pytest.mark.parametrize("kind", ["full", "partial", "window"])
@pytest.mark.parametrize("seed", range(6))
def test_the_storage_order_written_down_is_the_sorted_one(kind, seed):
    """`spatial_order` (the merge of the FE points and the particles) is its definition,
    the lexsort by (position, kind, logical index), also with centroids on nodes."""
    from mpdem_petsc.system.dofmap import DofMap, spatial_order, spatial_order_sorted

    for name in SCENE_NAMES if seed == 0 and kind == "full" else ():
        for run in build_runs(resolve(name)):
            dm = DofMap(run.layout)
            assert np.array_equal(spatial_order(run.layout, dm.nD, dm.hat_dofs),
                                  spatial_order_sorted(run.layout, dm.nD, dm.hat_dofs))
    lay = random_layout(np.random.default_rng(100 * seed + len(kind)), kind)
    dm = DofMap(lay)
    assert np.array_equal(dm.perm, spatial_order_sorted(lay, dm.nD, dm.hat_dofs))


@pytest.mark.parametrize("kind", ["full", "partial", "window"])
@pytest.mark.parametrize("seed", range(4))
def test_the_projection_operators_from_the_band_are_the_sorted_ones(kind, seed):
    """N_QD̂ (rectangular: its band follows each row's first column) and M, assembled
    from the band and by the sort: the same CSR, bit for bit."""
    from mpdem_petsc.la.aij import assemble_aij
    from mpdem_petsc.la.band import assemble_banded
    from mpdem_petsc.system.dofmap import DofMap
    from mpdem_petsc.system.operators import projection_normal_triplets, projection_triplets

    lay = random_layout(np.random.default_rng(100 * seed + len(kind) + 7), kind)
    dm = DofMap(lay)
    for trip, shape in ((projection_triplets(lay, dm.zidx), (dm.nP, dm.nZ)),
                        (projection_normal_triplets(lay, dm.zidx), (dm.nZ, dm.nZ))):
        a, b = assemble_banded(trip, shape), assemble_aij(trip, shape)
        for x, y in zip(a.mat.getValuesCSR(), b.mat.getValuesCSR()):
            assert np.array_equal(x, y)
        assert a.indices.size == b.indices.size > 0
        a.destroy()
        b.destroy()
