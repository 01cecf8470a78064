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

  `window`     a DE window of W spheres at the loaded end of the continuum that replaces a
               string of N_total spheres: §2.4.4's overlap after it, the rod up to the clamp at
               x = (N_total − 1) D (issue 16)
The wave scene's bounds (nodes on sphere centres, B̃ full of ghosts, B̄ to a far clamp)
follow from its packet and are set by `scene.wave.geometry`.

`automatic` decides when a scene takes `full`'s or `partial`'s bounds instead of its file's
(a size was given but no bound); `resolve` applies it.  The presets' bounds are these
formulas at their own N and R, so a preset is unchanged by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.errors import SceneError
from mpdem_petsc.model.positions import Positions

__all__ = ["RegionBounds", "string", "mesh", "mesh_piece", "positions", "window_pieces", "full", "partial", "automatic", "Window", "window", "window_of",
           "check_window", "REGION_KEYS"]


@dataclass(frozen=True)
class RegionBounds:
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


def mesh_piece(mesh_start: float, mesh_end: float, elements: int, k0: int = 0) -> tuple:
    """`mesh` as a `model.positions.Positions` piece (k0, count, start, step, last): node k at
    (k − k0)·((b − a)/E) + a, the last one b: `np.linspace`'s floats, no array."""
    a, b, E = float(mesh_start), float(mesh_end), int(elements)
    return (k0, E + 1, a, (b - a) / E, b)


def positions(N: int, R: float, pieces: tuple = ()) -> Positions:
    """The `Positions` of ``string(N, R)`` (x_i = (2R)·i) and a mesh of node-disjoint
    ``pieces`` (`mesh_piece`, `window_pieces`): every centroid and node by formula."""
    n_nodes = sum(p[1] for p in pieces)
    return Positions(int(N), n_nodes, 2.0 * R, tuple(pieces))


def full(N: int, R: float, mesh_start: float = 0.0) -> RegionBounds:
    """Full overlap (§2.4.3, eq. 122): the mesh covers the string from ``mesh_start`` to the
    last sphere, which sits on the clamp: mesh_end = x_N = (N - 1) 2R.  (N = 21, R = 0.5 cm:
    [0, 20 cm], the report's.)  The whole mesh is B̂."""
    return RegionBounds(mesh_start=mesh_start, mesh_end=2.0 * R * (N - 1))


def partial(N: int, R: float) -> RegionBounds:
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
    return RegionBounds(mesh_start=xN - 6 * D, mesh_end=xN + 10 * D, hat_end=xN - 2 * D, tilde_end=xN + 2 * D)


#: a scene's region bounds (given any of these, `automatic` leaves the partial layout alone)
REGION_KEYS = frozenset({"mesh_start", "mesh_end", "hat_end", "tilde_end"})


def automatic(p: dict, given: set) -> dict:
    """The region bounds that follow the string's size, for a scene ``p`` whose parameters
    ``given`` were set by the user (options, arguments, a user scene file's keys):

    * full: a given N, R or mesh_start without a given mesh_end → `full` (mesh_end = x_N),
      and without a given element count the scene's element length is kept (the number of
      elements follows the string: the preset's 5 elements under 10⁵ spheres would couple
      20,000 spheres per element and fill the LU factor densely);
    * partial: a given N or R without any given bound → `partial` (all four bounds);
    * otherwise nothing (the file's bounds, or the user's, stand).

    Returns the parameters to update (possibly none)."""
    model = p["model"]
    if model == "full" and "mesh_end" not in given and given & {"particles", "de_radius", "mesh_start"}:
        out = full(p["particles"], p["de_radius"], p["mesh_start"]).as_params()
        if "elements" not in given:
            h = (p["mesh_end"] - p["mesh_start"]) / p["elements"]  # the scene's element length
            out["elements"] = max(1, int(round((out["mesh_end"] - out["mesh_start"]) / h)))
        return out
    if model == "partial" and not (given & REGION_KEYS) and given & {"particles", "de_radius"}:
        return partial(p["particles"], p["de_radius"]).as_params()
    return {}


@dataclass(frozen=True)
class Window:
    """The window layout: ``particles`` spheres from x = 0, the regions and the mesh nodes."""

    particles: int
    regions: RegionBounds
    nodes: np.ndarray


def window(W: int, N_total: int, R: float, spacings: int = 4, overlap_elements: int = 1,
           continuum_elements: int = 2) -> Window:
    """A DE window of W spheres at the loaded end of the rod that replaces an all-particle
    string of N_total spheres (issue 16), with §2.4.4's overlap between them.  D = 2R, the
    overlap's elements of length h = spacings·D, n = overlap_elements of them in B̂ and in B̃:

        B^DE  spheres 1 … W at x = 0 … (W - 1)D
        B̂     [W D, W D + n h]           free spheres, on the nodes' L2 projection
        B̃     (hat_end, hat_end + n h]   ghosts up to its middle, x_N = tilde_end - n h/2
        B̄     (tilde_end, (N_total - 1)D]  ``continuum_elements`` equal elements to the clamp,
                                          where the all-particle string's last sphere is fixed

    so N = W + n·spacings + ⌊n·spacings/2⌋ + 1 spheres.  W = 4, N_total = 21, spacings 4, one
    element each, 2 continuum elements is the report's partial overlap (`partial` at N = 11).
    The continuum's elements may be longer than the overlap's (a coarse B̄ is where the
    coupled model saves its cost)."""
    D = 2.0 * R
    h = spacings * D
    start = W * D
    hat_end = start + overlap_elements * h
    tilde_end = hat_end + overlap_elements * h
    clamp = D * (N_total - 1)
    n = overlap_elements * spacings
    nodes = np.concatenate([start + h * np.arange(2 * overlap_elements), np.linspace(tilde_end, clamp,
                                                                                      continuum_elements + 1)])
    return Window(particles=W + n + n // 2 + 1, nodes=nodes,
                  regions=RegionBounds(mesh_start=start, mesh_end=clamp, hat_end=hat_end, tilde_end=tilde_end))


def window_pieces(W: int, N_total: int, R: float, spacings: int = 4, overlap_elements: int = 1,
                  continuum_elements: int = 2) -> tuple:
    """`window`'s nodes as two `Positions` pieces: the overlap's ``start + h·k`` (k < 2n,
    an arange: no exact last node) and the continuum's linspace from tilde_end to the clamp."""
    D = 2.0 * R
    h = spacings * D
    start = W * D
    tilde_end = start + overlap_elements * h + overlap_elements * h
    n2 = 2 * overlap_elements
    return ((0, n2, start, h, float("nan")), mesh_piece(tilde_end, D * (N_total - 1), continuum_elements, n2))


def window_of(p: dict) -> Window:
    """`window` with the parameters of a resolved window scene ``p``."""
    return window(p["window"], p["total_particles"], p["de_radius"], p["overlap_spacings"], p["overlap_elements"],
                  p["continuum_elements"])


def check_window(p: dict) -> None:
    """The clamp (the all-particle string's last sphere) must lie beyond the overlap:
    total_particles - 1 > window + 2·overlap_elements·overlap_spacings (`SceneError`)."""

    need = p["window"] + 2 * p["overlap_elements"] * p["overlap_spacings"] + 2
    if p["total_particles"] < need:
        raise SceneError(
            f"total_particles = {p['total_particles']} leaves no continuum after window = {p['window']} and the "
            f"overlap (2 x {p['overlap_elements']} elements of {p['overlap_spacings']} spacings); allowed: "
            f"total_particles >= {need} (window + 2*overlap_elements*overlap_spacings + 2)")
