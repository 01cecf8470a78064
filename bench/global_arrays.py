"""Issue 22, item 2: the arrays of global length every rank holds, measured, and the
per-rank layout formulas of docs/design/per-rank.md checked against the global code.

    mpiexec -n 2 python bench/global_arrays.py inventory N [--dynamic STEPS] [--no-trace]
        builds `Simulation` of the full overlap (N particles, (N-1)//5 elements, one load
        step) on every rank, walks every numpy array reachable from the simulation, its
        problems, solvers, results (and, during a dynamic run, the integrator) after the
        set-up, at the end of the static solve and after the dynamic run's steps; prints one
        table per phase: attribute path, dtype, shape, bytes on each rank, the global count
        it matches (Np, Nc, Ne, n, ...) and where it was allocated (tracemalloc: the
        innermost frame in mpdem_petsc), with the ranks' VmRSS/VmHWM, the transient peaks of
        the set-up's and the solve's calls, and a summary by holder; the JSON goes to
        $GA_JSON (default: the temporary folder), one file per rank after every phase.
        Hold ``flock /tmp/big.lock`` at 10⁶.
    python bench/global_arrays.py print|markdown FILE.json [PHASE]
        the tables again (markdown: the blocks of per-rank.md) from a run's JSON
    mpiexec -n 2 SCRATCH_VENV/bin/python bench/global_arrays.py h5mpi FILE.h5 [NP]
        parallel HDF5 smoke test with an h5py built with MPI (per-rank.md §5)
    python bench/global_arrays.py vds [SCENE [N]] | projection [N ...]
        the readers on per-rank files stitched by a VDS; the projection's M by CG
    python bench/global_arrays.py layout [NMAX]
        the arithmetic per-rank ranges (co-ranking of the merged position sequences) against
        `system.dofmap.spatial_order` and `system.localcontacts.localize` for the full, partial,
        window and string layouts, N = 11 … NMAX (default 10⁴), 1 … 4 ranks.

Nothing here is imported by the package; the numbers go into docs/design/per-rank.md.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
import tempfile
import tracemalloc
from collections import defaultdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)


# ---------------------------------------------------------------------------------- memory
def proc_status() -> dict:
    """VmRSS and VmHWM of this process [MB]."""
    out = {}
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith(("VmRSS", "VmHWM")):
                k, v = ln.split(":")
                out[k] = int(v.split()[0]) / 1024.0
    return out


def _site(arr) -> str:
    """Where ``arr``'s data was allocated: the innermost frame in mpdem_petsc (tracemalloc)."""
    if not tracemalloc.is_tracing():
        return "-"
    tb = tracemalloc.get_object_traceback(arr)
    if tb is None:
        return "?"
    frames = list(tb)[::-1]  # a Traceback runs from the oldest frame to the most recent
    for fr in frames:
        if "mpdem_petsc" in fr.filename:
            return f"{fr.filename.split('mpdem_petsc/')[-1]}:{fr.lineno}"
    fr = frames[0]
    return f"{os.path.basename(fr.filename)}:{fr.lineno}"


def _root_array(a):
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a


def walk(roots: dict) -> list:
    """Every ndarray reachable from ``roots`` ({name: object}) through attributes, dicts,
    lists and tuples of mpdem_petsc objects: (path, array).  Views are reported once, by
    the path that reaches their largest buffer first."""
    from petsc4py import PETSc

    seen: set[int] = set()
    out = []

    def rec(obj, path, depth):
        if depth > 14 or id(obj) in seen:
            return
        if isinstance(obj, PETSc.Object):
            seen.add(id(obj))
            if obj.handle:
                out.append((path, obj))
            return
        if isinstance(obj, np.ndarray):
            seen.add(id(obj))
            if obj.dtype != object:
                out.append((path, obj))
            return
        if isinstance(obj, (str, bytes, int, float, complex, bool, type(None), PETSc.Object, type)) \
                or callable(obj) and not hasattr(obj, "__dict__"):
            return
        seen.add(id(obj))
        if isinstance(obj, dict):
            for k, v in list(obj.items()):
                rec(v, f"{path}[{k!r}]" if not isinstance(k, int) else f"{path}[*]", depth + 1)
            return
        if isinstance(obj, (list, tuple, set, frozenset)):
            for v in list(obj):
                rec(v, f"{path}[*]", depth + 1)
            return
        mod = type(obj).__module__ or ""
        if not (mod.startswith("mpdem_petsc") or mod == "__main__"):
            return
        attrs = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
        for s in getattr(type(obj), "__slots__", ()):
            if hasattr(obj, s):
                attrs[s] = getattr(obj, s)
        for k, v in attrs.items():
            rec(v, f"{path}.{k}", depth + 1)

    for name, obj in roots.items():
        rec(obj, name, 0)
    return out


def global_counts(pb) -> dict:
    """The global counts an array of global length has as a dimension (name: value)."""
    dm = pb.dofmap
    c = {"Np": dm.Np, "Nc": pb.Nc, "Ne": dm.Ne, "Ne+1": dm.Ne + 1, "nP=3Np": dm.nP, "nD": dm.nD, "nZ": dm.nZ,
         "n": dm.n, "T (contact entries)": int(pb.contact_map.row.size), "6Nc": 6 * pb.Nc, "2Ne+1": 2 * dm.Ne + 1,
         "Np+1": dm.Np + 1, "nP+nD (a frame)": dm.nP + dm.nD}
    if pb.projection is not None:  # (several ranks: N and M are distributed, no _Nop: the global count)
        nnz = lambda A: pb.comm.tompi4py().allreduce(int(A.getValuesCSR()[1].size))  # noqa: E731
        c["nnz N_QD (projection)"] = nnz(pb.projection.N) if getattr(pb.projection, "distributed", False) else int(pb.projection._Nop.values.size)
        c["nnz M (projection)"] = nnz(pb.projection.M) if getattr(pb.projection, "distributed", False) else int(pb.projection._Mop.values.size)
    return {k: v for k, v in c.items() if v > 64}


def classify(shape, counts) -> str:
    for d in shape:
        for k, v in counts.items():
            if d == v:
                return k
    return ""


def _mat_bytes(M) -> int:
    """PETSc's own storage of an AIJ matrix, estimated: 8 + 4 bytes per allocated nonzero and
    4 per row (PETSc's ``memory`` info is 0 without -malloc_log).  A SeqAIJ made on numpy
    arrays (`la.aij.AIJ`) shares the arrays the walk lists: counted twice."""
    from petsc4py import PETSc

    info = M.getInfo(PETSc.Mat.InfoType.LOCAL)
    return int(12 * info["nz_allocated"] + 4 * (M.getLocalSize()[0] + 1))


def _petsc_row(path, o, counts):
    """A PETSc Vec or Mat (or a KSP's factor) as a row: local bytes, global kind when its
    local size is a global count (a sequential object of global length)."""
    from petsc4py import PETSc

    p = re.sub(r"\[\*\](\[\*\])*", "[*]", path)
    try:
        if isinstance(o, PETSc.KSP):
            pc = o.getPC()
            if pc.getType() not in ("lu", "cholesky"):
                return None
            F = pc.getFactorMatrix()
            if not F.handle:
                return None
            return dict(path=p + " (LU factor)", dtype="PETSc " + F.getType(), shape=list(F.getLocalSize()),
                        bytes=_mat_bytes(F),
                        kind=classify(F.getLocalSize(), counts) if o.getComm().getSize() == 1 else "", site="PETSc",
                        count=1, owns=True)
        if isinstance(o, PETSc.Vec):
            nl = o.getLocalSize()
            return dict(path=p, dtype="PETSc Vec", shape=[nl], bytes=8 * nl,
                        kind=classify((nl,), counts) if o.getComm().getSize() == 1 else "", site="PETSc", count=1,
                        owns=True)
        if isinstance(o, PETSc.Mat):
            (ml, nl), _ = o.getLocalSize(), None
            kind = classify((ml,), counts) if o.getComm().getSize() == 1 else ""
            # AIJ on numpy arrays: its values are the arrays the walk lists; PETSc's "memory"
            # counts what PETSc itself allocated
            on_arrays = o.getComm().getSize() == 1 and path.endswith(".mat")  # `la.aij.AIJ` (AS-8)
            return dict(path=p, dtype="PETSc " + o.getType(), shape=[ml, nl], bytes=0 if on_arrays else _mat_bytes(o),
                        kind=kind, site="PETSc, on the numpy arrays listed" if on_arrays else "PETSc (12 B/nz)",
                        count=1, owns=True)
    except PETSc.Error:
        return None
    return None


def table(pairs, counts, rank) -> list:
    """Rows (path with list indices as [*], dtype, shape, bytes, global kind, site), views of
    an array already listed left out; same path summed."""
    buf_seen: set[int] = set()
    rows = {}
    from petsc4py import PETSc

    petsc = [(p, o) for p, o in pairs if isinstance(o, PETSc.Object)]
    pairs = [(p, a) for p, a in pairs if isinstance(a, np.ndarray)]
    for path, o in petsc:
        row = _petsc_row(path, o, counts)
        if row is not None and row["path"] not in rows:
            rows[row["path"]] = row
    for path, a in sorted(pairs, key=lambda pa: -pa[1].nbytes):
        r = _root_array(a)
        key = id(r)
        if key in buf_seen:
            continue
        buf_seen.add(key)
        nb = int(r.nbytes) if r.flags.owndata else int(a.nbytes)
        p = re.sub(r"\[\*\](\[\*\])*", "[*]", path)
        kind = classify(a.shape, counts)
        if p in rows:
            rows[p]["bytes"] += nb
            rows[p]["count"] += 1
        else:
            rows[p] = dict(path=p, dtype=str(a.dtype), shape=list(a.shape), bytes=nb, kind=kind, site=_site(r),
                           count=1, owns=bool(r.flags.owndata))
    return sorted(rows.values(), key=lambda r: -r["bytes"])


def frame_roots(skip_self=True) -> dict:
    """Locals of the mpdem_petsc frames on the stack (temporaries of a solve in progress)."""
    roots = {}
    f = sys._getframe(1)
    while f is not None:
        fn = f.f_code.co_filename
        if "mpdem_petsc" in fn:
            where = f"{fn.split('mpdem_petsc/')[-1]}:{f.f_code.co_name}"
            for k, v in f.f_locals.items():
                roots[f"<{where}>.{k}"] = v
        f = f.f_back
    return roots


#: (module, attribute) of the functions and methods whose transient peak is measured; a
#: function imported by name is patched where it is used
PROBES = (
    ("mpdem_petsc.simulation", "build_runs"),
    ("mpdem_petsc.system.problem", "CoupledProblem.__init__"),
    ("mpdem_petsc.system.problem", "DofMap.__init__"),
    ("mpdem_petsc.system.problem", "L2Projection.__init__"),
    ("mpdem_petsc.system.problem", "fe_stiffness_blocks"),
    ("mpdem_petsc.system.problem", "interpolation_triplets"),
    ("mpdem_petsc.system.problem", "rank_contacts"),
    ("mpdem_petsc.system.problem", "constraint_parts"),
    ("mpdem_petsc.system.problem", "SystemMatrices.__init__"),
    ("mpdem_petsc.system.matrices", "csr_pattern"),
    ("mpdem_petsc.system.matrices", "ContactJacobian.__init__"),
    ("mpdem_petsc.system.problem", "DifferenceRows.__init__"),
    ("mpdem_petsc.system.problem", "IncrementalState.__init__"),
    ("mpdem_petsc.static.solver", "Solver.__init__"),
    ("mpdem_petsc.static.solver", "Solver.solve_increment"),
    ("mpdem_petsc.static.continuation", "LoadStepper.initial_guess"),
    ("mpdem_petsc.system.problem", "CoupledProblem.formFunction"),
    ("mpdem_petsc.system.problem", "CoupledProblem.formJacobian"),
    ("mpdem_petsc.system.problem", "CoupledProblem.rebase"),
    ("mpdem_petsc.simulation", "RunResult.freeze"),
    ("mpdem_petsc.simulation", "TimeIntegrator.__init__"),
    ("mpdem_petsc.dynamic.integrator", "TimeIntegrator.run"),
    ("mpdem_petsc.dynamic.recorder", "Recorder.monitor_step"),
)
_PEAKS: dict = {}
_STACK: list = []


def _probe(name, f):
    """``f`` recording the peak of traced memory above its entry (and what it keeps)."""
    import functools

    @functools.wraps(f)
    def g(*a, **k):
        cur, pk = tracemalloc.get_traced_memory()
        if _STACK:
            _STACK[-1][1] = max(_STACK[-1][1], pk)
        tracemalloc.reset_peak()
        _STACK.append([cur, 0])
        try:
            return f(*a, **k)
        finally:
            cur2, pk2 = tracemalloc.get_traced_memory()
            start, inner = _STACK.pop()
            peak = max(pk2, inner)
            rec = _PEAKS.setdefault(name, [0, 0, 0])
            rec[0] = max(rec[0], peak - start)
            rec[1] += cur2 - start
            rec[2] += 1
            if _STACK:
                _STACK[-1][1] = max(_STACK[-1][1], peak)
            tracemalloc.reset_peak()
    return g


def install_probes():
    import importlib

    for modname, attr in PROBES:
        mod = importlib.import_module(modname)
        owner, _, meth = attr.partition(".")
        if meth:
            cls = getattr(mod, owner)
            setattr(cls, meth, _probe(attr, getattr(cls, meth)))
        else:
            setattr(mod, owner, _probe(attr, getattr(mod, owner)))


def inventory(N: int, dyn_steps: int, trace: bool):
    if trace:
        tracemalloc.start(12)
    from mpi4py import MPI
    from petsc4py import PETSc  # noqa: F401

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    if trace:
        install_probes()
    over = dict(particles=N, elements=(N - 1) // 5, load_steps=1, allow_large_deformation=True)
    params = resolve("full", over, where="argument")
    report = {"N": N, "ranks": size, "phases": {}}
    out = os.environ.get("GA_JSON", os.path.join(tempfile.gettempdir(), f"global_arrays_{N}_{size}.json"))

    def record(phase, roots, pb):
        t = time.perf_counter()
        for i, sv in enumerate(getattr(roots.get("sim"), "solvers", ())):  # the python PC (SpikePC)
            try:
                pc = sv.snes.getKSP().getPC()
                if pc.getType() == "python":
                    roots[f"sim.solvers[{i}].pc(python)"] = pc.getPythonContext()
            except Exception:  # noqa: BLE001 (a solver without a KSP yet)
                pass
        rows = table(walk(roots), global_counts(pb), rank)
        st = proc_status()
        glob = sum(r["bytes"] for r in rows if r["kind"])
        allb = sum(r["bytes"] for r in rows)
        traced = tracemalloc.get_traced_memory() if tracemalloc.is_tracing() else (0, 0)
        report["phases"][phase] = dict(rows=rows, global_bytes=glob, all_bytes=allb, rss=st,
                                       traced_mb=[x / 2**20 for x in traced], walk_s=time.perf_counter() - t)
        report["peaks"] = {k: list(v) for k, v in _PEAKS.items()}
        with open(f"{out}.rank{rank}", "w") as f:  # what a run killed later leaves (``print`` reads them)
            json.dump(report, f)

    report["rss_start"] = proc_status()  # imports, MPI and PETSc up, nothing built
    t0 = time.perf_counter()
    sim = Simulation(params)
    report["setup_s"] = time.perf_counter() - t0
    pb = sim.problems[0]
    report["counts"] = global_counts(pb)
    report["local"] = dict(r0=pb.dofmap.r0, r1=pb.dofmap.r1, nloc=pb.dofmap.nloc, nl=int(pb.contacts.contacts.size))
    ip, ix = pb.jacobian_pattern
    rows = np.repeat(np.arange(pb.dofmap.r0, pb.dofmap.r1), np.diff(ip))
    d = ix.astype(np.int64) - rows
    ghosts = np.unique(ix[(ix < pb.dofmap.r0) | (ix >= pb.dofmap.r1)])
    report["local"].update(band=[int(d.min()), int(d.max())], ghost_columns=int(ghosts.size),
                           ghost_below=int(np.count_nonzero(ghosts < pb.dofmap.r0)),
                           gathered_particle_dofs=int(pb.contacts.gathered.size))
    del rows, d
    record("setup", {"sim": sim}, pb)
    seen_step = []

    def on_step(results):
        if not seen_step:
            seen_step.append(1)
            record("static (in the solve, after step 1)", {"sim": sim, "results": results, **frame_roots()}, pb)

    res = sim.solve(on_step=on_step, write=False)
    record("static (solved, results frozen)", {"sim": sim, "results": res}, pb)
    sim.destroy()
    del res
    if dyn_steps:
        p2 = resolve("full", dict(over, dynamics=True), where="argument")
        sim = Simulation(p2, petsc={"ts_max_steps": dyn_steps})
        pb = sim.problems[0]
        frames = []

        def on_frame(results):
            frames.append(1)
            if len(frames) == 2:  # a frame after the first step
                record("dynamic (in the run)", {"sim": sim, "results": results, **frame_roots()}, pb)

        res = sim.solve(on_step=on_frame, write=False)
        if len(frames) < 2:
            record("dynamic (run done)", {"sim": sim, "results": res}, pb)
        sim.destroy()
    report["final_rss"] = proc_status()
    report["peaks"] = {k: v for k, v in _PEAKS.items()}
    allr = comm.gather(report, root=0)
    if rank == 0:
        with open(out, "w") as f:
            json.dump(allr, f, indent=1)
        print_inventory(allr)
        summary(allr)


def _mb(b):
    return f"{b / 2**20:9.1f}"


#: holder groups of the summary: (label, regular expression on the path)
GROUPS = (
    ("layout (Layout: xp, roles, regions, nodes, q̃)", r"layout\."),
    ("dof map (perm, roles, zidx, hat_dofs)", r"dofmap\."),
    ("contact map (global entries)", r"contact_map\."),
    ("projection (N, M, M's LU, work vectors)", r"projection\."),
    ("element operators (K_blocks, difference rows)", r"K_blocks|difference_rows"),
    ("base state and load (base_x, base_s, b)", r"state\.base_|\.b$|problems\[\*\]\.b\b"),
    ("dynamics (masses, energies, recorder, frames)", r"mass\.|energies|recorder|_prev|frames"),
    ("static results (step states, frozen arrays)", r"^results\.|_solve\.steps"),
)


def summary(allr) -> None:
    """MB of global-length arrays per holder group, phase and rank."""
    r0 = allr[0]
    print(f"\n### summary: global-length arrays by holder, MB per rank (N = {r0['N']}, {r0['ranks']} ranks)")
    phases = list(r0["phases"])
    print("| holder | " + " | ".join(phases) + " |")
    print("|---|" + "---:|" * len(phases))
    for label, rx in GROUPS + (("other", None),):
        cells = []
        for ph in phases:
            vals = []
            for r in allr:
                tot = 0
                for row in r["phases"][ph]["rows"]:
                    if not row["kind"]:
                        continue
                    hit = [lb for lb, x in GROUPS if re.search(x, row["path"])]
                    if (rx is None and not hit) or (rx is not None and hit and hit[0] == label):
                        tot += row["bytes"]
                vals.append(tot / 2**20)
            cells.append("/".join(f"{v:.1f}" for v in vals))
        print(f"| {label} | " + " | ".join(cells) + " |")
    tot = ["/".join(f"{r['phases'][ph]['global_bytes'] / 2**20:.1f}" for r in allr) for ph in phases]
    hwm = ["/".join(f"{r['phases'][ph]['rss']['VmHWM']:.0f}" for r in allr) for ph in phases]
    print("| **all global-length arrays** | " + " | ".join(tot) + " |")
    print("| VmHWM (peak RSS) so far | " + " | ".join(hwm) + " |")


#: who reads the largest holders (from the source: the modules that use the attribute)
READERS = {
    "K_blocks": "`constraint_parts` (L's K_w rows), `postprocess.fe_force`, `system/energy.py`, `DifferenceRows`",
    "difference_rows": "`IncrementalState._linear` (L·base in difference coordinates)",
    "projection": "`LoadStepper.initial_guess` (D̂ of the guess), `postprocess.projected_fe_force`, "
                  "`dynamic/driving.py` (consistent initial state)",
    "contact_map": "`localize`, `ContactJacobian.__init__`, `postprocess.weighted_de_force`, `admissible`",
    "dofmap.perm": "`to_storage`/`to_logical` (state, solver, dynamics), `localize`, `ContactJacobian`, `field_is`",
    "dofmap.pdof_role": "`free_particle_dofs` (contact map), operators, `dynamic/driving.py`, `explicit`",
    "state.base": "`IncrementalState.rebase`/`_linear`/`restore`, `LoadStepper`",
    "problems[*].b": "`set_load` → `b_loc` (3 nonzeros), `postprocess.reduced_residual`",
    "_frozen": "`io.results._write_run` (rank 0 writes; every rank holds them)",
    "steps[*].x": "`RunResult.freeze`, the stepper's restarts",
    "layout.": "operators, mass, the results writer, `studies/*`",
}


def markdown(allr, phase=None, top=10) -> None:
    """The doc's blocks for a run: the summary, the largest holders of a phase with sites and
    readers, and the transient peaks of rank 0."""
    summary(allr)
    r0 = allr[0]
    phases = list(r0["phases"])
    phase = phase or phases[-1]
    rows = [r for r in r0["phases"][phase]["rows"] if r["kind"]]
    print(f"\n### largest holders, {phase} (MB per rank, rank 0)")
    print("| array | shape, dtype | MB | allocated at | read by |")
    print("|---|---|---:|---|---|")
    for r in rows[:top]:
        who = next((v for k, v in READERS.items() if k in r["path"]), "")
        shp = "×".join(str(x) for x in r["shape"]) + (f" (×{r['count']})" if r["count"] > 1 else "")
        print(f"| `{r['path']}` | {shp} {r['dtype']} | {r['bytes'] / 2**20:.1f} | `{r['site']}` | {who} |")
    if r0.get("peaks"):
        print("\n### transient peaks, rank 0 (MB above entry; kept)")
        print("| call | calls | peak MB | kept MB |")
        print("|---|---:|---:|---:|")
        for name, v in sorted(r0["peaks"].items(), key=lambda kv: -kv[1][0])[:top]:
            print(f"| `{name}` | {v[2]} | {v[0] / 2**20:.0f} | {v[1] / 2**20:.0f} |")


def print_inventory(allr, top=25):
    r0 = allr[0]
    print(f"\n## N = {r0['N']} on {r0['ranks']} ranks (full overlap, elements (N-1)//5): set-up "
          f"{r0['setup_s']:.1f} s on rank 0")
    print("global counts: " + ", ".join(f"{k} {v}" for k, v in r0["counts"].items()))
    if "rss_start" in r0:
        print("VmRSS before the set-up (imports, MPI, PETSc): "
              + ", ".join(f"rank {i} {r['rss_start']['VmRSS']:.0f} MB" for i, r in enumerate(allr)))
    print("owned rows: " + "; ".join(f"rank {i}: [{r['local']['r0']}, {r['local']['r1']}) contacts {r['local']['nl']}"
                                      for i, r in enumerate(allr)))
    if "band" in r0["local"]:
        print("Jacobian band (col - row) and ghost columns: " + "; ".join(
            f"rank {i}: band {r['local']['band']}, {r['local']['ghost_columns']} ghost columns "
            f"({r['local']['ghost_below']} below r0), {r['local']['gathered_particle_dofs']} particle dofs gathered"
            for i, r in enumerate(allr)))
    if r0.get("peaks"):
        print("\n### transient peaks (tracemalloc: the largest peak of traced memory above a call's entry, "
              "and what all its calls kept)")
        print("| function | calls | " + " | ".join(f"peak MB r{i} | kept MB r{i}" for i in range(len(allr))) + " |")
        print("|---|---:|" + "---:|---:|" * len(allr))
        for name, v in sorted(r0["peaks"].items(), key=lambda kv: -kv[1][0]):
            cells = []
            for r in allr:
                pv = r["peaks"].get(name, [0, 0, 0])
                cells += [f"{pv[0] / 2**20:.1f}", f"{pv[1] / 2**20:.1f}"]
            print(f"| `{name}` | {v[2]} | " + " | ".join(cells) + " |")
    for phase in r0["phases"]:
        ph = [r["phases"][phase] for r in allr]
        print(f"\n### {phase}")
        print("rank | global-length arrays MB | all arrays MB | VmRSS MB | VmHWM MB | traced MB (cur, peak)")
        for i, p in enumerate(ph):
            print(f"{i} | {_mb(p['global_bytes'])} | {_mb(p['all_bytes'])} | {p['rss']['VmRSS']:.0f} | "
                  f"{p['rss']['VmHWM']:.0f} | {p['traced_mb'][0]:.0f}, {p['traced_mb'][1]:.0f}")
        per = defaultdict(lambda: [0] * len(allr))
        meta = {}
        for i, p in enumerate(ph):
            for row in p["rows"]:
                per[row["path"]][i] += row["bytes"]
                meta.setdefault(row["path"], row)
        print("\n| path | dtype | shape (rank 0) | matches | " + " | ".join(f"MB r{i}" for i in range(len(allr)))
              + " | allocated at |")
        print("|---|---|---|---|" + "---:|" * len(allr) + "---|")
        ranked = sorted(per.items(), key=lambda kv: -max(kv[1]))
        glob = [kv for kv in ranked if meta[kv[0]]["kind"]][:top]
        loc = [kv for kv in ranked if not meta[kv[0]]["kind"]][:8]
        for path, b in glob + [("(rank-local or unmatched, largest)", None)] + loc:
            if b is None:
                print(f"| {path} | | | | " + " | " * len(allr) + " |")
                continue
            m = meta[path]
            shp = "×".join(str(s) for s in m["shape"]) + (f" (×{m['count']})" if m["count"] > 1 else "")
            print(f"| `{path}` | {m['dtype']} | {shp} | {m['kind'] or '-'} | "
                  + " | ".join(_mb(x).strip() for x in b) + f" | {m['site']} |")


# ---------------------------------------------------------------------------------- layout
def ownership(n: int, size: int, rank: int):
    """PETSc's default split of n rows (PetscSplitOwnership): the first n % size ranks one more."""
    q, m = divmod(n, size)
    r0 = rank * q + min(rank, m)
    return r0, r0 + q + (rank < m)


class Sequences:
    """The three sorted key sequences whose merge is the storage order (per-rank.md §3),
    each element computed on demand from N, R and the mesh, with the floats of the global
    code: P dofs (x_i, 2, 3i+c), Ď dofs (node or middle position, 1, oD+j), Z (the D̂ dof's
    position, 0, oZ+k).  Nothing of global length is built."""

    def __init__(self, Np, R, mesh_segments, hat_node, clamp_right):
        self.Np, self.D2 = Np, 2.0 * R
        # mesh: a list of (start, stop, elements) np.linspace pieces, concatenated (the window
        # joins an arange piece start + h·k: given as ("arange", start, h, count))
        self.segments = mesh_segments
        self.Ne = sum(s[-1] for s in mesh_segments) - (len(mesh_segments) - 1) * 0 if mesh_segments else 0
        self.nP, self.nD = 3 * Np, (4 * self.Ne + 3 if self.Ne else 0)
        # D̂ dofs: corner nodes 0 … hat_node and middles of elements 0 … hat_node-1, the clamped
        # node's dofs left out: dofs 0 … 4·hat_node+2 (the clamp at the last node, if hat_node = Ne)
        if self.Ne and hat_node is not None:
            nz = 4 * hat_node + 3
            if clamp_right and hat_node == self.Ne:
                nz -= 3
            self.nZ = nz
        else:
            self.nZ = 0
        self.oD, self.oZ = self.nP, self.nP + self.nD
        self.n = self.oZ + self.nZ
        self.len = (self.nP, self.nD, self.nZ)

    def node(self, k):
        """Corner node k (the global code's float)."""
        for seg in self.segments:
            if seg[0] == "arange":
                _, start, h, cnt = seg
                if k < cnt:
                    return start + h * float(k)
                k -= cnt
            else:
                start, stop, ne = seg
                if k <= ne:
                    if k == ne:
                        return stop
                    return float(k) * ((stop - start) / ne) + start
                k -= ne + 1
        raise IndexError(k)

    def fe_pos(self, j):
        k, c = divmod(j, 4)
        return self.node(k) if c < 3 else 0.5 * (self.node(k) + self.node(k + 1))

    def key(self, q, j):
        if q == 0:
            return (self.D2 * float(j // 3), 2, j)
        if q == 1:
            return (self.fe_pos(j), 1, self.oD + j)
        return (self.fe_pos(j), 0, self.oZ + j)  # the k-th D̂ dof is FE dof k (see __init__)

    def count_below(self, q, key):
        """Number of elements of sequence q with a key < ``key`` (binary search, O(log n))."""
        lo, hi = 0, self.len[q]
        while lo < hi:
            mid = (lo + hi) // 2
            if self.key(q, mid) < key:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def storage_index(self, q, j):
        k = self.key(q, j)
        return sum(self.count_below(p, k) for p in range(3))

    def split(self, s):
        """(i_P, i_D, i_Z): how many elements of each sequence lie in storage [0, s)."""
        out = []
        for q in range(3):
            lo, hi = 0, self.len[q]
            while lo < hi:
                mid = (lo + hi) // 2
                if self.storage_index(q, mid) < s:
                    lo = mid + 1
                else:
                    hi = mid
            out.append(lo)
        return tuple(out)

    def local_order(self, r0, r1):
        """Logical indices of storage rows r0 … r1-1, from the three owned index ranges."""
        a, b = self.split(r0), self.split(r1)
        keys = []
        for q in range(3):
            for j in range(a[q], b[q]):
                keys.append(self.key(q, j))
        keys.sort()
        return np.array([k[2] for k in keys], dtype=np.int64), a, b


def local_contacts(seq, lay, a, b):
    """The contacts whose force reaches an owned row, from the owned index ranges only
    (P dofs [a0, b0), Ď dofs [a1, b1), Z [a2, b2)): a free particle's contacts ε = i - 1, i;
    a ghost's contacts when an owned Ď or Z row is one of its element's seven dofs (the
    interpolation's rows; exact zeros of N are dropped by the global code, so this may be a
    superset at a ghost on a node)."""
    from mpdem_petsc.model.regions import FREE_DE, FREE_HAT, GHOST

    Nc = seq.Np - 1
    out = set()
    for i in range(a[0] // 3, -(-b[0] // 3)):
        if lay.particle_role[i] in (FREE_DE, FREE_HAT):  # (elementwise from x_i and the bounds)
            out.update(c for c in (i - 1, i) if 0 <= c < Nc)
    els = set()
    for q in (1, 2):
        for j in range(a[q], b[q]):
            k, c = divmod(j, 4)
            els.update(e for e in ((k, k - 1) if c < 3 else (k,)) if 0 <= e < seq.Ne)
    for e in els:
        x0, x1 = seq.node(e), seq.node(e + 1)
        for i in range(max(0, int(x0 // seq.D2) - 1), min(seq.Np, int(x1 // seq.D2) + 2)):
            if lay.particle_role[i] == GHOST and x0 <= seq.D2 * i <= x1:
                out.update(c for c in (i - 1, i) if 0 <= c < Nc)
    return out


def local_elements(seq, a, b):
    """The elements with an owned Ď or Z row among their seven dofs, from the ranges: an FE
    dof interval [lo, hi) touches elements ⌊lo/4⌋ − [lo mod 4 < 3] … ⌊(hi − 1)/4⌋ (a corner
    dof belongs to the elements on both sides of its node), clipped to [0, Ne)."""
    out = set()
    for q in (1, 2):
        lo, hi = a[q], b[q]
        if hi > lo and seq.Ne:
            e0 = lo // 4 - (1 if lo % 4 < 3 else 0)
            e1 = (hi - 1) // 4
            out.update(range(max(e0, 0), min(e1, seq.Ne - 1) + 1))
    return out


def _layouts(N):
    """(name, Layout, Sequences) of the four layouts at N particles."""
    from mpdem_petsc.scene import geometry as g
    from mpdem_petsc.model.regions import Layout

    R = 0.005
    out = []
    Ne = max(1, (N - 1) // 5)
    fb = g.full(N, R)
    lay = Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(fb.mesh_start, fb.mesh_end, Ne), coupled=True)
    out.append(("full", lay, Sequences(N, R, [(fb.mesh_start, fb.mesh_end, Ne)], Ne, True)))
    pb_ = g.partial(N, R)
    lay = Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(pb_.mesh_start, pb_.mesh_end, 4), coupled=True,
                 hat_end=pb_.hat_end, tilde_end=pb_.tilde_end, fe_radius=0.05)
    out.append(("partial", lay, Sequences(N, R, [(pb_.mesh_start, pb_.mesh_end, 4)], 1, True)))
    if N >= 30:
        W = N - 13  # window + overlap spheres = N
        tot = 2 * N
        w = g.window(W, tot, R)
        lay = Layout(xp=g.string(w.particles, R), radius=R, nodes=w.nodes, coupled=True, hat_end=w.regions.hat_end,
                     tilde_end=w.regions.tilde_end, fe_radius=0.05)
        h = 4 * 2 * R
        segs = [("arange", w.regions.mesh_start, h, 2), (w.regions.tilde_end, w.regions.mesh_end, 2)]
        out.append(("window", lay, Sequences(w.particles, R, segs, 1, True)))
    lay = Layout(xp=g.string(N, R), radius=R, nodes=np.zeros(0), coupled=False, fix_last_particle=True)
    out.append(("string", lay, Sequences(N, R, [], None, True)))
    return out


def _contact_map(lay, perm):
    """The global code's ContactMap of a layout (serial DofMap; the oracle)."""
    from mpdem_petsc.model.regions import GHOST
    from mpdem_petsc.system.contactmap import build_contact_map
    from mpdem_petsc.system.dofmap import DofMap
    from mpdem_petsc.system.operators import Triplets, interpolation_triplets

    dm = DofMap(lay)
    assert np.array_equal(dm.perm, perm)
    G = interpolation_triplets(lay, roles=(GHOST,)) if dm.Ne else Triplets.empty()
    return build_contact_map(dm, dm.Np - 1, lay.contact_weights((0.65, 0.5, 0.5)), G)


def check_layout(nmax: int):
    from mpdem_petsc.system.dofmap import fe_dof_roles, spatial_order

    sizes = sorted({257, 1001, 4096 + 1, nmax} | set(range(11, 101))
                   | {int(v) for v in np.geomspace(101, nmax, 30)})
    sizes = [n for n in sizes if n <= nmax]
    checked, bad = 0, []
    ccheck, extra, echeck = [0], [0], [0]
    t = time.perf_counter()
    for N in sizes:
        for name, lay, seq in _layouts(N):
            if lay.n_elements != seq.Ne:
                bad.append((name, N, "Ne"))
                continue
            nD = 4 * lay.n_elements + 3 if lay.n_elements else 0
            role = fe_dof_roles(lay) if lay.n_elements else np.zeros(0, np.int64)
            hat = np.nonzero(role == 0)[0]
            if hat.size != seq.nZ or not np.array_equal(hat, np.arange(seq.nZ)):
                bad.append((name, N, "hat_dofs"))
                continue
            if lay.n_elements and not all(seq.node(k) == lay.nodes[k] for k in range(lay.nodes.size)):
                bad.append((name, N, "nodes"))
                continue
            perm = spatial_order(lay, nD, hat)
            cmap = _contact_map(lay, perm) if lay.n_particles > 1 else None
            order = np.empty_like(perm)
            order[perm] = np.arange(perm.size)
            for size in range(1, 5):
                for rank in range(size):
                    r0, r1 = ownership(seq.n, size, rank)
                    loc, a, b = seq.local_order(r0, r1)
                    checked += 1
                    if not np.array_equal(loc, order[r0:r1]):
                        bad.append((name, N, size, rank))
                    if cmap is not None:
                        own = (perm[cmap.row] >= r0) & (perm[cmap.row] < r1)
                        want = set(np.unique(cmap.contact[own]).tolist())
                        got = local_contacts(seq, lay, a, b)
                        ccheck[0] += 1
                    if lay.n_elements:
                        edofs = 4 * np.arange(lay.n_elements)[:, None] + np.arange(7)
                        own = ((perm[seq.oD + edofs] >= r0) & (perm[seq.oD + edofs] < r1)).any(axis=1)
                        zd = np.where(edofs < seq.nZ, edofs, 0)
                        zown = (perm[seq.oZ + zd] >= r0) & (perm[seq.oZ + zd] < r1) & (edofs < seq.nZ)
                        want_e = set(np.flatnonzero(own | zown.any(axis=1)).tolist())
                        echeck[0] += 1
                        if local_elements(seq, a, b) != want_e:
                            bad.append((name, N, size, rank, "elements"))
                        if got != want:
                            extra[0] += len(got - want)
                            if want - got:
                                bad.append((name, N, size, rank, "contacts missing", sorted(want - got)[:3]))
    dt = time.perf_counter() - t
    print(f"layout formulas: {checked} (layout, N, ranks, rank) cases, N in {sizes[0]}..{sizes[-1]}, "
          f"{len(bad)} mismatches {bad[:5]} ({dt:.1f} s); contact sets: {ccheck[0]} cases, "
          f"{extra[0]} contacts more than the global code's in total (ghosts on a node); element sets: "
          f"{echeck[0]} cases")
    return not bad


# ---------------------------------------------------------------------------------- projection
def check_projection(sizes=(10001, 100001)):
    """The L2 projection's M (field D̂) solved by CG instead of the replicated LU: iterations
    to 1e-14 with Jacobi and with block Jacobi (4 blocks, LU each: what 4 ranks' own rows
    would give), and the difference from the LU solution (a random right-hand side)."""
    from petsc4py import PETSc

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation

    for N in sizes:
        sim = Simulation(resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1), where="argument"))
        proj = sim.problems[0].projection
        M = proj.M
        b = M.createVecLeft()
        b.setRandom(PETSc.Random().create(comm=PETSc.COMM_SELF))
        x_lu = M.createVecRight()
        proj.ksp.solve(b, x_lu)
        out = []
        for pc, blocks in (("jacobi", 0), ("bjacobi", 4)):
            ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
            ksp.setOperators(M)
            ksp.setType("cg")
            ksp.getPC().setType(pc)
            if blocks:
                PETSc.Options().setValue("gaproj_pc_bjacobi_local_blocks", blocks)
                PETSc.Options().setValue("gaproj_sub_ksp_type", "preonly")
                PETSc.Options().setValue("gaproj_sub_pc_type", "lu")
                ksp.setOptionsPrefix("gaproj_")
                ksp.setFromOptions()
            ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=5000)
            ksp.setComputeEigenvalues(True)
            ksp.setUp()
            x = M.createVecRight()
            ksp.solve(b, x)
            ev = ksp.computeEigenvalues()
            x.axpy(-1.0, x_lu)
            out.append(f"{pc}{'(' + str(blocks) + ' blocks, LU)' if blocks else ''}: {ksp.getIterationNumber()} its, "
                       f"|x - x_LU|/|x_LU| = {x.norm() / x_lu.norm():.1e}, "
                       f"cond ≈ {abs(ev).max() / abs(ev).min():.1f}")
            ksp.destroy()
        print(f"projection M at N = {N} (nZ = {M.getSize()[0]}): " + "; ".join(out))
        sim.destroy()


# ---------------------------------------------------------------------------------- output
def _split_copy(src, dst_dir, stem, ranks, counts):
    """Rewrite the results file ``src`` as ``ranks`` piece files (each with its contiguous
    share of every per-entity axis, as a rank would write it) and a file ``stem``.h5 whose
    per-entity datasets are HDF5 virtual datasets over the pieces (relative file names);
    everything else (attributes, per-step arrays) is copied.  Returns the master's path."""
    import h5py

    master = os.path.join(dst_dir, stem + ".h5")
    pieces = [h5py.File(os.path.join(dst_dir, f"{stem}.r{r}.h5"), "w") for r in range(ranks)]
    with h5py.File(src, "r") as h, h5py.File(master, "w", libver="latest") as m:
        for k, v in h.attrs.items():
            m.attrs[k] = v

        def visit(name, obj):
            if isinstance(obj, h5py.Group):
                g = m.require_group(name)
                for k, v in obj.attrs.items():
                    g.attrs[k] = v
                return
            data = obj[()]
            axis = next((a for a, d in enumerate(obj.shape) if d in counts), None)
            if axis is None or obj.shape[axis] < ranks:
                m.create_dataset(name, data=data)
            else:
                n = obj.shape[axis]
                layout = h5py.VirtualLayout(shape=obj.shape, dtype=obj.dtype)
                for r in range(ranks):
                    a, b = ownership(n, ranks, r)
                    sl = [slice(None)] * obj.ndim
                    sl[axis] = slice(a, b)
                    part = data[tuple(sl)]
                    pieces[r].create_dataset(name, data=part)
                    layout[tuple(sl)] = h5py.VirtualSource(f"{stem}.r{r}.h5", name, shape=part.shape)
                m.create_virtual_dataset(name, layout)
            for k, v in obj.attrs.items():
                m[name].attrs[k] = v

        h.visititems(visit)
    for f in pieces:
        f.close()
    return master


def _same(a, b, path=""):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], f"{path}/{k}") for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


def check_vds(scene="fig9", N=None):
    """The current readers (`plot.static.read_results`, `io.results.read_parameters`, h5py)
    on a results file and on its per-rank pieces stitched by a virtual dataset, read from
    another working directory: the same arrays."""
    import tempfile

    import h5py

    from mpdem_petsc import solve
    from mpdem_petsc.io.results import read_parameters
    from mpdem_petsc.plot.static import read_results

    d = tempfile.mkdtemp(prefix="vds_")
    out = os.path.join(d, "one.h5")
    over = {} if N is None else dict(particles=N, elements=(N - 1) // 5, load_steps=2)
    res = solve(scene, output=out, **over)
    run = res.runs[0]
    counts = {run.Np, run.Np - 1, run.Ne, run.Ne + 1} - {0, -1}
    sub = os.path.join(d, "stitched")
    os.makedirs(sub)
    master = _split_copy(out, sub, "vds", 2, counts)
    here = os.getcwd()
    os.chdir(tempfile.gettempdir())  # the sources are found beside the master, not in the cwd
    try:
        a, b = read_results(out), read_results(master)
        with h5py.File(out) as h1, h5py.File(master) as h2:
            ok = _same(a, b) and read_parameters(h1) == read_parameters(h2)
            names = []
            h1.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
            ok = ok and all(np.array_equal(h1[n][()], h2[n][()]) for n in names)
            virtual = [n for n in names if h2[n].is_virtual]
    finally:
        os.chdir(here)
    print(f"VDS check ({scene}{'' if N is None else f', N = {N}'}): {len(names)} datasets, {len(virtual)} virtual "
          f"over 2 piece files, readers agree: {ok}; h5py {h5py.version.version}, HDF5 {h5py.version.hdf5_version}")
    return ok


def h5mpi(path: str, Np: int = 1000001, S: int = 2):
    """Parallel HDF5 smoke test (an h5py built with MPI, per-rank.md §5): every rank writes its
    slab of one (S, Np, 3) dataset collectively; prints the time and the library versions."""
    import h5py
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    r, nr = comm.Get_rank(), comm.Get_size()
    if not h5py.get_config().mpi:
        raise SystemExit(f"h5py {h5py.version.version} (HDF5 {h5py.version.hdf5_version}) has no MPI")
    a, b = ownership(Np, nr, r)
    data = np.arange(a, b, dtype=float)[None, :, None] * np.ones((S, 1, 3))
    t = time.perf_counter()
    with h5py.File(path, "w", driver="mpio", comm=comm) as f:
        ds = f.create_dataset("particles/q", (S, Np, 3), dtype="f8")
        with ds.collective:
            ds[:, a:b, :] = data
    comm.Barrier()
    if r == 0:
        print(f"h5py {h5py.version.version}, HDF5 {h5py.version.hdf5_version}: {nr} ranks wrote ({S}, {Np}, 3) "
              f"collectively in {time.perf_counter() - t:.2f} s")


if __name__ == "__main__":
    cmd = sys.argv[1] if len(sys.argv) > 1 else "layout"
    if cmd == "inventory":
        N = int(float(sys.argv[2]))
        dyn = int(sys.argv[sys.argv.index("--dynamic") + 1]) if "--dynamic" in sys.argv else 0
        inventory(N, dyn, "--no-trace" not in sys.argv)
    elif cmd == "h5mpi":
        h5mpi(sys.argv[2], *(int(float(a)) for a in sys.argv[3:4]))
    elif cmd == "projection":
        check_projection(tuple(int(float(a)) for a in sys.argv[2:]) or (10001, 100001))
    elif cmd == "vds":
        sys.exit(0 if check_vds(*(sys.argv[2:3] or ["fig9"]),
                                *([int(float(sys.argv[3]))] if len(sys.argv) > 3 else [])) else 1)
    elif cmd in ("print", "markdown"):
        if os.path.exists(sys.argv[2]):
            with open(sys.argv[2]) as f:
                allr = json.load(f)
        else:  # the per-rank files of a run that did not finish
            allr = []
            while os.path.exists(f"{sys.argv[2]}.rank{len(allr)}"):
                with open(f"{sys.argv[2]}.rank{len(allr)}") as f:
                    allr.append(json.load(f))
            for r in allr:
                r.setdefault("setup_s", float("nan"))
        if cmd == "markdown":
            markdown(allr, *sys.argv[3:4])
        else:
            print_inventory(allr)
            summary(allr)
    else:
        sys.exit(0 if check_layout(int(float(sys.argv[2])) if len(sys.argv) > 2 else 10**4) else 1)
