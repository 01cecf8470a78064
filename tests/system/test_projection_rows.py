"""The per-rank builders of the projection's rows and columns (issue 22, per-rank step 6)
against the operators' builders of all rows (`system.operators.projection_triplets`,
`projection_normal_triplets`): over all rows the same arrays, bit for bit; over a split of
the rows (emulated ranks) exactly the global triplets of those rows, in the same order."""

import numpy as np
import pytest

from mpdem_petsc.model.regions import FE_PRESCRIBED
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.system.dofmap import fe_dof_roles
from mpdem_petsc.system.operators import projection_normal_triplets, projection_triplets
from mpdem_petsc.system.projection import owned_normal_triplets, owned_projection_columns, owned_projection_triplets

SCENES = [("full", dict(particles=1001, elements=200)), ("full", dict(particles=1000, elements=37)),
          ("partial", dict(particles=61)), ("window", dict(total_particles=401, overlap_elements=6)),
          ("fig9", {}), ("fig13", {})]


def layout_of(scene, kw):
    return build_runs(resolve(scene, dict(kw, load_steps=1)))[0].layout


def compact(layout):
    hat = np.flatnonzero(fe_dof_roles(layout) == FE_PRESCRIBED)
    zidx = np.full(4 * layout.n_elements + 3, -1)
    zidx[hat] = np.arange(hat.size)
    return hat, zidx


def same(a, b):
    return all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(a, b))


def rows_of(t, a, b, by="rows"):
    key = getattr(t, by)
    keep = (key >= a) & (key < b)
    return tuple(x[keep] for x in t)


@pytest.mark.parametrize("scene,kw", SCENES)
def test_owned_rows_are_the_global_rows(scene, kw):
    lay = layout_of(scene, kw)
    hat, zidx = compact(lay)
    nP, nZ = 3 * lay.n_particles, hat.size
    assert np.array_equal(hat, np.arange(nZ))  # the D̂ dofs are FE dofs 0 … nZ - 1 (per-rank.md §3)
    N, M = projection_triplets(lay, zidx), projection_normal_triplets(lay, zidx)
    assert N.rows.size and M.rows.size
    assert same(owned_projection_triplets(lay, (0, nP), nZ), N)
    assert same(owned_normal_triplets(lay, (0, nZ), nZ), M)
    rng = np.random.default_rng(7)
    for parts in (2, 3, 4, 7):
        # split points anywhere: inside a particle's three dofs, inside an element's dofs
        for n, build, full in ((nP, owned_projection_triplets, N), (nZ, owned_normal_triplets, M)):
            cuts = np.concatenate([[0], np.sort(rng.integers(0, n + 1, parts - 1)), [n]])
            for a, b in zip(cuts[:-1], cuts[1:]):
                assert same(build(lay, (int(a), int(b)), nZ), rows_of(full, a, b)), (scene, parts, a, b)
                if build is owned_normal_triplets:  # N's entries of these D̂ columns (the D̂ rows of L read them)
                    assert same(owned_projection_columns(lay, (int(a), int(b)), nZ), rows_of(N, a, b, "cols"))
