"""``python -m mpdem_petsc calibrate`` (console script ``mpdem-calibrate``): fit the continuum to
the string (issue 16) from the command line; the API is `mpdem_petsc.studies.calibration`.

    mpdem-calibrate -scene fig8 -fit qbar -fit_output qbar.toml
    python -m mpdem_petsc calibrate -fit moduli -tao_type pounders -tao_monitor -fit_output moduli.toml

PETSc reads its command line when petsc4py is first imported, so `main` calls
`mpdem_petsc.la.start.init_petsc` first and imports the PETSc layers after it (the imports
inside `main`, the one reason besides optional dependencies for an import inside a function).

Options: every parameter of the scene (model fig8: the string alone and the rod alone), and

  -fit qbar|moduli          the fitted set: q̄ = (q̄_u, q̄_v, q̄_θ), or (λ, μ, κ, γ) with q̄ = 1
  -fit_lower a,b,..         bounds of the fitted parameters (SI: λ, μ, κ in Pa, γ in N)
  -fit_upper a,b,..
  -fit_steps stages|all     the stage ends of the load path (the report's loads) or every step
  -fit_target field|tip     every particle, or particle 1 (the curves of fig. 8)
  -fit_weights u,v,theta    weights of the three components of the misfit
  -fit_output FILE.toml     write the fitted scene (a fig8 scene file; other scene files take its
                            rod and spheres with ``include = "FILE.toml"``)
  -tao_*                    TAO's options (-tao_type brgn|pounders|blmvm|…, -tao_monitor …)

Exit codes: 0 fitted; 2 bad input (one line naming the option and the allowed range); 3 TAO
or a solve did not converge.
"""

from __future__ import annotations

import sys

from mpdem_petsc.errors import ContactOpeningError, ConvergenceError, SceneError, TaoFailure, ValidityError
from mpdem_petsc.la.start import init_petsc
from mpdem_petsc.scene.resolve import check_output_path
from mpdem_petsc.scene.schema import MODEL_KEYS, PARAMS

__all__ = ["main"]


def _fail(msg, code=2):
    sys.stderr.write(f"mpdem_petsc.calibrate: error: {msg}\n")
    return code


def _help(out):
    out.write(__doc__.split("Options:")[1].split("Exit codes")[0].strip("\n") + "\n")
    out.write("  scene parameters (model fig8): " + " ".join("-" + k for k in MODEL_KEYS["fig8"]) + "\n")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    init_petsc(argv, "calibrate")
    # after init_petsc (module docstring): the PETSc layers
    from petsc4py import PETSc

    from mpdem_petsc.solvers.options import looks_like_petsc
    from mpdem_petsc.studies.calibration import DEFAULT_WEIGHTS, OWN_OPTIONS, calibrate

    opts = PETSc.Options()
    if opts.hasName("help"):
        _help(sys.stdout)
        return 0
    names = [k for k in opts.getAll() if k != "options_left"]
    for k in names:
        if k in OWN_OPTIONS or k in ("scene", "scene_file") or k in PARAMS or k.startswith("tao_"):
            continue
        if looks_like_petsc(k) and not any(t in k.split("_") for t in ("snes", "ksp", "pc", "mat", "ts")):
            continue  # a global PETSc option (-log_view …)
        return _fail(f"unknown option -{k}: neither a calibration option, a parameter of model fig8 "
                     f"({', '.join(MODEL_KEYS['fig8'][:4])} …, see -help) nor a TAO option (-tao_*)")
    get = lambda k, d=None: opts.getString(k, "") if opts.hasName(k) else d  # noqa: E731
    overrides = {k: opts.getString(k, "") for k in PARAMS if opts.hasName(k)}
    path = get("fit_output")
    try:
        if path:
            check_output_path(path)
        cal = calibrate(get("scene"), scene_file=get("scene_file"), fit=get("fit", "qbar"),
                        fit_lower=get("fit_lower"), fit_upper=get("fit_upper"), fit_steps=get("fit_steps", "stages"),
                        fit_target=get("fit_target", "field"), fit_weights=get("fit_weights", DEFAULT_WEIGHTS),
                        options_prefix="", **overrides)
    except SceneError as exc:
        return _fail(str(exc))
    except Exception as exc:  # the solver's errors: bad loads (exit 2) or a failed solve (3)
        if isinstance(exc, (ContactOpeningError, ValidityError)):
            return _fail(str(exc))
        if isinstance(exc, ConvergenceError):
            return _fail(f"solver failure: {exc}", 3)
        if isinstance(exc, TaoFailure):
            return _fail(str(exc), 3)
        raise
    sys.stdout.write("\n".join(cal.summary()) + "\n")
    if not cal.converged:
        return _fail(f"TAO did not converge ({cal.tao.reason_name} after {cal.tao.iterations} iterations); "
                     "nothing written", 3)
    if path:
        try:
            cal.write_toml(path)
        except OSError as exc:
            return _fail(f"cannot write {path!r}: {exc.strerror or exc}; nothing written", 4)
        sys.stdout.write(f"wrote {path}\n")
    if cal.unused_options:
        return _fail("unknown option(s) " + ", ".join("-" + k for k in cal.unused_options) + ": not read by TAO")
    return 0


if __name__ == "__main__":
    sys.exit(main())
