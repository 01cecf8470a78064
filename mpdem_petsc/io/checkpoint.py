"""Checkpoint files: everything a run needs to go on exactly, written whole or not at all.

A checkpoint is its own HDF5 file beside the results, ``STEM.ckpt.EXT`` for ``-output
STEM.EXT`` (or ``-checkpoint FILE``; decision IO-12):

    attrs     format ("mpdem_petsc checkpoint"), format_version, version (the package's),
              petsc_version, kind ("dynamic"), ranks, scene, state (JSON: the resolved
              parameters, the PETSc options in effect, the counters and scalars of the run),
              checksum (SHA-256 of these header attributes, of the state JSON and of every dataset:
              name, dtype, shape, bytes)
    /data/<name>  the arrays: the TS state (U, V, TSALPHA2's acceleration), the base state of
              `system.precision` (base + increment), the stored frames so far, the energy
              accumulators

On R > 1 ranks each rank writes its arrays to its own piece ``STEM.ckpt.TAG.rK.EXT`` (TAG new
for every write) and rank 0 then the master ``STEM.ckpt.EXT``, which names the pieces and their
checksums (no arrays); the earlier pieces go once the new master is in place (IO-9's order).
A restart must run on the same number of ranks: each reads the master and its own piece.

Each file is built in memory (h5py on a BytesIO, as the results) and put in place by the one
atomic writer (`io.atomic`: temporary file, fsync, os.replace): a failed write leaves the earlier
checkpoint as it was and raises `OutputError`.  `read_checkpoint` refuses, in one line naming the
file (`SceneError`, exit 2), what is not a checkpoint of this version with intact contents: a
missing, truncated or corrupt file, a foreign HDF5 file, another format or package version, a
checksum that does not match.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
from contextlib import contextmanager
from importlib.metadata import version

import h5py
import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import OutputError, SceneError
from mpdem_petsc.io.atomic import write_atomically
from mpdem_petsc.io.pieces import owned_entities, piece_name, remove_stale
from mpdem_petsc.io.results import output_names
from mpdem_petsc.scene.resolve import check_output_path
from mpdem_petsc.scene.schema import PARAMS
from mpdem_petsc.solvers.loadpath import load_path

__all__ = ["FORMAT", "FORMAT_VERSION", "RESTART_FREE", "STATIC_FREE", "checkpoint_name", "read_checkpoint", "signals_deferred",
           "write_checkpoint", "checksum", "check_checkpointing", "default_path", "jsonable", "layout_fingerprint",
           "remaining_path", "restart_parameters", "stored_options"]

FORMAT = "mpdem_petsc checkpoint"
FORMAT_VERSION = 1


def checkpoint_name(output) -> str:
    """``STEM.ckpt.EXT`` of a results name ``STEM.EXT`` (``run.h5`` → ``run.ckpt.h5``)."""
    stem, ext = os.path.splitext(os.fspath(output))
    return stem + ".ckpt" + (ext or ".h5")


def _package_version() -> str:
    try:
        return version("mpdem_petsc")
    except Exception:  # (run from a source tree that is not installed)
        return "unknown"


#: the header attributes the checksum covers too (with a piece's rank and tag, a master's tag)
_HEAD = ("format", "format_version", "version", "petsc_version", "kind", "ranks", "scene", "rank", "tag")
_INT_HEAD = ("format_version", "ranks", "rank")


def _head(attrs: dict) -> str:
    """The header attributes of ``attrs`` (`_HEAD`) as canonical JSON: the same text from the
    dict written and from the attributes read back (numpy integers, bytes)."""
    out = {}
    for k in _HEAD:
        if k in attrs:
            v = attrs[k]
            v = v.decode() if isinstance(v, bytes) else v
            out[k] = int(v) if k in _INT_HEAD else str(v)
    return json.dumps(out, sort_keys=True)


def checksum(state_json: str, arrays: dict, head: dict | None = None) -> str:
    """SHA-256 over the header attributes (``head``, `_HEAD`: format, versions, kind, ranks,
    scene …), the state JSON and every array (sorted by name: name, dtype, shape, bytes)."""
    h = hashlib.sha256((_head(head) + "\0" if head is not None else "").encode("utf-8"))
    h.update(state_json.encode("utf-8"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _image(attrs: dict, arrays: dict) -> memoryview:
    buf = io.BytesIO()
    with h5py.File(buf, "w", libver="latest") as h:
        h.attrs.update(attrs)
        g = h.create_group("data")
        for name, a in arrays.items():
            g.create_dataset(name, data=a)
    return buf.getbuffer()


def _put(path, image) -> None:
    try:
        write_atomically(path, image)
    except OSError as exc:
        raise OutputError(f"checkpoint {os.fspath(path)!r} could not be written ({exc.strerror or exc}); "
                          "the earlier checkpoint, if any, is untouched") from None


def _remove_stale_temps(path) -> None:
    """The temporary files a writer killed mid-write (kill -9) left beside ``path`` — its own
    (``.NAME.XXXX.tmp``, `io.atomic`) and its pieces' — removed once a complete checkpoint of
    that name is in place (a checkpoint at 10^6 spheres is 200 MB of such a file)."""
    folder = os.path.dirname(os.path.abspath(path))
    stem, ext = os.path.splitext(os.path.basename(os.fspath(path)))
    pattern = re.compile(r"\." + re.escape(stem) + r"(\.[0-9a-f]{8}\.r\d+)?" + re.escape(ext) + r"\.[A-Za-z0-9_]+\.tmp$")
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if pattern.match(name):
            try:
                os.unlink(os.path.join(folder, name))
            except OSError:
                pass  # (harmless: a stale temporary file no reader opens)


def write_checkpoint(path, kind: str, scene: str, state: dict, arrays: dict, comm=None) -> int:
    """Write the checkpoint (module docstring) to ``path`` atomically; returns its size in bytes
    (on several ranks all the files').  ``state``: JSON-able dict; ``arrays``: name → numpy
    array (a rank's own on several ranks).  Collective over ``comm`` (mpi4py; None: one
    process).  Raises `OutputError` (on every rank)."""
    text = json.dumps(state, sort_keys=True)
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    ranks = comm.Get_size() if comm is not None else 1
    head = dict(format=FORMAT, format_version=FORMAT_VERSION, version=_package_version(),
                petsc_version="%d.%d.%d" % PETSc.Sys.getVersion(), kind=kind, ranks=int(ranks), scene=scene)
    if ranks == 1:
        image = _image(dict(head, state=text, checksum=checksum(text, arrays, head)), arrays)
        _put(path, image)
        remove_stale(path)  # (the pieces of an earlier checkpoint of this name on several ranks)
        _remove_stale_temps(path)
        return len(image)
    return _write_pieces(path, head, text, arrays, comm)


def _write_pieces(path, head, text, arrays, comm) -> int:
    """Several ranks: each rank's piece STEM.TAG.rK.EXT under a new TAG, then rank 0's master
    naming the pieces and their checksums (replaced atomically: until then the earlier master and
    its pieces stand), then the earlier pieces removed (as the results' pieces, IO-9)."""
    rank = comm.Get_rank()
    tag = comm.bcast(os.urandom(4).hex() if rank == 0 else None)
    folder = os.path.dirname(os.path.abspath(path))
    piece = os.path.join(folder, piece_name(path, tag, rank))
    phead = dict(head, format=FORMAT + " piece", rank=rank, tag=tag)
    sums = checksum(text, arrays, phead)
    err, size = None, 0
    try:
        image = _image(dict(phead, state=text, checksum=sums), arrays)
        size = len(image)
        _put(piece, image)
    except OutputError as exc:
        err = str(exc)
    errs = [e for e in comm.allgather(err) if e]
    names, all_sums = comm.gather(os.path.basename(piece), root=0), comm.gather(sums, root=0)
    if not errs and rank == 0:
        master = dict(head, tag=tag, pieces=json.dumps(names), piece_checksums=json.dumps(all_sums), state=text)
        master["checksum"] = checksum(text + master["pieces"] + master["piece_checksums"], {}, master)
        try:
            image = _image(master, {})
            size += len(image)
            _put(path, image)
        except OutputError as exc:
            err = str(exc)
    errs = errs or [e for e in [comm.bcast(err if rank == 0 else None)] if e]
    if errs:
        if os.path.isfile(piece):
            os.unlink(piece)
        raise OutputError(errs[0])
    comm.Barrier()
    if rank == 0:
        remove_stale(path, keep=tag)
        _remove_stale_temps(path)  # (every rank's piece is in place: the barrier above)
    return int(comm.allreduce(size))


def _read(path, where, fmt=FORMAT):
    """(attrs, arrays) of one checkpoint file, refused in one line when it is not one."""
    if not os.path.isfile(path):
        raise SceneError(f"{where}: no such file; allowed: a checkpoint written by -checkpoint_every "
                         "(STEM.ckpt.h5 beside the results)")
    try:
        with h5py.File(path, "r") as h:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h.attrs.items()}
            if attrs.get("format") != fmt:
                raise SceneError(f"{where}: not a checkpoint of mpdem_petsc (an HDF5 file without its format "
                                 "attribute); allowed: a file written by -checkpoint_every")
            arrays = {k: ds[()] for k, ds in h["data"].items()} if "data" in h else {}
    except SceneError:
        raise
    except Exception as exc:  # (h5py: OSError for a truncated or corrupt file, KeyError, ValueError)
        raise SceneError(f"{where}: not a readable HDF5 file (truncated or corrupt: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    fv, pv = int(attrs.get("format_version", -1)), str(attrs.get("version", "?"))
    if fv != FORMAT_VERSION or pv != _package_version():
        raise SceneError(f"{where}: written by mpdem_petsc {pv} (checkpoint format {fv}); this is "
                         f"{_package_version()} (format {FORMAT_VERSION}), which continues only its own checkpoints")
    here = "%d.%d.%d" % PETSc.Sys.getVersion()
    if str(attrs.get("petsc_version", "?")) != here:
        raise SceneError(f"{where}: written with PETSc {attrs.get('petsc_version', '?')}; this is PETSc {here}, on which "
                         "the run would not go on bit for bit (allowed: the PETSc that wrote it, pinned by pyproject.toml)")
    return attrs, arrays


def read_checkpoint(path, kind: str | None = "dynamic", comm=None) -> tuple[dict, dict, dict]:
    """(attrs, state, arrays) of the checkpoint ``path`` (module docstring; on several ranks this
    rank's piece), every refusal one `SceneError` line naming the file, the same on every rank
    of ``comm`` (default: PETSc's COMM_WORLD when it has several)."""
    if comm is None and PETSc.COMM_WORLD.getSize() > 1:
        comm = PETSc.COMM_WORLD.tompi4py()
    out, err = None, None
    try:
        out = _read_rank(path, kind, comm)
    except SceneError as exc:
        err = str(exc)
    if comm is not None and comm.Get_size() > 1:
        errs = [e for e in comm.allgather(err) if e]
        err = errs[0] if errs else None
    if err:
        raise SceneError(err)
    return out


def _read_rank(path, kind, comm):
    where = f"-restart {os.fspath(path)!r}"
    attrs, arrays = _read(path, where)
    ranks, size = int(attrs.get("ranks", 1)), comm.Get_size() if comm is not None else 1
    if ranks != size:
        raise SceneError(f"{where}: written by a run on {ranks} process(es), restarted on {size}; allowed: the same "
                         f"number (mpiexec -n {ranks}): the checkpoint holds each rank's own rows")
    text = str(attrs.get("state", ""))
    if ranks > 1:
        expect = checksum(text + str(attrs.get("pieces")) + str(attrs.get("piece_checksums")), {}, attrs)
        if expect != attrs.get("checksum"):
            raise SceneError(f"{where}: its contents do not match its checksum (the file was changed or damaged "
                             "after it was written)")
        rank = comm.Get_rank()
        name = json.loads(attrs["pieces"])[rank]
        piece = os.path.join(os.path.dirname(os.path.abspath(path)), name)
        pattrs, arrays = _read(piece, f"{where}: its piece {name!r} (rank {rank})", FORMAT + " piece")
        if pattrs.get("tag") != attrs.get("tag") or pattrs.get("checksum") != json.loads(attrs["piece_checksums"])[rank]:
            raise SceneError(f"{where}: its piece {name!r} (rank {rank}) is not the one it was written with")
        attrs, text, head = dict(attrs, checksum=pattrs.get("checksum")), str(pattrs.get("state", "")), pattrs
    else:
        head = attrs
    if checksum(text, arrays, head) != attrs.get("checksum"):
        raise SceneError(f"{where}: its contents do not match its checksum (the file was changed or damaged "
                         "after it was written)")
    if kind is not None and attrs.get("kind") != kind:
        raise SceneError(f"{where}: a checkpoint of a {attrs.get('kind')} run; allowed: one of a {kind} run")
    return attrs, json.loads(text), arrays


#: scene parameters a restart may give other values than its checkpoint's
RESTART_FREE = ("output", "quiet", "checkpoint_every", "checkpoint", "restart", "output_every",
                "allow_large_deformation")
#: a static run's restart may also continue with further load stages: another Fy, M, load_steps
STATIC_FREE = ("Fy", "M", "load_steps")
#: options of the database that are not PETSc options of the run (the driver's own)
_NOT_STORED = ("options_left", "xdmf", "print_scene", "scene", "scene_file", "help")


def jsonable(v):
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _from_json(p: dict) -> dict:
    """Parameters read back: lists of the triple and list kinds as tuples again."""
    out = dict(p)
    for k, v in p.items():
        if k in PARAMS and PARAMS[k].kind in ("triple", "intlist") and isinstance(v, list):
            out[k] = tuple(v)
    return out


def check_checkpointing(p: dict, runs: int, resumed: bool = False) -> None:
    """Refuse (SceneError) -checkpoint_every / -restart where this version cannot continue a run,
    a ``restart`` that does not come from a restart (``resumed``: a scene file's key), and a
    checkpoint name that is one of the results' names."""
    what = "-restart" if p.get("restart") else "-checkpoint_every"
    if not (p.get("checkpoint_every") or p.get("restart")):
        return
    if p.get("restart") and not resumed:
        raise SceneError(f"restart = {p['restart']!r}: a restart is asked for by -restart FILE (CLI), "
                         "Simulation.from_checkpoint or solve(restart=...), not by a scene file's key")
    if p.get("model") == "wave" or runs != 1:
        raise SceneError(f"{what}: scene {p.get('scene')!r} has {runs} run(s) or is the wave study; allowed: a "
                         "scene of one run (string, full, partial, beam, window, fig9, fig13 ...)")
    if p.get("checkpoint_every") and not (p.get("checkpoint") or p.get("output")):
        raise SceneError(f"-checkpoint_every {p['checkpoint_every']}: give -output FILE.h5 (the checkpoint goes "
                         "to STEM.ckpt.h5) or -checkpoint FILE.h5")
    if p.get("checkpoint_every"):  # (the folder now, not after k steps: exit 2, not 4)
        try:
            check_output_path(default_path(p))
        except SceneError as exc:
            raise SceneError(str(exc).replace("output = ", "checkpoint = ", 1)) from None
    if p.get("checkpoint_every") and p.get("output"):
        ck = os.path.abspath(default_path(p))
        taken = {os.path.abspath(v) for v in output_names(p["output"]).values()}
        if ck in taken:
            raise SceneError(f"checkpoint = {default_path(p)!r} is one of the results' names of -output "
                             f"{p['output']!r}; allowed: another name (default STEM.ckpt.h5)")


def layout_fingerprint(pb) -> dict:
    """The layout's sizes and a SHA-256 of the positions and roles of this rank's own particles,
    nodes and elements (`io.pieces.owned_entities`; the layout's range readers: no array of
    global length on several ranks; on one rank the whole layout)."""
    lay = pb.layout
    own = owned_entities(pb.dofmap, pb.Np, pb.Ne)
    (pa, pb_, _), (na, nb, _), (ea, eb, _) = own["particles"], own["nodes"], own["elements"]
    h = hashlib.sha256()
    for a in (lay.xp_in(pa, pb_), lay.particle_role_in(pa, pb_), lay.nodes_in(na, nb), lay.node_role_in(na, nb),
              lay.element_region_in(ea, eb), lay.qtilde_in(ea, eb)):
        h.update(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes())
    return {"n": int(pb.n), "Np": int(pb.Np), "Ne": int(pb.Ne), "sha256": h.hexdigest()}


def stored_options(prefix: str, exclude=()) -> dict:
    """The PETSc options of the database under ``prefix`` (without it), scene parameters and
    ``exclude`` (the solvers' own defaults, inserted again by the restart's) aside."""
    out = {}
    for k, v in PETSc.Options().getAll().items():
        if not k.startswith(prefix) or k in exclude:
            continue
        name = k[len(prefix):]
        if name in PARAMS or name in _NOT_STORED:
            continue
        out[name] = "" if v is None else str(v)
    return out


def restart_parameters(path, scene=None, scene_file=None, overrides=None, where="option"):
    """(params, state, arrays) of a restart from checkpoint ``path``: the checkpoint's parameters
    with ``overrides`` of `RESTART_FREE`; any other override (and a scene or scene file) must
    equal the checkpoint's, else one `SceneError` line."""
    attrs, state, arrays = read_checkpoint(path, kind=None)
    p = _from_json(state["parameters"])
    head = f"-restart {os.fspath(path)!r}"
    if scene and scene != p.get("scene"):
        raise SceneError(f"{head}: the checkpoint is of scene {p.get('scene')!r}, not {scene!r}; a restart continues "
                         "its own scene (leave -scene out)")
    stored = os.path.join(state.get("cwd") or os.getcwd(), p.get("scene_file") or "")  # (as the run named it)
    if scene_file and os.path.abspath(scene_file) != os.path.normpath(stored):
        raise SceneError(f"{head}: the checkpoint is of scene file {os.path.normpath(stored)!r}, not "
                         f"{os.path.abspath(scene_file)!r} (a restart takes its scene from the checkpoint: leave "
                         "-scene_file out)")
    free = RESTART_FREE + (STATIC_FREE if attrs.get("kind") == "static" else ())
    for key, raw in (overrides or {}).items():
        if key not in PARAMS:
            raise SceneError(f"{where}: unknown parameter {key!r}")
        value = PARAMS[key].convert(raw, where)
        if key in free:
            p[key] = value
        elif key not in p or value != p[key]:
            what = ("materials, layout and the axial load" if attrs.get("kind") == "static"
                    else "layout, materials, loads and driving")
            raise SceneError(f"{head}: {key} = {value!r} differs from the checkpoint's {key} = {p.get(key)!r}: a restart "
                             f"continues the same scene ({what} cannot change; allowed to change: "
                             + ", ".join(k for k in free if k != "restart")
                             + (", -ts_max_time" if attrs.get("kind") == "dynamic" else "") + " and the solver options)")
    p["restart"] = os.fspath(path)
    if attrs.get("kind") == "static" and arrays.get("steps_load") is not None and len(arrays["steps_load"]):
        # (refused here, before the set-up: the new path must go on beyond the stored load)
        remaining_path(load_path(p["Fx"], p["Fy"], p.get("M", 0.0), p["load_steps"]), arrays["steps_load"][-1], head)
    out = p.get("output", "")
    if out and os.path.abspath(out) == os.path.abspath(path):
        raise SceneError(f"output = {out!r} is the -restart input; allowed: another results name")
    return p, state, arrays


def default_path(p: dict) -> str:
    """The checkpoint file of a run: ``checkpoint``, else STEM.ckpt.EXT of ``output``."""
    return p.get("checkpoint") or checkpoint_name(p["output"])


def remaining_path(path, last, where: str = "-restart") -> list:
    """The targets of load path ``path`` (axial stage, then transverse: `solvers.loadpath.load_path`)
    beyond the last accepted load ``last`` (`static.checkpoint`); refuses, in one `SceneError` line, a
    stored load off the new path or beyond its end (a restart continues a path, never back)."""
    path = [np.asarray(t, dtype=float) for t in path]
    last = np.asarray(last, dtype=float)
    Fx = path[-1][0]
    if not last[1] and not last[2] and last[0] < Fx * (1 - 1e-12):  # still in the axial stage
        return [t for t in path if (t[1] or t[2]) or t[0] > last[0] * (1 + 1e-12)]
    if abs(last[0] - Fx) > 1e-12 * abs(Fx):
        raise SceneError(f"{where}: the checkpoint's axial load Fx = {last[0]:g} N is not this path's Fx = {Fx:g} N")
    d = path[-1][1:]
    dd = float(d @ d)
    lam = float(last[1:] @ d) / dd if dd else 0.0
    if np.max(np.abs(last[1:] - lam * d)) > 1e-12 * max(np.max(np.abs(last[1:])), 1e-300):
        raise SceneError(f"{where}: the checkpoint's transverse load (Fy, M) = ({last[1]:g}, {last[2]:g}) is not on "
                         f"the line of the new (Fy, M) = ({d[0]:g}, {d[1]:g}); allowed: a Fy and M in the same ratio")
    if dd and (lam < 0.0 or lam > 1.0 + 1e-12):
        raise SceneError(f"{where}: the checkpoint's transverse load (Fy, M) = ({last[1]:g}, {last[2]:g}) is "
                         + ("beyond" if lam > 0 else "opposite to") + f" the new (Fy, M) = ({d[0]:g}, {d[1]:g}); "
                         "allowed: a restart continues the path outward, to a larger load of the same sign")
    return [t for t in path if (t[1] or t[2]) and float(t[1:] @ d) / dd > lam * (1 + 1e-12)]


@contextmanager
def signals_deferred(signals):
    """While a checkpointed run steps (static or dynamic), a signal of the driver's guard
    (``signals``: `cli.signals.SignalGuard`, or None) is only remembered; the run, seeing it at
    the end of its step, writes its last checkpoint and stops."""
    if signals is not None:
        signals.defer()
    try:
        yield
    finally:
        if signals is not None:
            signals.undefer()
