"""What each rank holds (issue 22, item 2): run under ``mpiexec -n R``, prints one JSON line on
rank 0 with, per rank and per phase, every array of global length the rank holds.

The walk is this file's own (it shares nothing with the package but the objects it walks): it
follows the attributes, dicts, lists and tuples of the package's objects from the `Simulation`
and its results, lists every numpy array and every sequential PETSc Vec/Mat/LU factor, and calls
one *global* when one of its dimensions equals a global count of the scene (Np, Nc, Ne, n, ...:
docs/design/per-rank.md §1).  Each global array is put under the *holder* of the first rule in
`HOLDERS` its path matches (the rows of per-rank.md §1); a path no rule matches is its own holder,
so a new global array shows up by name.

    mpiexec -n 2 python tests/rank_walk.py N [--dynamic STEPS]
"""

from __future__ import annotations

import json
import re
import sys

import numpy as np

#: (holder, regular expression on the walk's path), first match wins
HOLDERS = (
    ("layout", r"\.layout\b"),
    ("dofmap", r"\.dofmap\b|\.perm\b|\._perm\b"),
    ("contact map", r"\.contact_map\b|\.cmap\b"),
    ("projection", r"\.projection\b"),
    ("element operators", r"\.K_blocks\b|\._K_global\b|\.difference_rows\b|\.G_ghost\b"),
    ("base state and load", r"\.state\.|\.b$|\.load_vec\b"),
    ("dynamics", r"\.mass\b|\.energies\b|\.recorder\b|\.integrator\b|\.frames\b|\._prev\b|\.x_base\b"
                 r"|^<(monitor_step|_store)>"),
    ("static results", r"^results\.|\.steps\b|\._frozen\b|\.stepper\b"),
)


def global_counts(pb) -> dict:
    dm = pb.dofmap
    c = {"Np": dm.Np, "Nc": pb.Nc, "Ne": dm.Ne, "Ne+1": dm.Ne + 1, "3Np": dm.nP, "nD": dm.nD, "nZ": dm.nZ,
         "n": dm.n, "6Nc": 6 * pb.Nc, "2Ne+1": 2 * dm.Ne + 1, "Np+1": dm.Np + 1, "nP+nD": dm.nP + dm.nD,
         "nP+nZ": dm.nP + dm.nZ}
    cmap = getattr(pb, "__dict__", {}).get("contact_map")
    if cmap is not None:
        c["T (contact entries)"] = cmap.row.size
    return {k: int(v) for k, v in c.items() if v > 64}


def walk(roots: dict):
    """(path, object) of every ndarray and PETSc object reachable from ``roots``."""
    from petsc4py import PETSc

    seen: set[int] = set()
    out = []

    def rec(obj, path, depth):
        if depth > 16 or id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, PETSc.Object):
            if obj.handle:
                out.append((path, obj))
            return
        if isinstance(obj, np.ndarray):
            if obj.dtype != object:
                out.append((path, obj))
            return
        if isinstance(obj, (str, bytes, int, float, complex, bool, type(None), type)):
            return
        if isinstance(obj, dict):
            for k, v in list(obj.items()):
                rec(v, f"{path}[{k!r}]" if isinstance(k, str) else f"{path}[*]", depth + 1)
            return
        if isinstance(obj, (list, tuple, set, frozenset)):
            for v in list(obj):
                rec(v, f"{path}[*]", depth + 1)
            return
        if not (type(obj).__module__ or "").startswith("mpdem_petsc"):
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


def _shape(o):
    """The local shape of an array, or of a *sequential* PETSc object (None: distributed)."""
    from petsc4py import PETSc

    if isinstance(o, np.ndarray):
        return o.shape
    try:
        if o.getComm().getSize() > 1:
            return None
        if isinstance(o, PETSc.KSP):
            pc = o.getPC()
            if pc.getType() in ("lu", "cholesky") and pc.getFactorMatrix().handle:
                return pc.getFactorMatrix().getLocalSize()
            return None
        if isinstance(o, PETSc.Vec):
            return (o.getLocalSize(),)
        if isinstance(o, PETSc.Mat):
            return o.getLocalSize()
    except PETSc.Error:
        return None
    return None


def holder(path: str) -> str:
    for name, pattern in HOLDERS:
        if re.search(pattern, path):
            return name
    return re.sub(r"\[\*\](\[\*\])*", "[*]", path)


def globals_held(roots, counts) -> dict:
    """{holder: sorted list of 'path shape=count'} of the arrays of global length."""
    values = set(counts.values())
    name_of = {v: k for k, v in counts.items()}
    found: dict = {}
    for path, o in walk(roots):
        shape = _shape(o)
        if not shape:
            continue
        hit = [d for d in shape if d in values]
        if hit:
            short = re.sub(r"(\[\*\])+", "[*]", path)
            found.setdefault(holder(path), set()).add(f"{short} {name_of[hit[0]]}")
    return {k: sorted(v) for k, v in found.items()}


def stack_roots() -> dict:
    """The locals of the package's frames on the stack (what a run in progress holds)."""
    roots, f = {}, sys._getframe(1)
    while f is not None:
        if "mpdem_petsc" in f.f_code.co_filename:
            for k, v in f.f_locals.items():
                roots[f"<{f.f_code.co_name}>.{k}"] = v
        f = f.f_back
    return roots


def main(argv):
    import warnings

    from mpi4py import MPI

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation

    N = int(argv[0])
    dyn = int(argv[argv.index("--dynamic") + 1]) if "--dynamic" in argv else 0
    warnings.simplefilter("ignore")  # the dynamic preset's note on the printed moment law
    comm = MPI.COMM_WORLD
    over = dict(particles=N, elements=(N - 1) // 5, load_steps=1)
    report = {}
    sim = Simulation(resolve("full", over, where="argument"))
    pb = sim.problems[0]
    counts = global_counts(pb)
    report["setup"] = globals_held({"sim": sim}, counts)
    res = sim.solve(write=False)
    report["static"] = globals_held({"sim": sim, "results": res}, counts)
    sim.destroy()
    if dyn:
        sim = Simulation(resolve("full", dict(over, dynamics=True), where="argument"), petsc={"ts_max_steps": dyn})
        frames = []

        def on_frame(results):  # the second frame: after one step, the integrator on the stack
            frames.append(1)
            if len(frames) == 2:
                report["dynamic"] = globals_held({"sim": sim, "results": results, **stack_roots()}, counts)

        sim.solve(write=False, on_step=on_frame)
        sim.destroy()
    allr = comm.gather(report, root=0)
    if comm.Get_rank() == 0:
        print(json.dumps({"ranks": comm.Get_size(), "counts": counts, "per_rank": allr}))


if __name__ == "__main__":
    sys.path.insert(0, __import__("os").path.dirname(__import__("os").path.dirname(__import__("os").path.abspath(__file__))))
    main(sys.argv[1:])
