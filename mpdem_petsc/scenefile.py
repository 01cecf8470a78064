"""Scene files: the TOML files a scene is read from and written to.

A scene file (README, "Scene files") names its ``model`` (a key of `MODEL_KEYS`), gives
parameter values at top level or in any table ([loads], [fe], [de], [coupling] ...), and
PETSc options in [petsc].  The presets (§2.2.4, §2.4.3, §2.4.4) are scene files shipped
inside the package, mpdem_petsc/presets/NAME.toml, found through importlib.resources:

  beam            the §2.2.4 cantilever (L = 20 cm, R = 0.5 cm, E = 10 GPa, Fx = Fy = 1 kN)
  fig4            beam on meshes of 2, 5, 10, 20 elements (force–displacement curves)
  string          21 glued spheres (§2.4.3 DE parameters), sphere 21 fixed
  full / fig9     full overlap, eq. 122, q̂ = (0.65, 0.5, 0.5), q̄ = (0.077, 5.5, 1.0)
  fig8            DE string alone and q̄-scaled FE alone, no coupling
  fig10           full overlap with q̂ = 0
  partial / fig12 partial overlap, eqs. 125-126, q̂ = 0, q̄ = (0.0195, 0.8, 0.85)
  fig12_unscaled  fig12 with q̄ = 1
  fig13           fig12 with q̂ = (0, 0, 0.9)
  wave            a packet through the overlap into the calibrated rod (issue 15, `wave`)

`load_scene_file` checks the keys (not the values: `Param.convert` does, in `resolve`);
`to_toml` writes a resolved scene back (``-print_scene``).  Reading only: nothing here
creates a file.
"""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path

from .schema import MODEL_KEYS, SceneError

SCENE_NAMES = (
    "beam", "fig4", "string", "full", "partial",
    "fig8", "fig9", "fig10", "fig12", "fig12_unscaled", "fig13", "wave",
)
#: the presets that integrate in time (the others are static: fig-by-fig load paths)
DYNAMIC_SCENES = ("wave",)

#: the presets are scene files shipped inside the package, mpdem_petsc/presets/NAME.toml
#: (package data, read through importlib.resources so that a wheel install finds them)
SCENE_DIR = resources.files("mpdem_petsc") / "presets"


def scene_file_for(name: str):
    """The packaged preset file of scene ``name`` (a `Traversable`; a Path when installed)."""
    path = SCENE_DIR / f"{name}.toml"
    if name not in SCENE_NAMES or not path.is_file():
        raise SceneError(f"unknown scene {name!r}; allowed: {', '.join(SCENE_NAMES)}")
    return path


def load_scene_file(path) -> tuple[str, dict, dict]:
    """(model, parameter values, PETSc options) of a TOML scene file, keys checked.

    ``path`` is a file name or a `Traversable` (a packaged preset)."""
    if isinstance(path, (str, os.PathLike)):
        path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise SceneError(f"scene file {str(path)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene file {str(path)!r} is not valid TOML: {exc}") from None
    model = data.pop("model", None)
    if model not in MODEL_KEYS:
        raise SceneError(
            f"{path}: key 'model' = {model!r} is not allowed; allowed: one of {', '.join(MODEL_KEYS)}"
        )
    values, petsc = {}, {}
    for key, val in data.items():
        if isinstance(val, dict):
            if key == "petsc":
                for k, v in val.items():
                    if isinstance(v, (dict, list)):
                        raise SceneError(f"{path}: [petsc] {k} = {v!r} must be a string, number or boolean")
                    petsc[k.lstrip("-")] = "" if v is True else str(v).lower() if isinstance(v, bool) else str(v)
                continue
            for k, v in val.items():
                values[k] = (v, f"{path}: [{key}] {k}")
        else:
            values[key] = (val, f"{path}: {key}")
    allowed = MODEL_KEYS[model]
    for k, (v, where) in values.items():
        if k not in allowed:
            raise SceneError(f"{where}: unknown key {k!r} for model {model!r}; allowed: {', '.join(allowed)}")
    return model, values, petsc


def scene_parameters(name: str) -> tuple[str, ...]:
    """The parameters that scene ``name`` reads (others are unknown for it)."""
    model, _, _ = load_scene_file(scene_file_for(name))
    return MODEL_KEYS[model]


def to_toml(p: dict, sources: dict | None = None) -> str:
    """The resolved scene ``p`` as a TOML scene file (``-print_scene``); ``sources`` gives
    each PETSc option's origin, written as a comment."""
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (tuple, list)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(v) if isinstance(v, float) else str(v)

    out = [f"# scene {p['scene']!r} fully resolved (SI units)", f'model = "{p["model"]}"', ""]
    out.append("[parameters]")
    for k in MODEL_KEYS[p["model"]]:
        out.append(f"{k} = {fmt(p[k])}")
    out += ["", "[petsc]"]
    for k, v in p.get("petsc", {}).items():
        src = (sources or {}).get(k)
        out.append(f'{k} = {fmt(v)}' + (f"  # {src}" if src else ""))
    return "\n".join(out) + "\n"
