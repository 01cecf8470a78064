"""The FE fields u, v, θ at arbitrary points of the mesh (report eqs. 52-53), for comparing a
continuum answer with particles (`studies.fitting`, `studies.truth`).

u and θ are linear on the corner nodes, v quadratic on the corner nodes and the middle node
(`model.element.shape_u`, `model.element.shape_v`); the dofs are in the nodal order of §2.4.3 (element e
owns global dofs 4e + [u1, v1, θ1, v3, u2, v2, θ2]).  Vectorized over points and load steps.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.element import shape_u, shape_v

__all__ = ["fe_field_at"]


def fe_field_at(nodes, fe_dofs, x) -> np.ndarray:
    """(S, n, 3) the fields (u, v, θ) of the FE dof vectors ``fe_dofs`` (S, 4Ne+3) at the
    points ``x`` (n,) of the mesh with corner ``nodes`` (Ne+1,).

    A point outside [nodes[0], nodes[-1]] is a `ValueError` (the field is not defined there)."""
    nodes = np.asarray(nodes, dtype=float)
    x = np.asarray(x, dtype=float)
    D = np.atleast_2d(np.asarray(fe_dofs, dtype=float))
    tol = 1e-12 * max(1.0, float(np.max(np.abs(nodes))))
    if x.size and (x.min() < nodes[0] - tol or x.max() > nodes[-1] + tol):
        raise ValueError(f"points [{x.min():g}, {x.max():g}] m lie outside the mesh [{nodes[0]:g}, {nodes[-1]:g}] m")
    Ne = nodes.size - 1
    e = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, Ne - 1)
    a, b = nodes[e], nodes[e + 1]
    xi = (2.0 * x - a - b) / (b - a)
    Nu, Nv = shape_u(xi), shape_v(xi)  # (n, 2), (n, 3)
    dof = 4 * e
    u = D[:, dof] * Nu[:, 0] + D[:, dof + 4] * Nu[:, 1]
    v = D[:, dof + 1] * Nv[:, 0] + D[:, dof + 5] * Nv[:, 1] + D[:, dof + 3] * Nv[:, 2]
    th = D[:, dof + 2] * Nu[:, 0] + D[:, dof + 6] * Nu[:, 1]
    return np.stack([u, v, th], axis=-1)
