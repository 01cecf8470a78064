"""The rows of a rank by arithmetic (`mpdem_petsc.system.rankmap`) against the global code:
for the full, partial, window and string layouts of `scene.geometry` over a spread of N,
on 1 … 4 emulated ranks, the owned rows in storage order are `spatial_order`'s (the
inverse of ``perm`` over [r0, r1)), every storage index is ``perm``'s, and the field ranges
and the owners of particles, nodes, elements and contacts are those read off ``perm``
(docs/design/per-rank.md §3).  The oracle is `system.dofmap.spatial_order`, a different
computation (a merge written down from the whole layout's arrays); with the kinds' tie order
reversed it reports mismatches, so these comparisons can fail."""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.regions import Layout
from mpdem_petsc.scene import geometry as g
from mpdem_petsc.system import rankmap
from mpdem_petsc.system.dofmap import DofMap, fe_dof_roles, spatial_order
from mpdem_petsc.system.rankmap import RankMap, owner_of, positions_of, split_ownership

R = 0.005
#: every N up to 40 (the window from 30), then sizes spaced geometrically to 10⁴ with 257, 1001, 4097
SIZES = sorted(set(range(11, 41)) | {257, 1001, 4097} | {int(v) for v in np.geomspace(41, 10**4, 9)})


def layouts(N: int):
    """(name, Layout) of the four layouts at N spheres, as `scene.runs` builds them."""
    out = []
    Ne = max(1, (N - 1) // 5)
    fb = g.full(N, R)
    out.append(("full", Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(fb.mesh_start, fb.mesh_end, Ne))))
    pb = g.partial(N, R)
    out.append(("partial", Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(pb.mesh_start, pb.mesh_end, 4),
                                  hat_end=pb.hat_end, tilde_end=pb.tilde_end, fe_radius=0.05)))
    if N >= 30:
        w = g.window(N - 13, 2 * N, R)  # window + overlap spheres = N
        out.append(("window", Layout(xp=g.string(w.particles, R), radius=R, nodes=w.nodes,
                                     hat_end=w.regions.hat_end, tilde_end=w.regions.tilde_end, fe_radius=0.05)))
    out.append(("string", Layout(xp=g.string(N, R), radius=R, nodes=np.zeros(0), coupled=False,
                                 fix_last_particle=True)))
    return out


def oracle(lay: Layout):
    """(perm, order, nZ) of the global code: `spatial_order` and its inverse."""
    nD = 4 * lay.n_elements + 3 if lay.n_elements else 0
    role = fe_dof_roles(lay) if lay.n_elements else np.zeros(0, np.int64)
    hat = np.flatnonzero(role == 0)
    perm = spatial_order(lay, nD, hat)
    order = np.empty_like(perm)
    order[perm] = np.arange(perm.size)
    return perm, order, hat


def _run(s: np.ndarray, r0: int, r1: int) -> tuple[int, int]:
    """[first, last + 1) of the indices whose storage row is in [r0, r1), checked contiguous
    ((0, 0) when none)."""
    idx = np.flatnonzero((s >= r0) & (s < r1))
    if not idx.size:
        return (0, 0)
    assert idx[-1] - idx[0] == idx.size - 1, "not one range"
    return int(idx[0]), int(idx[-1]) + 1


def mismatches(lay: Layout, perm: np.ndarray, order: np.ndarray, hat: np.ndarray) -> list:
    """Every quantity of `RankMap` that differs from what ``perm`` says, on 1 … 4 ranks."""
    bad = []
    Np, Ne = lay.n_particles, lay.n_elements
    nP, nD = 3 * Np, (4 * Ne + 3 if Ne else 0)
    for size in range(1, 5):
        for rank in range(size):
            rm = RankMap.of_layout(lay, rank, size)
            r0, r1 = split_ownership(perm.size, size, rank)
            want = dict(rows=order[r0:r1], nZ=hat.size)
            got = dict(rows=rm.owned_logical, nZ=rm.nZ)
            for name, sl in (("P", slice(0, nP)), ("D", slice(nP, nP + nD)), ("Z", slice(nP + nD, None))):
                s = perm[sl]
                want[name] = _run(s, r0, r1)
                got[name] = rm.owned_range(name)
                want["rows" + name] = np.sort(s[(s >= r0) & (s < r1)])
                got["rows" + name] = rm.owned_rows(name)
            want["particles"] = _run(perm[0:nP:3], r0, r1)
            want["contacts"] = _run(perm[0:max(nP - 3, 0):3], r0, r1)
            want["nodes"] = _run(perm[nP:nP + nD:4], r0, r1) if Ne else (0, 0)
            want["elements"] = _run(perm[nP + 3:nP + nD:4], r0, r1) if Ne else (0, 0)
            if Ne:  # elements with an owned Ď or Z row among their seven dofs
                ed = 4 * np.arange(Ne)[:, None] + np.arange(7)
                own = ((perm[nP + ed] >= r0) & (perm[nP + ed] < r1)).any(axis=1)
                zs = perm[nP + nD + np.minimum(ed, max(hat.size - 1, 0))] if hat.size else np.full(ed.shape, -1)
                own |= ((zs >= r0) & (zs < r1) & (ed < hat.size)).any(axis=1)
                want["touched"] = _run(own.astype(np.int64), 1, 2)
                got["touched"] = rm.elements_touched()
            for key, f in (("P", None), ("D", None), ("Z", None), ("particles", rm.particle_range),
                           ("contacts", rm.contact_range), ("nodes", rm.node_range), ("elements", rm.element_range)):
                got[key] = f() if f else got[key]
                if got[key][0] == got[key][1]:  # an empty range: where it sits is not compared
                    got[key] = (0, 0)
            for key in want:
                if not np.array_equal(np.asarray(want[key]), np.asarray(got[key])):
                    bad.append((size, rank, key))
    return bad


def role_mismatches(lay: Layout) -> list:
    """The roles and regions by index (`RankMap.roles`) that differ from the Layout's arrays."""
    roles = RankMap.of_layout(lay).roles
    Np, Ne = lay.n_particles, lay.n_elements
    got = dict(particle=roles.particle(np.arange(Np)), contact=roles.contact(np.arange(max(Np - 1, 0))),
               node=roles.node(np.arange(Ne + 1 if Ne else 0)), element=roles.element(np.arange(Ne)))
    want = dict(particle=lay.particle_role, contact=lay.contact_region, node=lay.node_role,
                element=lay.element_region)
    return [k for k in want if not np.array_equal(got[k], want[k])]


def test_every_layout_and_size_on_one_to_four_ranks_is_the_global_order():
    """The four layouts, N = 11 … 10⁴, 1 … 4 ranks: rows, field ranges, field rows, owners
    and the touched elements equal the global code's, and the roles and regions by index the
    Layout's; every storage index equals ``perm``;
    the positions come from scalars (the formulas reproduce the layouts' floats bit for bit)."""
    bad, cases = [], 0
    for N in SIZES:
        for name, lay in layouts(N):
            pos = positions_of(lay)
            assert pos.from_scalars, (name, N)
            perm, order, hat = oracle(lay)
            rm = RankMap.of_layout(lay)
            np.testing.assert_array_equal(rm.storage_index(np.arange(perm.size)), perm)
            bad += [(name, N) + b for b in mismatches(lay, perm, order, hat)]
            bad += [(name, N, "roles", k) for k in role_mismatches(lay)]
            cases += 10
    assert cases == 10 * sum(len(layouts(N)) for N in SIZES) and not bad, bad[:10]


def test_the_comparison_sees_a_reversed_tie_order(monkeypatch):
    """The kinds' order reversed (P before Ď before Z at one position): the oracle reports
    mismatches, in the full overlap where every fifth sphere sits on a node."""
    monkeypatch.setattr(rankmap, "KIND", (0, 1, 2))
    lay = layouts(101)[0][1]
    perm, order, hat = oracle(lay)
    assert mismatches(lay, perm, order, hat)
    assert not np.array_equal(RankMap.of_layout(lay).storage_index(np.arange(perm.size)), perm)


def random_layout(rng, kind: str) -> Layout:
    """A small random layout (as tests/la/test_band.py's): elements of 3–5 diameters on an
    arange, centroids a diameter apart (some on nodes and middles) or shifted at random."""
    ne = int(rng.integers(2, 7))
    h = 2 * R * int(rng.integers(3, 6))
    nodes = (2 * R * int(rng.integers(2, 6)) if kind == "window" else 0.0) + h * np.arange(ne + 1)
    kh = ne if kind == "full" else int(rng.integers(1, ne))
    kt = ne if kind == "full" else int(rng.integers(kh, ne + 1))
    n = int(round(nodes[kt] / (2 * R))) + 1
    xp = 2 * R * np.arange(n)
    if rng.uniform() < 0.5:
        xp = xp + rng.uniform(0.0, 0.4 * R, n) * (xp < nodes[kt] - R)
    bounds = {} if kind == "full" else dict(hat_end=float(nodes[kh]), tilde_end=float(nodes[kt]))
    return Layout(xp=xp, radius=R, nodes=nodes, fe_radius=4 * R, **bounds)


def test_random_layouts_keep_their_arrays_and_the_global_order():
    """Layouts no formula reproduces (shifted centroids, elements of 3–5 diameters: some
    centroids on nodes and middles) keep the Layout's arrays by reference, same answers;
    both kinds occur among the 18 layouts."""
    rng = np.random.default_rng(7)
    kept = 0
    for _ in range(6):
        for kind in ("full", "partial", "window"):
            lay = random_layout(rng, kind)
            perm, order, hat = oracle(lay)
            pos = positions_of(lay)
            assert pos.xp is None or pos.xp is lay.xp
            kept += pos.xp is not None
            assert not mismatches(lay, perm, order, hat) and not role_mismatches(lay)
            np.testing.assert_array_equal(RankMap.of_layout(lay, 1, 3).storage_index(np.arange(perm.size)), perm)
    assert 0 < kept < 18


def test_positions_from_scalars_hold_no_global_array():
    """10⁶ spheres, full overlap, described by its scalars alone: a rank's split, rows and a
    few thousand ghost storage indices, with nothing of global length held; the ownership
    split's owner of every row is its rank."""
    N, Ne = 10**6 + 1, 10**6 // 5
    xN = 2 * R * (N - 1)
    pos = rankmap.Positions(N, Ne + 1, 2 * R, ((0, Ne + 1, 0.0, xN / Ne, xN),))
    rm = RankMap(pos, Ne, 4 * Ne, 2, 4)
    def held():
        arrays = [v for o in (rm, pos) for v in vars(o).values() if isinstance(v, np.ndarray)]
        arrays += [a for v in vars(rm).values() if isinstance(v, tuple) for a in v if isinstance(a, np.ndarray)]
        return max(a.size for a in arrays)

    assert held() == 3  # the fields' offsets and lengths
    assert rm.owned_logical.size == rm.nloc == rm.r1 - rm.r0 < rm.n // 3
    assert held() == rm.nloc  # the owned rows' logical indices and fields, nothing longer
    ghosts = rm.owned_logical[:2000] + 0  # logical indices of the first owned rows: storage r0, r0 + 1, …
    np.testing.assert_array_equal(rm.storage_index(ghosts), rm.r0 + np.arange(2000))
    n, size = 1003, 4
    for r in range(size):
        r0, r1 = split_ownership(n, size, r)
        assert np.all(owner_of(np.arange(r0, r1), n, size) == r)


def test_an_unsorted_mesh_falls_back_on_perm():
    """A mesh whose nodes decrease (a rod alone, not coupled): no rank map, the DofMap
    answers from ``perm``."""
    lay = Layout(xp=np.zeros(0), radius=R, nodes=np.linspace(0.2, 0.0, 5), coupled=False)
    assert RankMap.of_layout(lay) is None
    dm = DofMap(lay)
    assert dm.rankmap is None and dm.owned_range("D") == (0, dm.nD)
    np.testing.assert_array_equal(dm.storage_index([0, 5]), dm.perm[[0, 5]])
    dm.destroy()
