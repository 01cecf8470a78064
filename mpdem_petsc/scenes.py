"""Scenes: every parameter with its default, unit and allowed range, and the report's presets.

A scene is a flat dict of resolved parameters (SI units).  `resolve` starts from a preset,
applies overrides (command-line options, a script's keyword arguments), validates every
value and returns the dict; `build_runs` turns it into the models of each run.

Presets (§2.2.4, §2.4.3, §2.4.4):
  beam            the §2.2.4 cantilever (L = 20 cm, R = 0.5 cm, E = 10 GPa, Fx = Fy = 1 kN)
  fig4            beam on meshes of 2, 5, 10, 20 elements (force–displacement curves)
  string          21 glued spheres (§2.4.3 DE parameters), sphere 21 fixed
  full / fig9     full overlap, eq. 122, q̂ = (0.65, 0.5, 0.5), q̄ = (0.077, 5.5, 1.0)
  fig8            DE string alone and q̄-scaled FE alone, no coupling
  fig10           full overlap with q̂ = 0
  partial / fig12 partial overlap, eqs. 125-126, q̂ = 0, q̄ = (0.0195, 0.8, 0.85)
  fig12_unscaled  fig12 with q̄ = 1
  fig13           fig12 with q̂ = (0, 0, 0.9)
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .contact import CONTACT_MOMENTS, CONTACT_RADII, HertzMindlin
from .element import BEAM_FORMS, MicropolarSection
from .partitioning import Layout


class SceneError(ValueError):
    """A parameter outside its allowed range, an unknown scene or option, a bad file."""


@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # real | int | str | triple | choice | bool
    unit: str
    help: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()

    def describe_range(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "a string"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        lb = "(" if (self.lo is None or self.lo_open) else "["
        rb = ")" if (self.hi is None or self.hi_open) else "]"
        what = "an integer" if self.kind in ("int", "intlist") else "a finite number"
        if self.kind == "intlist":
            what = "comma-separated integers, each"
        if self.kind == "triple":
            what = "three comma-separated finite numbers (u,v,theta), each"
        return f"{what} in {lb}{lo}, {hi}{rb}"

    def check_number(self, x, where) -> None:
        if not math.isfinite(x):
            raise SceneError(f"{where}: {self.name} = {x!r} is not finite; allowed: {self.describe_range()}")
        bad = (self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo))) or (
            self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi))
        )
        if bad:
            raise SceneError(f"{where}: {self.name} = {x!r} is out of range; allowed: {self.describe_range()}")

    def convert(self, value, where="option"):
        """Convert a string / number / list to this parameter's type and check its range."""
        try:
            if self.kind == "real":
                x = float(value)
                self.check_number(x, where)
                return x
            if self.kind == "int":
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise ValueError
                x = int(str(value).strip()) if not isinstance(value, (int, float)) else int(value)
                self.check_number(x, where)
                return x
            if self.kind == "triple":
                if isinstance(value, str):
                    parts = [p for p in value.replace(" ", "").split(",") if p != ""]
                else:
                    parts = list(value) if np.ndim(value) else [value]
                if len(parts) == 1:
                    parts = parts * 3
                if len(parts) != 3:
                    raise ValueError
                xs = tuple(float(p) for p in parts)
                for x in xs:
                    self.check_number(x, where)
                return xs
            if self.kind == "intlist":
                parts = value.replace(" ", "").split(",") if isinstance(value, str) else list(value)
                xs = tuple(int(str(x)) for x in parts if str(x) != "")
                if not xs:
                    raise ValueError
                for x in xs:
                    self.check_number(x, where)
                return xs
            if self.kind == "choice":
                v = str(value).strip()
                if v not in self.choices:
                    raise SceneError(
                        f"{where}: {self.name} = {value!r} is not allowed; allowed: {self.describe_range()}"
                    )
                return v
            if self.kind == "bool":
                if isinstance(value, bool):
                    return value
                v = str(value).strip().lower()
                if v in ("1", "true", "yes", "on", ""):
                    return True
                if v in ("0", "false", "no", "off"):
                    return False
                raise ValueError
            return str(value)
        except SceneError:
            raise
        except (TypeError, ValueError):
            raise SceneError(
                f"{where}: {self.name} = {value!r} cannot be read; allowed: {self.describe_range()}"
            ) from None


SCENE_NAMES = (
    "beam", "fig4", "string", "full", "partial",
    "fig8", "fig9", "fig10", "fig12", "fig12_unscaled", "fig13",
)

_P = [
    Param("load_steps", "int", "-", "load increments of each stage (Fx, then Fy and M)", 1, 10000),
    Param("Fx", "real", "N", "axial end force at x = 0 (+x compresses the string)", -1e12, 1e12),
    Param("Fy", "real", "N", "transverse end force at x = 0", -1e12, 1e12),
    Param("M", "real", "N*m", "end moment at x = 0 (conjugate to theta)", -1e12, 1e12),
    # FE (micropolar beam, §2.2)
    Param("elements", "int", "-", "number of micropolar finite elements", 1, 10**8),
    Param("mesh_start", "real", "m", "x of the first FE node", -1e6, 1e6),
    Param("mesh_end", "real", "m", "x of the last FE node (clamped)", -1e6, 1e6),
    Param("fe_E", "real", "Pa", "Young's modulus of the micropolar rod (eq. 59)", 0.0, 1e15, lo_open=True),
    Param("fe_nu", "real", "-", "Poisson's ratio of the micropolar rod (eq. 59)", -1.0, 0.5, True, True),
    Param("fe_radius", "real", "m", "radius of the rod's circular cross-section", 0.0, 1e6, lo_open=True),
    Param("fe_kappa", "real", "-", "kappa / mu", 0.0, 1e6),
    Param("fe_gamma", "real", "-", "gamma / (ell^2 mu)", 0.0, 1e12),
    Param("fe_ell", "real", "m", "micropolar length scale ell", 0.0, 1e6, lo_open=True),
    Param("beam_form", "choice", "-", "theta equation: as printed or with w_{1,2}sigma_21 kept", choices=BEAM_FORMS),
    Param("qbar", "triple", "-", "stiffness scaling of the FE u, v, theta rows (§2.4.3)", 0.0, 1e6, lo_open=True),
    # DE (Hertz-Mindlin string, §2.3)
    Param("particles", "int", "-", "number of spheres in the string", 2, 10**8),
    Param("de_radius", "real", "m", "sphere radius R", 0.0, 1e6, lo_open=True),
    Param("de_E", "real", "Pa", "Young's modulus of the spheres (eq. 60)", 0.0, 1e15, lo_open=True),
    Param("de_nu", "real", "-", "Poisson's ratio of the spheres (eq. 60)", -1.0, 0.5, True, True),
    Param("de_B", "real", "-", "rotational stiffness factor B (eq. 66)", 0.0, 1e12, lo_open=True),
    Param("contact_radius", "choice", "-", "a = dn^1/2 (seed) or a = (R0 dn)^1/2 (mindlin)", choices=CONTACT_RADII),
    Param("contact_moment", "choice", "-", "moment law as printed (seed) or rigid-rotation invariant", choices=CONTACT_MOMENTS),
    Param("initial_overlap_factor", "real", "-", "first guess: this factor x the closed-form overlap", 0.0, 1e6, lo_open=True),
    # coupling (§2.4)
    Param("qhat", "triple", "-", "energy factors q-hat (u, v, theta) in the overlap", 0.0, 1.0, hi_open=True),
    Param("hat_end", "real", "m", "right end of the full overlap B-hat (a mesh node)", -1e6, 1e6),
    Param("tilde_end", "real", "m", "right end of the partial overlap B-tilde (a mesh node)", -1e6, 1e6),
    # run
    Param("output", "str", "-", "results file (HDF5); none if empty"),
    Param("quiet", "bool", "-", "no progress lines on stderr"),
    Param("allow_large_deformation", "bool", "-",
          "accept answers outside the models' validity (overlap/R > 0.2, rotations or strains > 0.5)"),
]
PARAMS = {p.name: p for p in _P}

Param_meshes = Param("meshes", "intlist", "-", "element counts of the fig4 meshes", 1, 10**6)
PARAMS["meshes"] = Param_meshes

_LOADS = ("Fx", "Fy", "M", "load_steps")
_FE = ("elements", "mesh_start", "mesh_end", "fe_E", "fe_nu", "fe_radius", "fe_kappa", "fe_gamma", "fe_ell",
       "beam_form", "qbar")
_DE = ("particles", "de_radius", "de_E", "de_nu", "de_B", "contact_radius", "contact_moment",
       "initial_overlap_factor")
_RUN = ("output", "quiet", "allow_large_deformation")
#: the parameters each model reads; a scene file or option outside this set is an error
MODEL_KEYS = {
    "beam": _LOADS + _FE + _RUN,
    "fig4": _LOADS + tuple(k for k in _FE if k != "elements") + ("meshes",) + _RUN,
    "string": _LOADS + _DE + _RUN,
    "full": _LOADS + _FE + _DE + ("qhat",) + _RUN,
    "partial": _LOADS + _FE + _DE + ("qhat", "hat_end", "tilde_end") + _RUN,
    "fig8": _LOADS + _FE + _DE + _RUN,
}
_RUN_DEFAULTS = dict(output="", quiet=False, allow_large_deformation=False)

#: the presets are scene files shipped inside the package, mpdem_petsc/presets/NAME.toml
#: (package data, read through importlib.resources so that a wheel install finds them)
SCENE_DIR = resources.files(__package__) / "presets"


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


def resolve(name: str | None = None, overrides: dict | None = None, where: str = "option",
            scene_file=None) -> dict:
    """The fully resolved, validated parameters of a scene with ``overrides``.

    The scene is a preset ``name`` (the packaged file mpdem_petsc/presets/NAME.toml) or ``scene_file``;
    a user file's missing keys come from the preset of its model (beam, fig4, string,
    full, partial, fig8).  Overrides (options, keyword arguments) win over the file.
    """
    file_keys = set()
    if scene_file is not None:
        path = Path(scene_file)
        model, values, petsc = load_scene_file(path)
        name = name or path.stem
        file_keys = set(values)  # a user file's keys count as given (automatic layouts)
        _, base, base_petsc = load_scene_file(scene_file_for(model))
        values = {**base, **values}
        petsc = {**base_petsc, **petsc}
    else:
        name = name or "fig9"
        path = scene_file_for(name)
        model, values, petsc = load_scene_file(path)
    allowed = MODEL_KEYS[model]
    p = dict(_RUN_DEFAULTS, model=model, scene=name, scene_file=str(path), petsc=petsc)
    for k, (v, w) in values.items():
        p[k] = PARAMS[k].convert(v, w)
    missing = [k for k in allowed if k not in p]
    if missing:
        raise SceneError(f"{path}: missing key(s) {', '.join(missing)} for model {model!r}")
    given = set(file_keys)
    for key, value in (overrides or {}).items():
        if key not in PARAMS:
            raise SceneError(f"{where}: unknown parameter {key!r} for scene {name!r}")
        if key not in allowed:
            raise SceneError(f"{where}: parameter {key!r} does not apply to scene {name!r} (model {model!r})")
        p[key] = PARAMS[key].convert(value, where)
        given.add(key)
    if model == "full" and "mesh_end" not in given and given & {"particles", "de_radius", "mesh_start"}:
        # the mesh covers the string: spheres at 0, 2R, …, (N-1)2R, sphere N on the clamp
        p["mesh_end"] = 2.0 * p["de_radius"] * (p["particles"] - 1)
    regions = {"mesh_start", "mesh_end", "hat_end", "tilde_end"}
    if model == "partial" and not (given & regions) and given & {"particles", "de_radius"}:
        # §2.4.4's layout kept at the string's end, the open window B^DE growing with N:
        # with D = 2R and the last sphere at x_N = (N-1)D (x_N = 10 D for the report's 11),
        # mesh [x_N - 6D, x_N + 10D], B-hat = [x_N - 6D, x_N - 2D], B-tilde = (x_N - 2D, x_N + 2D];
        # the bounds are nodes when the number of elements is a multiple of 4.  (Scaling the
        # rod with N instead makes its bending compliance grow as N³: at 10⁵ spheres the tip
        # would move ~10⁷ m under 10 kN, beyond what float64 equilibrium can resolve.)
        D = 2.0 * p["de_radius"]
        xN = D * (p["particles"] - 1)
        p.update(mesh_start=xN - 6 * D, hat_end=xN - 2 * D, tilde_end=xN + 2 * D, mesh_end=xN + 10 * D)
    _check_consistency(p)
    return p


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


def check_output_path(path: str) -> None:
    """The results file must be creatable: an existing, writable folder, not a folder name."""
    if not path:
        return
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise SceneError(f"output = {path!r} is a folder; allowed: a file path in an existing, writable folder")
    if not folder.is_dir():
        raise SceneError(f"output = {path!r}: folder {str(folder)!r} does not exist; allowed: a file path in an "
                         "existing, writable folder")
    try:  # the only sure test: create (and remove) a file there, as the writer will
        fd, probe = tempfile.mkstemp(prefix=".mpdem_probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SceneError(f"output = {path!r}: cannot create files in folder {str(folder)!r} "
                         f"({exc.strerror})") from None


def _check_consistency(p: dict) -> None:
    check_output_path(p.get("output", ""))
    model = p["model"]
    if "mesh_start" in p and not p["mesh_end"] > p["mesh_start"]:
        raise SceneError(f"mesh_end = {p['mesh_end']:g} m must be > mesh_start = {p['mesh_start']:g} m")
    if model in ("string", "full", "partial", "fig8") and p["Fx"] <= 0.0:
        raise SceneError(
            f"Fx = {p['Fx']:g} N would open contact 1 at load step 1; allowed: Fx > 0 "
            "(Hertz contacts carry no tension and the axial preload carries the transverse load)"
        )
    if model == "partial":
        if not (p["mesh_start"] < p["hat_end"] <= p["tilde_end"] <= p["mesh_end"]):
            raise SceneError(
                "regions out of order: need mesh_start < hat_end <= tilde_end <= mesh_end, got "
                f"{p['mesh_start']:g} < {p['hat_end']:g} <= {p['tilde_end']:g} <= {p['mesh_end']:g} m"
            )


# ---------------------------------------------------------------------- models of a scene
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
    return MicropolarSection(
        E=p["fe_E"], nu=p["fe_nu"], radius=p["fe_radius"], kappa_ratio=p["fe_kappa"],
        gamma_factor=p["fe_gamma"], ell=p["fe_ell"],
    )


def law_of(p) -> HertzMindlin:
    return HertzMindlin(
        E=p["de_E"], nu=p["de_nu"], radius=p["de_radius"], B=p["de_B"],
        radius_law=p["contact_radius"], moment_law=p["contact_moment"],
    )


def string_positions(p) -> np.ndarray:
    """Touching spheres from x = 0 at spacing 2R."""
    return 2.0 * p["de_radius"] * np.arange(p["particles"], dtype=float)


def build_runs(p: dict) -> list[Run]:
    model = p["model"]
    none = np.zeros(0)
    if model in ("beam", "fig4"):
        meshes = p["meshes"] if model == "fig4" else (p["elements"],)
        runs = []
        for ne in meshes:
            nodes = np.linspace(p["mesh_start"], p["mesh_end"], int(ne) + 1)
            lay = Layout(xp=none, radius=p["fe_radius"], nodes=nodes, coupled=False)
            runs.append(Run(f"ne{ne}", lay, None, section_of(p), p["beam_form"], p["qbar"], (0.0, 0.0, 0.0)))
        return runs
    if model == "string":
        lay = Layout(xp=string_positions(p), radius=p["de_radius"], nodes=none, coupled=False,
                     fix_last_particle=True)
        return [Run("string", lay, law_of(p), None, "seed", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))]
    if model == "fig8":
        xs = string_positions(p)
        de = Layout(xp=xs, radius=p["de_radius"], nodes=none, coupled=False, fix_last_particle=True)
        nodes = np.linspace(p["mesh_start"], p["mesh_end"], p["elements"] + 1)
        fe = Layout(xp=none, radius=p["fe_radius"], nodes=nodes, coupled=False)
        return [
            Run("de", de, law_of(p), None, "seed", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
            Run("fe", fe, None, section_of(p), p["beam_form"], p["qbar"], (0.0, 0.0, 0.0)),
        ]
    nodes = np.linspace(p["mesh_start"], p["mesh_end"], p["elements"] + 1)
    xs = string_positions(p)
    if model == "full":
        lay = Layout(xp=xs, radius=p["de_radius"], nodes=nodes, coupled=True, fe_radius=p["fe_radius"])
    else:
        lay = Layout(xp=xs, radius=p["de_radius"], nodes=nodes, hat_end=p["hat_end"],
                     tilde_end=p["tilde_end"], coupled=True, fe_radius=p["fe_radius"])
    return [Run(model, lay, law_of(p), section_of(p), p["beam_form"], p["qbar"], p["qhat"])]
