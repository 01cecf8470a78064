"""The layout per rank (docs/design/per-rank.md §6 step 3): a `Layout` made from the scene's
scalars holds no array of global length; its arrays, made on first use, equal the arrays of
`scene.geometry` bit for bit; any range of them (`*_in`) equals the slice of the global
array bit for bit (q̃ included: `model.layoutcheck`'s sums of the few spheres); the checks of
a share per rank, combined, raise the serial `LayoutError` messages."""

from __future__ import annotations

import numpy as np
import pytest

from mpdem_petsc.errors import LayoutError
from mpdem_petsc.model import layoutcheck
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.scene import geometry as g
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import build_runs

PRESETS = ("beam", "fig4", "fig8", "fig9", "fig10", "fig12", "fig13", "full", "partial", "string", "wave", "window")
ARRAYS = ("xp", "nodes", "particle_role", "node_role", "element_region", "contact_region", "qtilde")


def from_arrays(lay: Layout) -> Layout:
    """The same layout from the arrays of `scene.geometry` (the code before the layout per rank)."""
    pos = lay.positions
    return Layout(xp=pos.particle(np.arange(pos.n_particles)), radius=lay.radius,
                  nodes=pos.node(np.arange(pos.n_nodes)), hat_end=lay.hat_end,
                  tilde_end=lay.tilde_end, clamp_right=lay.clamp_right, coupled=lay.coupled,
                  fix_last_particle=lay.fix_last_particle, fe_radius=lay.fe_radius)


def classify_before(xp, radius, nodes, hat_end, tilde_end, clamp_right, coupled, fix_last, fe_radius):
    """The roles, regions and q̃ as `Layout` computed them before the layout per rank (its
    `_classify` at main 28f85e6, the checks left out): the independent oracle."""
    Np, Ne = xp.size, max(nodes.size - 1, 0)
    prole = np.full(Np, 0, dtype=np.int64)
    creg = np.full(max(Np - 1, 0), 0, dtype=np.int64)
    ereg = np.full(Ne, 3, dtype=np.int64)
    nrole = np.full(Ne + 1 if Ne else 0, 1, dtype=np.int64)
    qt = np.zeros(Ne)
    if Ne and clamp_right:
        nrole[-1] = 2
    if Np and fix_last:
        prole[-1] = 3
    out = dict(particle_role=prole, contact_region=creg, element_region=ereg, node_role=nrole, qtilde=qt)
    if not (coupled and Np and Ne):
        return out
    x0, xL = nodes[0], nodes[-1]
    kh = int(np.argmin(np.abs(nodes - hat_end)))
    kt = int(np.argmin(np.abs(nodes - tilde_end)))
    ereg[:kh] = 1
    ereg[kh:kt] = 2
    tol = 1e-9 * max(1.0, abs(xL))
    prole[(xp >= x0 - tol) & (xp <= hat_end + tol)] = 1
    prole[(xp > hat_end + tol) & (xp <= tilde_end + tol)] = 2
    if clamp_right:
        prole[np.abs(xp - xL) <= tol] = 3
    nrole[: kh + 1] = 0
    if clamp_right:
        nrole[-1] = 2
    xc = 0.5 * (xp[:-1] + xp[1:])
    creg[(xc >= x0 - tol) & (xc <= hat_end + tol)] = 1
    creg[(xc > hat_end + tol) & (xc <= tilde_end + tol)] = 2
    tilde = np.nonzero(ereg == 2)[0]
    if tilde.size:
        a, b = nodes[tilde], nodes[tilde + 1]
        lo = np.clip(a[None, :] - xp[:, None], -radius, radius)
        hi = np.clip(b[None, :] - xp[:, None], -radius, radius)
        F = lambda t: np.pi * (radius**2 * t - t**3 / 3.0)  # noqa: E731
        vol = np.where(hi > lo, F(hi) - F(lo), 0.0).sum(axis=0)
        hA = (b - a) * np.pi * (radius if fe_radius is None else fe_radius) ** 2
        q = (hA - vol) / hA
        q[np.abs(q) <= 1e-12] = 0.0
        qt[tilde] = q
    return out


def scenes():
    """The presets, the window with 1–3 overlap elements (1 or more B̃ elements), the partial
    overlap at 4 and 8 elements, at a few sizes."""
    out = [(s, {}) for s in PRESETS]
    for N in (101, 1001, 10001):
        out += [("full", dict(particles=N, elements=(N - 1) // 5)), ("partial", dict(particles=N))]
        out += [("partial", dict(particles=N, elements=e)) for e in (4, 8)]
        out += [("window", dict(window=N, total_particles=3 * N, overlap_elements=n, continuum_elements=7))
                for n in (1, 2, 3)]
    return out


def layouts():
    for name, over in scenes():
        for run in build_runs(resolve(name, over, where="argument")):
            yield f"{name} {over} {run.name}", run.layout


def test_a_layout_from_scalars_holds_nothing_until_read():
    lay = build_runs(resolve("full", dict(particles=10**6 + 1, elements=200000), where="argument"))[0].layout
    assert lay.positions.from_scalars
    assert not [k for k, v in vars(lay).items() if isinstance(v, np.ndarray)]
    lay.check(1, 4, allgather=lambda r: [r])  # one rank's share, no array kept
    x = lay.xp_in(500000, 500010)
    assert x.size == 10 and not [k for k, v in vars(lay).items() if isinstance(v, np.ndarray)]


def test_the_global_arrays_equal_the_geometry_and_the_code_before():
    """Every array of a layout made from scalars, bit for bit: xp and nodes against
    `scene.geometry.string`/`mesh`/`window`, everything against a layout given those arrays."""
    cases = 0
    for label, lay in layouts():
        old = from_arrays(lay)
        before = classify_before(old.xp, lay.radius, old.nodes, lay.hat_end, lay.tilde_end, lay.clamp_right,
                                 lay.coupled, lay.fix_last_particle, lay.fe_radius)
        for k, v in before.items():
            np.testing.assert_array_equal(getattr(lay, k), v, err_msg=f"{label}: {k} (before)")
        for k in ARRAYS:
            np.testing.assert_array_equal(getattr(lay, k), getattr(old, k), err_msg=f"{label}: {k}")
            assert getattr(lay, k).dtype == getattr(old, k).dtype
        cases += 1
    p = resolve("window", {}, where="argument")
    w = g.window_of(p)
    lay = build_runs(p)[0].layout
    assert np.array_equal(lay.nodes, w.nodes) and np.array_equal(lay.xp, g.string(w.particles, p["de_radius"]))
    p = resolve("full", dict(particles=1001, elements=200), where="argument")
    lay = build_runs(p)[0].layout
    assert np.array_equal(lay.nodes, g.mesh(p["mesh_start"], p["mesh_end"], 200))
    assert cases > 30


def test_every_range_equals_the_slice_of_the_global_array():
    """Ranges by index from the scalars (`*_in`) against slices of the global arrays, bit for
    bit, q̃ from its few spheres included (one B̃ element: numpy's pairwise sum reproduced;
    several: the sequential one); both occur."""
    rng = np.random.default_rng(3)
    n_tilde = set()
    for label, lay in layouts():
        ref = from_arrays(lay)
        Np, Ne = lay.n_particles, lay.n_elements
        n_tilde.add(int(np.count_nonzero(ref.element_region == 2)))
        for _ in range(6):
            for n, names in ((Np, ("xp", "particle_role")), (max(Np - 1, 0), ("contact_region",)),
                             (Ne + 1 if Ne else 0, ("nodes", "node_role")), (Ne, ("element_region", "qtilde"))):
                a = int(rng.integers(0, n + 1))
                b = int(rng.integers(a, n + 1))
                for k in names:
                    got = getattr(lay, f"{k}_in")(a, b)
                    np.testing.assert_array_equal(got, getattr(ref, k)[a:b], err_msg=f"{label}: {k}[{a}:{b}]")
        assert not [k for k in ARRAYS if k in vars(lay)], label  # nothing global was made
    assert 1 in n_tilde and max(n_tilde) > 1


def bad_layouts():
    """The bad layouts of tests/system/test_coupling.py, and a q̃ outside [0, 1]."""
    R = 0.005
    yield dict(positions=g.positions(11, R, (g.mesh_piece(0.04, 0.2, 4),)), hat_end=0.12, tilde_end=0.08)
    yield dict(positions=g.positions(16, R, (g.mesh_piece(0.04, 0.2, 4),)), hat_end=0.08, tilde_end=0.12)
    yield dict(positions=g.positions(11, R, (g.mesh_piece(0.04, 0.2, 4),)), hat_end=0.07, tilde_end=0.12)
    yield dict(positions=g.positions(3, 0.05, (g.mesh_piece(0.0, 0.2, 2),)))  # one sphere per B̂ element
    yield dict(positions=g.positions(11, R, (g.mesh_piece(0.04, 0.2, 4),)), hat_end=0.08, tilde_end=0.12,
               fe_radius=0.001)
    yield dict(positions=g.positions(1001, R, (g.mesh_piece(0.0, 10.0, 1000),)))  # h = D: one centroid each
    yield dict(positions=g.positions(10001, R, (g.mesh_piece(99.9, 100.16, 26),)), hat_end=100.0,
               tilde_end=100.08, fe_radius=0.004)  # q̃ < 0 in several B̃ elements


def message(kw, rank=None, size=1):
    """The LayoutError message of a layout made from arrays (rank None) or from scalars and
    checked by ``size`` emulated ranks, or None."""
    pos = kw["positions"]
    rest = {k: v for k, v in kw.items() if k != "positions"}
    R = 0.05 if pos.n_particles == 3 else 0.005
    try:
        if rank is None:
            Layout(xp=pos.particle(np.arange(pos.n_particles)), radius=R, nodes=pos.node(np.arange(pos.n_nodes)),
                   **rest)
        else:
            lay = Layout.of_positions(pos, R, **rest)
            reports = [layoutcheck.local_report(lay, r, size) for r in range(size)]
            lay.check(rank, size, allgather=lambda mine: reports)
    except LayoutError as exc:
        return str(exc)
    return None


def test_the_checks_per_rank_give_the_serial_messages():
    kinds = set()
    for kw in bad_layouts():
        want = message(kw)
        assert want is not None
        kinds.add(want.split(" ")[0])
        for size in (1, 2, 3, 4):
            for rank in range(size):
                assert message(kw, rank, size) == want, (kw, size, rank)
    assert kinds == {"regions", "particle", "hat_end", "B-hat", "q-tilde"}, kinds


def test_a_check_sees_one_bad_share():
    """The combination is not blind: the report of the one rank whose share holds the bad
    element decides, whichever rank reads it."""
    kw = list(bad_layouts())[5]
    lay = Layout.of_positions(kw["positions"], 0.005)
    reports = [layoutcheck.local_report(lay, r, 4) for r in range(4)]
    assert [r["deficient"] is not None for r in reports] == [True, True, True, True]
    with pytest.raises(LayoutError, match="B-hat element 1 "):
        layoutcheck.combine(lay, reports[::-1])
    with pytest.raises(LayoutError, match="B-hat element 751 "):
        layoutcheck.combine(lay, reports[3:])
