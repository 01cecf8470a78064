"""Where things are: sphere centres, mesh nodes and overlap regions as functions of the
scene's sizes (report §2.2.4, §2.4.3, §2.4.4, figure 6).  Pure arithmetic, SI units.

Notation: N spheres of radius R touch along x, D = 2R apart, sphere i (1-based) at
x_i = (i - 1) D, so the last one is at x_N = (N - 1) D.  The FE rod is clamped at its right
end, mesh_end; the load acts at x = 0 (sphere 1, or the beam's first node).

  `string`     x_i = (i - 1) D, i = 1 … N                         (§2.4.3: 21 spheres, 0 … 20 cm)
  `mesh`       Ne equal elements over [mesh_start, mesh_end]      (§2.2.4: beam, fig4; all meshes)
  `full`       mesh [mesh_start, x_N]: sphere N on the clamp      (§2.4.3, eq. 122: [0, 20 cm])
  `partial`    mesh [x_N − 6D, x_N + 10D], B̂ = [x_N − 6D, x_N − 2D],
               B̃ = (x_N − 2D, x_N + 2D]                           (§2.4.4: N = 11, R = 0.5 cm
                                                                    gives mesh 4–20 cm, B̂ [4, 8],
                                                                    B̃ (8, 12] cm)

The wave scene's bounds (nodes on sphere centres, B̃ full of ghosts, B̄ to a far clamp)
follow from its packet and are set by `wave.geometry`.

`automatic` decides when a scene takes `full`'s or `partial`'s bounds instead of its file's
(a size was given but no bound); `resolve` applies it.  The presets' bounds are these
formulas at their own N and R, so a preset is unchanged by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Regions:
    """Region bounds of a scene (m): the mesh [mesh_start, mesh_end] and, for the partial
    overlap, the right ends of B̂ = [mesh_start, hat_end] and B̃ = (hat_end, tilde_end]."""

    mesh_start: float
    mesh_end: float
    hat_end: float | None = None
    tilde_end: float | None = None

    def as_params(self) -> dict:
        """The bounds as scene parameters (the None ones left out)."""
        names = ("mesh_start", "hat_end", "tilde_end", "mesh_end")
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}


def string(N: int, R: float) -> np.ndarray:
    """Centres of N touching spheres of radius R from x = 0: x_i = (i - 1) 2R, i = 1 … N."""
    return 2.0 * R * np.arange(N, dtype=float)


def mesh(mesh_start: float, mesh_end: float, elements: int) -> np.ndarray:
    """Corner nodes of ``elements`` equal elements over [mesh_start, mesh_end]."""
    return np.linspace(mesh_start, mesh_end, int(elements) + 1)


def full(N: int, R: float, mesh_start: float = 0.0) -> Regions:
    """Full overlap (§2.4.3, eq. 122): the mesh covers the string from ``mesh_start`` to the
    last sphere, which sits on the clamp: mesh_end = x_N = (N - 1) 2R.  (N = 21, R = 0.5 cm:
    [0, 20 cm], the report's.)  The whole mesh is B̂."""
    return Regions(mesh_start=mesh_start, mesh_end=2.0 * R * (N - 1))


def partial(N: int, R: float) -> Regions:
    """Partial overlap (§2.4.4, eqs. 125-126): the report's layout kept at the string's end,
    the open window B^DE growing with N.  With D = 2R and the last sphere at x_N = (N - 1) D:

        mesh [x_N - 6D, x_N + 10D],  B̂ = [x_N - 6D, x_N - 2D],  B̃ = (x_N - 2D, x_N + 2D]

    N = 11, R = 0.5 cm (x_N = 10 D = 10 cm): mesh [4, 20] cm, B̂ [4, 8] cm, B̃ (8, 12] cm,
    spheres 10 and 11 (9, 10 cm) ghosts in B̃.  The bounds are mesh nodes when the number of
    elements is a multiple of 4 (16D / 4 = 4D per element).  Scaling the rod with N instead
    would make its bending compliance grow as N³: at 10⁵ spheres the tip would move ~10⁷ m
    under 10 kN, beyond what float64 equilibrium can resolve."""
    D = 2.0 * R
    xN = D * (N - 1)
    return Regions(mesh_start=xN - 6 * D, mesh_end=xN + 10 * D, hat_end=xN - 2 * D, tilde_end=xN + 2 * D)


#: a scene's region bounds (given any of these, `automatic` leaves the partial layout alone)
REGION_KEYS = frozenset({"mesh_start", "mesh_end", "hat_end", "tilde_end"})


def automatic(p: dict, given: set) -> dict:
    """The region bounds that follow the string's size, for a scene ``p`` whose parameters
    ``given`` were set by the user (options, arguments, a user scene file's keys):

    * full: a given N, R or mesh_start without a given mesh_end → `full` (mesh_end = x_N);
    * partial: a given N or R without any given bound → `partial` (all four bounds);
    * otherwise nothing (the file's bounds, or the user's, stand).

    Returns the parameters to update (possibly none)."""
    model = p["model"]
    if model == "full" and "mesh_end" not in given and given & {"particles", "de_radius", "mesh_start"}:
        return full(p["particles"], p["de_radius"], p["mesh_start"]).as_params()
    if model == "partial" and not (given & REGION_KEYS) and given & {"particles", "de_radius"}:
        return partial(p["particles"], p["de_radius"]).as_params()
    return {}
