"""Calibration of the continuum: the FE rod alone fitted to the DE string alone by least
squares on their responses under the report's load path, with PETSc TAO (issue 16).

The report tunes the rod by hand (§2.4.3, fig. 8: q̄ = (0.077, 5.5, 1.0), γ raised) and defers
the homogenization ⟨·⟩ to future work.  Here the two runs of a fig8 scene — the string alone
(the last sphere fixed) and the rod alone (clamped at x = L), the same loads at x = 0 — are
solved through `simulation.solve`, and TAO fits one parameter set (`FIT_SETS`):

  qbar     the row scalings q̄ = (q̄_u, q̄_v, q̄_θ) of K^D (§2.4.3); the moduli stay the scene's
  moduli   the micropolar moduli (λ, μ, κ, γ) of eqs. 12-15 and 59, with q̄ = 1

The misfit (`Misfit`), at every fitted load step s and particle i (target ``field``: every
particle; ``tip``: particle 1, the curves of fig. 8), per component c of (u, v, θ) against
(q_x, q_y, ω):

    r_{s,i,c} = w_c (F_c(x_i; s) − q_c,i(s)) / (Q_c √n_c)

with F the FE field at the centroid x_i (eqs. 52-53, `model.fields.fe_field_at`), Q_c the largest
|q_c| of the string over the fitted steps and n_c the number of terms of component c, so that
‖r‖² = Σ_c w_c² · (mean squared relative misfit of c): ‖r‖ is a root-mean-square relative
misfit.  A component the string never moves (Q_c = 0) is left out.

Fitted steps: ``stages`` (default) takes the end of each stage of the load path — Fx alone,
then Fx with Fy (and M): the report's loads.  The rod is linear, the Hertz string is not
(δn ∝ Fx^{2/3}), so a linear rod can match the string's axial response at one load only;
``all`` takes every load step of the path (a least-squares compromise over the curve).

TAO works on scaled variables (`CalibrationProblem`): the relative compliances p_ref/q̄ of a
q̄ fit, the relative moduli p/p_ref of a moduli fit (p_ref: the scene's value, or a modulus
scale where that is 0), with the bounds mapped alike.  Least-squares types (brgn,
pounders) get the residual r and its Jacobian; the others (blmvm, bqnls, lmvm, nm …) the
objective ½‖r‖² and its gradient Jᵀr.  The Jacobian is the central difference of r in s
(one-sided next to a bound): every column costs two FE solves of a few ms.  A trial point
outside the bounds (from a type that ignores them) is evaluated at its projection onto them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpdem_petsc.errors import SceneError
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.fields import fe_field_at
from mpdem_petsc.scene.schema import MODEL_KEYS
from mpdem_petsc.simulation import solve
from mpdem_petsc.solvers.loadpath import load_path

__all__ = ["FitSet", "initial_values", "reference_scales", "default_bounds", "check_moduli_bounds",
           "scene_overrides", "stiffness_ratios", "Misfit", "fitted_rows", "path_targets",
           "CalibrationProblem", "STEPS", "TARGETS", "FIT_SETS"]

#: the parameters of the DE string alone and of the FE rod alone in a fig8 scene
_DE_KEYS = tuple(k for k in MODEL_KEYS["string"])
_FE_KEYS = tuple(k for k in MODEL_KEYS["beam"])
STEPS = ("stages", "all")
TARGETS = ("field", "tip")


@dataclass(frozen=True)
class FitSet:
    """One set of fitted parameters: names, units and the allowed range of each."""

    name: str
    labels: tuple
    units: tuple
    lowest: tuple  # smallest allowed bound of each (closed unless in ``open_low``)
    open_low: tuple
    highest: float  # largest allowed bound (the scene's range of q̄; 1e15 for the moduli)

    def describe(self, k) -> str:
        lb = "(" if self.open_low[k] else "["
        return f"{lb}{self.lowest[k]:g}, {self.highest:g}]"


FIT_SETS = {
    "qbar": FitSet("qbar", ("qbar_u", "qbar_v", "qbar_theta"), ("-", "-", "-"), (0.0, 0.0, 0.0), (True, True, True),
                   1e6),
    "moduli": FitSet("moduli", ("lambda", "mu", "kappa", "gamma"), ("Pa", "Pa", "Pa", "N"),
                     (0.0, 0.0, 0.0, 0.0), (False, True, False, False), 1e15),
}


def initial_values(fit: str, p: dict) -> np.ndarray:
    """The scene's own values of the fitted parameters (the hand-tuned start)."""
    if fit == "qbar":
        return np.array(p["qbar"], dtype=float)
    s = _section(p)
    return np.array([s.lam, s.mu, s.kappa, s.gamma])


def reference_scales(fit: str, p: dict) -> np.ndarray:
    """p_ref of the scaled variables: the scene's value, or a modulus scale where it is 0."""
    p0 = initial_values(fit, p)
    if fit == "qbar":
        return np.where(p0 > 0, p0, 1.0)
    mu = _section(p).mu
    fallback = np.array([mu, mu, mu, mu * p["fe_ell"] ** 2])
    return np.where(p0 > 0, p0, fallback)


def default_bounds(fit: str, p: dict) -> tuple[np.ndarray, np.ndarray]:
    """Bounds when none are given: q̄ in [1e-6, 1e6]; λ, κ, γ in [0, 1e3 p_ref], μ in
    [1e-3 μ0, 1e3 μ0] (p_ref: `reference_scales`), inside `check_moduli_bounds`."""
    if fit == "qbar":
        return np.full(3, 1e-6), np.full(3, 1e6)
    ref = reference_scales(fit, p)
    return np.array([0.0, 1e-3 * ref[1], 0.0, 0.0]), 1e3 * ref


def check_moduli_bounds(lower, upper, ell) -> str | None:
    """Why the box of moduli bounds holds a point the scene cannot express, or None.

    The rod takes (λ, μ, κ, γ) through the scene's fe_E, fe_nu (eq. 59 inverted), fe_kappa =
    κ/μ ≤ 1e6 and fe_gamma = γ/(ℓ²μ) ≤ 1e12; λ/μ ≤ 1e12 keeps ν = λ/(2(λ+μ)) below 0.5 in
    float64.  Over the box the ratios are largest at the smallest μ."""
    mu = lower[1]
    for what, top, limit in (("kappa", upper[2] / mu, 1e6), ("gamma / ell^2", upper[3] / (ell**2 * mu), 1e12),
                             ("lambda", upper[0] / mu, 1e12)):
        if top > limit:
            return (f"fit_upper of {what} over fit_lower of mu = {top:.3g} exceeds {limit:g} (the scene's range of "
                    f"fe_kappa, fe_gamma, fe_nu); allowed: a box of moduli whose ratios stay within it")
    return None


def scene_overrides(fit: str, values, p: dict) -> dict:
    """The scene parameters that give the rod the fitted ``values`` (SI).

    moduli: eq. 59 inverted, E = μ(3λ + 2μ)/(λ + μ), ν = λ/(2(λ + μ)), and κ/μ, γ/(ℓ²μ) as
    the scene's fe_kappa, fe_gamma (ℓ kept), with q̄ = 1."""
    v = np.asarray(values, dtype=float)
    if fit == "qbar":
        return {"qbar": tuple(float(x) for x in v)}
    lam, mu, kap, gam = (float(x) for x in v)
    return {"fe_E": mu * (3.0 * lam + 2.0 * mu) / (lam + mu), "fe_nu": lam / (2.0 * (lam + mu)),
            "fe_kappa": kap / mu, "fe_gamma": gam / (p["fe_ell"] ** 2 * mu), "qbar": (1.0, 1.0, 1.0)}


def _section(p) -> MicropolarSection:
    return MicropolarSection(E=p["fe_E"], nu=p["fe_nu"], radius=p["fe_radius"], kappa_ratio=p["fe_kappa"],
                             gamma_factor=p["fe_gamma"], ell=p["fe_ell"])


def stiffness_ratios(fit: str, values, p: dict) -> np.ndarray:
    """(EA, GA, DI) of the fitted rod, each q̄-scaled, over those of the scene's moduli with
    q̄ = 1: for a q̄ fit the q̄ itself; for a moduli fit its equivalent row scalings."""
    if fit == "qbar":
        return np.asarray(values, dtype=float)
    s0, s1 = _section(p), _section({**p, **scene_overrides(fit, values, p)})
    return np.array([s1.EA / s0.EA, s1.GA / s0.GA, s1.DI / s0.DI])


# ---------------------------------------------------------------------- the misfit
@dataclass
class Misfit:
    """The string's answer at the fitted steps and the weights of the misfit (module
    docstring): ``x`` the centroids compared, ``q`` (S, n, 3) their (q_x, q_y, ω),
    ``scale`` (3,) the Q_c, ``weights`` (3,) the w_c / (Q_c √n_c) (0 for a left-out c)."""

    x: np.ndarray
    q: np.ndarray
    loads: np.ndarray
    scale: np.ndarray
    weights: np.ndarray

    @classmethod
    def of(cls, x, q, loads, target: str, w) -> "Misfit":
        if target == "tip":
            x, q = x[:1], q[:, :1]
        scale = np.max(np.abs(q), axis=(0, 1))
        n = q.shape[0] * q.shape[1]
        used = scale > 0
        weights = np.where(used, np.asarray(w, float) / np.where(used, scale, 1.0) / math.sqrt(n), 0.0)
        return cls(x=np.asarray(x, float), q=q, loads=loads, scale=scale, weights=weights)

    def residual(self, nodes, fe_dofs) -> np.ndarray:
        """r (S·n·3,) of the FE dof vectors ``fe_dofs`` (S, nD) on ``nodes``."""
        return ((fe_field_at(nodes, fe_dofs, self.x) - self.q) * self.weights).ravel()

    def components(self, nodes, fe_dofs) -> dict:
        """Per component: RMS and max relative misfit, and the tip values at the last step."""
        rel = (fe_field_at(nodes, fe_dofs, self.x) - self.q) / np.where(self.scale > 0, self.scale, 1.0)
        names = ("u", "v", "theta")
        out = {f"rms_{c}": float(np.sqrt(np.mean(rel[..., k] ** 2))) for k, c in enumerate(names)}
        out.update({f"max_{c}": float(np.max(np.abs(rel[..., k]))) for k, c in enumerate(names)})
        out["tip"] = [float(t) for t in fe_field_at(nodes, fe_dofs[-1:], self.x[:1])[0, 0]]
        return out


def fitted_rows(loads, targets) -> list[int]:
    """Row of ``loads`` (S, 3) holding each of the ``targets`` loads (the last such row)."""
    rows = []
    for t in targets:
        hit = np.flatnonzero(np.all(np.isclose(loads, t, rtol=1e-12, atol=0.0), axis=1))
        if not hit.size:
            raise SceneError(f"load {tuple(t)} of the fitted steps was not recorded by the run")
        rows.append(int(hit[-1]))
    return rows


def path_targets(p: dict, steps: str) -> list[np.ndarray]:
    """The loads of the fitted steps: the end of each stage, or every step of the path."""

    path = load_path(p["Fx"], p["Fy"], p["M"], p["load_steps"])
    if steps == "all":
        return path
    n = p["load_steps"]
    return [path[n - 1]] + ([path[-1]] if len(path) > n else [])


# ---------------------------------------------------------------------- the fit problem
@dataclass
class CalibrationProblem:
    """The FE response as a function of the fitted parameters, and its misfit against the
    target: every evaluation is a `simulation.solve` of the rod alone (scene model beam).

    TAO's variables s: the compliances s = p_ref/q̄ for q̄ (the rod's answer is nearly linear
    in them: u ∝ 1/q̄_u, v, θ ∝ 1/q̄_v), the scaled moduli s = p/p_ref for (λ, μ, κ, γ) (which
    may be 0); `values` and `scaled` convert, ``lower``/``upper`` bound s."""

    fit: str
    params: dict
    misfit: Misfit
    ref: np.ndarray
    lower: np.ndarray  # bounds of s
    upper: np.ndarray
    evaluations: int = 0
    _cache: dict = field(default_factory=dict)

    @classmethod
    def of(cls, fit, params, misfit, lower, upper) -> "CalibrationProblem":
        """With the bounds ``lower``, ``upper`` of the parameters (SI)."""
        ref = reference_scales(fit, params)
        pb = cls(fit=fit, params=params, misfit=misfit, ref=ref, lower=np.zeros(ref.size), upper=np.zeros(ref.size))
        a, b = pb.scaled(lower), pb.scaled(upper)
        pb.lower, pb.upper = np.minimum(a, b), np.maximum(a, b)
        return pb

    def values(self, s) -> np.ndarray:
        s = np.clip(np.asarray(s, float), self.lower, self.upper)
        return self.ref / s if self.fit == "qbar" else s * self.ref

    def scaled(self, values) -> np.ndarray:
        v = np.asarray(values, float)
        return self.ref / v if self.fit == "qbar" else v / self.ref

    def fe_dofs(self, values=None):
        """(nodes, fe_dofs (S, nD)) at the fitted steps of the rod with the fitted ``values``
        (None: the scene's rod as given, q̄ and moduli)."""

        key = None if values is None else tuple(float(v) for v in values)
        if key not in self._cache:
            p = self.params
            kw = {k: p[k] for k in _FE_KEYS if k in p}
            if values is not None:
                kw.update(scene_overrides(self.fit, values, p))
            kw.update(quiet=True, output="", allow_large_deformation=True)
            self.evaluations += 1
            rr = solve("beam", **kw).runs[0]
            rows = fitted_rows(rr.load, self.misfit.loads)
            self._cache[key] = (rr.layout.nodes.copy(), rr.fe_dofs[rows])
        return self._cache[key]

    def residual_of_scaled(self, s) -> np.ndarray:
        return self.misfit.residual(*self.fe_dofs(self.values(s)))

    def jacobian_of_scaled(self, s, columns=None) -> np.ndarray:
        """∂r/∂s by central differences (one-sided next to a bound), step 1e-5·max(|s_k|, 1);
        only the ``columns`` given (default: all)."""
        s = np.clip(np.asarray(s, float), self.lower, self.upper)
        cols = []
        for k in range(s.size) if columns is None else columns:
            h = 1e-5 * max(abs(s[k]), 1.0)
            hi, lo = min(s[k] + h, self.upper[k]), max(s[k] - h, self.lower[k])
            if hi == lo:  # a fixed parameter (lower = upper)
                cols.append(np.zeros(self.residual_of_scaled(s).size))
                continue
            sp, sm = s.copy(), s.copy()
            sp[k], sm[k] = hi, lo
            cols.append((self.residual_of_scaled(sp) - self.residual_of_scaled(sm)) / (hi - lo))
        return np.stack(cols, axis=1)
