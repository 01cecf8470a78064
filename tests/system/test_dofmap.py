"""The dof layout (`mpdem_petsc.system.dofmap`): sizes and offsets counted by hand, the spatial
storage order, the per-field index sets, and ``-pc_type fieldsplit`` with the named splits
P, D, Z reaching the default solver's answer (serial and on two ranks)."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from petsc4py import PETSc

from mpdem_petsc.system.dofmap import FIELDS, DofMap
from mpdem_petsc.model.regions import FE_CLAMPED, FE_PRESCRIBED, Layout
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.static.solver import Solver
from mpdem_petsc.solvers.loadpath import load_path

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

R = 0.005
MPIEXEC = shutil.which("mpiexec")


def partial_layout():
    """11 spheres at 0..10 cm; 4 elements of 4 cm from 4 to 20 cm; B̂ = [4, 8], B̃ = [8, 12] cm."""
    return Layout(xp=0.01 * np.arange(11), radius=R, nodes=np.linspace(0.04, 0.2, 5), hat_end=0.08,
                  tilde_end=0.12)


def test_sizes_and_offsets_by_hand():
    """P: 11 spheres × 3; D: 5 nodes × 3 + 4 middle nodes; D̂: the nodes at 4 and 8 cm and the
    middle node of the one B̂ element (7 dofs); the node at 20 cm clamped (3 dofs)."""
    dm = DofMap(partial_layout())
    assert (dm.nP, dm.nD, dm.nZ) == (33, 19, 7)
    assert (dm.oD, dm.oZ, dm.n) == (33, 52, 59)
    np.testing.assert_array_equal(dm.hat_dofs, [0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(np.nonzero(dm.fe_role == FE_CLAMPED)[0], [16, 17, 18])
    assert dm.coupled and dm.zidx[6] == 6 and dm.zidx[7] == -1
    np.testing.assert_array_equal(dm.fe_index([0, 18]), [33, 51])
    np.testing.assert_array_equal(dm.z_index_of_fe(dm.hat_dofs), np.arange(52, 59))
    np.testing.assert_array_equal(dm.load_dofs(), [0, 1, 2])
    x = np.arange(dm.n, dtype=float)
    P, D, Z = dm.split(x)
    assert P.shape == (11, 3) and D[0] == 33 and Z[0] == 52 and Z.size == 7
    assert np.all(dm.fe_role[dm.hat_dofs] == FE_PRESCRIBED)


def test_storage_order_sorts_by_position_and_is_banded():
    """Storage order: by x (centroid, node, middle node), ties Z before Ď before P; so the
    Jacobian of a 101-sphere full overlap is banded in storage order (its bandwidth does not
    grow with N) while the logical order couples the ends."""
    lay = partial_layout()
    dm = DofMap(lay)
    assert np.array_equal(np.sort(dm.perm), np.arange(dm.n))
    x = np.random.default_rng(1).standard_normal(dm.n)
    np.testing.assert_array_equal(dm.to_logical(dm.to_storage(x)), x)
    mid = 0.5 * (lay.nodes[:-1] + lay.nodes[1:])
    fe_pos = np.zeros(dm.nD)
    fe_pos[0::4], fe_pos[1::4], fe_pos[2::4], fe_pos[3::4] = lay.nodes, lay.nodes, lay.nodes, mid
    pos = np.concatenate([np.repeat(lay.xp, 3), fe_pos, fe_pos[dm.hat_dofs]])
    kind = np.concatenate([np.full(dm.nP, 2), np.ones(dm.nD), np.zeros(dm.nZ)])
    slot = np.argsort(dm.perm)  # logical index in each storage slot
    keys = list(zip(pos[slot], kind[slot]))
    assert keys == sorted(keys)
    run = build_runs(resolve("full", dict(particles=101, elements=20)))[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    J = pb.create_jacobian()
    ai, aj, _ = J.getValuesCSR()
    rows = np.repeat(np.arange(pb.n), np.diff(ai))
    band = int(np.max(np.abs(rows - aj)))
    lrows, lcols = pb.perm[rows], pb.perm[aj]
    assert band <= 40 < pb.n // 4 < int(np.max(np.abs(lrows - lcols)))
    J.destroy()
    pb.destroy()


def test_field_index_sets_partition_the_rows():
    """Serial: the IS of P, D, Z are the storage rows of each field, increasing, disjoint and
    together every row; a field that is empty (the string has no D, Z) has no IS."""
    dm = DofMap(partial_layout())
    fis = dm.field_is()
    assert list(fis) == list(FIELDS)
    allrows = []
    for name, iset in fis.items():
        idx = iset.getIndices()
        np.testing.assert_array_equal(idx, np.sort(dm.perm[dm.field_slice(name)]))
        allrows.append(idx)
    np.testing.assert_array_equal(np.sort(np.concatenate(allrows)), np.arange(dm.n))
    string = DofMap(Layout(xp=2 * R * np.arange(4), radius=R, nodes=np.zeros(0), coupled=False,
                           fix_last_particle=True))
    assert list(string.field_is()) == ["P"]
    pc = PETSc.PC().create()
    pc.setType("fieldsplit")
    assert not string.apply_fieldsplit(pc)  # one field: nothing to split
    pc.setType("lu")
    assert not dm.apply_fieldsplit(pc)  # not a fieldsplit PC
    pc.destroy()
    dm.destroy()
    string.destroy()


def _solve_fig9(prefix, options):
    run = build_runs(resolve("fig9", dict(quiet=True)))[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    opts = PETSc.Options()
    for k, v in options.items():
        opts.setValue(prefix + k, v)
    try:
        s = Solver(pb, options_prefix=prefix)
        s.configure(float(np.hypot(1e4, 1e4)))
        pc = s.snes.getKSP().getPC()
        applied = pb.dofmap.apply_fieldsplit(pc)
        res = s.solve(load_path(1e4, 1e4, 0.0, steps=4))
        kind = (s.snes.getKSP().getType(), pc.getType())
        s.destroy()
    finally:
        for k in options:
            opts.delValue(prefix + k)
    x = res.steps[-1].x.copy()
    pb.destroy()
    return res.complete, applied, kind, x


@pytest.mark.parametrize("split", ["multiplicative", "additive"])
def test_fieldsplit_with_named_splits_reaches_the_same_answer(split):
    """fig9 with -pc_type fieldsplit (splits P, D, Z from `DofMap.field_is`) inside GMRES:
    the same equilibrium as the default direct solve, to 1e-8."""
    ok, applied, _, x0 = _solve_fig9("fsref_", {})
    assert ok and not applied
    ok, applied, kind, x = _solve_fig9(f"fs{split[:3]}_", {"pc_type": "fieldsplit", "pc_fieldsplit_type": split,
                                                          "ksp_type": "gmres"})
    assert ok and applied and kind == ("gmres", "fieldsplit")
    assert np.max(np.abs(x - x0)) <= 1e-8 * np.max(np.abs(x0))


_MPI_SCRIPT = textwrap.dedent("""
    import numpy as np
    from mpi4py import MPI
    from test_dofmap import _solve_fig9
    from mpdem_petsc.system.dofmap import DofMap
    from mpdem_petsc.scene.runs import build_runs
    from mpdem_petsc.scene.resolve import resolve
    comm = MPI.COMM_WORLD
    dm = DofMap(build_runs(resolve("fig13", dict(quiet=True)))[0].layout)
    fis = dm.field_is()
    mine = np.concatenate([iset.getIndices() for iset in fis.values()])
    assert np.array_equal(np.sort(mine), np.arange(dm.r0, dm.r1)), "owned rows"
    for name, iset in fis.items():
        every = np.concatenate(comm.allgather(iset.getIndices()))
        assert np.array_equal(every, np.sort(dm.perm[dm.field_slice(name)])), name
    ok0, _, _, x0 = _solve_fig9("ref_", {})
    # the P block's block-Jacobi ILU meets a zero pivot without a shift (in serial it does not)
    ok, applied, kind, x = _solve_fig9("fs_", {"pc_type": "fieldsplit", "ksp_type": "gmres",
                                               "pc_fieldsplit_type": "multiplicative",
                                               "fieldsplit_P_sub_pc_factor_shift_type": "nonzero"})
    assert ok0 and ok and applied, (ok0, ok, applied)
    assert np.max(np.abs(x - x0)) <= 1e-8 * np.max(np.abs(x0))
    ranges = comm.gather((dm.r0, dm.r1))  # one line from rank 0: the ranks' lines may interleave
    if comm.rank == 0:
        print("ranks ok:", len(ranges), ranges)
""")


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
def test_field_index_sets_and_fieldsplit_on_two_ranks(tmp_path):
    """Two ranks: each rank's IS are its owned rows; their union over the ranks is each
    field; fieldsplit (with a shifted ILU on the P block) reaches the default parallel
    solver's answer."""
    script = tmp_path / "fis.py"
    script.write_text(_MPI_SCRIPT)
    here = os.path.dirname(os.path.abspath(__file__))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.pathsep.join([here, str(TESTS), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([MPIEXEC, "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "ranks ok: 2 " in p.stdout, p.stdout


def test_owned_range_storage_index_and_field_is_do_not_make_perm():
    """Serial, the fig13 partial overlap and a 1001-sphere full overlap: the rank map's
    field ranges, storage indices and index sets are ``perm``'s, and asking for them does
    not make ``perm`` nor the roles (properties made on first use); the D̂ dofs by
    arithmetic are the prescribed ones of the roles."""
    for lay in (build_runs(resolve("fig13", dict(quiet=True)))[0].layout,
                build_runs(resolve("full", dict(quiet=True, particles=1001)))[0].layout):
        dm = DofMap(lay)
        fis = {name: iset.getIndices().copy() for name, iset in dm.field_is().items()}
        ranges = {name: dm.owned_range(name) for name in FIELDS}
        assert dm.rankmap is not None and not {"perm", "pdof_role", "fe_role", "hat_dofs", "zidx"} & set(vars(dm))
        si = dm.rankmap.storage_index(np.arange(dm.n))  # serial `storage_index` is `perm` itself
        np.testing.assert_array_equal(si, dm.perm)
        np.testing.assert_array_equal(dm.storage_index(np.arange(dm.n)), dm.perm)
        np.testing.assert_array_equal(dm.hat_dofs, np.flatnonzero(dm.fe_role == FE_PRESCRIBED))
        assert "perm" in vars(dm)
        for name in FIELDS:
            np.testing.assert_array_equal(fis[name], np.sort(dm.perm[dm.field_slice(name)]))
            assert ranges[name] == (0, dm.sizes[name])
        dm.destroy()


def _launch(ranks: int, script) -> dict:
    here = os.path.dirname(os.path.abspath(__file__))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.pathsep.join([here, str(TESTS), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([MPIEXEC, "-n", str(ranks), sys.executable, str(script)], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
@pytest.mark.parametrize("ranks", [2, 4])
def test_the_rank_map_on_real_ranks_is_the_global_code(ranks):
    """2 and 4 ranks (one launch each, tests/system/rankmap_mpi.py): for every preset's runs
    and a full (1001) and partial (501) overlap, r0, r1 are PETSc's ``Vec.createMPI``
    ownership, the field IS, owned ranges and storage indices of 3000 probes are those of
    ``perm``, neither ``perm`` nor the roles were made for them, and the DofMap (with its
    rank map) holds no array longer than the rank's rows, each position from the scene's
    formulas."""
    out = _launch(ranks, pathlib.Path(__file__).with_name("rankmap_mpi.py"))
    assert out["size"] == ranks and len(out["cases"]) == 13
    for case, per_rank in out["cases"].items():
        n = per_rank[0]["n"]
        assert [r["r"] for r in per_rank] == [list(divmod_split(n, ranks, k)) for k in range(ranks)], case
        for r in per_rank:
            assert r["bad"] == [] and r["lazy"] and r["rankmap"] and r["scalars"], (case, r)
            assert r["held"] == r["r"][1] - r["r"][0] <= -(-n // ranks), (case, r)


def divmod_split(n: int, size: int, rank: int) -> tuple[int, int]:
    """The rows [r0, r1) of ``rank``: the first n mod size ranks one more (PetscSplitOwnership's
    rule, written here again as the test's own count)."""
    counts = [n // size + (k < n % size) for k in range(size)]
    return sum(counts[:rank]), sum(counts[: rank + 1])
