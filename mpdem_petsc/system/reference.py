"""An extended-precision refinement of a float64 answer *of the project's own equations*.

`refine(problem, x)` takes a converged state x of a `CoupledProblem` (serial) and improves it
by Newton iterations whose *residual* is evaluated in np.longdouble (x86-64: 64-bit mantissa,
ε = 1.1e-19) from positions kept in np.longdouble: the linear rows through the problem's own
difference-coordinate evaluation (`system.differencerows.DifferenceRows`, the rows the solver's base uses),
and the contact kinematics and forces (eqs. 60-62, 66, written out again here in extended
precision, independently of `model.contact.HertzMindlin`) formed from the extended positions.  The
correction is solved with the float64 Jacobian (LU): it only has to be good enough for the
iteration to contract, while the residual decides the fixed point.

What it can see: how far float64 solving (the base + increment scheme, the tolerances, the
solver choice) leaves the answer from the root of the project's equations — the residual's
own rounding, a large increment resolved in float64, a loose tolerance.  What it cannot
see: an error in those equations, since it takes the project's assembled operators, its
element matrices, shape functions and roles.  Before issue 20 it took L's rounded entries,
which do not annihilate a rigid rotation: the project then agreed with it to 1e-14 at 10⁴
spheres while both were 6e-10 (10⁵: 4.3e-7, 10⁶: 4e-4) off eq. 122 in q_y.  The check that
sees such errors is the independent solve of eq. 122 in tests/eq122.py (no operator code
shared; bench/accuracy.py reports both).

`field_errors(problem, x, ref)` is the error of x in every field, each relative to that
field's largest magnitude: (qx, qy, ω) of the particles and (u, v, θ, v_mid) of the FE dofs.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.system.differencerows import DifferenceRows

__all__ = ["residual", "refine", "field_errors", "LD", "FIELDS"]

LD = np.longdouble


def _forces(law, P):
    """(Nc, 6) contact forces in extended precision from extended positions P (Np, 3)."""
    qa, qb = P[:-1], P[1:]
    R, nu, E = LD(law.radius), LD(law.nu), LD(law.E)
    dn = qa[:, 0] - qb[:, 0]
    ws = qa[:, 2] + qb[:, 2]
    dt = qa[:, 1] - qb[:, 1] + R * ws
    E0 = E / (2 * (1 - nu * nu))
    R0 = R / 2
    mu = E / (2 * (1 + nu))
    k0 = 4 * mu / (2 - nu)
    k_roll = LD(law.B) * k0 * R * R * np.sqrt(R)
    a = np.sqrt(dn) if law.radius_law == "seed" else np.sqrt(R0 * dn)
    fx = LD(4) / 3 * E0 * np.sqrt(R0) * dn * np.sqrt(dn)
    fy = k0 * a * dt
    if law.moment_law == "seed":
        fwa = k_roll * ws + R * fy
        fwb = -fwa
    else:
        roll = k_roll * (qa[:, 2] - qb[:, 2])
        fwa, fwb = roll + R * fy, -roll + R * fy
    return np.stack([fx, fy, fwa, -fx, -fy, fwb], axis=1)


def _rows(problem):
    """The problem's linear rows in difference coordinates, evaluated in np.longdouble."""

    rows = getattr(problem, "_reference_rows", None)
    if rows is None:
        rows = problem._reference_rows = DifferenceRows(problem.dofmap, problem.layout, problem.ks,
                                                        problem.K_blocks, dtype=LD)
    return rows


def residual(problem, x) -> np.ndarray:
    """R(x) of the augmented system in extended precision, logical order (x: logical)."""
    dm = problem.dofmap
    x = np.asarray(x, dtype=LD)
    r = _rows(problem).apply(x)
    r[problem.load_dofs] -= np.asarray(problem.load, dtype=LD)
    if problem.Nc:
        cm = problem.contact_map
        f = _forces(problem.law, dm.particles(x))
        np.add.at(r, cm.row, cm.weight.astype(LD) * f.ravel()[cm.force_index])
    return r


def refine(problem, x, iterations: int = 4, tol: float = 1e-15):
    """The extended-precision equilibrium near the logical state x (module docstring).
    Serial only; the problem's load must be the one x was solved for.  Returns
    (x_ref as np.longdouble, the residual norms of the iterations)."""
    if problem.comm.getSize() != 1:
        raise RuntimeError("the extended-precision reference runs on one rank")
    dm = problem.dofmap
    xr = np.array(x, dtype=LD)
    J = problem.create_jacobian()
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    configure_direct(ksp, "reference")
    rhs, dx = J.createVecLeft(), J.createVecRight()
    norms = []
    scale = max(float(np.linalg.norm(problem.load)), 1e-300)
    try:
        for _ in range(iterations):
            r = residual(problem, xr)
            norms.append(float(np.sqrt(np.sum(r * r))))
            if norms[-1] <= tol * scale:
                break
            problem.reset_base(xr.astype(float))  # the Jacobian at the current iterate
            X = problem.create_vec()
            X.set(0.0)
            problem.formJacobian(None, X, J, J)
            X.destroy()
            ksp.setOperators(J)
            rhs.setArray(dm.to_storage(r.astype(float)))
            ksp.solve(rhs, dx)
            xr -= dm.to_logical(dx.getArray()).astype(LD)
    finally:
        for obj in (ksp, J, rhs, dx):
            obj.destroy()
    return xr, norms


FIELDS = ("qx", "qy", "omega", "u", "v", "theta", "v_mid")


def field_errors(problem, x, ref) -> dict:
    """max |x - ref| over each field, relative to the field's largest |ref| (0 if empty)."""
    dm = problem.dofmap
    e = (np.asarray(x, dtype=LD) - np.asarray(ref, dtype=LD)).astype(float)
    ref = np.asarray(ref, dtype=LD).astype(float)
    out = {}
    P, Pr = dm.particles(e), dm.particles(ref)
    D, Dr = e[dm.oD : dm.oZ], ref[dm.oD : dm.oZ]
    parts = [(P[:, c], Pr[:, c]) for c in range(3)] + [(D[c::4], Dr[c::4]) for c in range(4)]
    for name, (a, b) in zip(FIELDS, parts):
        big = float(np.max(np.abs(b))) if b.size else 0.0
        out[name] = float(np.max(np.abs(a))) / big if big > 0 else 0.0
    return out
