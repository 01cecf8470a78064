"""A results file of a run on more than one rank, written without gathering its arrays on one rank.

Each rank writes its own slabs of every per-entity dataset (its particles, FE corner nodes,
elements and contacts: the owners of docs/design/per-rank.md §3) to a *piece* beside the
results file, and rank 0 writes the *master* under the results file's name: the attributes,
the small datasets (per step, per run, scalars) and every per-entity dataset as an HDF5
virtual dataset (VDS) over the pieces.  Readers open the master as a plain results file
(HDF5 resolves a VDS's relative source names beside the master).

    NAME = STEM.EXT              the master (what every reader opens)
    STEM.TAG.rK.EXT              rank K's piece, K = 0 … R−1; TAG: 8 hex digits, new for every write

The order of a write, and why a failure at any point leaves a complete earlier result readable
(decisions IO-8 … IO-11 in docs/design/decisions/io.md):

1. rank 0 draws TAG and broadcasts it; the new pieces' names are new, so no file of an earlier
   result is touched while they are written;
2. every rank writes its piece with the atomic writer (`io.atomic`) and reports to rank 0 its
   outcome and its slab bounds (two integers per dataset: O(ranks) integers, never data): this
   gather is the barrier that confirms every piece complete;
3. only if every piece is complete, rank 0 builds the master (its VDS sources: the new pieces)
   and renames it over NAME: the one step that replaces the earlier result;
4. after the rename rank 0 removes the pieces of NAME with any other TAG (those of the earlier
   result, or left by a failed or killed write): a rerun on fewer ranks leaves no old piece.

A failure before the rename (a piece or the master not written) removes the new pieces and
leaves NAME and its pieces as they were; a process killed before the rename leaves at most
orphan pieces with a TAG no master names, removed by the next complete write.  A reader
checks that every piece the master names exists (`check_pieces`): a missing piece would read
as the fill value (NaN for floating data, −1 for integer codes), so it is refused in one line.

The writer takes slabs and their global offsets (`owned_entities`: the bounds, per entity, of a
rank's slab); `slab_of` is the adapter that slices today's global arrays of a run's results
(`simulation.RunResult`, `io.frames.DynamicRunResult`) to the rank's slab at the writer.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re

import h5py
import numpy as np

from mpdem_petsc.errors import OutputError
from mpdem_petsc.io.atomic import write_atomically
from mpdem_petsc.model.positions import entity_ranges

__all__ = ["ENTITY", "owned_entities", "slab_of", "piece_name", "remove_stale", "check_pieces", "open_results",
           "Plain", "PieceSink", "MasterSink", "write_parallel"]

_S = ("particles", 1)
#: every per-entity dataset (path in a run's group, or in /xdmf/<run>/) → (entity, its axis)
ENTITY = {
    "particles/x": ("particles", 0), "particles/role": ("particles", 0), "particles/q": _S,
    "particles/f_de": _S, "particles/f_fe": _S, "particles/v": _S,
    "contacts/overlap": ("contacts", 1), "contacts/region": ("contacts", 0),
    "fe/x": ("nodes", 0), "fe/role": ("nodes", 0), "fe/d": ("nodes", 1), "fe/v": ("nodes", 1),
    "fe/qtilde": ("elements", 0), "fe/region": ("elements", 0), "fe/v_mid": ("elements", 1),
    "fe/vdot_mid": ("elements", 1),
    "xdmf/particles_xyz": ("particles", 0), "xdmf/particles_displacement": _S, "xdmf/particles_velocity": _S,
    "xdmf/particles_force_de": _S, "xdmf/particles_force_fe": _S,
    "xdmf/fe_xyz": ("nodes", 0), "xdmf/fe_displacement": ("nodes", 1), "xdmf/fe_velocity": ("nodes", 1),
}


def owned_entities(dm, Np: int, Ne: int) -> dict:
    """entity → (lo, hi, total): this rank's slab [lo, hi) of particles, contacts, corner nodes
    and elements (`system.rankmap.entity_ranges`: the owners of per-rank.md §3) from the dof
    map's owned ranges of fields P and D alone.  Over the ranks the slabs partition each
    entity's index range."""
    P = dm.owned_range("P") if Np else (0, 0)
    D = dm.owned_range("D") if Ne else (0, 0)
    totals = {"particles": Np, "contacts": max(Np - 1, 0), "nodes": Ne + 1 if Ne else 0, "elements": Ne}
    return {k: (*r, totals[k]) for k, r in entity_ranges(P, D, Np, Ne).items()}


# ------------------------------------------------------------------------------ the adapter (step 8 deletes it)
_RUN = {"particles_q": _S, "particles_f_de": _S, "particles_f_fe": _S, "particles_v": _S,
        "overlap": ("contacts", 1), "fe_d": ("nodes", 1), "fe_v": ("nodes", 1),
        "fe_v_mid": ("elements", 1), "fe_vdot_mid": ("elements", 1)}
_LAYOUT = {"xp": ("particles", 0), "particle_role": ("particles", 0), "contact_region": ("contacts", 0),
           "nodes": ("nodes", 0), "node_role": ("nodes", 0), "qtilde": ("elements", 0),
           "element_region": ("elements", 0)}


class _LayoutSlab:
    """A run's layout seen through this rank's slab: its per-entity arrays of the slab's range
    by index from the layout's scalars (`Layout.xp_in`, `qtilde_in`, …), no global array."""

    def __init__(self, layout, owned: dict):
        self._layout, self._owned = layout, owned

    def __getattr__(self, name):
        if name in _LAYOUT:
            lo, hi, _ = self._owned[_LAYOUT[name][0]]
            return getattr(self._layout, f"{name}_in")(lo, hi)
        return getattr(self._layout, name)


class _Slab:
    """A run's results (or its layout) seen through this rank's slab: the per-entity arrays
    sliced to [lo, hi) of their entity axis, everything else as it is."""

    def __init__(self, obj, owned: dict, table: dict):
        self._obj, self._owned, self._table = obj, owned, table

    def __getattr__(self, name):
        value = getattr(self._obj, name)
        if name == "layout":
            return _LayoutSlab(value, self._owned)
        if name in self._table:
            entity, axis = self._table[name]
            lo, hi, _ = self._owned[entity]
            return np.asarray(value)[(slice(None),) * axis + (slice(lo, hi),)]
        return value


def slab_of(rr):
    """The adapter of issue 22 step 9: a run's results whose arrays are global (gathered on
    every rank), seen as this rank's slabs with their bounds ``owned``.  A static run frozen on
    several ranks (``rr.sliced``, step 8) holds its slabs already: only its layout is cut here
    (until the layout is per rank, step 3); the dynamic runs' arrays until step 10."""
    return _Slab(rr, rr.owned, {} if getattr(rr, "sliced", False) else _RUN)


# ------------------------------------------------------------------------------ names
def piece_name(master, tag: str, rank: int) -> str:
    """The file name (no folder) of rank ``rank``'s piece of ``master``: STEM.TAG.rK.EXT."""
    stem, ext = os.path.splitext(os.path.basename(os.fspath(master)))
    return f"{stem}.{tag}.r{rank}{ext}"


def remove_stale(master, keep: str | None = None) -> list:
    """Remove the pieces of ``master`` whose TAG is not ``keep`` (None: every piece); the
    removed paths.  Called after a complete ``master`` is in place (or removed)."""
    folder = os.path.dirname(os.path.abspath(master))
    stem, ext = os.path.splitext(os.path.basename(os.fspath(master)))
    pattern = re.compile(re.escape(stem) + r"\.([0-9a-f]{8})\.r\d+" + re.escape(ext) + "$")
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in sorted(names):
        m = pattern.match(name)
        if m and m.group(1) != keep:
            try:
                os.unlink(os.path.join(folder, name))
                removed.append(os.path.join(folder, name))
            except OSError:
                pass  # a stale piece no master names is harmless
    return removed


# ------------------------------------------------------------------------------ the reader's check
def check_pieces(h, path=None) -> None:
    """Refuse a master whose pieces are not all beside it (raises `OutputError`, one line); a
    plain (serial) results file passes."""
    if "pieces" not in h.attrs:
        return
    path = os.fspath(path if path is not None else h.filename)
    folder = os.path.dirname(os.path.abspath(path))
    pieces = json.loads(h.attrs["pieces"])
    for k, name in enumerate(pieces):
        if not os.path.isfile(os.path.join(folder, name)):
            raise OutputError(f"results file {path!r} is not whole: its piece {name!r} (rank {k} of {len(pieces)}) "
                              "is missing beside it (a parallel run's results are the master and its pieces)")


class open_results:
    """``with open_results(path) as h``: the results file opened read-only with h5py, a
    parallel run's master refused unless all its pieces are beside it (`check_pieces`)."""

    def __init__(self, path):
        self.path = os.fspath(path)
        self.h = None

    def __enter__(self):
        self.h = h5py.File(self.path, "r")
        try:
            check_pieces(self.h, self.path)
        except BaseException:
            self.h.close()
            raise
        return self.h

    def __exit__(self, *exc):
        self.h.close()
        return False


# ------------------------------------------------------------------------------ the three ways to write a dataset
class Plain:
    """A serial run's file: every dataset whole (the slab of a single rank is everything)."""

    small = True  # the small datasets and the run attributes go into this file
    virtual = False

    def __init__(self, put):
        self._put = put

    def bind(self, rr):
        return self._put


class PieceSink:
    """A rank's piece: the per-entity datasets only, each the rank's slab; records the slab
    bounds (axis, lo, hi, total) of every dataset written, by its path in the file."""

    small = False
    virtual = False

    def __init__(self, put):
        self._put = put
        self.record: dict = {}

    def bind(self, rr):
        def put(g, rel, data, dtype=None, group=None, like=None):
            if rel not in ENTITY:
                return None
            entity, axis = ENTITY[rel]
            ds = self._put(g, rel, data, dtype, group)
            lo, hi, total = self.record[like][1:] if like is not None else rr.owned[entity]
            if ds.shape[axis] != hi - lo:
                raise ValueError(f"{ds.name}: a slab of {ds.shape[axis]} along axis {axis}, owned {hi - lo}")
            self.record[ds.name] = (axis, lo, hi, total)
            return ds
        return put


class MasterSink:
    """Rank 0's master: the small datasets as they are, every per-entity dataset a VDS over
    the pieces (shape and attributes from rank 0's piece ``template``, the other ranks' slab
    bounds from ``bounds``: path → (ranks, 2) array of [lo, hi))."""

    small = True
    virtual = True

    def __init__(self, put, template, record: dict, bounds: dict, pieces: list):
        self._put, self.template, self.record, self.bounds, self.pieces = put, template, record, bounds, pieces

    def bind(self, rr):
        def put(g, rel, data, dtype=None, group=None, like=None):
            if rel not in ENTITY:
                return self._put(g, rel, data, dtype, group)
            grp, name = rel.split("/")
            where = group if group is not None else g.require_group(grp)
            return self.virtual_dataset(where, name)
        return put

    def virtual_dataset(self, where, name):
        path = where.name.rstrip("/") + "/" + name
        src = self.template[path]
        axis, _, _, total = self.record[path]
        shape = list(src.shape)
        shape[axis] = total
        layout = h5py.VirtualLayout(shape=tuple(shape), dtype=src.dtype)
        for piece, (lo, hi) in zip(self.pieces, self.bounds[path]):
            if hi > lo:
                part, sel = list(shape), [slice(None)] * len(shape)
                part[axis], sel[axis] = int(hi - lo), slice(int(lo), int(hi))
                layout[tuple(sel)] = h5py.VirtualSource(piece, path, shape=tuple(part))
        fill = np.nan if src.dtype.kind == "f" else -1
        ds = where.create_virtual_dataset(name, layout, fillvalue=fill)
        for k, v in src.attrs.items():
            ds.attrs[k] = v
        return ds


# ------------------------------------------------------------------------------ the collective write
def write_parallel(comm, h5path, put, build_piece, build_master, place) -> None:
    """Write ``h5path`` as a master and one piece per rank of ``comm`` (mpi4py), in the order
    of this module's docstring; collective.  ``put`` writes one plain dataset
    (`io.results._put`); ``build_piece(sink, attrs)`` → the piece's bytes;
    ``build_master(sink)`` → a list of (final path, bytes) for rank 0's files (the master, its
    XDMF companion); ``place(files)`` renames them into place (raises `OutputError` with
    ``written``: the final paths already in place).  Raises `OutputError` on every rank when
    a piece or the master could not be written."""
    rank, size = comm.Get_rank(), comm.Get_size()
    tag = comm.bcast(os.urandom(4).hex() if rank == 0 else None, root=0)
    names = [piece_name(h5path, tag, r) for r in range(size)]
    mine = os.path.join(os.path.dirname(os.path.abspath(h5path)), names[rank])
    sink, image, failure, bug = PieceSink(put), None, None, None
    try:
        image = build_piece(sink, dict(master=os.path.basename(os.fspath(h5path)), tag=tag, rank=rank, ranks=size))
        write_atomically(mine, image)
    except OSError as exc:
        failure = f"cannot write piece {mine!r} of rank {rank}: {os.strerror(exc.errno) if exc.errno else exc}"
    except Exception as exc:  # noqa: BLE001 (reported after the collective, not a deadlock)
        failure, bug = f"rank {rank} could not build its piece: {type(exc).__name__}: {exc}", exc
    digest = hashlib.sha1("\n".join(sink.record).encode()).hexdigest()  # the datasets, in order
    lohi = np.array([v[1:3] for v in sink.record.values()], dtype=np.int64).reshape(-1, 2)
    got = comm.gather((failure, digest, lohi), root=0)  # the barrier: every piece complete, or why not
    outcome = None
    if rank == 0:
        try:
            outcome = _master(got, h5path, names, tag, sink, image, (put, build_master), place)
        except Exception as exc:  # noqa: BLE001 (every rank must reach the broadcast)
            outcome, bug = (f"rank 0 could not build the master: {type(exc).__name__}: {exc}", False), exc
    outcome = comm.bcast(outcome, root=0)
    if outcome is not None:
        message, keep = outcome
        if not keep:
            try:
                os.unlink(mine)
            except OSError:
                pass
        if bug is not None:
            raise bug
        raise OutputError(message)


def _master(got, h5path, names, tag, sink, image, builder, place):
    """Rank 0, after the barrier: the master written and renamed, stale pieces removed; None,
    or (message, whether the new pieces stay: the master is in place)."""
    bad = [f for f, _, _ in got if f]
    keys = list(sink.record)
    if not bad and any(d != got[0][1] for _, d, _ in got):
        bad = ["the ranks' pieces hold different datasets"]
    if bad:
        return (f"{bad[0]}; results file {os.fspath(h5path)!r} not replaced, earlier files untouched", False)
    bounds = {k: np.array([g[2][i] for g in got]) for i, k in enumerate(keys)}
    with h5py.File(io.BytesIO(bytes(image)), "r") as template:
        put, build_master = builder
        files = build_master(MasterSink(put, template, sink.record, bounds, names))
    try:
        place(files)
    except OutputError as exc:
        written = os.fspath(h5path) in getattr(exc, "written", ())
        if written:
            remove_stale(h5path, tag)
        return (str(exc), written)
    remove_stale(h5path, tag)
    return None
