"""Calibration of the continuum against the string (issue 16): the API; the command line is
`mpdem_petsc.cli.calibrate` (``mpdem-calibrate``, ``python -m mpdem_petsc calibrate``).

    >>> from mpdem_petsc.studies.calibration import calibrate
    >>> cal = calibrate("fig8", fit="moduli", tao={"tao_type": "blmvm"})
    >>> cal.values, cal.residual, cal.residual_hand
    >>> cal.write_toml("moduli.toml")

The fit itself is `studies.fitting` (misfit, parameter sets, the FE response) and `la.tao` (TAO).
The command line's options are listed in `mpdem_petsc.cli.calibrate`.
"""

from __future__ import annotations

import itertools
import os
import sys
import warnings
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import SceneError
from mpdem_petsc.io.atomic import write_atomically
from mpdem_petsc.la.tao import check_tao_type, minimize
from mpdem_petsc.scene.files import to_toml
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import solve
from mpdem_petsc.solvers.options import option_value
from mpdem_petsc.studies import fitting as cb

__all__ = ["Calibration", "check_fit_input", "calibrate", "fit_response", 
           "TAO_DEFAULTS", "TAO_TYPE", "DEFAULT_WEIGHTS", "OWN_OPTIONS"]

TAO_DEFAULTS = {"tao_brgn_regularization_type": "lm", "tao_gatol": "1e-13", "tao_grtol": "0", "tao_gttol": "0",
                "tao_max_it": "200"}
"""TAO's defaults here (the user's options win): brgn with a Levenberg-Marquardt damping
(PETSc's default proximal damping stops a zero-residual fit after one inexact step), and a
gradient tolerance that lets a zero-residual fit reach round-off."""
#: the default TAO type of each fit set: brgn (Gauss-Newton) for q̄; blmvm (projected
#: quasi-Newton) for the moduli, whose fit to the string ends on bounds (λ = 0, μ and γ on
#: theirs), where brgn's damped steps stall on the plateau of a rigid rod
TAO_TYPE = {"qbar": "brgn", "moduli": "blmvm"}

#: the misfit's weights of (u, v, θ): the displacements.  The report matches the displacements
#: ("the rotations of the FE and DE do not match closely", fig. 8) and the seed string's rotations
#: alternate 0, -R Fy/k_r, 0 … from sphere to sphere, which no rotation field of a rod can follow;
#: the rotation misfit is reported all the same (-fit_weights 1,1,1 fits it too)
DEFAULT_WEIGHTS = (1.0, 1.0, 0.0)
_PREFIXES = itertools.count(1)
OWN_OPTIONS = ("fit", "fit_lower", "fit_upper", "fit_steps", "fit_target", "fit_weights", "fit_output")


@dataclass
class Calibration:
    """A fit's outcome: fitted and hand-tuned (the scene's) values, misfits, TAO's verdict."""

    fit: str
    labels: tuple
    units: tuple
    values: np.ndarray
    hand: np.ndarray  # the scene's values of the fitted parameters (the start)
    lower: np.ndarray
    upper: np.ndarray
    residual: float
    residual_hand: float
    components: dict
    components_hand: dict
    de_tip: list
    ratios: np.ndarray
    ratios_hand: np.ndarray
    at_bound: list
    insensitive: list
    tao: object
    evaluations: int
    params: dict
    overrides: dict
    steps: str
    target: str
    weights: tuple
    unused_options: list = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.tao.converged

    def scene_params(self) -> dict:
        """The calibration scene with the fitted values (a resolved fig8 scene)."""
        return {**self.params, **self.overrides}

    def summary(self) -> list[str]:
        """The report's lines: fitted values against the hand-tuned ones, misfits, notes."""
        t = self.tao
        out = [f"calibration of scene {self.params['scene']!r} (fit {self.fit}, steps {self.steps}, target "
               f"{self.target}, weights {','.join(f'{w:g}' for w in self.weights)}): TAO {t.tao_type} "
               f"{t.reason_name} in {t.iterations} iterations, {self.evaluations} FE solves",
               f"  {'parameter':<12s} {'fitted':>14s} {'scene (start)':>14s}  bounds"]
        for k, lab in enumerate(self.labels):
            out.append(f"  {lab:<12s} {self.values[k]:14.6g} {self.hand[k]:14.6g}  [{self.lower[k]:g}, "
                       f"{self.upper[k]:g}] {self.units[k]}")
        qb = ", ".join(f"{x:g}" for x in self.params["qbar"])
        out.append(f"  misfit ||r|| (RMS, each component relative to the string's largest |q_c| over the fitted "
                   f"steps): fitted {self.residual:.4e}; hand-tuned (the scene's rod as given, "
                   f"q-bar = ({qb})) {self.residual_hand:.4e}")
        for name, c in (("fitted", self.components), ("hand-tuned", self.components_hand)):
            out.append(f"  {name:<10s} RMS / max misfit relative to the string's largest |q_c|: "
                       f"u {c['rms_u']:.3e} / {c['max_u']:.3e}, "
                       f"v {c['rms_v']:.3e} / {c['max_v']:.3e}, theta {c['rms_theta']:.3e} / {c['max_theta']:.3e}")
        fmt = lambda v: "(" + ", ".join(f"{x:.6e}" for x in v) + ")"  # noqa: E731
        out.append(f"  particle 1, last fitted step: DE (qx, qy, omega) = {fmt(self.de_tip)}; FE (u, v, theta) fitted "
                   f"{fmt(self.components['tip'])}, hand-tuned {fmt(self.components_hand['tip'])}")
        out.append("  (EA, GA, DI) over the scene's moduli with q-bar = 1: fitted " + fmt(self.ratios)
                   + ", hand-tuned " + fmt(self.ratios_hand))
        if self.fit == "qbar" and self.steps == "stages":
            out.append(f"  note: the fit reproduces the string's secant stiffness at Fx = {self.params['Fx']:g} N only "
                       "(Hertz: Fx D/delta_n grows as Fx^(1/3)); at another Fx the rod's strain is wrong on every "
                       "contact it replaces: refit per axial load (docs/theory/truth.md section 8)")
        for lab in self.insensitive:
            out.append(f"  note: the misfit does not depend on {lab} under this load path (held at its start value)")
        for lab in self.at_bound:
            out.append(f"  note: {lab} ends on a bound")
        return out

    def to_toml(self, path=None) -> str:
        """The fitted scene as a TOML scene file (model fig8), the fit's report as comments;
        ``path``: where it will be written (named in the comments that say how to use it)."""


        run, name = (str(path), os.path.basename(str(path))) if path else ("FILE.toml", "FILE.toml")
        head = ["# Calibrated continuum: python -m mpdem_petsc calibrate", "#"]
        head += ["# " + ln.strip() for ln in self.summary()]
        head += ["#", "# Run it (the string alone and the fitted rod alone):",
                 f"#   python -m mpdem_petsc -scene_file {run}",
                 "# Take its rod and spheres into another scene file (in the same folder):",
                 f'# include = "{name}"', ""]
        body = to_toml({**self.scene_params(), "petsc": {}}).splitlines()[1:]
        return "\n".join(head + body) + "\n"

    def write_toml(self, path) -> None:
        """`to_toml` written to ``path`` atomically (an earlier file is replaced whole or not at all)."""
        write_atomically(path, self.to_toml(path))


# ---------------------------------------------------------------------- input checks
def _vector(name, value, n, where):
    if value is None:
        return None
    try:
        parts = value.replace(" ", "").split(",") if isinstance(value, str) else list(np.atleast_1d(value))
        v = np.array([float(x) for x in parts], dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.size != n or not np.all(np.isfinite(v)):
        raise SceneError(f"{where}: {name} = {value!r} cannot be read; allowed: {n} comma-separated finite numbers")
    return v


def check_fit_input(p, fit, fit_lower, fit_upper, fit_steps, fit_target, fit_weights, where="argument"):
    """(lower, upper, weights) after checking every input of a calibration (`SceneError`)."""
    if p["model"] != "fig8":
        raise SceneError(f"scene {p['scene']!r} has model {p['model']!r}; allowed: a scene of model fig8 "
                         "(the string alone and the rod alone)")
    if fit not in cb.FIT_SETS:
        raise SceneError(f"{where}: fit = {fit!r} is not allowed; allowed: one of {', '.join(cb.FIT_SETS)}")
    for name, val, allowed in (("fit_steps", fit_steps, cb.STEPS), ("fit_target", fit_target, cb.TARGETS)):
        if val not in allowed:
            raise SceneError(f"{where}: {name} = {val!r} is not allowed; allowed: one of {', '.join(allowed)}")
    if fit == "moduli" and p["beam_form"] != "seed":
        raise SceneError("fit = moduli needs beam_form = seed: the symmetric form depends on mu and kappa only "
                         "through mu + kappa (allowed: fit = qbar, or beam_form = seed)")
    fs = cb.FIT_SETS[fit]
    n = len(fs.labels)
    w = _vector("fit_weights", fit_weights, 3, where)
    if np.any(w < 0) or not np.any(w > 0):
        raise SceneError(f"{where}: fit_weights = {fit_weights!r} is out of range; allowed: three numbers >= 0, "
                         "not all 0")
    lo0, hi0 = cb.default_bounds(fit, p)
    lo = _vector("fit_lower", fit_lower, n, where)
    hi = _vector("fit_upper", fit_upper, n, where)
    lo = lo0 if lo is None else lo
    hi = hi0 if hi is None else hi
    for k, lab in enumerate(fs.labels):
        for name, b in (("fit_lower", lo[k]), ("fit_upper", hi[k])):
            bad = b < fs.lowest[k] or (fs.open_low[k] and b == fs.lowest[k]) or b > fs.highest
            if bad:
                raise SceneError(f"{where}: {name} = {b:g} for {lab} is out of range; allowed: {fs.describe(k)}")
        if lo[k] > hi[k]:
            raise SceneError(f"{where}: fit_lower = {lo[k]:g} > fit_upper = {hi[k]:g} for {lab}; "
                             "allowed: fit_lower <= fit_upper")
    msg = cb.check_moduli_bounds(lo, hi, p["fe_ell"]) if fit == "moduli" else None
    if msg:
        raise SceneError(f"{where}: {msg}")
    return lo, hi, tuple(float(x) for x in w)


# ---------------------------------------------------------------------- the API
def _de_target(p, targets):
    """The string alone: (centroids, q at the fitted steps (S, Np, 3), its run)."""

    kw = {k: p[k] for k in cb._DE_KEYS if k in p and k != "output"}
    rr = solve("string", **dict(kw, quiet=True, output="")).runs[0]
    rows = cb.fitted_rows(rr.load, targets)
    return rr.layout.xp.copy(), rr.particles_q[rows]


def _tao_options(tao, prefix, fit):
    """Put the user's TAO options and the defaults under ``prefix``; returns (inserted names,
    the user's names)."""


    opts = PETSc.Options()
    user = {prefix + str(k).lstrip("-"): option_value(v) for k, v in (tao or {}).items()}
    for k in user:
        if not k[len(prefix):].startswith("tao_"):
            raise SceneError(f"tao: {k[len(prefix):]!r} is not a TAO option; allowed: tao_* options (tao_type, "
                             "tao_max_it, tao_monitor ...)")
    inserted = []
    for k, v in user.items():
        opts.setValue(k, v)
        inserted.append(k)
    for k, v in dict(TAO_DEFAULTS, tao_type=TAO_TYPE[fit]).items():
        if not opts.hasName(prefix + k):
            opts.setValue(prefix + k, v)
            inserted.append(prefix + k)

    try:
        check_tao_type(prefix + "tao_type", opts.getString(prefix + "tao_type"))
    except SceneError:
        for k in inserted:
            opts.delValue(k)
        raise
    given = list(user) if prefix else [k for k in opts.getAll() if k.startswith("tao_") and k not in inserted]
    return inserted, given


def calibrate(scene: str | None = None, *, scene_file=None, fit: str = "qbar", fit_lower=None, fit_upper=None,
              fit_steps: str = "stages", fit_target: str = "field", fit_weights=DEFAULT_WEIGHTS,
              tao: dict | None = None, options_prefix: str | None = None, **overrides) -> Calibration:
    """Fit the rod of a fig8 scene (default: the preset) to its string alone (module docstring).

    ``tao``: TAO options as a dict ({"tao_type": "pounders", "tao_monitor": True}) set under
    a prefix of this call's own (``calib_<n>_``) and removed afterwards; the driver passes
    ``options_prefix=""`` (its command line's options).  Raises `SceneError` for bad input,
    the solver's errors when a solve of the string fails."""

    p = resolve(scene or ("fig8" if scene_file is None else None), overrides, where="argument", scene_file=scene_file)
    check = check_fit_input(p, fit, fit_lower, fit_upper, fit_steps, fit_target, fit_weights)
    targets = cb.path_targets(p, fit_steps)
    x, q = _de_target(p, targets)
    return fit_response(p, x, q, fit=fit, bounds=check[:2], fit_steps=fit_steps, fit_target=fit_target,
                        weights=check[2], tao=tao, options_prefix=options_prefix)


def fit_response(p, x, q, *, fit, bounds, fit_steps, fit_target, weights, tao=None,
                 options_prefix=None) -> Calibration:
    """Fit the rod of the resolved fig8 scene ``p`` to the answer ``q`` (S, n, 3) at the
    centroids ``x`` at the fitted steps of ``fit_steps`` (the string's, or any other target:
    the tests give an FE answer of known moduli).  A parameter the misfit does not depend on
    at the start (q̄_θ without an end moment) is held at its start value."""


    lower, upper = (np.asarray(b, dtype=float) for b in bounds)
    targets = cb.path_targets(p, fit_steps)
    misfit = cb.Misfit.of(np.asarray(x, float), np.asarray(q, float), np.array(targets), fit_target, weights)
    hand = cb.initial_values(fit, p)
    pb = cb.CalibrationProblem.of(fit, p, misfit, lower, upper)
    s0 = pb.scaled(np.clip(hand, lower, upper))
    prefix = f"calib_{next(_PREFIXES)}_" if options_prefix is None else options_prefix
    opts = PETSc.Options()
    inserted, given = _tao_options(tao, prefix, fit)
    try:
        try:
            r_hand = misfit.residual(*pb.fe_dofs(None))
            J0 = pb.jacobian_of_scaled(s0)
            fixed = _insensitive(J0)
            out = _minimize_free(pb, s0, fixed, J0.shape[0], prefix, minimize)
        except ValueError as exc:  # a mesh that does not cover the string
            raise SceneError(str(exc)) from None
        unused = [k[len(prefix):] for k in given if not opts.used(k)]
    finally:
        for k in inserted:
            if opts.hasName(k):
                opts.delValue(k)
    cal = _outcome(pb, out, hand, lower, upper, r_hand, fixed, fit_steps, fit_target, weights)
    cal.unused_options = unused
    if unused and options_prefix is None:

        warnings.warn("TAO option(s) " + ", ".join(unused) + " were not read by TAO (misspelled, or not used by "
                      "the chosen type)", UserWarning, stacklevel=3)
    return cal


def _minimize_free(pb, s0, fixed, m, prefix, minimize):
    """TAO over the free variables only: a held parameter (index in ``fixed``) keeps its start
    value and is none of TAO's variables (a zero-width box of it would stop pounders).  The
    outcome's s is the full vector."""
    free = np.setdiff1d(np.flatnonzero(pb.upper > pb.lower), fixed)  # lower = upper: held as well
    labels = cb.FIT_SETS[pb.fit].labels
    if not free.size:
        raise SceneError("nothing to fit: every one of " + ", ".join(labels) + " is held (fit_lower = fit_upper, or "
                         "no effect under this load path and fit_weights); allowed: at least one free parameter")

    def full(z):
        s = s0.copy()
        s[free] = z
        return s

    out = minimize(lambda z: pb.residual_of_scaled(full(z)), lambda z: pb.jacobian_of_scaled(full(z), free),
                   s0[free], pb.lower[free], pb.upper[free], m, prefix, labels=[labels[k] for k in free])
    out.s = full(out.s)
    return out


def _insensitive(J) -> np.ndarray:
    """Indices of the columns of J (∂r/∂s) that are zero to round-off: parameters the misfit
    does not depend on."""
    norm = np.linalg.norm(J, axis=0)
    return np.flatnonzero(norm <= 1e-9 * max(float(norm.max()), 1e-300))


def _outcome(pb, out, hand, lower, upper, r_hand, fixed, steps, target, weights) -> Calibration:
    fit, p = pb.fit, pb.params
    values = pb.values(out.s)
    fs = cb.FIT_SETS[fit]
    insensitive = [fs.labels[k] for k in sorted(set(fixed) | set(_insensitive(pb.jacobian_of_scaled(out.s))))]
    span = np.maximum(upper - lower, 1e-300)
    at_bound = [lab for k, lab in enumerate(fs.labels)
                if lab not in insensitive and min(values[k] - lower[k], upper[k] - values[k]) <= 1e-9 * span[k]]
    nodes, D = pb.fe_dofs(values)
    comp_hand = pb.misfit.components(*pb.fe_dofs(None))
    return Calibration(
        fit=fit, labels=fs.labels, units=fs.units, values=values, hand=hand, lower=lower, upper=upper,
        residual=float(np.linalg.norm(pb.residual_of_scaled(out.s))),
        residual_hand=float(np.linalg.norm(r_hand)),
        components=pb.misfit.components(nodes, D), components_hand=comp_hand,
        de_tip=[float(v) for v in pb.misfit.q[-1, 0]], ratios=cb.stiffness_ratios(fit, values, p),
        ratios_hand=np.array(p["qbar"], float),
        at_bound=at_bound, insensitive=insensitive, tao=out, evaluations=pb.evaluations, params=p,
        overrides=cb.scene_overrides(fit, values, p), steps=steps, target=target, weights=weights)




if __name__ == "__main__":  # the API module run as a script: point to the command
    sys.stderr.write("mpdem_petsc.studies.calibration: error: this module is the API; the command is "
                     "python -m mpdem_petsc calibrate (or mpdem-calibrate)\n")
    sys.exit(2)
