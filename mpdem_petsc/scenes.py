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
from dataclasses import dataclass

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
        what = "an integer" if self.kind == "int" else "a finite number"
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
                if isinstance(value, float) and not value.is_integer():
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
]
PARAMS = {p.name: p for p in _P}

# §2.2.4 beam and §2.4.3 materials
_BEAM = dict(
    model="beam", elements=5, mesh_start=0.0, mesh_end=0.2, fe_E=10e9, fe_nu=0.3, fe_radius=0.005,
    fe_kappa=0.1, fe_gamma=0.05, fe_ell=0.01, beam_form="seed", qbar=(1.0, 1.0, 1.0),
    Fx=1e3, Fy=1e3, M=0.0, load_steps=4,
)
_DE = dict(
    particles=21, de_radius=0.005, de_E=29e9, de_nu=0.25, de_B=50.0, contact_radius="seed",
    contact_moment="seed", initial_overlap_factor=1.0,
)
_FE243 = dict(fe_E=29e9, fe_nu=0.25, fe_radius=0.005, fe_kappa=0.1, fe_gamma=400.0, fe_ell=0.01, beam_form="seed")
_FULL = dict(
    model="full", **_DE, **_FE243, elements=5, mesh_start=0.0, mesh_end=0.2,
    qbar=(0.077, 5.5, 1.0), qhat=(0.65, 0.5, 0.5), Fx=1e4, Fy=1e4, M=0.0, load_steps=4,
)
_PARTIAL = dict(
    _DE, **_FE243, model="partial", particles=11, elements=4, mesh_start=0.04, mesh_end=0.2,
    hat_end=0.08, tilde_end=0.12, qbar=(0.0195, 0.8, 0.85), qhat=(0.0, 0.0, 0.0),
    Fx=1e4, Fy=1e4, M=0.0, load_steps=4,
)
PRESETS = {
    "beam": dict(_BEAM),
    "fig4": dict(_BEAM, model="fig4", meshes=(2, 5, 10, 20)),
    "string": dict(model="string", **_DE, Fx=1e4, Fy=1e4, M=0.0, load_steps=4),
    "full": dict(_FULL),
    "fig9": dict(_FULL),
    "fig10": dict(_FULL, qhat=(0.0, 0.0, 0.0)),
    "fig8": dict(_FULL, model="fig8", qhat=(0.0, 0.0, 0.0)),
    "partial": dict(_PARTIAL),
    "fig12": dict(_PARTIAL),
    "fig12_unscaled": dict(_PARTIAL, qbar=(1.0, 1.0, 1.0)),
    "fig13": dict(_PARTIAL, qhat=(0.0, 0.0, 0.9)),
}
_COMMON = dict(output="", quiet=False)


def scene_parameters(name: str) -> tuple[str, ...]:
    """The parameters that scene ``name`` reads (others are unknown for it)."""
    if name not in PRESETS:
        raise SceneError(f"unknown scene {name!r}; allowed: {', '.join(SCENE_NAMES)}")
    keys = [k for k in PRESETS[name] if k in PARAMS] + list(_COMMON)
    return tuple(keys)


def resolve(name: str, overrides: dict | None = None, where: str = "option") -> dict:
    """The fully resolved, validated parameters of scene ``name`` with ``overrides``."""
    if name not in PRESETS:
        raise SceneError(f"unknown scene {name!r}; allowed: {', '.join(SCENE_NAMES)}")
    p = dict(PRESETS[name], **_COMMON)
    p["scene"] = name
    allowed = set(scene_parameters(name))
    for key, value in (overrides or {}).items():
        if key not in PARAMS:
            raise SceneError(f"{where}: unknown parameter {key!r} for scene {name!r}")
        if key not in allowed:
            raise SceneError(f"{where}: parameter {key!r} does not apply to scene {name!r}")
        p[key] = PARAMS[key].convert(value, where)
    for key in allowed:  # defaults are checked too: a preset must be valid
        p[key] = PARAMS[key].convert(p[key], "scene " + name)
    given = set(overrides or {})
    if p["model"] == "full" and "mesh_end" not in given and given & {"particles", "de_radius", "mesh_start"}:
        # the mesh covers the string: spheres at 0, 2R, …, (N-1)2R, sphere N on the clamp
        p["mesh_end"] = 2.0 * p["de_radius"] * (p["particles"] - 1)
    _check_consistency(p)
    return p


def _check_consistency(p: dict) -> None:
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
        meshes = p.get("meshes", (p["elements"],)) if model == "fig4" else (p["elements"],)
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
        lay = Layout(xp=xs, radius=p["de_radius"], nodes=nodes, coupled=True)
    else:
        lay = Layout(xp=xs, radius=p["de_radius"], nodes=nodes, hat_end=p["hat_end"],
                     tilde_end=p["tilde_end"], coupled=True)
    return [Run(model, lay, law_of(p), section_of(p), p["beam_form"], p["qbar"], p["qhat"])]
