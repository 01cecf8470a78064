"""The algebra of a move of the window (issue 24, docs/design/moving-window.md §2.2, §3), as
vectorised numpy functions of arrays, independent of the PETSc objects: the axial (linear-element)
field of the FE rod on its nodes and the spheres' values at their centres.

* `shape_matrix`: N, the FE interpolation at the sphere centres (eqs. 74-77 with the linear shape
  functions N^u of eq. 52, `model.element.shape_u`), the axial rows of N_QD̂ / N_Q̂D̂ + N_Q̂D
  (eqs. 78, 123-124) for the nodes given;
* `interpolate`: q = N d, new ghosts ahead (eq. 78), for U, V and A alike (one column each);
* `project`: d = M⁻¹ Nᵀ q, M = NᵀN, eq. 81's unweighted L2 projection (N_QD = 0), or with the
  optional weights W the mass-weighted d = (NᵀWN)⁻¹NᵀW q (§3.4: not the coupling's, a variant);
* `reset`: q ← N project(q), the spheres made ghosts behind (§2.2): an orthogonal projector
  (W-orthogonal with weights);
* `refine` / `coarsen`: a linear element split exactly into m, and its inverse by nodal sampling;
* `join`: the carry of values from one layout to another by global names (§1.2), never by
  float positions.

`project` is a small dense numpy solve of the banded M for the move's bookkeeping and its tests;
it is *not* the package's projection (`system.projection.L2Projection`, a KSP solve with the
assembled N_QD̂ and M over the scene's dofs), which the move's `consistent_state` pass uses.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.element import shape_u

__all__ = ["shape_matrix", "interpolate", "project", "reset", "refine", "coarsen", "join"]


def _element_of(x_nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The element (0 .. n_nodes-2) holding each x; a point on a shared node goes to the right
    element, the last node to the last element.  Points outside the nodes are an error."""
    if np.any(x < x_nodes[0]) or np.any(x > x_nodes[-1]):
        raise ValueError("a sphere centre lies outside the FE nodes")
    e = np.searchsorted(x_nodes, x, side="right") - 1
    return np.clip(e, 0, len(x_nodes) - 2)


def shape_matrix(x_nodes, x_spheres) -> np.ndarray:
    """N (n_spheres × n_nodes, dense): row α holds N^u_1, N^u_2 (eq. 52) of the element holding
    x^α at ξ = (2/h)[x^α − (x1+x2)/2] (§2.4.3), so q^α = N^α d (eqs. 74-78, axial rows)."""
    xn = np.asarray(x_nodes, dtype=float)
    xs = np.asarray(x_spheres, dtype=float)
    e = _element_of(xn, xs)
    x1, x2 = xn[e], xn[e + 1]
    xi = (2.0 / (x2 - x1)) * (xs - 0.5 * (x1 + x2))
    n = np.zeros((len(xs), len(xn)))
    rows = np.arange(len(xs))
    sh = shape_u(xi)
    n[rows, e] = sh[:, 0]
    n[rows, e + 1] += sh[:, 1]
    return n


def interpolate(x_nodes, d, x_spheres) -> np.ndarray:
    """q = N d (eq. 78: the ghost constraint q̂ = N_Q̂D̂ D̂ + N_Q̂D D on the axial rows): the FE
    field at the sphere centres.  ``d`` is (n_nodes,) or (n_nodes, k) (U, V, A as columns)."""
    return shape_matrix(x_nodes, x_spheres) @ np.asarray(d, dtype=float)


def _normal_solve(n: np.ndarray, q: np.ndarray, w) -> np.ndarray:
    if w is None:
        m, rhs = n.T @ n, n.T @ q
    else:
        w = np.asarray(w, dtype=float)
        nw = n * w[:, None]
        m, rhs = n.T @ nw, nw.T @ q
    return np.linalg.solve(m, rhs)


def project(x_nodes, q, x_spheres, weights=None) -> np.ndarray:
    """D̂ = M⁻¹ N_QD̂ᵀ Q with M = N_QD̂ᵀ N_QD̂ (eq. 81, N_QD = 0): the unweighted least-squares fit of
    the spheres' values by the FE field on ``x_nodes`` (every node must carry sphere support).
    With ``weights`` W (the spheres' mass shares in the region) the mass-weighted fit
    (NᵀWN)⁻¹NᵀW q of §3.4, which conserves the momentum wᵀq of a reset.  A dense numpy solve of the
    small banded M for the move, not the package's KSP projection (`system.projection`)."""
    q = np.asarray(q, dtype=float)
    return _normal_solve(shape_matrix(x_nodes, x_spheres), q, weights)


def reset(x_nodes, q, x_spheres, weights=None) -> np.ndarray:
    """q ← N M⁻¹ Nᵀ q (eqs. 81 then 78): the spheres made ghosts behind (B̂_L → B̃_L, §2.2), set to the
    interpolation of their own projection.  P = N M⁻¹ Nᵀ is symmetric and reproduces constants,
    so Σ q_i is kept; with ``weights`` P_w = N(NᵀWN)⁻¹NᵀW is W-self-adjoint and keeps wᵀq (§3.4)."""
    n = shape_matrix(x_nodes, x_spheres)
    return n @ _normal_solve(n, np.asarray(q, dtype=float), weights)


def refine(x_nodes, d, m: int):
    """Split every linear element into ``m`` equal ones: the new nodes and the field's values on
    them (the linear interpolation, exact: the refined field is the same function).  Returns
    (x_fine, d_fine), node i·m of the fine mesh being node i of the coarse one."""
    if m < 1:
        raise ValueError("refine: m must be at least 1")
    xn = np.asarray(x_nodes, dtype=float)
    d = np.asarray(d, dtype=float)
    t = np.arange(m) / m
    x_fine = np.append((xn[:-1, None] + t[None, :] * np.diff(xn)[:, None]).ravel(), xn[-1])
    d0, d1 = d[:-1], d[1:]
    tt = t.reshape((1, m) + (1,) * (d.ndim - 1))
    inner = (d0[:, None] * (1.0 - tt) + d1[:, None] * tt).reshape((-1,) + d.shape[1:])
    return x_fine, np.concatenate([inner, d[-1:]], axis=0)


def coarsen(x_nodes, d, m: int):
    """The inverse of `refine`: every ``m``-th node, its values sampled (exact on a field that is
    linear over each group of m elements; otherwise the nodal interpolant of the coarse mesh)."""
    xn = np.asarray(x_nodes, dtype=float)
    if m < 1 or (len(xn) - 1) % m:
        raise ValueError("coarsen: the element count must be a multiple of m")
    return xn[::m].copy(), np.asarray(d)[::m].copy()


def join(old_names, old_values, new_names, fill=0.0):
    """Carry values by global identity (§1.2): for each of ``new_names`` (global sphere or node
    indices, unique) the row of ``old_values`` with the same name, ``fill`` where the old layout
    had none.  Returns (new_values, carried), ``carried`` the boolean mask of the rows carried."""
    old_names = np.asarray(old_names)
    new_names = np.asarray(new_names)
    old_values = np.asarray(old_values)
    if len(np.unique(old_names)) != len(old_names) or len(np.unique(new_names)) != len(new_names):
        raise ValueError("join: global names must be unique")
    order = np.argsort(old_names, kind="stable")
    pos = np.searchsorted(old_names[order], new_names)
    pos = np.clip(pos, 0, max(len(old_names) - 1, 0))
    if len(old_names):
        carried = old_names[order][pos] == new_names
    else:
        carried = np.zeros(len(new_names), dtype=bool)
    out = np.full((len(new_names),) + old_values.shape[1:], fill, dtype=old_values.dtype)
    out[carried] = old_values[order[pos[carried]]]
    return out, carried
