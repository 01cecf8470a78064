"""The model factory: a resolved scene → the runs to solve, each a `Run` with its layout
(`model.regions.Layout` from the positions of `scene.geometry`), contact law (`model.contact.HertzMindlin`,
§2.3), cross-section (`model.element.MicropolarSection`, §2.2) and the q̄ / q̂ factors (§2.4.3).

  beam, fig4   the FE rod alone, one run per mesh ("ne<Ne>")
  string       the DE string alone, the last sphere fixed ("string")
  fig8         both alone, no coupling: runs "de" and "fe"
  full         coupled, full overlap (eq. 122), one run "full"
  partial      coupled, partial overlap (eqs. 125-126), one run "partial"
  window       coupled, partial overlap: a DE window at the loaded end of a continuum that ends
               at a long string's clamp (`scene.geometry.window`), one run "window"
  wave         coupled, partial overlap, the rod calibrated to the string (`scene.wave`): run
               "wave", then "truth", the same string as particles only up to the clamp
               (``wave_runs``: both, coupled or truth)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.regions import Layout
from mpdem_petsc.scene import geometry as layouts

__all__ = ["Run", "section_of", "law_of", "string_positions", "build_runs"]

_ONE = (1.0, 1.0, 1.0)
_ZERO = (0.0, 0.0, 0.0)


@dataclass
class Run:
    """One solve of a scene: its layout and models, with a name for multi-run scenes."""

    name: str
    layout: Layout
    law: HertzMindlin | None
    section: MicropolarSection | None
    beam_form: str
    qbar: tuple
    qhat: tuple


def section_of(p) -> MicropolarSection:
    """The micropolar rod's cross-section and material of scene ``p`` (eq. 59)."""
    return MicropolarSection(
        E=p["fe_E"], nu=p["fe_nu"], radius=p["fe_radius"], kappa_ratio=p["fe_kappa"],
        gamma_factor=p["fe_gamma"], ell=p["fe_ell"],
    )


def law_of(p) -> HertzMindlin:
    """The Hertz-Mindlin contact law of scene ``p``'s spheres (eqs. 60-66)."""
    return HertzMindlin(
        E=p["de_E"], nu=p["de_nu"], radius=p["de_radius"], B=p["de_B"],
        radius_law=p["contact_radius"], moment_law=p["contact_moment"],
    )


def string_positions(p) -> np.ndarray:
    """Touching spheres from x = 0 at spacing 2R (`scene.geometry.string`)."""
    return layouts.string(p["particles"], p["de_radius"])


def _mesh_of(p, elements=None) -> tuple:
    """The mesh's one linspace piece (`scene.geometry.mesh`, by formula)."""
    return (layouts.mesh_piece(p["mesh_start"], p["mesh_end"], p["elements"] if elements is None else elements),)


def _rod(p, name, elements=None) -> Run:
    lay = Layout.of_positions(layouts.positions(0, p["fe_radius"], _mesh_of(p, elements)), p["fe_radius"],
                              coupled=False)
    return Run(name, lay, None, section_of(p), p["beam_form"], p["qbar"], _ZERO)


def _string(p, name) -> Run:
    lay = Layout.of_positions(layouts.positions(p["particles"], p["de_radius"]), p["de_radius"], coupled=False,
                              fix_last_particle=True)
    return Run(name, lay, law_of(p), None, "seed", _ONE, _ZERO)


def _coupled(p) -> Run:
    bounds = {} if p["model"] == "full" else dict(hat_end=p["hat_end"], tilde_end=p["tilde_end"])
    lay = Layout.of_positions(layouts.positions(p["particles"], p["de_radius"], _mesh_of(p)), p["de_radius"],
                              coupled=True, fe_radius=p["fe_radius"], mass_split=p.get("mass_split", "centroid"),
                              **bounds)
    return Run(p["model"], lay, law_of(p), section_of(p), p["beam_form"], p["qbar"], p["qhat"])


def _window(p) -> Run:
    w = layouts.window_of(p)  # (its nodes array is small: the window's few elements)
    pieces = layouts.window_pieces(p["window"], p["total_particles"], p["de_radius"], p["overlap_spacings"],
                                   p["overlap_elements"], p["continuum_elements"])
    lay = Layout.of_positions(layouts.positions(w.particles, p["de_radius"], pieces), p["de_radius"], coupled=True,
                              fe_radius=p["fe_radius"], hat_end=w.regions.hat_end, tilde_end=w.regions.tilde_end)
    return Run("window", lay, law_of(p), section_of(p), p["beam_form"], p["qbar"], p["qhat"])
def _truth(p) -> Run:
    """The wave scene's string as particles only, from x = 0 to the rod's clamp (its last
    sphere fixed there): the transmitted wave's reference."""
    n = int(round(p["mesh_end"] / (2.0 * p["de_radius"]))) + 1
    lay = Layout.of_positions(layouts.positions(n, p["de_radius"]), p["de_radius"], coupled=False,
                              fix_last_particle=True)
    return Run("truth", lay, law_of(p), None, "seed", _ONE, _ZERO)


def build_runs(p: dict) -> list[Run]:
    """The runs of the resolved scene ``p`` (module docstring), in the order they are solved."""
    model = p["model"]
    if model == "beam":
        return [_rod(p, f"ne{p['elements']}")]
    if model == "fig4":
        return [_rod(p, f"ne{ne}", ne) for ne in p["meshes"]]
    if model == "string":
        return [_string(p, "string")]
    if model == "fig8":
        return [_string(p, "de"), _rod(p, "fe")]
    if model == "window":
        return [_window(p)]
    if model == "wave":
        which = p.get("wave_runs", "both")
        return ([_coupled(p)] if which != "truth" else []) + ([_truth(p)] if which != "coupled" else [])
    return [_coupled(p)]
