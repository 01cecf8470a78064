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


@pytest.mark.parametrize("scene", ["full", "partial"])
def test_slabs_equal_the_serial_results_rows(scene):
    """`system.slabs.SlabStates` (what `RunResult.freeze` keeps on several ranks) on slabs of a
    serial run (the whole, and inner slabs as 3 ranks' owners would cut them): every array
    equals the serial result's rows bit for bit (the same sums in the same order)."""
    from mpdem_petsc.io.pieces import owned_entities
    from mpdem_petsc.model.validity import _combine, measures
    from mpdem_petsc.system.slabs import SlabStates

    sim = Simulation(resolve(scene, dict(particles=201, load_steps=2), where="argument"))
    pb = sim.problems[0]
    res = sim.solve(write=False)
    rr = res.runs[0]
    rows = [s.rows for s in rr.steps]
    whole = {k: getattr(rr, k) for k in ("particles_q", "overlap", "particles_f_de", "particles_f_fe",
                                          "fe_d", "fe_v_mid")}
    cuts = [owned_entities(pb.dofmap, pb.Np, pb.Ne)]
    for r in range(3):  # the owners of rank r of 3, the rows still all this process's
        d = _rank(pb.dofmap, 3, r)
        cuts.append(owned_entities(d, pb.Np, pb.Ne))
    entity = {"particles_q": "particles", "particles_f_de": "particles", "particles_f_fe": "particles",
              "overlap": "contacts", "fe_d": "nodes", "fe_v_mid": "elements"}
    views = []
    for owned in cuts:
        s = SlabStates(pb, owned)
        got = s.arrays(rows)
        s.destroy()
        for k, e in entity.items():
            lo, hi, _ = owned[e]
            assert np.array_equal(got[k], whole[k][:, lo:hi]), (scene, owned, k)
        # the validity check's view of the same slabs: the measures of the whole state's
        s = SlabStates(pb, owned)
        v = s.view(rows[-1])
        s.destroy()
        views.append(measures(pb, None, view=v))
    # the validity measures of the slabs, combined over the ranks as `check_state` does: the
    # whole state's (so the same ValidityError on any number of ranks)
    full = measures(pb, rr.steps[-1].x)
    assert views[0] == full and _combine(views[1:]) == full
    assert len(cuts[1]) and cuts[1]["particles"][1] < pb.Np  # (the inner cuts are slabs)
    sim.destroy()
