"""The set-up per rank (issue 22 item 2, per-rank.md §6 step 5): the `mpdemSetup` event and the
peak RSS of each rank at the end of the set-up, for two source trees interleaved in one sitting.

    python bench/setup_ranks.py --trees BEFORE_TREE AFTER_TREE --sizes 100001 --ranks 1 2 --repeats 3

Each run is ``mpiexec -n R python bench/setup_ranks.py --child N`` with PYTHONPATH = the tree: a
`Simulation` of the full overlap (N particles, (N - 1)/5 elements, one load step) is built and
nothing solved; each rank reports the event's time (`PETSc.Log.Event("mpdemSetup")`), its
the CPU seconds of the process over the set-up (`time.process_time`: on a loaded machine
the wall time of a rank waits for a core, its CPU time does not), its VmHWM (the kernel's
peak RSS of the process so far) and VmRSS before the set-up.  The 10⁶ runs
hold /tmp/big.lock.  Prints one JSON line per run and a table of medians.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys

HERE = os.path.abspath(__file__)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def _vm(key: str) -> float:
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith(key):
                return int(ln.split()[1]) / 1024.0
    return float("nan")


def child(N: int):
    import petsc4py

    petsc4py.init([])
    from petsc4py import PETSc

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation

    import time

    PETSc.Log.begin()
    before = _vm("VmRSS")
    cpu0 = time.process_time()
    sim = Simulation(resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1, quiet=True),
                             where="argument"), options_prefix="")
    t = PETSc.Log.Event("mpdemSetup").getPerfInfo()["time"]
    cpu = time.process_time() - cpu0
    hwm = _vm("VmHWM")
    comm = PETSc.COMM_WORLD.tompi4py()
    got = comm.gather(dict(rank=comm.rank, setup=t, cpu=cpu, hwm=hwm, rss_before=before), root=0)
    if comm.rank == 0:
        print("CHILD", json.dumps(got), flush=True)
    sim.destroy() if hasattr(sim, "destroy") else None


def run(tree: str, N: int, ranks: int) -> dict:
    cmd = [sys.executable, HERE, "--child", str(N)]
    if ranks > 1:
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks)] + cmd
    if N > 200000:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    env = dict(ENV, PYTHONPATH=tree)
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("CHILD ")), None)
    if line is None:
        return dict(tree=tree, N=N, ranks=ranks, ok=False, error=p.stderr[-500:])
    per = json.loads(line[6:])
    return dict(tree=tree, N=N, ranks=ranks, ok=True, setup=max(r["setup"] for r in per),
                cpu=[r["cpu"] for r in per],
                hwm=[r["hwm"] for r in per], rss_before=[r["rss_before"] for r in per], loadavg=os.getloadavg()[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", type=int)
    ap.add_argument("--trees", nargs="+", default=[os.path.dirname(os.path.dirname(HERE))])
    ap.add_argument("--sizes", nargs="+", type=int, default=[100001])
    ap.add_argument("--ranks", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.child)
    rows = []
    for N in a.sizes:
        for _ in range(a.repeats):
            for R in a.ranks:
                for tree in a.trees:  # interleaved
                    r = run(tree, N, R)
                    print(json.dumps(r), flush=True)
                    rows.append(r)
    print("| tree | N | ranks | mpdemSetup [s] (runs) | set-up CPU per rank [s] (median per rank) | "
          "peak RSS per rank at the end of the set-up [MB] (median per rank) |")
    print("|---|---:|---:|---|---|---|")
    for N in a.sizes:
        for R in a.ranks:
            for tree in a.trees:
                rs = [r for r in rows if r["tree"] == tree and r["N"] == N and r["ranks"] == R and r["ok"]]
                if not rs:
                    continue
                t = [r["setup"] for r in rs]
                hw = [statistics.median(r["hwm"][k] for r in rs) for k in range(R)]
                cp = [statistics.median(r["cpu"][k] for r in rs) for k in range(R)]
                print(f"| {tree} | {N} | {R} | {statistics.median(t):.3g} ({', '.join(f'{x:.3g}' for x in t)}) | "
                      f"{', '.join(f'{c:.3g}' for c in cp)} | {', '.join(f'{h:.0f}' for h in hw)} |")


if __name__ == "__main__":
    main()
