"""Run under ``mpiexec -n 2`` and ``-n 4`` by tests/system/test_dofmap.py: `DofMap`'s r0, r1,
field index sets, owned ranges and storage indices from `system.rankmap` on real ranks,
against the global code they replace (PETSc's ownership of ``Vec.createMPI(n)``, the rows of
``perm``), and neither ``perm`` nor the roles made by them: what the DofMap holds is the
rank's rows, nothing of global length.  Every scene preset's runs plus a full overlap of
1001 and a partial of 501 spheres.  Rank 0 prints one JSON line: {case: [per-rank dict]}."""

from __future__ import annotations

import json

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.system.dofmap import FIELDS, DofMap

SCENES = [(name, {}) for name in ("beam", "fig8", "fig9", "fig13", "full", "partial", "string", "window", "wave")]
SCENES += [("full", dict(particles=1001)), ("partial", dict(particles=501))]


def shapes(obj, seen=None) -> list[int]:
    """The largest dimension of every numpy array the DofMap reaches (its attributes, the
    rank map's, their tuples, lists, dicts and dataclasses), the Layout left out (step 3)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return []
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return [max(obj.shape, default=1)]
    if isinstance(obj, (tuple, list)):
        return [d for v in obj for d in shapes(v, seen)]
    if isinstance(obj, dict):
        return [d for v in obj.values() for d in shapes(v, seen)]
    if hasattr(obj, "__dict__") and type(obj).__module__.startswith("mpdem_petsc"):
        return [d for k, v in vars(obj).items() if k != "layout" for d in shapes(v, seen)]
    return []


def check(lay) -> dict:
    dm = DofMap(lay)
    fis = {name: iset.getIndices().copy() for name, iset in dm.field_is().items()}
    ranges = {name: dm.owned_range(name) for name in FIELDS}
    probe = (np.arange(dm.n) if dm.n <= 20000 else  # every unknown: owned rows and ghosts
             np.unique(np.linspace(0, dm.n - 1, 3000).astype(np.int64)))
    probe = np.concatenate([probe, probe[::-1][: min(probe.size, 500)]])  # unsorted, repeated
    si = dm.storage_index(probe)
    lazy = not {"perm", "pdof_role", "fe_role", "hat_dofs", "zidx"} & set(vars(dm))
    rm = dm.rankmap
    held = max(shapes(dm), default=0)
    # the global code, the oracle
    v = PETSc.Vec().createMPI(dm.n, comm=dm.comm)
    r0, r1 = v.getOwnershipRange()
    v.destroy()
    perm = dm.perm
    bad = []
    if (dm.r0, dm.r1, dm.nloc) != (r0, r1, r1 - r0):
        bad.append("r0, r1")
    for name in FIELDS:
        rows = np.sort(perm[dm.field_slice(name)])
        mine = rows[(rows >= r0) & (rows < r1)]
        if dm.sizes[name] and (name not in fis or not np.array_equal(fis[name], mine)):
            bad.append("field_is " + name)
        a, b = np.searchsorted(rows, [r0, r1])
        if ranges[name] != (int(a), int(b)):
            bad.append("owned_range " + name)
    if list(fis) != [f for f in FIELDS if dm.sizes[f]]:
        bad.append("fields")
    if not np.array_equal(si, perm[probe]):
        bad.append("storage_index")
    fe_role = dm.fe_role
    if not np.array_equal(dm.hat_dofs, np.flatnonzero(fe_role == 0)):  # FE_PRESCRIBED
        bad.append("hat_dofs")
    dm.destroy()
    return dict(r=[dm.r0, dm.r1], n=dm.n, lazy=lazy, rankmap=rm is not None, held=held, bad=bad,
                scalars=rm is not None and rm.pos.from_scalars)


def main():
    comm = MPI.COMM_WORLD
    out = {}
    for name, over in SCENES:
        for run in build_runs(resolve(name, dict(quiet=True, **over))):
            key = f"{name}{over.get('particles', '')}/{run.name}"
            out[key] = comm.gather(check(run.layout))
    if comm.rank == 0:
        print(json.dumps(dict(size=comm.size, cases=out)))


if __name__ == "__main__":
    main()
