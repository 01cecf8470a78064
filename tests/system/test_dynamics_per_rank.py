"""Dynamics per rank (docs/design/per-rank.md §6 step 10) on emulated ranks, serially: a rank's
window of the state (`system.window.RankWindow`), its part's masses, its energies, its M_aug
rows, its validity share, its frames' slabs and the power iteration's start vector, each
against the serial whole (the mpiexec runs are tests/la/test_mpi.py's and
tests/dynamic/test_explicit_fast.py's two-rank trajectories and tests/test_rank_sizes.py)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from mpdem_petsc.dynamic.driving import consistent_rows, consistent_state, free_dofs
from mpdem_petsc.dynamic.explicit import START_SEED, start_vector
from mpdem_petsc.io.frames import DynamicRunResult, Frame
from mpdem_petsc.model.opening import OpeningHertzMindlin
from mpdem_petsc.model.validity import WindowState, _combine, measures
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.system.energy import Energies, EnergyBook
from mpdem_petsc.system.mass import augmented_mass_triplets, mass_model
from mpdem_petsc.system.operators import fe_stiffness_blocks, rank_part
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.system.rankmap import RankMap
from mpdem_petsc.system.window import RankWindow, owned_logical, storage_of

SCENES = [("full", dict(particles=101, elements=20)), ("partial", dict(particles=61)),
          ("partial", dict(particles=201, elements=8, rhat=0.4, dynamics=True)), ("fig13", {})]


class _Comm:
    """What `rank_part` reads of an emulated rank's communicator."""

    def __init__(self, rank, size):
        self.rank, self.size = rank, size

    def getSize(self):
        return self.size

    def getRank(self):
        return self.rank


def _rank(dm, nr, r):
    """A copy of the serial `DofMap` owning rank r of nr's rows (its rank map, PETSc's split)."""
    d = copy.copy(dm)
    d.rankmap = RankMap.of_layout(dm.layout, r, nr)
    d.r0, d.r1 = d.rankmap.r0, d.rankmap.r1
    d.nloc = d.r1 - d.r0
    d.comm = _Comm(r, nr)
    return d


def _window(d):
    """The emulated rank's window, its sums local (the test adds the ranks')."""
    P = d.owned_range("P") if d.Np else (0, 0)
    D = d.owned_range("D") if d.Ne else (0, 0)
    return RankWindow(d.Np, d.Ne, P, D)


@pytest.fixture(scope="module", params=range(len(SCENES)), ids=lambda i: f"{SCENES[i][0]}-{i}")
def scene(request):
    name, over = SCENES[request.param]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (a dynamic preset's note on its moment law)
        p = resolve(name, dict(over))
    run = build_runs(p)[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    rhat = float(over.get("rhat", 0.0))
    yield pb, run, rhat
    pb.destroy()


def _state(pb, seed, scale=1e-6):
    """A compressed chain (every overlap > 0) plus noise, on the constraint manifold, logical."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(pb.n) * scale * free_dofs(pb)
    x[: pb.nP : 3] -= 10 * scale * np.arange(pb.Np)
    return consistent_state(pb, x)


def _rank_parts(pb, run, rhat, nr):
    out = []
    for r in range(nr):
        d = _rank(pb.dofmap, nr, r)
        part = rank_part(d, run.layout)
        mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2000.0, rhat, part=part)
        K = fe_stiffness_blocks(run.layout, run.section, run.beam_form, pb.qhat, pb.qbar, part.elements) \
            if pb.Ne else None
        out.append((d, part, mm, K, _window(d)))
    return out


@pytest.mark.parametrize("nr", [1, 2, 3, 4])
def test_windows_are_the_owners_entities_and_hold_what_their_sums_read(scene, nr):
    """Each rank's own particles, contacts, nodes, elements are the rank map's output ranges
    (an independent code of per-rank.md §3's owners); over the ranks they partition every
    range; the window holds both particles of each own contact and the dofs of each own
    element and node; in serial it is every P and Ď unknown."""
    pb, _, _ = scene
    dm = pb.dofmap
    got = {k: [] for k in ("particles", "contacts", "nodes", "elements")}
    for r in range(nr):
        d = _rank(dm, nr, r)
        w = _window(d)
        rm = d.rankmap
        assert w.particles == rm.particle_range() and w.nodes == rm.node_range()
        assert w.elements == rm.element_range() and w.contacts == rm.contact_range()
        for k in got:
            got[k].append(getattr(w, k))
        c0, c1 = w.contacts
        if c1 > c0:
            assert 3 * c0 >= w.p0 and 3 * (c1 + 1) <= w.p1
        if w.elements[1] > w.elements[0]:
            e = w.element_dofs()
            assert e.min() >= 0 and e.max() < w.d1 - w.d0
        k0, k1 = w.nodes
        if k1 > k0:
            assert 4 * k0 >= w.d0 and 4 * (k1 - 1) + 3 <= w.d1
        assert w.size == w.logical().size and np.array_equal(w.position(w.logical()), np.arange(w.size))
        # the window's storage rows (owned ones by their place, the rest by bisection) are perm's
        assert np.array_equal(storage_of(d, w.logical()), dm.perm[w.logical()])
        assert np.array_equal(storage_of(d, np.arange(dm.n)[::7]), dm.perm[::7])
    counts = {"particles": dm.Np, "contacts": max(dm.Np - 1, 0), "nodes": dm.Ne + 1 if dm.Ne else 0,
              "elements": dm.Ne}
    for k, ranges in got.items():
        assert ranges[0][0] == 0 and ranges[-1][1] == counts[k], k
        assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:])), k
    assert RankWindow(dm.Np, dm.Ne).whole and np.array_equal(RankWindow(dm.Np, dm.Ne).logical(), np.arange(dm.oZ))


@pytest.mark.parametrize("nr", [2, 3, 4])
def test_energies_of_the_ranks_add_up_to_the_serial_ones(scene, nr):
    """Kinetic, potential, excess energies, M-work and the load's work of a random state and rate,
    each rank's from its window, its part's masses and K_w: their sum is the serial value
    (1e-12 relative), by model and region."""
    pb, run, rhat = scene
    x0, x, v = _state(pb, 1), _state(pb, 2), _state(pb, 3, 1e-3)
    mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2000.0, rhat)
    law = OpeningHertzMindlin.of(pb.law)  # (the dynamic problem's law: its energies)
    E = Energies(run.layout, mm, law, pb.qhat, pb.K_local)
    E.set_reference(x0[: pb.oZ])
    book = EnergyBook(pb.nP, pb.load_dofs, 0)
    book.step(x0[: pb.oZ], x[: pb.oZ], v[: pb.oZ], v[: pb.oZ], np.array([1.0, 2.0, 3.0]), 0.5, 0.7, mm, pb.nD)
    want = (E.kinetic(v[: pb.oZ]), E.potential(x[: pb.oZ]), E.potential_excess(x[: pb.oZ]),
            E.mass_work(x[: pb.oZ] - x0[: pb.oZ], v[: pb.oZ]), book.work, book.dissipated)
    assert np.all(want[0].sum() > 0) and want[1].sum() > 0 and want[2].sum() > 0
    got = [np.zeros_like(np.asarray(a)) for a in want]
    for d, part, mmr, K, w in _rank_parts(pb, run, rhat, nr):
        Er = Energies(run.layout, mmr, law, pb.qhat, K, w)
        lg = w.logical()
        Er.set_reference(x0[lg])
        br = EnergyBook(pb.nP, pb.load_dofs, 0, w)
        br.step(x0[lg], x[lg], v[lg], v[lg], np.array([1.0, 2.0, 3.0]), 0.5, 0.7, mmr, pb.nD, Er)
        for k, a in enumerate((Er.kinetic(v[lg]), Er.potential(x[lg]), Er.potential_excess(x[lg]),
                               Er.mass_work(x[lg] - x0[lg], v[lg]), br.work, br.dissipated)):
            got[k] += a
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))


@pytest.mark.parametrize("nr", [2, 4])
def test_the_augmented_mass_of_a_ranks_part_is_its_rows_of_the_serial_one(scene, nr):
    """M_aug of each rank's part (its masses, `mass_model(part=…)`) on the rank's owned rows is
    the serial operator's rows, entry by entry (summed duplicates, 1e-15 relative)."""
    pb, run, rhat = scene
    dm = pb.dofmap
    mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2000.0, rhat)
    t = augmented_mass_triplets(dm, mm, pb.G_ghost)
    S = np.zeros((dm.n, dm.n))
    np.add.at(S, (dm.perm[t.rows], dm.perm[t.cols]), t.vals)
    for d, part, mmr, _, _ in _rank_parts(pb, run, rhat, nr):
        tr = augmented_mass_triplets(d, mmr, pb.G_ghost)
        r, c = d.storage_index(tr.rows), d.storage_index(tr.cols)
        own = (r >= d.r0) & (r < d.r1)
        A = np.zeros((d.nloc, dm.n))
        np.add.at(A, (r[own] - d.r0, c[own]), tr.vals[own])
        np.testing.assert_allclose(A, S[d.r0 : d.r1], rtol=0, atol=1e-15 * np.max(np.abs(S)))


@pytest.mark.parametrize("nr", [2, 3, 4])
def test_validity_measures_and_frame_slabs_of_the_ranks_are_the_serial_ones(scene, nr):
    """The validity check's worst values and places over the ranks' windows (`model.validity.
    measures` with a window) and the frames' per-entity slabs (`DynamicRunResult` with a
    window), put together, are the serial run's."""
    pb, run, _ = scene
    x = _state(pb, 5, 1e-3)
    want = _combine([measures(pb, x)])
    serial = DynamicRunResult("s", run.layout, pb.nP, pb.nD, pb.coupled)
    serial.frames = [Frame(0.0, x[: pb.oZ], 2 * x[: pb.oZ], *([np.zeros((2, 4))] * 2), np.zeros(2), np.zeros(2))]
    slabs, per_rank = {k: [] for k in serial.slabs()}, []
    for r in range(nr):
        d = _rank(pb.dofmap, nr, r)
        w = _window(d)
        lg = w.logical()
        per_rank.append(measures(pb, x[lg], view=WindowState(pb, w, x[lg])))
        rr = DynamicRunResult("p", run.layout, pb.nP, pb.nD, pb.coupled)
        rr.window = w
        rr.frames = [Frame(0.0, x[lg], 2 * x[lg], *([np.zeros((2, 4))] * 2), np.zeros(2), np.zeros(2))]
        for k, a in rr.slabs().items():
            slabs[k].append(a)
    assert _combine(per_rank) == want
    for k, a in serial.slabs().items():
        assert np.array_equal(np.concatenate(slabs[k], axis=1), a), k


def _splitmix64(seed: int, j: int) -> int:
    """SplitMix64's (j+1)-th output from ``seed``, in Python integers (an independent code)."""
    m = (1 << 64) - 1
    z = (seed + (j + 1) * 0x9E3779B97F4A7C15) & m
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & m
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & m
    return z ^ (z >> 31)


def test_the_start_vector_is_splitmix64_of_the_logical_index_on_any_ranks(scene):
    """The power iteration's start vector: SplitMix64 of the logical index (Python-integer
    reference), in [-1, 1), mean ≈ 0; the ranks' own rows in storage order are the serial
    vector's rows (`owned_logical`)."""
    pb, _, _ = scene
    j = np.array([0, 1, 2, 7, 1000, pb.n - 1])
    ref = np.array([(_splitmix64(START_SEED, int(k)) >> 11) * 2.0 ** -52 - 1.0 for k in j])
    assert np.array_equal(start_vector(j), ref)
    s = start_vector(np.arange(pb.n))
    assert s.min() >= -1.0 and s.max() < 1.0 and abs(s.mean()) < 5.0 / np.sqrt(pb.n)
    whole = start_vector(owned_logical(pb.dofmap))
    for nr in (2, 4):
        parts = [start_vector(owned_logical(_rank(pb.dofmap, nr, r))) for r in range(nr)]
        assert np.array_equal(np.concatenate(parts), whole)


def test_the_owned_rows_made_consistent_are_the_whole_state_made_consistent(scene):
    """`driving.consistent_rows` (the distributed projection, the ghosts' FE values gathered) on
    the owned rows in storage order is `consistent_state` of the whole logical state there, bit
    for bit (serially; on 2 ranks the trajectory tests start from it)."""
    pb, _, _ = scene
    rng = np.random.default_rng(9)
    x = rng.standard_normal(pb.n)
    rows = owned_logical(pb.dofmap)
    got = consistent_rows(pb, rows, x[rows])
    assert np.array_equal(got, consistent_state(pb, x)[rows])
    assert not np.array_equal(got, x[rows])  # (something was made consistent)
