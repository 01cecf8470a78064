"""Which phase holds a rank's peak memory (issue 22's memory targets): the peak resident set of
each phase of a full-overlap run, per rank, measured by the kernel.

    python bench/memory_phases.py --sizes 1000001 --ranks 1 2 4        (and --weak 2000001:2)

Each run is ``[mpiexec -n R] python bench/memory_phases.py --child N`` (10⁶ and more under
``flock /tmp/big.lock``): the full overlap with N particles, (N - 1)/5 elements and one load step,
through the Python API in three phases — the set-up (`Simulation`), the solve (`Simulation.solve`
without writing) and the output (`simulation.write_output`).  Before each phase the process's
peak RSS is reset (``echo 5 > /proc/self/clear_refs``, Linux ≥ 4.0), after it VmHWM is the
phase's own peak and VmRSS what the phase leaves; so "transient" = peak − what the phase started
with, "kept" = what it leaves − what it started with.  Also per rank: the nonzeros of the
Jacobian's rows the rank owns and of its direct solver's factor(s) (`MatGetInfo` of the factored
matrices the PC holds: PETSc's LU in serial; SpikePC's local factor on several ranks), whose
bytes (12 a nonzero: a double and an int) are the part of the solve's peak the factorization
explains.  Prints one JSON line per run (``RUN {...}``) and a table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

HERE = os.path.abspath(__file__)
ROOT = os.path.dirname(os.path.dirname(HERE))
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
MB = 1024.0


def _status(key: str) -> float:
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith(key):
                return int(ln.split()[1]) / MB
    raise RuntimeError(f"/proc/self/status has no {key}")


def _reset_peak() -> None:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


class Phases:
    """The peak and the kept RSS of each phase, in MB."""

    def __init__(self):
        self.rows = {}

    def run(self, name, fn):
        start = _status("VmRSS")
        _reset_peak()
        out = fn()
        self.rows[name] = dict(start=start, peak=_status("VmHWM"), end=_status("VmRSS"))
        return out


def _factor_nonzeros(solver) -> dict:
    """Nonzeros of the Jacobian's owned rows and of the factors the static KSP's PC holds."""
    from petsc4py import PETSc

    snes = solver.snes
    J = snes.getJacobian()[0]
    out = dict(jacobian=int(J.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]))
    pc = snes.getKSP().getPC()
    if pc.getType() == "python":  # SpikePC: its local factorization (a PC of PETSc's LU), or its fallback's
        ctx = pc.getPythonContext()
        lu = ctx.lu if ctx.lu is not None else getattr(ctx.fallback, "lu", None)
        pc = lu
    out["factor"] = int(pc.getFactorMatrix().getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]) if pc else None
    return out


def child(N: int, out: str):
    import petsc4py

    petsc4py.init([])
    from petsc4py import PETSc

    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation, write_output

    comm = PETSc.COMM_WORLD.tompi4py()
    params = resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1, quiet=True,
                                  allow_large_deformation=True, output=out), where="argument")
    ph = Phases()
    start = _status("VmRSS")
    sim = ph.run("setup", lambda: Simulation(params, options_prefix=""))
    results = ph.run("solve", lambda: sim.solve(write=False))
    if results.error is not None:
        raise SystemExit(f"the run failed: {results.error}")
    nz = _factor_nonzeros(sim.solvers[0])
    ph.run("output", lambda: write_output(results))
    row = dict(rank=comm.rank, start=start, phases=ph.rows, nonzeros=nz, hwm=_status("VmHWM"))
    got = comm.gather(row, root=0)
    if comm.rank == 0:
        print("CHILD " + json.dumps(got), flush=True)
    sim.destroy()


def run(N: int, ranks: int) -> dict:
    tmp = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"memphase_{os.getpid()}_{N}_{ranks}.h5")
    cmd = [sys.executable, HERE, "--child", str(N), "--out", tmp]
    if ranks > 1:
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks)] + cmd
    if N > 200000:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    for f in os.listdir(os.path.dirname(tmp)):
        if f.startswith(os.path.basename(tmp)[:-3]):
            os.remove(os.path.join(os.path.dirname(tmp), f))
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("CHILD ")), None)
    if line is None:
        return dict(N=N, ranks=ranks, ok=False, error=(p.stderr or p.stdout)[-800:])
    return dict(N=N, ranks=ranks, ok=True, per_rank=json.loads(line[6:]))


def table(rows) -> list[str]:
    out = ["| N | ranks | rank | at start [MB] | set-up: peak / kept [MB] | solve: peak / kept [MB] | "
           "output: peak [MB] | Jacobian nonzeros (owned rows) | factor nonzeros | factor [MB] |",
           "|---:|---:|---:|---:|---|---|---:|---:|---:|---:|"]
    for r in rows:
        if not r["ok"]:
            out.append(f"| {r['N']} | {r['ranks']} | – | failed: {r['error'][-120:]!r} |")
            continue
        for k in r["per_rank"]:
            p, nz = k["phases"], k["nonzeros"]
            f = nz.get("factor")
            out.append(f"| {r['N']} | {r['ranks']} | {k['rank']} | {k['start']:.0f} | "
                       f"{p['setup']['peak']:.0f} / {p['setup']['end']:.0f} | {p['solve']['peak']:.0f} / "
                       f"{p['solve']['end']:.0f} | {p['output']['peak']:.0f} | {nz['jacobian']} | "
                       f"{f if f is not None else '–'} | {12 * f / MB**2 if f else float('nan'):.0f} |")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", type=int)
    ap.add_argument("--out", default="")
    ap.add_argument("--sizes", nargs="*", type=int, default=[1000001])
    ap.add_argument("--ranks", nargs="*", type=int, default=[1, 2, 4])
    ap.add_argument("--weak", nargs="*", default=["2000001:2"], help="N:ranks runs")
    ap.add_argument("--json", default="", help="append the runs to this JSON-lines file")
    a = ap.parse_args(argv)
    if a.child:
        return child(a.child, a.out)
    plan = [(N, R) for N in a.sizes for R in a.ranks] + [tuple(map(int, w.split(":"))) for w in a.weak]
    rows = []
    for N, R in plan:
        r = run(N, R)
        print("RUN " + json.dumps(r), flush=True)
        rows.append(r)
        if a.json:
            with open(a.json, "a") as f:
                f.write(json.dumps(r) + "\n")
    print("\n".join(table(rows)))


if __name__ == "__main__":
    main()
