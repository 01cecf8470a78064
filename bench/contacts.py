"""Contacts per rank (issue 22 step 4): the global build against the rank's own, in one run.

    mpiexec -n R python bench/contacts.py [N] [--repeat K]      (10⁶: under flock /tmp/big.lock)

For the full overlap (N spheres, (N − 1)/5 elements) and the partial overlap (N spheres, its
ghosts), each rank builds its contacts both ways, alternately, K times:

* before: ``localize(build_contact_map(…))`` (the global map of ≈ 6 Nc entries, then the
  rank's share; the problem kept both until step 4);
* after: ``rank_contacts(…)`` (`system.localcontacts`: from the rank's contact interval).

Printed per rank (JSON, one line per rank, rank order): the median wall time of each, their
ratio, the peak of traced (numpy) memory above the call's entry, what the problem kept (MB:
the map and the share before, the share after), the local contacts and entries against the
global ones, and whether the two shares are equal field by field.  The layout, the dof map
and the ghost interpolation are made once, outside the timings.
"""

from __future__ import annotations

import json
import sys
import time
import tracemalloc

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.model.regions import GHOST, Layout  # noqa: E402
from mpdem_petsc.scene import geometry as g  # noqa: E402
from mpdem_petsc.system.contactmap import build_contact_map  # noqa: E402
from mpdem_petsc.system.dofmap import DofMap  # noqa: E402
from mpdem_petsc.system.localcontacts import localize, rank_contacts  # noqa: E402
from mpdem_petsc.system.operators import interpolation_triplets  # noqa: E402

R = 0.005
QHAT = (0.65, 0.5, 0.5)
FIELDS = ("contacts", "row", "target", "weight", "force_index", "gathered")


def layouts(N):
    fb, pb = g.full(N, R), g.partial(N, R)
    return {
        "full": Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(fb.mesh_start, fb.mesh_end, (N - 1) // 5)),
        "partial": Layout(xp=g.string(N, R), radius=R, nodes=g.mesh(pb.mesh_start, pb.mesh_end, 4),
                          hat_end=pb.hat_end, tilde_end=pb.tilde_end, fe_radius=0.05),
    }


def _mb(*objs) -> float:
    """MB of the numpy arrays of ``objs``' attributes, an array two of them share counted once."""
    seen = {}
    for o in objs:
        for v in vars(o).values():
            if isinstance(v, np.ndarray):
                seen[(v.__array_interface__["data"][0], v.nbytes)] = v.nbytes
    return sum(seen.values()) / 1e6


def measure(f):
    """(seconds, peak MB above entry, result) of f()."""
    tracemalloc.reset_peak()
    start = tracemalloc.get_traced_memory()[0]
    t = time.perf_counter()
    out = f()
    dt = time.perf_counter() - t
    return dt, (tracemalloc.get_traced_memory()[1] - start) / 1e6, out


def run(name, lay, repeat):
    dm = DofMap(lay, PETSc.COMM_WORLD)
    Nc = dm.Np - 1
    G = interpolation_triplets(lay, roles=(GHOST,))
    w = lay.contact_weights(QHAT)
    times = {"before": [], "after": []}
    peaks = {}
    for _ in range(repeat):
        dt, pk, (cmap, old) = measure(lambda: (lambda m: (m, localize(m, dm)))(build_contact_map(dm, Nc, w, G)))
        times["before"].append(dt)
        peaks["before"] = pk
        kept_before = _mb(cmap, old)
        T = cmap.row.size
        del cmap
        dt, pk, new = measure(lambda: rank_contacts(dm, lay, Nc, QHAT))
        times["after"].append(dt)
        peaks["after"] = pk
    same = all(np.array_equal(getattr(new, f), getattr(old, f)) for f in FIELDS)
    tb, ta = float(np.median(times["before"])), float(np.median(times["after"]))
    return {"scene": name, "N": dm.Np, "rank": dm.comm.getRank(), "ranks": dm.comm.getSize(),
            "before_s": round(tb, 4), "after_s": round(ta, 4), "ratio_before_over_after": round(tb / ta, 2),
            "peak_MB_before": round(peaks["before"], 1), "peak_MB_after": round(peaks["after"], 1),
            "kept_MB_before": round(kept_before, 1), "kept_MB_after": round(_mb(new), 1),
            "nl": int(new.contacts.size), "Nc": Nc, "Tl": int(new.row.size), "T": int(T), "equal": bool(same)}


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    N = int(args[0]) if args else 100001
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 3
    tracemalloc.start()
    comm = PETSc.COMM_WORLD.tompi4py()
    rows = [run(name, lay, repeat) for name, lay in layouts(N).items()]
    for r in range(comm.size):
        if r == comm.rank:
            for row in rows:
                print(json.dumps(row), flush=True)
        comm.Barrier()


if __name__ == "__main__":
    main()
