"""Output of a parallel run without gathering (issue 22 step 9, `io.pieces`): per-rank pieces
and a master of virtual datasets.

The collective write is run here on R emulated ranks in one process (one thread per rank, a
communicator of barriers), each rank seeing the slabs its rows would give on R ranks (PETSc's
split of the serial storage order): the master must read exactly as the serial file, and every
failure must leave the earlier complete result readable.  tests/la/test_mpi.py checks the same
master under real `mpiexec -n 2/3/4` runs against their serial files."""

import contextlib
import copy
import dataclasses
import json
import os
import threading
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from mpdem_petsc.errors import OutputError
from mpdem_petsc.io import pieces, results
from mpdem_petsc.io.pieces import ENTITY, owned_entities
from mpdem_petsc.io.results import read_parameters, write_results_safely
from mpdem_petsc.plot import dynamic as plot_dynamic
from mpdem_petsc.plot.command import main as plot_main
from mpdem_petsc.plot.static import read_results
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.system.dofmap import DofMap
from mpdem_petsc.system.window import RankWindow

SCENES = {
    "fig9": ("fig9", {}, None),
    "fig8": ("fig8", {}, None),  # two runs: the DE string's particles and the FE rod's nodes in the root
    "dynamic": ("partial", dict(particles=61, dynamics=True, preload=True, pulse="u", Fy=0, load_steps=1,
                                output_every=20), {"ts_max_steps": 60}),
}


@pytest.fixture(scope="module")
def solved():
    """scene → (results, the dof maps of its runs), the simulation kept alive for the maps."""
    out, sims = {}, []
    for key, (scene, over, petsc) in SCENES.items():
        sim = Simulation(resolve(scene, dict(over, quiet=True), where="argument"), petsc=petsc)
        res = sim.solve(write=False)
        out[key] = (res, [pb.dofmap for pb in sim.problems])
        sims.append(sim)
    yield out
    for sim in sims:
        sim.destroy()


def split(n, R, r):
    """PETSc's default ownership of n rows on R ranks (PetscSplitOwnership)."""
    r0 = r * (n // R) + min(r, n % R)
    return r0, r0 + n // R + (r < n % R)


def rank_view(dm, R, r):
    """The dof map of rank r of R: the serial storage order, rows [r0, r1)."""
    view = SimpleNamespace(perm=dm.perm, field_slice=dm.field_slice, rankmap=None)  # the perm oracle
    view.r0, view.r1 = split(dm.n, R, r)
    view.owned_range = lambda name: DofMap.owned_range(view, name)
    return view


def on_rank(res, maps, R, r):
    """The results as rank r of R holds them today (a static run's global arrays; a dynamic run's
    frames on the rank's window, `system.window`, since issue 22 step 10) with that rank's slab
    bounds."""
    runs = []
    for rr, dm in zip(res.runs, maps):
        rr = copy.copy(rr)
        view = rank_view(dm, R, r)
        rr.owned = owned_entities(view, rr.Np, rr.Ne)
        if getattr(rr, "dynamic", False):
            w = RankWindow(dm.Np, dm.Ne, view.owned_range("P") if dm.Np else (0, 0),
                           view.owned_range("D") if dm.Ne else (0, 0))
            lg = w.logical()
            rr.window = w
            rr.frames = [dataclasses.replace(f, x=f.x[lg], v=f.v[lg]) for f in rr.frames]
        runs.append(rr)
    return dataclasses.replace(res, runs=runs)


class ThreadComm:
    """The mpi4py calls `io.pieces` makes, for ranks that are threads of one process."""

    def __init__(self, shared, rank):
        self.s, self.rank = shared, rank

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.s.size

    def _exchange(self, obj):
        self.s.items[self.rank] = obj
        self.s.barrier.wait()
        got = list(self.s.items)
        self.s.barrier.wait()
        return got

    def bcast(self, obj, root=0):
        return self._exchange(obj)[root]

    def gather(self, obj, root=0):
        got = self._exchange(obj)
        return got if self.rank == root else None


def write_on_ranks(R, path, res, maps, xdmf=True, monkeypatch=None):
    """`write_results_safely` on R emulated ranks; per rank its `Saved` or the exception."""
    shared = SimpleNamespace(size=R, items=[None] * R, barrier=threading.Barrier(R, timeout=60))
    out = [None] * R

    def rank(r):
        try:
            out[r] = write_results_safely(str(path), on_rank(res, maps, R, r), xdmf, comm=ThreadComm(shared, r))
        except BaseException as exc:  # noqa: BLE001 (the test inspects it)
            out[r] = exc

    threads = [threading.Thread(target=rank, args=(r,)) for r in range(R)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    return out


@pytest.fixture(autouse=True)
def no_petsc_log(monkeypatch):
    """PETSc's log events are not for threads."""
    monkeypatch.setattr(results, "logged", lambda name: contextlib.nullcontext())


def files(folder):
    return {f: open(os.path.join(folder, f), "rb").read() for f in sorted(os.listdir(folder))}


def datasets(path):
    with h5py.File(path) as h:
        names = []
        h.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        return {n: (h[n][()], dict(h[n].attrs), h[n].is_virtual) for n in names}, dict(h.attrs)


def test_slabs_partition_every_entity_by_its_owner(solved):
    """On 1-5 ranks the slabs of each entity are disjoint and cover it, and each index is in
    the slab of the rank that owns its defining row (per-rank.md §3: particle i ↦ dof 3i,
    node k ↦ FE dof 4k, element e ↦ FE dof 4e + 3, contact c ↦ particle c), read off the
    storage order directly."""
    for key in ("fig9", "fig8"):
        res, maps = solved[key]
        for rr, dm in zip(res.runs, maps):
            rows = {"particles": dm.perm[3 * np.arange(rr.Np)],
                    "contacts": dm.perm[3 * np.arange(max(rr.Np - 1, 0))],
                    "nodes": dm.perm[dm.oD + 4 * np.arange(rr.Ne + 1)] if rr.Ne else np.zeros(0, int),
                    "elements": dm.perm[dm.oD + 4 * np.arange(rr.Ne) + 3]}
            for R in range(1, 6):
                bounds = [owned_entities(rank_view(dm, R, r), rr.Np, rr.Ne) for r in range(R)]
                for entity, storage in rows.items():
                    owner = np.searchsorted([split(dm.n, R, r)[1] for r in range(R)], storage, side="right")
                    got = np.concatenate([np.full(b[entity][1] - b[entity][0], r) for r, b in enumerate(bounds)])
                    assert bounds[0][entity][0] == 0 and bounds[-1][entity][1] == storage.size
                    assert np.array_equal(got, owner), (key, rr.name, R, entity)


@pytest.mark.parametrize("key", list(SCENES))
@pytest.mark.parametrize("R", [2, 3, 5])
def test_master_reads_as_the_serial_file(tmp_path, solved, key, R, monkeypatch):
    res, maps = solved[key]
    (tmp_path / "serial").mkdir()
    write_results_safely(str(tmp_path / "serial" / "s.h5"), res, True)
    saved = write_on_ranks(R, tmp_path / "run.h5", res, maps)
    assert all(not isinstance(s, BaseException) and s.path == str(tmp_path / "run.h5") for s in saved), saved
    assert saved[0].note == f"results written to {str(tmp_path / 'run.h5')!r} (with its {R} per-rank piece files beside it)"
    (a, attrs_a), (b, attrs_b) = datasets(tmp_path / "serial" / "s.h5"), datasets(tmp_path / "run.h5")
    assert a.keys() == b.keys()
    for name, (x, xattrs, _) in a.items():
        y, yattrs, virtual = b[name]
        assert x.dtype == y.dtype and np.array_equal(x, y), name  # the same arrays: bit-equal
        assert xattrs == yattrs, name
        assert virtual == ("/".join(name.split("/")[-2:]) in ENTITY or name.startswith("xdmf/")), name
    pieces_named = json.loads(attrs_b.pop("pieces"))
    assert attrs_a == attrs_b and len(pieces_named) == R
    assert sorted(os.listdir(tmp_path)) == sorted(["serial", "run.h5", "run.xdmf", *pieces_named])
    assert (tmp_path / "run.xdmf").read_text() == (tmp_path / "serial" / "s.xdmf").read_text().replace("s.h5", "run.h5")
    monkeypatch.chdir(tmp_path / "serial")  # the pieces are found beside the master, not in the working folder
    if key == "dynamic":
        x, y = plot_dynamic.read(tmp_path / "serial" / "s.h5"), plot_dynamic.read(tmp_path / "run.h5")
        assert all(np.array_equal(x[k], y[k]) for k in x if isinstance(x[k], np.ndarray)) and x.keys() == y.keys()
    else:
        x, y = read_results(tmp_path / "serial" / "s.h5"), read_results(tmp_path / "run.h5")
        assert all(np.array_equal(x["root"][k], y["root"][k]) for k in x["root"])
    with h5py.File(tmp_path / "serial" / "s.h5") as h, h5py.File(tmp_path / "run.h5") as g:
        assert read_parameters(h) == read_parameters(g)


def test_a_failed_piece_or_master_leaves_the_earlier_result(tmp_path, solved, monkeypatch):
    """A rerun whose rank-1 piece meets a full disk, then one whose master does: OutputError
    on every rank in one line, and the folder byte for byte as the earlier complete result
    left it (its master still reads, its pieces are untouched, no new piece stays)."""
    res, maps = solved["fig9"]
    write_on_ranks(3, tmp_path / "run.h5", res, maps)
    before = files(tmp_path)
    write = pieces.write_atomically

    def full_disk_on_rank_1(path, data):
        if ".r1." in os.path.basename(path):
            raise OSError(28, os.strerror(28))
        return write(path, data)

    monkeypatch.setattr(pieces, "write_atomically", full_disk_on_rank_1)
    out = write_on_ranks(2, tmp_path / "run.h5", res, maps)
    assert all(isinstance(e, OutputError) for e in out), out
    msg = str(out[0])
    assert "\n" not in msg and ".r1.h5" in msg and "No space left on device" in msg and "not replaced" in msg
    assert files(tmp_path) == before
    monkeypatch.setattr(pieces, "write_atomically", write)
    temp = results.write_temp

    def full_disk_on_the_master(final, data):
        if os.path.basename(final) == "run.h5":
            raise OSError(28, os.strerror(28))
        return temp(final, data)

    monkeypatch.setattr(results, "write_temp", full_disk_on_the_master)
    out = write_on_ranks(2, tmp_path / "run.h5", res, maps)
    assert all(isinstance(e, OutputError) for e in out) and "no file written" in str(out[1]), out
    assert files(tmp_path) == before
    assert np.array_equal(read_results(tmp_path / "run.h5")["root"]["p_q"], res.runs[0].particles_q)


def test_a_rerun_replaces_the_pieces_only_with_its_master(tmp_path, solved):
    """4 ranks, then 2, then 1: each complete write leaves exactly its own file set (a rerun
    on fewer ranks leaves no old piece a master could be confused with), the last the
    serial file."""
    res, maps = solved["fig9"]
    for R in (4, 2):
        write_on_ranks(R, tmp_path / "run.h5", res, maps, xdmf=False)
        with h5py.File(tmp_path / "run.h5") as h:
            named = json.loads(h.attrs["pieces"])
        assert sorted(os.listdir(tmp_path)) == sorted(["run.h5", *named]) and len(named) == R
    write_results_safely(str(tmp_path / "run.h5"), res)
    assert os.listdir(tmp_path) == ["run.h5"]
    with h5py.File(tmp_path / "run.h5") as h:
        assert "pieces" not in h.attrs and not h["particles/q"].is_virtual


def test_a_partial_parallel_result_goes_with_its_pieces(tmp_path, solved):
    res, maps = solved["fig9"]
    write_on_ranks(2, tmp_path / "run.h5", dataclasses.replace(res, complete=False), maps, xdmf=False)
    assert sorted(f.split(".")[0] + "." + f.split(".")[1] for f in os.listdir(tmp_path)) == ["run.partial"] * 3
    write_on_ranks(3, tmp_path / "run.h5", res, maps, xdmf=False)
    assert not [f for f in os.listdir(tmp_path) if "partial" in f] and len(os.listdir(tmp_path)) == 4


def test_a_missing_piece_is_refused_in_one_line(tmp_path, solved, capsys):
    res, maps = solved["fig9"]
    write_on_ranks(2, tmp_path / "run.h5", res, maps, xdmf=False)
    with h5py.File(tmp_path / "run.h5") as h:
        gone = json.loads(h.attrs["pieces"])[1]
    os.remove(tmp_path / gone)
    with h5py.File(tmp_path / "run.h5") as h:
        assert np.isnan(h["particles/q"][-1, -1, 0])  # what a reader without the check would see
        with pytest.raises(OutputError, match=f"its piece '{gone}' \\(rank 1 of 2\\) is missing") as err:
            read_parameters(h)
    assert "\n" not in str(err.value)
    with pytest.raises(OutputError, match=gone):
        read_results(tmp_path / "run.h5")
    assert plot_main([str(tmp_path / "run.h5")]) == 2
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and gone in e and e.startswith("mpdem_petsc.plot: error: ")
