"""The state per rank (docs/design/per-rank.md §6 step 7): L·base from the difference rows on a
rank's window (`system.differencerows.DifferenceRows`), on emulated ranks against the serial
rows bit for bit, and the window's size against the rank's share.

The emulated rank: the serial `DofMap` with the owned rows of rank r of nr (PETSc's split) and
its `RankMap`, the part of `system.operators.rank_part` and K_w of the part's elements; the
parallel path itself (the window's VecScatter, the base on the owned rows) is what
tests/la/test_mpi.py runs on 2, 3 and 4 ranks, and tests/test_rank_sizes.py walks."""

from __future__ import annotations

import numpy as np
import pytest

from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.system.differencerows import DifferenceRows
from mpdem_petsc.system.operators import fe_stiffness_blocks, rank_part

from system.test_contacts_per_rank import _rank


class _Comm:
    def __init__(self, size):
        self.size = size

    def getSize(self):
        return self.size


def _state(pb, seed):
    """A state of every unknown: a rigid motion of ~10² m plus a small deformation (what L·base
    of a long chain sees: the rows must cancel the large part)."""
    rng = np.random.default_rng(seed)
    x = 1e-3 * rng.standard_normal(pb.n)
    P = x[: pb.nP].reshape(-1, 3)
    P[:, 0] += 50.0
    P[:, 1] += 0.3 * pb.layout.xp
    P[:, 2] += 0.3
    return x


@pytest.mark.parametrize("scene,over", [("full", dict(particles=201)), ("partial", dict(particles=201)),
                                        ("window", {})])
def test_window_rows_equal_the_serial_rows_on_emulated_ranks(scene, over):
    sim = Simulation(resolve(scene, over, where="argument"))
    pb = sim.problems[0]
    dm, lay = pb.dofmap, pb.layout
    x = _state(pb, 3)
    serial = pb.difference_rows.apply(x)  # logical, every row
    for nr in (2, 3, 4):
        for r in range(nr):
            d = _rank(dm, nr, r)
            d.comm = _Comm(nr)
            part = rank_part(d, lay)
            K = fe_stiffness_blocks(lay, pb.section, pb.beam_form, pb.qhat, pb.qbar, part.elements)
            rows = DifferenceRows(d, lay, pb.ks, K, part=part)
            w = rows.window_logical
            got = rows.apply(x[w])
            own = d.rankmap.owned_logical
            pos = rows.position(own)
            assert np.array_equal(w[pos], own), (scene, nr, r)  # every owned row in the window
            assert np.array_equal(got[pos], serial[own]), (scene, nr, r)  # bit for bit
            # the window: the rank's rows and at most five elements' rows beyond (an element:
            # 4 FE dofs, their ≤ 4 multipliers, ≤ 5 spheres' 15 dofs), not the scene
            assert w.size <= d.nloc + 5 * 23 and w.size < 0.8 * dm.n, (scene, nr, r, w.size, d.nloc)
    sim.destroy()


def test_serial_window_is_the_logical_state():
    sim = Simulation(resolve("partial", dict(particles=101), where="argument"))
    rows = sim.problems[0].difference_rows
    assert np.array_equal(rows.window_logical, np.arange(sim.problems[0].n))
    assert np.array_equal(rows.position(rows.window_logical), rows.window_logical)
    sim.destroy()
