"""Run under mpiexec (tests/system/test_rank_rows.py): each rank's L and Jacobian rows, built
from its own part only (`system.operators.rank_part`), against the serial problem built on
the same rank over PETSc.COMM_SELF (every element, every particle: the serial path).  Rank 0
prints one JSON line, the list of every rank's report: per scene whether L's pattern, its
rounded entries and their lost parts (`L_exact`) and the Jacobian's pattern are equal, the
largest relative difference of L's entries, of a refilled Jacobian's values and of L·base,
whether the band made the pattern, and the sizes of what the rank built against the scene's."""

import json

import numpy as np
import petsc4py

petsc4py.init([])
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.scene.resolve import resolve  # noqa: E402
from mpdem_petsc.scene.runs import build_runs  # noqa: E402
from mpdem_petsc.system.problem import CoupledProblem  # noqa: E402

SCENES = {
    "full": ("full", dict(particles=1001, elements=200)),
    "full_ties": ("full", dict(particles=101, elements=20)),
    "partial": ("partial", dict(particles=301)),
    "fig13": ("fig13", {}),
    "window": ("window", {}),
    "fig8": ("fig8", {}),  # a string alone (no elements) and a rod alone (no particles)
}


def problem(run, comm):
    return CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat, comm=comm)


def rel(a, b):
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    return float(np.max(np.abs(a - b), initial=0.0)) / scale


def rows_of(csr, r0, r1):
    ip, ind = csr[0], csr[1]
    a, b = int(ip[r0]), int(ip[r1])
    return [ip[r0 : r1 + 1] - a, ind[a:b]] + [v[a:b] for v in csr[2:]]


def state(pb):
    """A deformed state: every contact compressed (q_x falling along the chain, as
    tests/la/test_mpi.py), a rotation φ x and a small random field (same on all ranks)."""
    rng = np.random.default_rng(7)
    x = 1e-9 * rng.standard_normal(pb.n)
    x[0 : pb.nP : 3] += 1e-5 * np.arange(pb.Np - 1, -1, -1)
    x[1 : pb.nP : 3] += 1e-3 * pb.layout.xp
    return x


def check(name, scene, extra):
    p = resolve(scene, dict(extra, load_steps=1, quiet=True))
    out = {}
    for run in build_runs(p):
        par = problem(run, PETSc.COMM_WORLD)
        ser = problem(run, PETSc.COMM_SELF)
        r0, r1 = par.r0, par.r1
        Lp, Ls = par.L_exact, rows_of(ser.L_exact, r0, r1)
        Jp, Js = par.jacobian_pattern, rows_of(ser.jacobian_pattern, r0, r1)
        res = dict(
            L_pattern=bool(np.array_equal(Lp[0], Ls[0]) and np.array_equal(Lp[1], Ls[1])),
            L_values=rel(Lp[2], Ls[2]), L_lo_equal=bool(np.array_equal(Lp[3], Ls[3])),
            L_bits=bool(np.array_equal(Lp[2], Ls[2])),
            from_band=bool(par.matrices.from_band),
            J_pattern=bool(np.array_equal(Jp[0], Js[0]) and np.array_equal(Jp[1], Js[1])),
        )
        # a Jacobian refilled at a deformed state: the same values
        x = state(ser)
        for pb in (par, ser):
            pb.reset_base(x)
        Xp, Xs = par.create_vec(), ser.create_vec()
        Xp.set(0.0)
        Xs.set(0.0)
        Pp, Ps = par.create_jacobian(), ser.create_jacobian()
        par.formJacobian(None, Xp, Pp, Pp)
        ser.formJacobian(None, Xs, Ps, Ps)
        vp = par.jacobian_values(Pp)
        vs = ser.jacobian_values(Ps)[int(ser.jacobian_pattern[0][r0]) : int(ser.jacobian_pattern[0][r1])]
        res["J_values"] = rel(vp, vs)
        # L·base of the difference rows on the owned rows (the extended-precision pair)
        res["L_base"] = rel(np.asarray(par.state.L_base, dtype=float),
                            np.asarray(ser.state.L_base[r0:r1], dtype=float))
        res["L_base_bits"] = bool(np.array_equal(par.state.L_hi, ser.state.L_hi[r0:r1])
                                  and np.array_equal(par.state.L_lo, ser.state.L_lo[r0:r1]))
        # the shapes of what the rank built: its elements and particles against the scene's
        part = par.part
        res["elements"] = [int(part.elements[1] - part.elements[0]), int(par.Ne)]
        res["particles"] = [int(part.particles[1] - part.particles[0]), int(par.Np)]
        res["K_local"] = int(par.K_local[0].shape[0]) if par.K_local is not None else 0
        dr = par.difference_rows
        res["diff_rows_elements"] = int(dr.edofs.shape[0]) if par.Ne else 0
        # its per-FE-dof arrays: of the part's FE dofs (4 ne + 3), not of the scene's nD
        res["diff_rows_fe"] = [int(dr.d_rows.size), int(dr.f1 - dr.f0)] if par.Ne and dr.hat is not None else [0, 0]
        out[f"{name}/{run.name}"] = res
        for M in (Pp, Ps):
            M.destroy()
        for v in (Xp, Xs):
            v.destroy()
        par.destroy()
        ser.destroy()
    return out


def main():
    comm = PETSc.COMM_WORLD
    report = {}
    for name, (scene, extra) in SCENES.items():
        report.update(check(name, scene, extra))
    mine = dict(rank=comm.getRank(), size=comm.getSize(), scenes=report)
    every = comm.tompi4py().gather(mine, root=0)  # one line from rank 0 (ranks' lines may interleave)
    if comm.getRank() == 0:
        print("RANKS", json.dumps(every), flush=True)


if __name__ == "__main__":
    main()
