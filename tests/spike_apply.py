"""One application of the substructured direct solve against a serial LU (run under mpiexec
by tests/la/test_spike.py): ``python spike_apply.py SCENE PARTICLES``, JSON on rank 0's stdout.

The Jacobian is the one of the scene's converged first load step; the right-hand side is
random (seeded, the same on every rank count).  Reported: the normwise backward error
‖Jx − b‖∞ / (‖J‖∞‖x‖∞ + ‖b‖∞) of the PC's x and of the serial natural-order LU's, their
relative difference, the number of shifted pivots over all ranks, the fallback reason.
"""

import json
import sys

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.la.spike import SpikePC


def main(scene, N):
    kw = dict(particles=N, load_steps=1, quiet=True)
    if scene == "full":
        kw["elements"] = (N - 1) // 5
    sim = Simulation(resolve(scene, kw), options_prefix="spike_check_")
    sim.solve(write=False)
    J = sim.solvers[0].J
    comm = J.getComm()
    n = J.getSize()[0]
    r0, r1 = J.getOwnershipRange()
    b_full = np.random.default_rng(7).standard_normal(n)
    b = J.createVecLeft()
    b.setArray(b_full[r0:r1])
    x = J.createVecRight()
    ksp = PETSc.KSP().create(comm)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("python")
    ctx = SpikePC()
    pc.setPythonContext(ctx)
    ksp.setOperators(J)
    ksp.solve(b, x)
    # the serial reference: the whole matrix on every rank, natural-order LU
    iset = PETSc.IS().createStride(n, 0, 1, comm=PETSc.COMM_SELF)
    A = J.createSubMatrices(iset, iset)[0]
    lu = PETSc.PC().create(PETSc.COMM_SELF)
    lu.setType("lu")
    lu.setFactorOrdering("natural")
    lu.setOperators(A)
    bs, xs = A.createVecLeft(), A.createVecRight()
    bs.setArray(b_full)
    lu.apply(bs, xs)
    x_ref = xs.getArray().copy()
    x_all = np.concatenate(comm.tompi4py().allgather(x.getArray().copy()))
    ai, aj, av = A.getValuesCSR()
    norm_A = np.max(np.add.reduceat(np.abs(av), ai[:-1]))

    def backward(v):
        Xv = A.createVecRight()
        Xv.setArray(v)
        R = A.createVecLeft()
        A.mult(Xv, R)
        return float(np.max(np.abs(R.getArray() - b_full)) / (norm_A * np.max(np.abs(v)) + np.max(np.abs(b_full))))

    shifts = comm.tompi4py().allreduce(len(ctx.shifts))
    out = dict(backward=backward(x_all), backward_lu=backward(x_ref), shifts=shifts, reason=ctx.reason,
               difference=float(np.max(np.abs(x_all - x_ref)) / np.max(np.abs(x_ref))))
    if comm.getRank() == 0:
        print("SPIKE" + json.dumps(out))
    ksp.destroy()
    sim.destroy()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
