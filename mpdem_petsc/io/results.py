"""HDF5 results (h5py) and their XDMF companion, written so that no result is lost or damaged.

Layout (docs/guide/results-file.md, one table; later versions extend it, never rename it):

    attrs  scene, version, petsc_version, parameters (JSON, SI), complete (bool), error (if any)
    /steps/load (S,3)  /steps/load_factor (S,)  /steps/iterations (S,)  /steps/reason (S,)
    /steps/residual (S,)
    /fe/x (Nn,)  /fe/d (S,Nn,3) u, v, θ  /fe/v_mid (S,Ne)  /fe/role (Nn,)  /fe/qtilde (Ne,)
    /fe/region (Ne,)
    /particles/x (Np,)  /particles/q (S,Np,3)  /particles/f_de (S,Np,3)  /particles/f_fe (S,Np,3)
    /particles/role (Np,)   /contacts/overlap (S,Nc)  /contacts/region (Nc,)
    /runs/<name>/...  the same groups for every run of a multi-run scene (fig4, fig8)
    /xdmf/<run>/...   with -xdmf only: point coordinates and (u, v, 0) vectors for ParaView
    a dynamic run (-dynamics): /time, the states and rates, /energy/... (`io.frames`); its
                      XDMF has one grid per stored time

Every dataset has an attribute ``units`` (one entry per component where it has components,
e.g. ``"m, m, rad"``) and ``description``; a dataset with a component axis (the last) has
``components`` (e.g. ``"qx, qy, omega"``); code datasets (roles, regions, SNES reasons) have
``names``, a JSON map code → name.  A multi-run scene's root holds its primary run (fig4:
the 5-element mesh the report keeps; fig8: the DE string in /particles, the FE rod in /fe).

Safety policy (`write_results_safely`, used by the CLI and meant for the Python API):

* the output name and its companions must be distinct files (`check_output_names`):
  ``NAME`` (the HDF5 file), ``STEM.xdmf`` (with -xdmf), ``STEM.partial.EXT`` and
  ``STEM.partial.xdmf``.  A name ending in .xdmf or .partial.EXT is refused;
* a complete run replaces ``NAME`` (and ``STEM.xdmf``) atomically — the file is built in
  memory, written to a temporary file in the same folder, fsync'ed and renamed with
  `os.replace` — and then removes a stale ``STEM.partial.*`` of an earlier failed run of the
  same name (older than the complete file it would otherwise be confused with);
* a run that did not complete (solver failure, refusal, signal) with at least one completed
  load step writes ``STEM.partial.EXT`` (+ ``STEM.partial.xdmf``) the same way and never
  touches ``NAME``; with zero completed steps it writes nothing and touches nothing;
* any failure to write (full disk, quota, I/O error) removes the temporary files, leaves
  every earlier file as it was and raises `OutputError` (one line; the CLI's exit code 4).

The HDF5 file is built in memory (h5py on a `BytesIO`) and written with plain `os.write`:
an h5py file on disk that meets a full disk while closing stays half-open inside the HDF5
library, prints tracebacks from its destructors and crashes the interpreter at exit (the
"PETSc SEGV" of a full disk); bytes written by Python fail with one clean `OSError`.
"""

from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass, field
from importlib.metadata import version

import h5py
import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import OutputError, SceneError
from mpdem_petsc.io.atomic import fsync_dir, write_temp
from mpdem_petsc.io.frames import META as dyn
from mpdem_petsc.io.frames import write_run
from mpdem_petsc.io.pieces import MasterSink, Plain, check_pieces, remove_stale, slab_of, write_parallel
from mpdem_petsc.la.petsc import logged
from mpdem_petsc.solvers.diagnosis import SNES_REASONS

# code → name of the role and region datasets (partitioning.py's constants)
PARTICLE_ROLES = {0: "free_de", 1: "free_hat", 2: "ghost", 3: "fixed"}
NODE_ROLES = {0: "prescribed_hat", 1: "free", 2: "clamped"}
REGIONS = {0: "de", 1: "hat", 2: "tilde", 3: "bar"}

_Q = ("m, m, rad", "qx, qy, omega")
_F = ("N, N, N*m", "fx, fy, m")
# path (relative to a run's group) → (units, components or None, description)
META = {
    "steps/load": ("N, N, N*m", "Fx, Fy, M", "applied load at x = 0, final state last"),
    "steps/load_factor": ("-", None, "load factor: Fx/Fx_target in the axial stage (0..1], "
                          "1 + Fy/Fy_target (or M/M_target) in the transverse stage (1..2]"),
    "steps/iterations": ("-", None, "SNES iterations of the load step"),
    "steps/reason": ("-", None, "SNES converged reason (names: PETSc SNESConvergedReason)"),
    "steps/residual": ("N", None, "final 2-norm of the residual vector (force rows in N, moment rows in N*m)"),
    "particles/x": ("m", None, "sphere centroids"),
    "particles/role": ("-", None, "particle role"),
    "particles/q": (*_Q, "particle displacements and rotation"),
    "particles/f_de": (*_F, "weighted DE internal force (1 - qhat) F_INT (weight 1 in B_DE)"),
    "particles/f_fe": (*_F, "projected FE force B_DQ^T F_INT,D (zero where none)"),
    "contacts/overlap": ("m", None, "normal overlap of each contact (positive in compression)"),
    "contacts/region": ("-", None, "region of each contact"),
    "fe/x": ("m", None, "corner-node positions"),
    "fe/role": ("-", None, "corner-node role"),
    "fe/d": ("m, m, rad", "u, v, theta", "corner-node displacements and rotation"),
    "fe/v_mid": ("m", None, "transverse displacement v of each element's middle node"),
    "fe/qtilde": ("-", None, "qtilde (eq. 119) per element, 0 outside B-tilde"),
    "fe/region": ("-", None, "region of each element"),
    "xdmf/particles_xyz": ("m, m, m", "x, y, z", "particle coordinates for ParaView"),
    "xdmf/particles_displacement": ("m, m, m", "qx, qy, 0", "particle displacement vector for ParaView"),
    "xdmf/particles_force_de": ("N, N, N", "fx, fy, 0", "f_de force vector for ParaView"),
    "xdmf/particles_force_fe": ("N, N, N", "fx, fy, 0", "f_fe force vector for ParaView"),
    "xdmf/fe_xyz": ("m, m, m", "x, y, z", "corner-node coordinates for ParaView"),
    "xdmf/fe_displacement": ("m, m, m", "u, v, 0", "corner-node displacement vector for ParaView"),
}
_DYN_XDMF = {
    "xdmf/particles_velocity": ("m/s, m/s, m/s", "vx, vy, 0", "particle velocity vector for ParaView"),
    "xdmf/fe_velocity": ("m/s, m/s, m/s", "u_dot, v_dot, 0", "corner-node velocity vector for ParaView"),
}
META.update(_DYN_XDMF)


def _dynamic_meta():

    META.update(dyn)


_dynamic_meta()
_NAMES = {"particles/role": PARTICLE_ROLES, "fe/role": NODE_ROLES, "fe/region": REGIONS, "contacts/region": REGIONS}


@dataclass
class Saved:
    """What `write_results_safely` did: ``path`` written (None: nothing), the XDMF companion
    written (or None), whether it is the partial file, the completed steps, stale files removed."""

    path: str | None
    xdmf: str | None
    partial: bool
    steps: int
    target: str
    removed: list = field(default_factory=list)
    what: str = "load step"  # a dynamic run's are stored times
    pieces: int = 0  # a parallel run's: the master reads its data from this many piece files beside it

    @property
    def note(self) -> str:
        """One sentence for stderr about where the completed steps went."""
        if self.path is None:
            return f"no {self.what} completed: nothing written, {self.target!r} untouched"
        where = f" (with its {self.pieces} per-rank piece files beside it)" if self.pieces else ""
        if self.partial:
            return (f"{self.steps} completed {self.what}(s) kept in {self.path!r}{where} (marked incomplete); "
                    f"{self.target!r} untouched")
        return f"results written to {self.path!r}{where}"


# ------------------------------------------------------------------------------ names
def output_names(path) -> dict:
    """The four file names of an output ``path``: h5, xdmf, partial, partial_xdmf."""
    path = os.fspath(path)
    stem, ext = os.path.splitext(path)
    return dict(h5=path, xdmf=stem + ".xdmf", partial=stem + ".partial" + ext, partial_xdmf=stem + ".partial.xdmf")


def check_output_names(path, xdmf: bool = False) -> None:
    """Refuse an output name whose companions would collide with it (raises `SceneError`):
    NAME, STEM.xdmf, STEM.partial.EXT and STEM.partial.xdmf must be four distinct files."""

    if not path:
        return
    names = output_names(path)
    allowed = "allowed: an HDF5 file name not ending in .xdmf or .partial.<ext>, e.g. 'run.h5'"
    stem, ext = os.path.splitext(names["h5"])
    if ext.lower() == ".xdmf":
        what = (f"its XDMF companion {names['xdmf']!r} would overwrite it" if xdmf
                else "an .xdmf name is the XDMF companion's (-xdmf)")
        raise SceneError(f"output = {path!r}: {what}; {allowed}")
    if stem.lower().endswith(".partial") or ext.lower() == ".partial":
        main = stem[: -len(".partial")] + ext if ext.lower() != ".partial" else stem
        raise SceneError(f"output = {path!r} is the name kept for the partial results of -output {main!r}; {allowed}")
    for key in ("partial",) + (("xdmf", "partial_xdmf") if xdmf else ()):
        if os.path.isdir(names[key]):
            what = "partial-results name" if key == "partial" else "companion"
            raise SceneError(f"output = {path!r}: its {what} {names[key]!r} is a folder; allowed: a name whose "
                             "companions (STEM.xdmf, STEM.partial.EXT, STEM.partial.xdmf) are not folders")


# ------------------------------------------------------------------------------ the policy
def write_results_safely(path, results, xdmf: bool = False, *, comm=None) -> Saved:
    """Write ``results`` under the complete/partial policy of this module's docstring.

    Complete: ``path`` (and its .xdmf companion with ``xdmf``) replaced atomically, a stale
    ``STEM.partial.*`` removed.  Incomplete with ≥ 1 step: ``STEM.partial.EXT`` (+ .xdmf),
    ``path`` untouched.  Zero steps: nothing.  Collective: on one rank a plain file, on more
    ranks a master and one piece per rank (`io.pieces`); every rank returns the same `Saved`.
    ``comm``: the run's ranks as an mpi4py communicator (default: PETSc's COMM_WORLD).  Raises `SceneError` for a colliding name (check it before the
    run with `check_output_names`) and `OutputError` when the write fails."""

    check_output_names(path, xdmf)
    names = output_names(path)
    steps = sum(len(rr.steps) for rr in results.runs)
    complete = bool(results.complete) and results.error is None
    what = "stored time" if getattr(results, "dynamic", False) else "load step"
    if not complete and steps == 0:
        return Saved(None, None, not complete, steps, names["h5"], what=what)
    h5 = names["h5"] if complete else names["partial"]
    xd = (names["xdmf"] if complete else names["partial_xdmf"]) if xdmf else None
    _write_files(h5, xd, results, complete, comm)
    removed = []
    if complete and (comm.Get_rank() if comm is not None else PETSc.COMM_WORLD.getRank()) == 0:
        for stale in (names["partial"], names["partial_xdmf"]):
            try:
                if os.path.isfile(stale):
                    os.unlink(stale)
                    removed.append(stale)
            except OSError:
                pass  # a stale partial that cannot be removed is harmless beside a complete file
        removed += remove_stale(names["partial"])  # a parallel partial's pieces
    ranks = comm.Get_size() if comm is not None else PETSc.COMM_WORLD.getSize()
    return Saved(h5, xd, not complete, steps, names["h5"], removed, what, ranks if ranks > 1 else 0)


def write_results(path, results, xdmf: bool = False) -> str:
    """Write ``results`` to exactly ``path`` atomically (and with ``xdmf`` its companion
    STEM.xdmf), whatever their completeness (the file's ``complete`` attribute says it); no
    policy.  Returns ``path``; raises `OutputError` when the write fails."""
    path = os.fspath(path)
    _write_files(path, output_names(path)["xdmf"] if xdmf else None, results, bool(results.complete))
    return path


def _write_files(h5path, xdmf_path, results, complete, comm=None):
    """One plain file (one rank: as always), or a master and its pieces (more ranks, `io.pieces`)."""
    ref = os.path.basename(h5path) if xdmf_path else None
    with logged("mpdemOutput"):
        if comm is None:
            comm = PETSc.COMM_WORLD.tompi4py() if PETSc.COMM_WORLD.getSize() > 1 else None
        if comm is None or comm.Get_size() == 1:
            image, xml = _build(results, complete, ref, Plain(_put))
            _place([(h5path, image)] + ([(xdmf_path, xml.encode())] if xdmf_path else []))
            remove_stale(h5path)  # the pieces of an earlier parallel run of this name
            return

        def piece(sink, attrs):
            return _build(results, complete, ref, sink, attrs)[0]

        def master(sink):
            image, xml = _build(results, complete, ref, sink)
            return [(h5path, image)] + ([(xdmf_path, xml.encode())] if xdmf_path else [])

        write_parallel(comm, h5path, _put, piece, master, _place)


def _place(files):
    """``files`` (final path, bytes) written to temporary files, then renamed in order, the
    folder fsync'ed; on a failure `OutputError` (``written``: the paths already in place)."""
    h5path, xdmf_path = files[0][0], files[1][0] if len(files) > 1 else None
    tmps, done = [], []
    try:
        for final, data in files:
            tmps.append(write_temp(final, data))
        for tmp, (final, _) in zip(list(tmps), files):
            os.replace(tmp, final)  # a rename in one folder: does not need space
            tmps.remove(tmp)
            done.append(final)
        fsync_dir(os.path.dirname(os.path.abspath(h5path)))
    except OSError as exc:
        if done:  # the HDF5 file is in place, its companion could not be renamed
            err = OutputError(f"cannot write XDMF companion {xdmf_path!r}: {_reason(exc)}; {h5path!r} was written")
        else:
            err = OutputError(f"cannot write results file {h5path!r}: {_reason(exc)}; "
                              "no file written, earlier files untouched")
        err.written = done
        raise err from None
    finally:
        for tmp in tmps:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _reason(exc: OSError) -> str:
    if exc.errno:
        return os.strerror(exc.errno)
    m = re.search(r"error message = '([^']*)'", str(exc))
    return m.group(1) if m else " ".join(str(exc).split())[:200]


# ------------------------------------------------------------------------------ contents
def _put(g, rel, data, dtype=None, group=None, like=None):
    """Dataset ``rel`` of META (``group/name``) under ``g`` (or directly in ``group``), with
    its attributes.  (``like``: the dataset whose slab a derived one shares, `io.pieces`.)"""
    units, comps, desc = META[rel]
    grp, name = rel.split("/") if "/" in rel else ("", rel)
    where = group if group is not None else (g.require_group(grp) if grp else g)
    ds = where.create_dataset(name, data=np.asarray(data, dtype=dtype))
    ds.attrs["units"] = units
    ds.attrs["description"] = desc
    if comps:
        ds.attrs["components"] = comps
    names = _NAMES.get(rel)
    if rel == "steps/reason":

        names = SNES_REASONS
    if names is not None:
        ds.attrs["names"] = json.dumps({str(k): v for k, v in sorted(names.items())})
    return ds


def load_factor(load, target, load_steps) -> np.ndarray:
    """The load factor of each recorded load (the XDMF Time): Fx/Fx_target on the axial stage,
    1 + Fy/Fy_target (or 1 + M/M_target) on the transverse stage (loads of `solvers.loadpath.load_path`).
    With Fx_target = 0 (an FE-only scene) the axial steps are k/load_steps."""
    load = np.asarray(load, dtype=float).reshape(-1, 3)
    Fx, Fy, M = (float(v) for v in target)
    second = (load[:, 1] != 0.0) | (load[:, 2] != 0.0)
    lam = np.empty(len(load))
    if Fx != 0.0:
        lam[~second] = load[~second, 0] / Fx
    else:
        lam[~second] = np.arange(1, int((~second).sum()) + 1) / max(int(load_steps), 1)
    if Fy != 0.0:
        lam[second] = 1.0 + load[second, 1] / Fy
    elif M != 0.0:
        lam[second] = 1.0 + load[second, 2] / M
    return lam


def _write_run(g, rr, params, sink, particles=True, fe=True, steps=True):
    """The datasets of run ``rr`` (whole, or this rank's slabs) under ``g``, each written as
    ``sink`` says (`io.pieces`: plain, a piece's slab or the master's VDS)."""
    put = sink.bind(rr)
    if getattr(rr, "dynamic", False):

        write_run(g, rr, put, sink.small)
        return
    if steps and sink.small:
        put(g, "steps/load", rr.load)
        target = (params.get("Fx", 0.0), params.get("Fy", 0.0), params.get("M", 0.0))
        put(g, "steps/load_factor", load_factor(rr.load, target, params.get("load_steps", 1)))
        put(g, "steps/iterations", rr.iterations)
        put(g, "steps/reason", rr.reason)
        put(g, "steps/residual", rr.residual)
    lay = rr.layout
    if particles and rr.Np:
        put(g, "particles/x", lay.xp)
        put(g, "particles/role", lay.particle_role, np.int64)
        put(g, "particles/q", rr.particles_q)
        put(g, "particles/f_de", rr.particles_f_de)
        put(g, "particles/f_fe", rr.particles_f_fe)
        put(g, "contacts/overlap", rr.overlap)
        put(g, "contacts/region", lay.contact_region, np.int64)
    if fe and rr.Ne:
        put(g, "fe/x", lay.nodes)
        put(g, "fe/role", lay.node_role, np.int64)
        put(g, "fe/qtilde", lay.qtilde)
        put(g, "fe/region", lay.element_region, np.int64)
        put(g, "fe/d", rr.fe_d)
        put(g, "fe/v_mid", rr.fe_v_mid)


def _jsonable(params):
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}


def _build(results, complete, xdmf_ref, sink, piece=None):
    """The HDF5 file image (bytes-like) and, with ``xdmf_ref`` (the name the XDMF refers to),
    the XDMF text.  ``sink`` (`io.pieces`): a plain file; ``piece`` given: rank
    ``piece["rank"]``'s piece (its attributes: master, tag, rank, ranks); else the master."""

    bio = io.BytesIO()
    params = results.parameters
    with h5py.File(bio, "w") as h:
        if piece is not None:
            for k, v in piece.items():
                h.attrs[k] = v
        else:
            h.attrs["scene"] = results.scene
            h.attrs["version"] = version("mpdem_petsc")
            h.attrs["petsc_version"] = "%d.%d.%d" % PETSc.Sys.getVersion()
            h.attrs["parameters"] = json.dumps(_jsonable(params), sort_keys=True)
            h.attrs["complete"] = bool(complete)
            if results.error is not None:
                h.attrs["error"] = str(results.error)
        if isinstance(sink, MasterSink):
            h.attrs["pieces"] = json.dumps(sink.pieces)
        runs = results.runs if isinstance(sink, Plain) else [slab_of(rr) for rr in results.runs]
        groups = {}  # run name → its group path
        if runs:
            primary = runs[results.runs.index(_primary(results))]
            _write_run(h, primary, params, sink)
            groups[primary.name] = "/"
            if params.get("model") == "fig8":
                for rr in runs:
                    if rr is not primary:
                        _write_run(h, rr, params, sink, steps=False)
            if len(runs) > 1:
                for rr in runs:
                    _write_run(h.require_group("runs").require_group(rr.name), rr, params, sink)
                groups = {rr.name: f"/runs/{rr.name}/" for rr in runs}
        xml = None
        if xdmf_ref is not None:
            for name, base in groups.items():
                _xdmf_arrays(h, h.require_group("xdmf").require_group(name), base, sink)
            xml = _xdmf_text(h, groups, xdmf_ref) if sink.small else None
    return bio.getbuffer(), xml


def _xdmf_arrays(h, g, base, sink):
    """/xdmf/<run>/: point coordinates on the x axis and (x, y, 0) vectors for ParaView (in
    the master: VDS over the pieces' own, which each piece derives from its slabs)."""
    put = sink.bind(None)

    def read(rel):
        return None if sink.virtual else h[base + rel][()]

    def vec3(a):
        return None if a is None else np.concatenate([a[..., :2], np.zeros(a.shape[:-1] + (1,))], axis=-1)

    def xyz(x):
        return None if x is None else np.stack([x, 0 * x, 0 * x], axis=1)

    dynamic = any(base + rel in h for rel in ("time", "particles/v", "fe/v"))  # a piece has no /time
    if base + "particles" in h:
        p = dict(group=g, like=base + "particles/x")
        put(h, "xdmf/particles_xyz", xyz(read("particles/x")), **p)
        put(h, "xdmf/particles_displacement", vec3(read("particles/q")), **p)
        if dynamic:
            put(h, "xdmf/particles_velocity", vec3(read("particles/v")), **p)
        else:
            put(h, "xdmf/particles_force_de", vec3(read("particles/f_de")), **p)
            put(h, "xdmf/particles_force_fe", vec3(read("particles/f_fe")), **p)
    if base + "fe" in h:
        p = dict(group=g, like=base + "fe/x")
        put(h, "xdmf/fe_xyz", xyz(read("fe/x")), **p)
        put(h, "xdmf/fe_displacement", vec3(read("fe/d")), **p)
        if dynamic:
            put(h, "xdmf/fe_velocity", vec3(read("fe/v")), **p)


def _xdmf_text(h, groups, ref) -> str:
    """XDMF 3: per run a temporal collection (Time = /steps/load_factor), per step the
    particle cloud (Polyvertex: displacement (qx, qy, 0), rotation ω, the forces (fx, fy, 0)
    and moments of f_de and f_fe, role) and the FE mesh (Polyline through the corner nodes:
    displacement (u, v, 0), rotation θ, role).  Every DataItem has Precision 8.  A dynamic
    run: one grid per stored time (Time = /time), velocities instead of forces."""
    def item(path, dims, number="Float"):
        return f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="8" Format="HDF">{ref}:{path}</DataItem>'

    def slab(path, S, k, n, width, comp=None):
        """Step k of a (S, n, width) dataset: all components, or component ``comp`` only."""
        start, count, dims = (f"{k} 0 0", f"1 {n} {width}", f"{n} {width}") if comp is None else \
            (f"{k} 0 {comp}", f"1 {n} 1", f"{n}")
        return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" NumberType="Float" Precision="8">'
                f'<DataItem Dimensions="3 3" NumberType="Int" Precision="8" Format="XML">{start} 1 1 1 {count}'
                f'</DataItem>{item(path, f"{S} {n} {width}")}</DataItem>')

    def attr(name, kind, data):
        return f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node">{data}</Attribute>'

    out = ['<?xml version="1.0"?>', '<Xdmf Version="3.0">', "<Domain>"]
    for run, base in groups.items():
        dynamic = base + "time" in h
        lam = h[base + "time"][()] if dynamic else h[base + "steps/load_factor"][()]
        S = lam.size
        xg = f"/xdmf/{run}/"
        out.append(f'<Grid Name="{run}" GridType="Collection" CollectionType="Temporal">')
        for k in range(S):
            out.append(f'<Grid Name="{run} step {k + 1}" GridType="Collection" CollectionType="Spatial">')
            out.append(f'<Time Value="{float(lam[k])!r}"/>')
            for part, q in (("particles", "particles/q"), ("fe", "fe/d")):
                if base + part not in h:
                    continue
                n = h[base + part + "/x"].shape[0]
                topo = (f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>' if part == "particles"
                        else f'<Topology TopologyType="Polyline" NodesPerElement="{n}" NumberOfElements="1"/>')
                out.append(f'<Grid Name="{"particles" if part == "particles" else "mesh"}" GridType="Uniform">'
                           f'{topo}<Geometry GeometryType="XYZ">{item(xg + part + "_xyz", f"{n} 3")}</Geometry>')
                out.append(attr("displacement", "Vector", slab(xg + part + "_displacement", S, k, n, 3)))
                out.append(attr("rotation", "Scalar", slab(base + q, S, k, n, 3, 2)))
                if dynamic:
                    out.append(attr("velocity", "Vector", slab(xg + part + "_velocity", S, k, n, 3)))
                if part == "particles" and not dynamic:
                    for f in ("de", "fe"):
                        out.append(attr(f"force_{f}", "Vector", slab(xg + f"particles_force_{f}", S, k, n, 3)))
                        out.append(attr(f"moment_{f}", "Scalar", slab(base + f"particles/f_{f}", S, k, n, 3, 2)))
                out.append(attr("role", "Scalar", item(base + part + "/role", n, "Int")))
                out.append("</Grid>")
            out.append("</Grid>")
        out.append("</Grid>")
    out.append("</Domain></Xdmf>")
    return "\n".join(out) + "\n"


def _primary(results):
    runs = results.runs
    if results.parameters.get("model") == "fig4":
        for rr in runs:
            if rr.name == "ne5":
                return rr
    return runs[0]


def read_parameters(h5file) -> dict:
    """The scene parameters of an open results file (a parallel run's master: refused unless
    its pieces are all beside it, `io.pieces.check_pieces`)."""
    check_pieces(h5file)
    return json.loads(h5file.attrs["parameters"])


__all__ = ["write_results_safely", "write_results", "check_output_names", "output_names", "load_factor",
           "Saved", "read_parameters"]
