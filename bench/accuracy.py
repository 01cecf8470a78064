"""Accuracy of a solve against the extended-precision reference (`make bench`, parts d, f).

    python bench/accuracy.py SCENE N [PETSc options ...]   prints one line "ACCURACY {json}"

The scene is solved with its defaults (or the given PETSc options: a solver choice, a
tolerance) and one load step a stage; `mpdem_petsc.reference` refines the answer with the
residual in np.longdouble; the error of every field relative to its largest magnitude, the
float64 answer's own residual and the reference's, the solve time and the iteration counts
are reported.
"""

import json
import sys
import time

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1] + sys.argv[3:])

from mpdem_petsc.reference import field_errors, refine  # noqa: E402
from mpdem_petsc.scenes import resolve  # noqa: E402
from mpdem_petsc.simulation import Simulation  # noqa: E402


def main(scene, N):
    # the scaling scenes' default loads rotate the far end of a 10⁶-sphere string by 0.6 rad,
    # beyond the validity bound (0.5 rad): a numerical benchmark, so accepted explicitly
    kw = dict(particles=N, load_steps=1, allow_large_deformation=True)
    if scene == "full":
        kw["elements"] = (N - 1) // 5
    sim = Simulation(resolve(scene, kw), options_prefix="")
    t = time.perf_counter()
    res = sim.solve(write=False)
    solve_s = time.perf_counter() - t
    if res.error is not None:
        print("ACCURACY" + json.dumps(dict(scene=scene, N=N, error=str(res.error)[:200])))
        return
    pb = sim.problems[0]
    steps = res.runs[0].steps
    x = steps[-1].x
    t = time.perf_counter()
    ref, norms = refine(pb, x)
    out = dict(scene=scene, N=N, solve_s=solve_s, refine_s=time.perf_counter() - t,
               F=float(np.linalg.norm(pb.load)), residual_answer=norms[0], residual_reference=norms[-1],
               its=int(sum(s.iterations for s in steps)), jacobians=int(sum(s.jacobians for s in steps)),
               step_residual=float(max(s.residual for s in steps)), errors=field_errors(pb, x, ref))
    sim.destroy()
    print("ACCURACY" + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
