"""Contacts per rank (docs/design/per-rank.md §6 step 4): `system.localcontacts.rank_contacts`,
built from a rank's own rows, against the global map's share ``localize(build_contact_map(…))``.

Serially with emulated ranks (a `DofMap` whose owned rows are set to rank r of nr's share,
PETSc's split), over the full, partial, window and string layouts and many sizes; and under
mpiexec on 2 and 4 ranks (tests/contacts_per_rank.py, one launch each): the entries, rows,
weights, force indices, the residual and the Jacobian bit for bit, and the sizes each rank
holds.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys

import numpy as np

from mpdem_petsc.system.rankmap import RankMap
import pytest

from mpdem_petsc.model.regions import GHOST, Layout
from mpdem_petsc.scene import geometry as g
from mpdem_petsc.system.contactmap import build_contact_map
from mpdem_petsc.system.dofmap import DofMap
from mpdem_petsc.system.localcontacts import contact_interval, localize, rank_contacts
from mpdem_petsc.system.operators import Triplets, interpolation_triplets

from paths import ROOT, TESTS

R = 0.005
QHAT = (0.65, 0.5, 0.4)
MPIEXEC = shutil.which("mpiexec")


def _layouts(N):
    """(name, Layout) of the four layouts at N particles (the window from N = 30)."""
    fb = g.full(N, R)
    out = [("full", Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(fb.mesh_start, fb.mesh_end, max(1, (N - 1) // 5))))]
    pb = g.partial(N, R)
    out.append(("partial", Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(pb.mesh_start, pb.mesh_end, 4),
                                  hat_end=pb.hat_end, tilde_end=pb.tilde_end, fe_radius=0.05)))
    if N >= 30:
        w = g.window(N - 13, 2 * N, R)
        out.append(("window", Layout(xp=g.string(w.particles, R), radius=R, nodes=w.nodes, hat_end=w.regions.hat_end,
                                     tilde_end=w.regions.tilde_end, fe_radius=0.05)))
    out.append(("string", Layout(xp=g.string(N, R), radius=R, nodes=np.zeros(0), coupled=False,
                                 fix_last_particle=True)))
    return out


def _rank(dm, nr, r):
    """A copy of the serial `DofMap` ``dm`` owning rank r of nr's rows (PETSc's default split)."""
    q, m = divmod(dm.n, nr)
    d = copy.copy(dm)
    d.r0 = r * q + min(r, m)
    d.r1 = d.r0 + q + (r < m)
    d.nloc = d.r1 - d.r0
    if dm.rankmap is not None:  # the rank map of that rank (what `owned_range` reads)
        d.rankmap = RankMap.of_layout(dm.layout, r, nr)
        assert (d.rankmap.r0, d.rankmap.r1) == (d.r0, d.r1)
    return d


def _equal(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("N", [11, 12, 16, 21, 30, 31, 41, 57, 64, 101, 257, 1001])
def test_rank_contacts_equal_the_global_maps_share_on_emulated_ranks(N):
    """Every field of `rank_contacts` equals the share of the global map (`localize`) bit for
    bit, on 1 to 4 emulated ranks; the candidate interval reaches at most a few contacts beyond
    those the rank keeps (O(its rows), not O(Nc))."""
    cases = 0
    for name, lay in _layouts(N):
        dm = DofMap(lay)
        Nc = dm.Np - 1
        G = interpolation_triplets(lay, roles=(GHOST,)) if dm.Ne else Triplets.empty()
        cmap = build_contact_map(dm, Nc, lay.contact_weights(QHAT), G)
        seen = np.zeros(Nc, dtype=int)
        for nr in range(1, 5):
            for r in range(nr):
                d = _rank(dm, nr, r)
                want, got = localize(cmap, d), rank_contacts(d, lay, Nc, QHAT)
                where = (name, N, nr, r)
                e = want.entries
                c, comp = np.divmod(got.force_index, 6)
                assert np.array_equal(got.contacts[c], cmap.contact[e]), where
                assert np.array_equal(comp, cmap.component[e]) and _equal(got.target, cmap.row[e]), where
                for f in ("contacts", "row", "weight", "force_index", "gathered", "alpha_index", "beta_index"):
                    assert _equal(getattr(got, f), getattr(want, f)), (where, f)
                assert (got.consecutive, got.nloc) == (want.consecutive, want.nloc), where
                iv = contact_interval(d, lay)
                if got.contacts.size:
                    assert iv[0] <= got.contacts[0] and got.contacts[-1] <= iv[1], where
                    assert iv[1] - iv[0] + 1 <= got.contacts.size + 4, (where, iv, got.contacts.size)
                if nr == 2:
                    seen[got.contacts] += 1
                cases += 1
        if Nc:  # every contact is some rank's, the one at the boundary on both
            assert np.all(seen >= 1) and np.sum(seen > 1) <= 2, (name, N)
    assert cases == 10 * len(_layouts(N))


def test_one_rank_takes_every_entry_of_the_map_in_its_order():
    """On one rank the build holds every entry of the global map, in its order: the serial
    residual's sums are the map's."""
    lay = _layouts(101)[1][1]  # the partial overlap: free, B̂, ghost and fixed spheres
    dm = DofMap(lay)
    cmap = build_contact_map(dm, dm.Np - 1, lay.contact_weights(QHAT), interpolation_triplets(lay, roles=(GHOST,)))
    got = rank_contacts(dm, lay, dm.Np - 1, QHAT)
    assert got.row.size == cmap.row.size and np.array_equal(got.target, cmap.row)
    np.testing.assert_array_equal(got.row, dm.perm[cmap.row])
    np.testing.assert_array_equal(got.weight, cmap.weight)
    np.testing.assert_array_equal(got.force_index, cmap.force_index)
    assert np.any(cmap.row >= dm.oZ) and np.any((cmap.row >= dm.oD) & (cmap.row < dm.oZ))  # ghost targets


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
@pytest.mark.parametrize("nproc", [2, 4])
def test_contacts_per_rank_under_mpiexec(nproc):
    """tests/contacts_per_rank.py on ``nproc`` ranks: every check true on every rank for the
    full, partial and window scenes; no rank holds a ContactMap or an array with a global
    contact count, and each rank's contacts are about its share of Nc."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([MPIEXEC, "-n", str(nproc), sys.executable, str(TESTS / "contacts_per_rank.py")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["ranks"] == nproc and len(out["results"]) == nproc
    for rank, res in enumerate(out["results"]):
        assert set(res) == {"full", "partial", "window"}
        for scene, v in res.items():
            bad = [k for k, x in v.items() if x is False]
            assert not bad, (rank, scene, bad)
            assert v["nl"] < v["Nc"] and v["Tl"] < v["T"], (rank, scene)
            if scene == "full":  # the spheres are spread evenly over the ranks' rows
                assert v["nl"] <= -(-v["Nc"] // nproc) + 2, (rank, v["nl"], v["Nc"])
