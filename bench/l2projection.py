"""The L2 projection's per-rank memory and time (issue 22, per-rank step 6; bench/PARALLEL.md part t).

    mpiexec -n 2 python bench/l2projection.py N CALLS [PETSc options]   # one JSON line (rank 0)
    python bench/l2projection.py sitting N REPS BEFORE_TREE AFTER_TREE   # interleaved: RAW line + table
    python bench/l2projection.py table FILE ...     # the tables of saved RAW lines (bench/l2projection.json)

Full overlap, N particles, (N - 1)/5 elements.  The layout and the dof map are built as the
problem builds them; then, per rank, `system.projection.L2Projection` alone is measured:

* set-up: the wall time of the constructor (N, M assembled, the KSP set up: M's LU, or the
  block Jacobi LU blocks), without tracemalloc;
* numpy memory of the set-up: tracemalloc's peak above the constructor's entry and what it
  keeps once `forget_triplets` has dropped the cached triplets, as the problem does after
  building L (a second construction, traced).  On several ranks L's set-up still makes the
  whole triplets of N and M once, on demand (`N_triplets`, `M_triplets`: step 5 of
  docs/design/per-rank.md replaces that): a transient of the problem's set-up outside this
  count (before, the constructor made them);
* PETSc memory: 12 bytes a stored nonzero (8 value + 4 column index) plus 4 bytes a row, of
  N, M and every LU factor the rank holds (PETSc does not track the bytes itself in this
  build; a serial AIJ made on numpy arrays is counted as numpy memory);
* a call: the median wall and CPU time of ``project(q)`` and ``apply_BT(g)`` (whole numpy
  vectors in and out on every rank, as the callers use them) over ``calls`` calls.

It runs against either tree (``PYTHONPATH``): before issue 22's step 6 the constructor takes no
dof map and every rank factors the whole M on COMM_SELF; after it N and M are distributed.
"""

from __future__ import annotations

import inspect
import json
import sys
import time
import tracemalloc

import numpy as np


def petsc_bytes(A) -> float:
    """PETSc's own storage of A on this rank: an MPIAIJ's copy of its local rows (their CSR:
    MatInfo counts an MPIAIJ's nonzeros twice in this build), a factor's nonzeros; 0 for a
    SeqAIJ made on numpy arrays (those are numpy memory, in tracemalloc's count)."""
    if A.getType() == "mpiaij":
        return 12.0 * A.getValuesCSR()[1].size + 4.0 * A.getLocalSize()[0]
    nz = A.getInfo()["nz_allocated"]
    return 12.0 * nz + 4.0 * A.getLocalSize()[0] if nz else 0.0


def factors(proj) -> list:
    pc = proj.ksp.getPC()
    if pc.getType() == "lu":
        return [pc.getFactorMatrix()]
    if pc.getType() == "bjacobi":
        return [s.getPC().getFactorMatrix() for s in pc.getBJacobiSubKSP() if s.getPC().getType() == "lu"]
    return []


def build(lay, dm):
    from mpdem_petsc.system.projection import L2Projection

    kw = {"dofmap": dm} if "dofmap" in inspect.signature(L2Projection).parameters else {}
    proj = L2Projection(lay, dm.fe_role, options_prefix="proj_", **kw)
    proj.forget_triplets()  # as the problem does once its L is built
    return proj


def main(N: int, calls: int):
    import petsc4py

    petsc4py.init(sys.argv[:1] + sys.argv[3:])  # PETSc options after N and calls
    from mpi4py import MPI
    from petsc4py import PETSc

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.scene.runs import build_runs
    from mpdem_petsc.system.dofmap import DofMap

    comm = MPI.COMM_WORLD
    p = resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1, quiet=True), where="argument")
    lay = build_runs(p)[0].layout
    dm = DofMap(lay, PETSc.COMM_WORLD)
    comm.Barrier()
    t0, c0 = time.perf_counter(), time.process_time()
    proj = build(lay, dm)
    setup, setup_cpu = time.perf_counter() - t0, time.process_time() - c0
    mats = {"N": petsc_bytes(proj.N), "M": petsc_bytes(proj.M),
            "LU factors": sum(petsc_bytes(F) for F in factors(proj))}
    rng = np.random.default_rng(1)
    q, g = rng.standard_normal(dm.nP), rng.standard_normal(dm.nZ)
    tp, ta = [], []
    for _ in range(calls):
        for f, x, out in ((proj.project, q, tp), (proj.apply_BT, g, ta)):
            comm.Barrier()
            t0, c0 = time.perf_counter(), time.process_time()
            f(x)
            out.append((time.perf_counter() - t0, time.process_time() - c0))
    tp, ta = np.median(tp, axis=0), np.median(ta, axis=0)
    its = proj.ksp.getIterationNumber()
    kind = f"{proj.ksp.getType()}/{proj.ksp.getPC().getType()}"
    proj.destroy()
    comm.Barrier()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    proj = build(lay, dm)
    kept, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    proj.destroy()
    row = {"rank": comm.rank, "solver": kind, "iterations": its, "setup_s": setup, "setup_cpu_s": setup_cpu,
           "project_s": float(tp[0]), "project_cpu_s": float(tp[1]),
           "apply_BT_s": float(ta[0]), "apply_BT_cpu_s": float(ta[1]),
           "numpy_peak_MB": (peak - base) / 1e6, "numpy_kept_MB": (kept - base) / 1e6,
           "petsc_MB": {k: v / 1e6 for k, v in mats.items()}}
    rows = comm.gather(row, root=0)
    if comm.rank == 0:
        print("JSON " + json.dumps({"N": N, "ranks": comm.size, "rows": rows}), flush=True)


KEYS = ("setup_s", "setup_cpu_s", "project_s", "project_cpu_s", "apply_BT_s", "apply_BT_cpu_s")


def per_rank_MB(row) -> float:
    return row["numpy_kept_MB"] + sum(row["petsc_MB"].values())


def sitting(N: int, reps: int, before: str, after: str, ranks: int = 2, calls: int = 7) -> dict:
    """``reps`` interleaved launches of each tree (PYTHONPATH ``before``, ``after``) in one
    sitting: the raw rows of every launch, printed as one JSON line (``RAW ...``) and returned."""
    import os
    import subprocess

    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    load0 = os.getloadavg()
    got = {"before": [], "after": []}
    for _ in range(reps):
        for name, tree in (("before", before), ("after", after)):
            p = subprocess.run(["mpiexec", "-n", str(ranks), sys.executable, __file__, str(N), str(calls)],
                               env=dict(env, PYTHONPATH=tree), capture_output=True, text=True, check=True)
            got[name].append(json.loads(next(ln for ln in p.stdout.splitlines() if ln.startswith("JSON "))[5:]))
    raw = {"N": N, "ranks": ranks, "load": [load0, os.getloadavg()], **got}
    print("RAW " + json.dumps(raw), flush=True)
    return raw


def medians(raw) -> dict:
    """Per tree, the median over the launches of the worst rank's figure."""
    med = {}
    for name in ("before", "after"):
        runs = raw[name]

        def worst(f):
            return float(np.median([max(f(r) for r in run["rows"]) for run in runs]))

        med[name] = {k: worst(lambda r, k=k: r[k]) for k in KEYS}
        med[name]["MB"] = worst(per_rank_MB)
        med[name]["peak"] = worst(lambda r: r["numpy_peak_MB"])
        for part in ("N", "M", "LU factors"):
            med[name][part] = worst(lambda r, part=part: r["petsc_MB"][part])
        med[name]["numpy"] = worst(lambda r: r["numpy_kept_MB"])
        med[name]["solver"] = runs[0]["rows"][0]["solver"]
        med[name]["its"] = runs[0]["rows"][0]["iterations"]
    return med


def table(raw) -> list[str]:
    """The markdown table of one sitting (medians, after / before)."""
    med = medians(raw)
    b, a = med["before"], med["after"]
    out = [f"| {raw['N']} particles, {raw['ranks']} ranks | before ({b['solver']}) | "
           f"after ({a['solver']}, {a['its']} iterations) | after / before |", "|---|---:|---:|---:|"]
    rows = [("**held per rank** [MB]: numpy kept + PETSc", "MB", 1.0, "{:.2f}"),
            ("  numpy kept (N, M on numpy arrays; index maps) [MB]", "numpy", 1.0, "{:.2f}"),
            ("  PETSc N / M (MPIAIJ copies) [MB]", None, 1.0, None),
            ("  LU factor(s) of M [MB]", "LU factors", 1.0, "{:.2f}"),
            ("set-up: numpy peak per rank [MB]", "peak", 1.0, "{:.1f}")]
    rows += [(f"{k.replace('_cpu_s', ', CPU').replace('_s', ', wall').replace('setup', 'set-up')} [ms]", k, 1e3,
              "{:.1f}" if k.startswith("setup") else "{:.2f}") for k in KEYS]
    for label, k, f, fmt in rows:
        if k is None:
            out.append(f"| {label} | {b['N']:.2f} / {b['M']:.2f} | {a['N']:.2f} / {a['M']:.2f} | |")
            continue
        x, y = b[k] * f, a[k] * f
        out.append(f"| {label} | {fmt.format(x)} | {fmt.format(y)} | {y / x:.2f} |" if x else
                   f"| {label} | {fmt.format(x)} | {fmt.format(y)} | |")
    lo, hi = raw["load"]
    out.append(f"| (load average of the machine, start / end) | | | {lo[0]:.1f} / {hi[0]:.1f} |")
    return out


if __name__ == "__main__":
    if sys.argv[1] == "sitting":
        print("\n".join(table(sitting(int(float(sys.argv[2])), int(sys.argv[3]), sys.argv[4], sys.argv[5]))))
    elif sys.argv[1] == "table":
        for path in sys.argv[2:]:
            for line in open(path):  # RAW lines of a sitting's output, or bench/l2projection.json's lines
                if line.strip():
                    print("\n".join(table(json.loads(line.removeprefix("RAW ")))) + "\n")
    else:
        main(int(float(sys.argv[1])), int(sys.argv[2]))
