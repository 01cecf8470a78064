"""Dense evaluators of a `CoupledProblem` for the tests (serial, small problems).

They evaluate the augmented system at a *full* logical state with numpy, independently of
the base/increment scheme the SNES callbacks use (`mpdem_petsc.system.precision`)."""

from __future__ import annotations

import numpy as np

from mpdem_petsc.system.contactmap import Kinematics, contact_kinematics


def dense_triplets(t, shape) -> np.ndarray:
    """A dense array from COO triplets (rows, cols, vals); repeated entries are summed."""
    A = np.zeros(shape)
    np.add.at(A, (t[0], t[1]), t[2])
    return A


def dense_mat(A) -> np.ndarray:
    """A serial PETSc AIJ matrix as a dense array."""
    m, n = A.getSize()
    out = np.zeros((m, n))
    ai, aj, av = A.getValuesCSR()
    out[np.repeat(np.arange(m), np.diff(ai)), aj] = av
    return out


def dense_L(pb) -> np.ndarray:
    """The linear rows L as a dense matrix, storage order."""
    L = pb.L_triplets
    return dense_triplets((pb.perm[L.rows], pb.perm[L.cols], L.vals), (pb.n, pb.n))


def dense_residual(pb, x):
    """R at a logical state x, in logical order (None outside the Hertz domain)."""
    xs = pb.to_storage(x)
    r = dense_L(pb) @ xs - pb.b
    if pb.Nc:
        k = contact_kinematics(pb.law, pb.particles(x))
        if np.any(k.dn <= 0.0):
            return None
        f = pb.law.forces(k.dn, k.dt, k.wsum, k.wdiff)
        cmap = pb.contact_map
        r += np.bincount(pb.perm[cmap.row], cmap.weight * f.ravel()[cmap.force_index], minlength=pb.n)
    return pb.to_logical(r)


def dense_jacobian(pb, x) -> np.ndarray:
    """The Jacobian the SNES callbacks assemble, at logical state x, dense, logical order."""
    J = pb.create_jacobian()
    if pb.Nc:
        pb.fill_jacobian(Kinematics(*pb.contacts.kinematics_full(pb.law, pb.particles(x))), J)
    A = dense_mat(J)
    J.destroy()
    return A[np.ix_(pb.perm, pb.perm)]
