"""One application of the substructured direct solve against a serial LU (run under mpiexec
by tests/la/test_spike.py): ``python spike_apply.py SCENE PARTICLES [SCENE PARTICLES ...]``, one
JSON line per case on rank 0's stdout (one launch per rank count for all its cases).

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

    rows = np.repeat(np.arange(n), np.diff(ai))

    def residual_ld(v):  # b − A v with products and sums in extended precision
        prod = av.astype(np.longdouble) * np.asarray(v, dtype=np.longdouble)[aj]
        return b_full - np.bincount(rows, weights=prod.astype(np.float64), minlength=n) \
            - np.bincount(rows, weights=(prod - prod.astype(np.float64)).astype(np.float64), minlength=n)

    x_exact = x_ref.copy()  # iterative refinement of the serial LU's answer: exact to round-off
    for _ in range(3):
        bs.setArray(residual_ld(x_exact))
        lu.apply(bs, xs)
        x_exact = x_exact + xs.getArray()
    scale = np.max(np.abs(x_exact))
    shifts = comm.tompi4py().allreduce(len(ctx.shifts))
    out = dict(backward=backward(x_all), backward_lu=backward(x_ref), shifts=shifts, reason=ctx.reason,
               difference=float(np.max(np.abs(x_all - x_ref)) / np.max(np.abs(x_ref))),
               error=float(np.max(np.abs(x_all - x_exact)) / scale),
               error_lu=float(np.max(np.abs(x_ref - x_exact)) / scale))
    out.update(residual=float(np.max(np.abs(residual_ld(x_all))) / np.max(np.abs(b_full))))
    if ctx.sub is not None:  # the structure the PC chose, for the test to check independently
        sub = ctx.sub
        per_rank = comm.tompi4py().gather((sub.nG, len(ctx.shifts), ctx.tidx.size, ctx.S.stored), root=0)
        out.update(separators=[s.tolist() for s in sub.seps], ranges=[int(r) for r in J.getOwnershipRanges()],
                   trailing=[q[0] for q in per_rank or []], rank_shifts=[q[1] for q in per_rank or []],
                   message=[q[2] for q in per_rank or []], stored=[q[3] for q in per_rank or []])
    if comm.getRank() == 0:
        # the Jacobian's edges across each rank boundary b (read from the whole matrix's pattern):
        # (i, j) with i < b ≤ j, from a nonzero at (i, j) or (j, i)
        lo, hi = np.minimum(rows, aj), np.maximum(rows, aj)
        out["cross_edges"] = [np.unique(np.stack([lo, hi], 1)[(lo < b) & (hi >= b)], axis=0).tolist()
                              for b in J.getOwnershipRanges()[1:-1]]
        print("SPIKE" + json.dumps(out))
    ksp.destroy()
    sim.destroy()


if __name__ == "__main__":  # SCENE PARTICLES [SCENE PARTICLES ...]: one report line each, in order
    for a in range(1, len(sys.argv), 2):
        main(sys.argv[a], int(sys.argv[a + 1]))
