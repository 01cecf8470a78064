"""Accuracy of a solve against the extended-precision references (`make bench`, parts d, f).

    python bench/accuracy.py SCENE N [PETSc options ...]   prints one line "ACCURACY {json}"

The scene is solved with its defaults (or the given PETSc options: a solver choice, a
tolerance); BENCH_LOAD_STEPS=1 makes it one load step a stage.  Two references:

* ``independent`` (full, string): tests/eq122.py, eq. 122 rebuilt from the scene's parameters
  with no operator code shared with the solver, residual in np.longdouble in difference
  coordinates, its own Jacobian (the correction solved by PETSc's LU: iterative refinement
  converges to the root of the extended-precision residual whatever solves the correction);
* ``refine`` (every scene): `mpdem_petsc.system.reference.refine`, the project's own equations with
  the residual in np.longdouble — how well float64 solves them, blind to an error in them.

Reported: the error of every field relative to its largest magnitude against each, the
float64 answer's own residual and the refined one's, the solve time and iteration counts.
"""

import json
import os
import sys
import time

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1] + sys.argv[3:])

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests", "system"))  # (the tests mirror the packages)

from mpdem_petsc.system.reference import field_errors, refine
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation


def independent_errors(p, P, D):
    """Per-field errors of (P, D) against tests/eq122.py's solve of scene p, its time and its
    last residual (∞-norm / ‖F‖∞)."""
    from eq122 import Eq122
    from test_independent_reference import field_errors as errors

    t = time.perf_counter()
    ref = Eq122(p)
    xr, norms = ref.solve()
    Pr, Dr = ref.fields(xr)
    return errors(P, D, Pr, Dr), time.perf_counter() - t, norms[-1], float(Pr[0, 1])


def main(scene, N):
    # the scaling scenes' default loads rotate the far end of a 10⁶-sphere string by 0.6 rad,
    # beyond the validity bound (0.5 rad): a numerical benchmark, so accepted explicitly
    kw = dict(particles=N, allow_large_deformation=True)
    if os.environ.get("BENCH_LOAD_STEPS"):
        kw["load_steps"] = int(os.environ["BENCH_LOAD_STEPS"])
    if scene == "full":
        kw["elements"] = (N - 1) // 5
    p = resolve(scene, kw)
    sim = Simulation(p, options_prefix="")
    t = time.perf_counter()
    res = sim.solve(write=False)
    solve_s = time.perf_counter() - t
    if res.error is not None:
        print("ACCURACY" + json.dumps(dict(scene=scene, N=N, error=str(res.error)[:200])))
        return
    pb = sim.problems[0]
    steps = res.runs[0].steps
    x = steps[-1].x
    out = dict(scene=scene, N=N, solve_s=solve_s, load_steps=len(steps), F=float(np.linalg.norm(pb.load)),
               its=int(sum(s.iterations for s in steps)), jacobians=int(sum(s.jacobians for s in steps)),
               step_residual=float(max(s.residual for s in steps)), tip_qy=float(pb.particles(x)[0, 1]))
    if os.environ.get("BENCH_REFINE", "1") == "1":
        t = time.perf_counter()
        ref, norms = refine(pb, x)
        out.update(refine_s=time.perf_counter() - t, residual_answer=norms[0], residual_reference=norms[-1],
                   errors=field_errors(pb, x, ref))
        del ref
    P, D = pb.particles(x).copy(), x[pb.oD : pb.oZ].copy()
    sim.destroy()
    del sim, res, pb, x, steps
    if scene in ("full", "string"):
        err, t_ind, r_ind, tip = independent_errors(p, P, D)
        out.update(independent=err, independent_s=t_ind, independent_residual=r_ind, independent_tip_qy=tip)
    print("ACCURACY" + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
