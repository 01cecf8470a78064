"""The coupled model against the all-particle truth (issue 16).

The truth is a string of N_total spheres solved entirely as particles (scene model string,
the last sphere fixed); the coupled model is a window scene (`scene.geometry.window`: W spheres at
the loaded end, the §2.4.4 overlap, the rod up to the string's clamp) or the full overlap of
the same string (model full, §2.4.3: the mesh under every sphere, the report's benchmark for
nearly homogeneous deformation).  Both are solved through `simulation.Simulation` under the
same load path; the errors are those of the final step (the report's loads), per component c:

  window     e_c = max_{i ≤ W} |q_c,i − q*_c,i| / range_{i ≤ W} q*_c,i              c = qx, qy, ω
  continuum  e_c = max_{x_j ∈ B̄} |F_c(x_j) − q*_c,j| / range_{x_j ∈ B̄} q*_c,j      F = (u, v, θ)

with q* the truth's spheres, range = max − min (the truth's own displacement range over the
window's spheres 1 … W, or over B̄), F the rod's field at the truth's centroids x_j in the pure
continuum B̄ = (tilde_end, clamp) of the window layout (`model.fields.fe_field_at`).  The window's
displacement error is max(e_qx, e_qy), its rotation error e_ω.  Beside them the window's shift
in units of the contact overlap, s_c = max_{i ≤ W} |q_c,i − q*_c,i| / δn (c = qx, qy), δn the
truth's largest overlap q*_x,k − q*_x,k+1 over the window's contacts k = 1 … W.

Why these (docs/theory/truth.md §7, decision CT-11): in statics the window's error is one rigid shift
(docs/theory/truth.md §3), whose size is set by the overlap, not by the far field.  Dividing it by the
truth's largest displacement in the window (issue 16's measure) divided it by the far field's
rigid motion, which grows with N_total: the same 0.115 mm shift read 1.27e-3 at N_total = 201
and 1.27e-4 at 2001.  The window's own range and δn do not change when the far field grows, so
the same shift gives the same e_c and s_c at every N_total; a shift that does grow with the far
field (a rod calibrated at another load, §8) shows as growing.  e_c is undefined (NaN) for a
component whose truth is constant over the window (W = 1, or Fy = 0 for q_y).  Run times are
wall-clock set-up + solve of each model in this process (`Answer.seconds`).

The command line (``mpdem-truth``, ``python -m mpdem_petsc truth``) is `mpdem_petsc.cli.truth`.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from mpdem_petsc.model.fields import fe_field_at
from mpdem_petsc.scene import geometry as layouts
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.schema import MODEL_KEYS
from mpdem_petsc.simulation import Simulation

__all__ = ["Answer", "solve_scene", "truth_of", "full_overlap_of", "window_errors", "continuum_errors",
           "Comparison", "compare", "report"]

_DE_KEYS = MODEL_KEYS["string"]
_FULL_KEYS = MODEL_KEYS["full"]


@dataclass
class Answer:
    """The final state of one model: particles' (q_x, q_y, ω), the rod's nodes and dofs."""

    q: np.ndarray
    xp: np.ndarray
    nodes: np.ndarray
    fe_dofs: np.ndarray
    seconds: float
    unknowns: int
    iterations: int


def solve_scene(scene: str, overrides: dict) -> Answer:
    """Resolve ``scene`` with ``overrides`` (quiet, no results file) and solve it; raises the
    run's error."""

    t0 = time.perf_counter()
    sim = Simulation(resolve(scene, dict(overrides, quiet=True, output=""), where="argument"))
    try:
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    seconds = time.perf_counter() - t0
    if res.error is not None:
        raise res.error
    rr = res.runs[0]
    return Answer(q=rr.particles_q[-1], xp=rr.layout.xp.copy(), nodes=rr.layout.nodes.copy(), fe_dofs=rr.fe_dofs[-1],
                  seconds=seconds, unknowns=int(rr.n), iterations=int(rr.iterations.sum()))


def truth_of(p: dict) -> Answer:
    """The all-particle string of the resolved window scene ``p``: total_particles spheres."""
    kw = {k: p[k] for k in _DE_KEYS if k in p and k not in ("output", "quiet")}
    return solve_scene("string", dict(kw, particles=p["total_particles"]))


def full_overlap_of(p: dict) -> Answer:
    """The full overlap (model full) of the window scene's string: the mesh under all
    total_particles spheres, elements of the window's overlap length (the last one shorter
    when the string's length is no multiple of it)."""
    kw = {k: p[k] for k in _FULL_KEYS if k in p and k not in ("output", "quiet", "elements", "mesh_start",
                                                               "mesh_end", "particles")}
    n = p["total_particles"]
    kw.update(particles=n, elements=max(1, -(-(n - 1) // p["overlap_spacings"])), mesh_start=0.0)
    return solve_scene("full", kw)


def _relative(d, q_ref) -> np.ndarray:
    """``d`` over the range (max − min) of ``q_ref`` per column; NaN where the range is zero."""
    r = np.ptp(q_ref, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0, d / np.where(r > 0, r, 1.0), np.nan)


def _nanmax(*x) -> float:
    x = [v for v in x if np.isfinite(v)]
    return max(x) if x else float("nan")


def window_errors(q, q_truth, W: int) -> dict:
    """The window's errors over spheres 1 … W (module docstring): e_qx, e_qy, e_omega relative to
    the truth's range over the window, their maxima (displacement, rotation), the largest
    absolute differences (shift_qx, shift_qy [m], shift_omega [rad]), the truth's largest overlap
    δn over the window's W contacts (delta_n [m]) and the shifts in its units (qx_dn, qy_dn).
    ``q_truth`` needs W + 1 spheres (contact W joins sphere W to W + 1)."""
    q, q_truth = np.asarray(q, float), np.asarray(q_truth, float)
    d = np.abs(q[:W] - q_truth[:W]).max(axis=0)
    e = _relative(d, q_truth[:W])
    dn = float((q_truth[:W, 0] - q_truth[1:W + 1, 0]).max())
    out = dict(qx=float(e[0]), qy=float(e[1]), omega=float(e[2]))
    out.update(displacement=_nanmax(out["qx"], out["qy"]), rotation=out["omega"],
               shift_qx=float(d[0]), shift_qy=float(d[1]), shift_omega=float(d[2]), delta_n=dn,
               qx_dn=float(d[0] / dn) if dn > 0 else float("nan"),
               qy_dn=float(d[1] / dn) if dn > 0 else float("nan"))
    return out


def continuum_errors(nodes, fe_dofs, x_truth, q_truth, x_from: float) -> dict:
    """e_u, e_v, e_theta of the rod against the truth's spheres at x > ``x_from`` (B̄), relative
    to the truth's range there."""
    sel = (x_truth > x_from + 1e-9 * max(1.0, abs(x_from))) & (x_truth <= nodes[-1] * (1 + 1e-12))
    F = fe_field_at(nodes, fe_dofs, x_truth[sel])[0]
    qt = q_truth[sel]
    e = _relative(np.abs(F - qt).max(axis=0), qt)
    out = dict(u=float(e[0]), v=float(e[1]), theta=float(e[2]))
    out.update(displacement=_nanmax(out["u"], out["v"]), rotation=out["theta"])
    return out


@dataclass
class Comparison:
    """One coupled model against the truth: its errors, run times and sizes."""

    model: str  # window | full
    params: dict
    window: dict
    continuum: dict
    seconds: float
    seconds_truth: float
    unknowns: int
    unknowns_truth: int
    extra: dict = field(default_factory=dict)

    @property
    def speedup(self) -> float:
        return self.seconds_truth / self.seconds


def compare(p: dict, truth: Answer | None = None, model: str = "window") -> Comparison:
    """The window scene ``p`` (resolved), or its full-overlap equivalent (``model = "full"``),
    against ``truth`` (solved here when None)."""
    truth = truth or truth_of(p)
    ans = solve_scene("window", {k: p[k] for k in MODEL_KEYS["window"] if k not in ("output", "quiet")}) \
        if model == "window" else full_overlap_of(p)
    w = layouts.window_of(p)
    return Comparison(
        model=model, params=p, window=window_errors(ans.q, truth.q, p["window"]),
        continuum=continuum_errors(ans.nodes, ans.fe_dofs, truth.xp, truth.q, w.regions.tilde_end),
        seconds=ans.seconds, seconds_truth=truth.seconds, unknowns=ans.unknowns, unknowns_truth=truth.unknowns,
        extra=dict(iterations=ans.iterations, particles=int(ans.q.shape[0]), elements=int(ans.nodes.size - 1)))


# ---------------------------------------------------------------------- the CLI
def _e(x: float) -> str:
    return f"{x:.3e}" if np.isfinite(x) else "undefined (the truth's range is 0)"


def report(c: Comparison) -> list[str]:
    """The lines `main` prints for the comparison ``c``: every error says what it is relative to."""
    p, w, b = c.params, c.window, c.continuum
    W = p["window"]
    return [f"truth: string of {p['total_particles']} spheres, {c.unknowns_truth} unknowns, {c.seconds_truth:.3g} s",
            f"{c.model} model: {c.extra['particles']} spheres, {c.extra['elements']} elements, {c.unknowns} unknowns, "
            f"{c.seconds:.3g} s (speed-up {c.speedup:.3g})",
            f"window (spheres 1-{W}) error relative to the truth's range over the window: displacement "
            f"{_e(w['displacement'])} (q_x {_e(w['qx'])}, q_y {_e(w['qy'])}), rotation {_e(w['rotation'])}",
            f"window (spheres 1-{W}) shift in units of the truth's contact overlap delta_n = {w['delta_n']:.4e} m: "
            f"q_x {w['qx_dn']:.3e}, q_y {w['qy_dn']:.3e} (absolute: q_x {w['shift_qx']:.3e} m, "
            f"q_y {w['shift_qy']:.3e} m, omega {w['shift_omega']:.3e} rad)",
            f"continuum error relative to the truth's range over B-bar: displacement {_e(b['displacement'])} "
            f"(u {_e(b['u'])}, v {_e(b['v'])}), rotation {_e(b['rotation'])}"]



if __name__ == "__main__":  # the API module run as a script: point to the command
    sys.stderr.write("mpdem_petsc.studies.truth: error: this module is the API; the command is "
                     "python -m mpdem_petsc truth (or mpdem-truth)\n")
    sys.exit(2)
