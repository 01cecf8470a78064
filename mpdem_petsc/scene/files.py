"""Scene files: the TOML files a scene is read from and written to.

A scene file (docs/guide/scene-files.md) names its ``model`` (a key of `MODEL_KEYS`), gives
parameter values at top level or in any table ([loads], [fe], [de], [coupling] ...), and
PETSc options in [petsc].  The presets (§2.2.4, §2.4.3, §2.4.4) are scene files shipped
inside the package, mpdem_petsc/scene/presets/NAME.toml, found through importlib.resources:

  beam            the §2.2.4 cantilever (L = 20 cm, R = 0.5 cm, E = 10 GPa, Fx = Fy = 1 kN)
  fig4            beam on meshes of 2, 5, 10, 20 elements (force–displacement curves)
  string          21 glued spheres (§2.4.3 DE parameters), sphere 21 fixed
  full / fig9     full overlap, eq. 122, q̂ = (0.65, 0.5, 0.5), q̄ = (0.077, 5.5, 1.0)
  fig8            DE string alone and q̄-scaled FE alone, no coupling
  fig10           full overlap with q̂ = 0
  partial / fig12 partial overlap, eqs. 125-126, q̂ = 0, q̄ = (0.0195, 0.8, 0.85)
  fig12_unscaled  fig12 with q̄ = 1
  fig13           fig12 with q̂ = (0, 0, 0.9)
  window          a DE window of 20 spheres at the loaded end of a 201-sphere string, then the
                  §2.4.4 overlap and the continuum up to the string's clamp (issue 16)
  wave            a packet through the overlap into the calibrated rod (issue 15, `scene.wave`)

The list of scenes is the folder's content (`SCENE_NAMES`, read from it): ``-help`` prints it
with each preset's first comment line, and a test checks the list in docs/guide/driver.md against it.

A scene file may take the materials of other scene files with ``include = "FILE.toml"`` (or a
list; relative to the including file): the keys of `INCLUDED_KEYS` that the including model
reads — the rod's material, section and q̄, the spheres' — not their geometry, loads or run
settings.  The including file's own keys win over the included ones, later includes over
earlier ones.  This is how a calibrated continuum (``python -m mpdem_petsc calibrate
-fit_output FILE.toml``) enters other scenes.

`load_scene_file` checks the keys (not the values: `Param.convert` does, in `resolve`);
`to_toml` writes a resolved scene back (``-print_scene``).  Reading only: nothing here
creates a file.
"""

from __future__ import annotations

import difflib
import os
import re
import tomllib
from importlib import resources
from pathlib import Path

from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.schema import MODEL_KEYS

__all__ = ["scene_summary", "closest", "scene_file_for", "load_scene_file", "scene_parameters", "to_toml",
           "SCENE_DIR", "SCENE_NAMES", "DYNAMIC_SCENES", "INCLUDED_KEYS"]

#: the presets are scene files shipped inside the package, mpdem_petsc/scene/presets/NAME.toml
#: (package data, read through importlib.resources so that a wheel install finds them)
SCENE_DIR = resources.files("mpdem_petsc.scene") / "presets"


def _natural(name: str):
    """Sort key: fig4 < fig8 < fig10 < fig12 < fig12_unscaled."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


#: the preset scenes: every NAME.toml of the presets folder, so that no list of them (the
#: driver's -help, the error messages, docs/guide/driver.md, checked by a test) can drift from it
SCENE_NAMES = tuple(sorted((f.name[:-5] for f in SCENE_DIR.iterdir() if f.name.endswith(".toml")), key=_natural))
#: the presets that integrate in time (the others are static: fig-by-fig load paths)
DYNAMIC_SCENES = ("wave",)


def scene_summary(name: str, width: int = 96) -> str:
    """The first sentence of preset ``name``'s leading comment (its description, for -help),
    cut at a word to ``width`` characters."""
    words = []
    for line in (SCENE_DIR / f"{name}.toml").read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        words += line.lstrip("#").split()
    text = " ".join(words)
    m = re.search(r"\.(\s+[A-Z]|$)", text)  # (not "Fig. 9", "eq. 122")
    text = text[: m.start() + 1] if m else text
    if len(text) > width:
        text = text[: text.rfind(" ", 0, width - 3)].rstrip(",;:") + " ..."
    return text


def closest(word: str, choices, cutoff: float = 0.6) -> str | None:
    """The nearest of ``choices`` to ``word`` (a did-you-mean hint), or None."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=cutoff)
    return close[0] if close else None


def scene_file_for(name: str):
    """The packaged preset file of scene ``name`` (a `Traversable`; a Path when installed)."""
    path = SCENE_DIR / f"{name}.toml"
    if name not in SCENE_NAMES or not path.is_file():
        near = closest(name, SCENE_NAMES)
        hint = f" (did you mean {near!r}?)" if near else ""
        raise SceneError(f"unknown scene {name!r}{hint}; allowed: {', '.join(SCENE_NAMES)}")
    return path


#: what ``include`` takes from another scene file: the materials of the rod and the spheres
INCLUDED_KEYS = ("fe_E", "fe_nu", "fe_radius", "fe_kappa", "fe_gamma", "fe_ell", "beam_form", "qbar",
                 "de_radius", "de_E", "de_nu", "de_B", "contact_radius", "contact_moment")


def _included(path, names, model, seen) -> dict:
    """The `INCLUDED_KEYS` values (that ``model`` reads) of the files ``names`` included by
    ``path``, later files winning."""
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SceneError(f"{path}: include = {names!r}; allowed: a file name or a list of file names")
    if not isinstance(path, Path):
        raise SceneError(f"{path}: a packaged preset cannot include other files")
    out = {}
    for name in names:
        target = (path.parent / name).resolve()
        if target in seen:
            raise SceneError(f"{path}: include = {name!r} includes itself (a cycle through {str(target)!r})")
        _, values, _ = load_scene_file(target, seen | {target})
        out.update({k: v for k, v in values.items() if k in INCLUDED_KEYS and k in MODEL_KEYS[model]})
    return out


def load_scene_file(path, _seen=frozenset()) -> tuple[str, dict, dict]:
    """(model, parameter values, PETSc options) of a TOML scene file, keys checked, its
    ``include`` files' materials merged under its own keys.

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
    include = data.pop("include", None)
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
    if include is not None:
        me = path.resolve() if isinstance(path, Path) else path
        values = {**_included(path, include, model, _seen | {me}), **values}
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
