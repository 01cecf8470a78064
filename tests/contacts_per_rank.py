"""This rank's contacts built from its own rows against the global map's share (run under mpiexec
by tests/system/test_contacts_per_rank.py): ``python contacts_per_rank.py``, JSON on rank 0's stdout.

For the full, partial and window scenes (distinct q̂ per field, so a weight mix-up shows), each
rank compares what the problem built (`system.localcontacts.rank_contacts`) with
``localize(build_contact_map(…))`` (the oracle, built here and dropped): the entries (their
contact, component and logical target row), storage rows, weights, force indices, gathered
dofs; the contact residual (`ContactJacobian.residual`, the in-place `ContactResidual.add`) and
the whole residual `formFunction` bit for bit; the Jacobian's pattern and values (a
`SystemMatrices` made from the oracle's share, both filled at the same contact kinematics).  It
also reports the sizes it holds: no `ContactMap` is reachable from the problem, and no array
of its contact holders has a dimension equal to a global contact count.
"""

import json
import sys

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.scene.resolve import resolve  # noqa: E402
from mpdem_petsc.simulation import Simulation  # noqa: E402
from mpdem_petsc.system.contactmap import ContactJacobian, ContactMap, Kinematics, global_contact_map  # noqa: E402
from mpdem_petsc.system.contactresidual import ContactResidual  # noqa: E402
from mpdem_petsc.system.localcontacts import localize  # noqa: E402
from mpdem_petsc.system.matrices import SystemMatrices  # noqa: E402
from mpdem_petsc.system.operators import constraint_parts  # noqa: E402

QHAT = [0.3, 0.4, 0.5]
SCENES = {
    "full": dict(particles=601, elements=120, qhat=QHAT),
    "partial": dict(particles=401, qhat=QHAT),
    "window": dict(window=60, total_particles=301, qhat=QHAT),
}


def _state(pb, seed):
    """A generic logical state: every contact compressed, with slips and rotations."""
    rng = np.random.default_rng(seed)
    x = 1e-6 * rng.standard_normal(pb.n)
    dn = 1e-5 * rng.uniform(0.5, 1.5, pb.Np - 1)
    x[0 : pb.nP : 3] = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])
    x[2 : pb.nP : 3] *= 1.0 / pb.layout.radius
    return x


def _same(a, b) -> bool:
    return a is None and b is None or (a is not None and b is not None and a.dtype == b.dtype
                                       and np.array_equal(a, b))


def _walk(obj, seen, found, depth=0):
    """Every numpy array and ContactMap reachable from obj through attributes and containers."""
    if id(obj) in seen or depth > 8:
        return
    seen.add(id(obj))
    if isinstance(obj, ContactMap):
        found["maps"] += 1
    if isinstance(obj, np.ndarray):
        found["arrays"].append(obj.shape)
        return
    if isinstance(obj, (PETSc.Object, str, bytes, int, float, type)) or obj is None:
        return
    items = obj.values() if isinstance(obj, dict) else obj if isinstance(obj, (list, tuple)) else \
        getattr(obj, "__dict__", {}).values()
    for v in list(items):
        _walk(v, seen, found, depth + 1)


def _entries_equal(loc, ref, cmap, dm) -> dict:
    """Each field of the rank's build against the oracle's share, and against the global map
    itself (written here: the entries whose storage row is owned, in the map's order)."""
    e = ref.entries
    c, comp = np.divmod(loc.force_index, 6)
    row_s = dm.perm[cmap.row]
    own = np.flatnonzero((row_s >= dm.r0) & (row_s < dm.r1))
    lc = np.unique(cmap.contact[own])
    parts = np.union1d(lc, lc + 1)
    direct = {
        "owned_entries": bool(np.array_equal(e, own)),
        "rows_direct": bool(np.array_equal(loc.row, row_s[own] - dm.r0)),
        "weights_direct": bool(np.array_equal(loc.weight, cmap.weight[own])),
        "force_index_direct": bool(np.array_equal(loc.force_index, 6 * np.searchsorted(lc, cmap.contact[own])
                                                  + cmap.component[own])),
        "gathered_direct": bool(np.array_equal(loc.gathered, dm.perm[(3 * parts[:, None] + np.arange(3)).ravel()])),
    }
    out = {**direct,
        "entries": bool(np.array_equal(loc.contacts[c], cmap.contact[e]) and np.array_equal(comp, cmap.component[e])
                        and _same(loc.target, cmap.row[e])),
        "contacts": _same(loc.contacts, ref.contacts), "rows": _same(loc.row, ref.row),
        "weights": _same(loc.weight, ref.weight), "force_index": _same(loc.force_index, ref.force_index),
        "gathered": _same(loc.gathered, ref.gathered), "consecutive": loc.consecutive == ref.consecutive,
        "alpha_beta": _same(loc.alpha_index, ref.alpha_index) and _same(loc.beta_index, ref.beta_index),
        "nloc": loc.nloc == ref.nloc,
    }
    return out


def _residuals(pb, ref, x) -> dict:
    """The contact residual and formFunction with the rank's build and with the oracle's share."""
    law = pb.law
    kin = Kinematics(*pb.contacts.kinematics_full(law, pb.particles(x)))
    cj_ref = ContactJacobian(ref, pb.dofmap)
    out = {"contact_residual": bool(np.array_equal(pb.cjac.residual(law, kin), cj_ref.residual(law, kin)))}
    r1, r2 = np.zeros(pb.nloc), np.zeros(pb.nloc)
    pb._contact_residual.add(law, kin, r1)
    ContactResidual(cj_ref, ref.consecutive).add(law, kin, r2)
    out["contact_residual_in_place"] = bool(np.array_equal(r1, r2))
    pb.reset_base(x)
    pb.set_load((1e3, 1e2, 0.0))
    X, F = pb.create_vec(), pb.create_vec()
    X.setArray(1e-9 * np.random.default_rng(3).standard_normal(pb.nloc))
    pb.formFunction(None, X, F)
    f1 = F.getArray().copy()
    mine = pb._contact_residual
    pb._contact_residual = ContactResidual(cj_ref, ref.consecutive)
    pb.formFunction(None, X, F)
    pb._contact_residual = mine
    out["formFunction"] = bool(np.array_equal(f1, F.getArray()))
    X.destroy(), F.destroy()
    return out, kin


def _median(pb) -> dict:
    """`median_overlap` (a distributed selection over the contacts each rank owns) against the
    median of every rank's (contact, δn) gathered, each contact once."""
    comm = pb.comm.tompi4py()
    c, dn = pb.contacts.contacts, pb.last_kinematics.dn
    lo, hi = pb.dofmap.rankmap.contact_range()
    parts = comm.allgather((c, dn))
    call = np.concatenate([p[0] for p in parts])
    _, first = np.unique(call, return_index=True)
    want = float(np.median(np.concatenate([p[1] for p in parts])[first]))
    return {"median_overlap": pb.median_overlap() == want,
            "median_owners_partition": comm.allreduce(int(np.count_nonzero((c >= lo) & (c < hi)))) == pb.Nc}


def _jacobians(pb, ref, kin) -> dict:
    """The Jacobian's pattern and values from the rank's build and from the oracle's share."""
    parts = constraint_parts(pb.dofmap, pb.ks, pb.K_triplets, pb.G_ghost, *pb._projection_triplets())
    other = SystemMatrices(pb.dofmap, parts, ref, pb.Nc, pb.comm)
    A, B = pb.create_jacobian(), other.create_jacobian()
    pb.fill_jacobian(kin, A)
    other.fill_jacobian(pb.law, kin, B)
    ia, ja = pb.jacobian_pattern
    ib, jb = other.jacobian_pattern
    out = {"jacobian_pattern": bool(np.array_equal(ia, ib) and np.array_equal(ja, jb)),
           "jacobian_values": bool(np.array_equal(pb.jacobian_values(A), other.jacobian_values(B)))}
    A.destroy(), other.destroy()
    return out


def check(scene, kw):
    sim = Simulation(resolve(scene, dict(kw, load_steps=1, quiet=True)), options_prefix="cpr_")
    pb = sim.problems[0]
    cmap = global_contact_map(pb)
    ref = localize(cmap, pb.dofmap)
    res = _entries_equal(pb.contacts, ref, cmap, pb.dofmap)
    T = cmap.row.size
    del cmap
    r, kin = _residuals(pb, ref, _state(pb, 11))
    res.update(r)
    res.update(_median(pb))
    res.update(_jacobians(pb, ref, kin))
    found = {"maps": 0, "arrays": []}
    _walk(pb, set(), found)
    holders = {"maps": 0, "arrays": []}
    _walk([pb.contacts, pb.cjac, pb._contact_residual, pb.state.base_kin], set(), holders)
    global_dims = {pb.Nc, pb.Nc + 1, T, 6 * pb.Nc, 28 * pb.Nc}
    res["no_contact_map"] = found["maps"] == 0
    res["holder_dims"] = sorted({d for s in holders["arrays"] for d in s if d > 6})[-3:]
    res["no_global_dims"] = not any(d in global_dims for s in holders["arrays"] for d in s)
    res["nl"], res["Nc"], res["Tl"], res["T"] = int(pb.contacts.contacts.size), pb.Nc, int(pb.contacts.row.size), T
    sim.destroy() if hasattr(sim, "destroy") else None
    return res


def main():
    comm = PETSc.COMM_WORLD.tompi4py()
    out = {name: check(name, kw) for name, kw in SCENES.items()}
    allr = comm.gather(out, root=0)
    if comm.rank == 0:
        print(json.dumps({"ranks": comm.size, "results": allr}), flush=True)


if __name__ == "__main__":
    main()
