"""The factorization kernel of the parallel solve alone, two at once and the whole matrix
(bench part p's kernel ceiling).

    mpiexec -n 2 python bench/spike_kernel.py dump DIR N   each rank writes its local matrix M_p,
                                                          rank 0 the whole Jacobian, to DIR
    python bench/spike_kernel.py time FILE                 prints "KERNEL {json}": the numeric
                                                          refactorization and one solve [s]
"""

import json
import os
import sys
import time

import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402


def dump(d, N):
    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation
    from mpdem_petsc.la.spike import SpikePC

    sim = Simulation(resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1, quiet=True,
                                          allow_large_deformation=True)), options_prefix="kernel_")
    sim.solve(write=False)
    J = sim.solvers[0].J
    pc = PETSc.PC().create(J.getComm())
    pc.setType("python")
    ctx = SpikePC()
    pc.setPythonContext(ctx)
    pc.setOperators(J)
    pc.setUp()
    rank = J.getComm().getRank()
    v = PETSc.Viewer().createBinary(os.path.join(d, f"M{rank}.bin"), "w", comm=PETSc.COMM_SELF)
    ctx.M.view(v)
    v.destroy()
    iset = PETSc.IS().createStride(J.getSize()[0], 0, 1, comm=PETSc.COMM_SELF)
    A = J.createSubMatrices(iset, iset)[0]
    if rank == 0:
        v = PETSc.Viewer().createBinary(os.path.join(d, "A.bin"), "w", comm=PETSc.COMM_SELF)
        A.view(v)
        v.destroy()
    pc.destroy()
    sim.destroy()


def timing(path, repeat=4):
    v = PETSc.Viewer().createBinary(path, "r", comm=PETSc.COMM_SELF)
    M = PETSc.Mat().create(PETSc.COMM_SELF)
    M.setType("aij")
    M.load(v)
    lu = PETSc.PC().create(PETSc.COMM_SELF)
    lu.setType("lu")
    lu.setFactorOrdering("natural")
    lu.setOperators(M)
    lu.setUp()
    num = []
    for _ in range(repeat):
        M.assemble()
        t = time.perf_counter()
        lu.setUp()
        num.append(time.perf_counter() - t)
    b, x = M.createVecs()
    b.set(1.0)
    t = time.perf_counter()
    for _ in range(repeat):
        lu.apply(b, x)
    print("KERNEL" + json.dumps(dict(numeric=min(num), solve=(time.perf_counter() - t) / repeat)))


if __name__ == "__main__":
    if sys.argv[1] == "dump":
        dump(sys.argv[2], int(sys.argv[3]))
    else:
        timing(sys.argv[2])
