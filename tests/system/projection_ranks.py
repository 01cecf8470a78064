"""The distributed L2 projection against the serial LU, on the ranks of one launch (issue 22,
per-rank step 6); prints one JSON line on rank 0.  Run by tests/system/test_projection_ranks.py:

    mpiexec -n 2 python tests/system/projection_ranks.py

For each scene (full, partial and window overlaps): every rank builds the problem (the
distributed projection) and, independently, the serial `L2Projection` of the same layout on
COMM_SELF (N, M whole, M by LU: today's path, the oracle).  Reported per scene, the worst
over the ranks: the relative difference of ``project`` and ``apply_BT`` (whole vectors, random
seeded inputs) and of ``project_vec``/``apply_BT_vec`` (the owned rows) from the serial LU;
whether the owned rows of N and M equal the serial matrices' rows (pattern and values, bit for
bit); the local sizes against the owned ranges; the PC and the sizes of every matrix a
sub-solve factors; the CG iterations; and the same with ``-<prefix>ksp_type preonly
-<prefix>pc_type lu`` (a parallel direct solve, selected by options).
"""

import json
import sys

import numpy as np
import petsc4py

petsc4py.init(sys.argv[1:])
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.scene.resolve import resolve  # noqa: E402
from mpdem_petsc.simulation import Simulation  # noqa: E402
from mpdem_petsc.system.projection import L2Projection  # noqa: E402

SCENES = {
    "full": ("full", dict(particles=1001, elements=200)),
    "partial": ("partial", dict(particles=61)),
    "window": ("window", dict(total_particles=401, overlap_elements=6)),
    "fig9": ("fig9", {}),
}
comm = MPI.COMM_WORLD


def rel(a, b):
    return float(np.max(np.abs(a - b), initial=0.0) / max(np.max(np.abs(b), initial=0.0), 1e-300))


def rows_equal(dist: PETSc.Mat, ser: PETSc.Mat, rows) -> bool:
    """The owned rows of the distributed matrix equal the serial matrix's rows [rows), bit for bit."""
    ip, ind, val = dist.getValuesCSR()
    sp, sind, sval = ser.getValuesCSR()
    a, b = rows
    sp_loc = sp[a : b + 1] - sp[a]
    return bool(np.array_equal(ip, sp_loc) and np.array_equal(ind, sind[sp[a] : sp[b]])
                and np.array_equal(val, sval[sp[a] : sp[b]]))


def check(proj, ser, rng):
    q = rng.standard_normal(proj.shape[0])
    g = rng.standard_normal(proj.shape[1])
    (pa, pb), (za, zb) = proj.rows_P, proj.rows_Z
    d_ser, f_ser = ser.project(q), ser.apply_BT(g)
    out = {"project": rel(proj.project(q), d_ser), "apply_BT": rel(proj.apply_BT(g), f_ser)}
    Q = proj.N.createVecLeft()
    Q.setArray(q[pa:pb])
    D = proj.project_vec(Q)
    G = proj.M.createVecLeft()
    G.setArray(g[za:zb])
    F = proj.apply_BT_vec(G)
    scale_d, scale_f = np.max(np.abs(d_ser)), np.max(np.abs(f_ser))
    out["project_vec"] = float(np.max(np.abs(D.getArray() - d_ser[za:zb]), initial=0.0) / scale_d)
    out["apply_BT_vec"] = float(np.max(np.abs(F.getArray() - f_ser[pa:pb]), initial=0.0) / scale_f)
    for v in (Q, D, G, F):
        v.destroy()
    return out


def main():
    rng = np.random.default_rng(2022)
    opts = PETSc.Options()
    report = {"ranks": comm.size}
    for name, (scene, kw) in SCENES.items():
        sim = Simulation(resolve(scene, dict(kw, load_steps=1, quiet=True)), options_prefix="")
        pb = sim.problems[0]
        proj, dm = pb.projection, pb.dofmap
        ser = L2Projection(pb.layout, dm.fe_role, options_prefix="serial_proj_")
        r = check(proj, ser, rng)
        (pa, pb_), (za, zb) = proj.rows_P, proj.rows_Z
        r["owned_P"], r["owned_Z"] = [pa, pb_], [za, zb]
        r["N_local"] = [list(proj.N.getLocalSize()), list(proj.N.getSize())]
        r["M_local"] = [list(proj.M.getLocalSize()), list(proj.M.getSize())]
        # the projection's own arrays (the layout and the dof map are their steps' holders)
        r["arrays"] = {k: list(v.shape) for k, v in vars(proj).items() if isinstance(v, np.ndarray)}
        r["vec_local"] = [proj._q.getLocalSize(), proj._rhs.getLocalSize(), proj._sol.getLocalSize()]
        r["N_rows_equal"] = rows_equal(proj.N, ser.N, proj.rows_P)
        r["M_rows_equal"] = rows_equal(proj.M, ser.M, proj.rows_Z)
        pc = proj.ksp.getPC()
        r["ksp"], r["pc"] = proj.ksp.getType(), pc.getType()
        r["iterations"] = proj.ksp.getIterationNumber()
        subs = pc.getBJacobiSubKSP() if pc.getType() == "bjacobi" else []
        r["sub_pc"] = [s.getPC().getType() for s in subs]
        r["sub_sizes"] = [list(s.getOperators()[0].getSize()) for s in subs]
        # a parallel direct solve chosen by options (PETSc picks its MPI LU package)
        opts["alt_proj_ksp_type"] = "preonly"
        opts["alt_proj_pc_type"] = "lu"
        alt = L2Projection(pb.layout, dm.fe_role, options_prefix="alt_proj_", dofmap=dm)
        del opts["alt_proj_ksp_type"], opts["alt_proj_pc_type"]
        ra = check(alt, ser, rng)
        r["alt"] = dict(ra, ksp=alt.ksp.getType(), pc=alt.ksp.getPC().getType())
        alt.destroy()
        ser.destroy()
        sim.destroy()
        report[name] = comm.gather(r, root=0)
    if comm.rank == 0:
        print("JSON " + json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
