"""``python -m mpdem_petsc truth`` (console script ``mpdem-truth``): the coupled model against the
all-particle truth from the command line; the API and the measures are `mpdem_petsc.studies.truth`.

    mpdem-truth -scene_file window_k0.toml     # a window scene file (or -scene window)
    python -m mpdem_petsc truth -window 20 -total_particles 201 -model full

prints both errors and the run times of a window scene (any parameter of model window as an
option, ``-model full`` for its full overlap); exit 2 for bad input, 3 for a failed solve.
PETSc reads its command line when petsc4py is first imported: `main` calls
`mpdem_petsc.la.start.init_petsc` first and imports the PETSc layers after it.
"""

from __future__ import annotations

import sys

from mpdem_petsc.errors import ConvergenceError, SceneError
from mpdem_petsc.la.start import init_petsc
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.schema import PARAMS

__all__ = ["main"]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    init_petsc(argv, "truth")
    # after init_petsc (module docstring): the PETSc layers
    from petsc4py import PETSc

    from mpdem_petsc.solvers.options import looks_like_petsc
    from mpdem_petsc.studies.truth import compare, report

    def fail(msg, code=2):
        sys.stderr.write(f"mpdem_petsc.truth: error: {msg}\n")
        return code

    opts = PETSc.Options()
    get = lambda k: opts.getString(k, "") if opts.hasName(k) else None  # noqa: E731
    for k in opts.getAll():
        if k not in ("options_left", "scene", "scene_file", "model") and k not in PARAMS and not looks_like_petsc(k):
            return fail(f"unknown option -{k}: neither -scene, -scene_file, -model nor a parameter of model window")
    model = get("model") or "window"
    overrides = {k: opts.getString(k, "") for k in PARAMS if opts.hasName(k)}
    try:
        if model not in ("window", "full"):
            raise SceneError(f"option -model {model}: not allowed; allowed: one of window, full")
        scene_file = get("scene_file")
        p = resolve(get("scene") or (None if scene_file else "window"), overrides, scene_file=scene_file)
        if p["model"] != "window":
            raise SceneError(f"scene {p['scene']!r} has model {p['model']!r}; allowed: a scene of model window")
        c = compare(p, model=model)
    except SceneError as exc:
        return fail(str(exc))
    except ConvergenceError as exc:
        return fail(f"solver failure: {exc}", 3)
    sys.stdout.write("\n".join(report(c)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
