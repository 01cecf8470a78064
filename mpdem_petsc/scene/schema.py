"""The parameter schema of a scene: every parameter with its unit, allowed range and the
conversion of a string, number or list to its value (`Param.convert`), and which parameters
each model reads (`MODEL_KEYS`).

A value outside its range raises `SceneError` naming the parameter, where it came from
(option, argument, scene file key) and the allowed range: the one line the driver prints
(docs/guide/errors.md, "Bad input").  The ranges of lengths, moduli and densities are physical ones (a
sphere of 1 nm to 1 km, a modulus of at least 1 Pa, a density of 1 g/m^3 to 10^6 kg/m^3,
issue 20): beyond them the closed forms of the contact and of the calibrated rod underflow
to a division by zero instead of an answer.  Nothing here reads a file or knows a preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpdem_petsc.errors import SceneError
from mpdem_petsc.model.contact import CONTACT_MOMENTS, CONTACT_RADII
from mpdem_petsc.model.element import BEAM_FORMS

__all__ = ["Param", "PARAMS", "MODEL_KEYS", "RUN_DEFAULTS", "DYNAMICS_DEFAULTS"]


def _whole(value) -> int:
    """An integer from an int, an integral float or a string ("100001", "1e5", "1.0e6": a
    count written in the benchmark's notation is accepted when it is a whole number)."""
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError
        return int(value)
    text = str(value).strip()
    try:
        return int(text)
    except ValueError:
        x = float(text)  # ValueError if not a number
        if not (np.isfinite(x) and x.is_integer()) or abs(x) > 2**53:
            raise ValueError from None
        return int(x)


@dataclass(frozen=True)
class Param:
    """One scene parameter: name, kind, SI unit, help line and allowed range (closed unless
    ``lo_open`` / ``hi_open``; None: unbounded) or choices."""

    name: str
    kind: str  # real | int | intlist | str | triple | choice | bool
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
            what = "three comma-separated finite numbers (u,v,theta), or one for all three, each"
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
                x = _whole(value)
                self.check_number(x, where)
                return x
            if self.kind == "triple":
                if isinstance(value, str):
                    parts = [p for p in value.replace(" ", "").split(",") if p != ""]
                else:
                    parts = list(value) if np.ndim(value) else [value]
                if len(parts) == 1:  # one number: the same factor on u, v and theta (documented)
                    parts = parts * 3
                if len(parts) != 3:
                    raise ValueError
                xs = tuple(float(p) for p in parts)
                for x in xs:
                    self.check_number(x, where)
                return xs
            if self.kind == "intlist":
                parts = value.replace(" ", "").split(",") if isinstance(value, str) else list(value)
                xs = tuple(_whole(x) for x in parts if str(x) != "")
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


_P = [
    Param("load_steps", "int", "-", "load increments of each stage (Fx, then Fy and M)", 1, 10000),
    Param("Fx", "real", "N", "axial end force at x = 0 (+x compresses the string)", -1e12, 1e12),
    Param("Fy", "real", "N", "transverse end force at x = 0", -1e12, 1e12),
    Param("M", "real", "N*m", "end moment at x = 0 (conjugate to theta)", -1e12, 1e12),
    # FE (micropolar beam, §2.2)
    Param("elements", "int", "-", "number of micropolar finite elements", 1, 10**8),
    Param("mesh_start", "real", "m", "x of the first FE node", -1e6, 1e6),
    Param("mesh_end", "real", "m", "x of the last FE node (clamped)", -1e6, 1e6),
    Param("fe_E", "real", "Pa", "Young's modulus of the micropolar rod (eq. 59)", 1.0, 1e15),
    Param("fe_nu", "real", "-", "Poisson's ratio of the micropolar rod (eq. 59)", -1.0, 0.5, True, True),
    Param("fe_radius", "real", "m", "radius of the rod's circular cross-section", 1e-9, 1e3),
    Param("fe_kappa", "real", "-", "kappa / mu", 0.0, 1e6),
    Param("fe_gamma", "real", "-", "gamma / (ell^2 mu)", 0.0, 1e12),
    Param("fe_ell", "real", "m", "micropolar length scale ell", 1e-9, 1e3),
    Param("beam_form", "choice", "-", "theta equation: as printed or with w_{1,2}sigma_21 kept", choices=BEAM_FORMS),
    Param("qbar", "triple", "-", "stiffness scaling of the FE u, v, theta rows (§2.4.3)", 1e-6, 1e6),
    # DE (Hertz-Mindlin string, §2.3)
    Param("particles", "int", "-", "number of spheres in the string", 2, 10**8),
    Param("de_radius", "real", "m", "sphere radius R (metres: 5 mm is 0.005)", 1e-9, 1e3),
    Param("de_E", "real", "Pa", "Young's modulus of the spheres (eq. 60)", 1.0, 1e15),
    Param("de_nu", "real", "-", "Poisson's ratio of the spheres (eq. 60)", -1.0, 0.5, True, True),
    Param("de_B", "real", "-", "rotational stiffness factor B (eq. 66)", 1e-6, 1e12),
    Param("contact_radius", "choice", "-", "a = dn^1/2 (seed) or a = (R0 dn)^1/2 (mindlin)", choices=CONTACT_RADII),
    Param("contact_moment", "choice", "-", "moment law as printed (seed) or rigid-rotation invariant", choices=CONTACT_MOMENTS),
    Param("initial_overlap_factor", "real", "-", "first guess: this factor x the closed-form overlap", 0.0, 1e6, lo_open=True),
    # coupling (§2.4)
    Param("qhat", "triple", "-", "energy factors q-hat (u, v, theta) in the overlap", 0.0, 1.0, hi_open=True),
    Param("hat_end", "real", "m", "right end of the full overlap B-hat (a mesh node)", -1e6, 1e6),
    Param("tilde_end", "real", "m", "right end of the partial overlap B-tilde (a mesh node)", -1e6, 1e6),
    # the window layout (issue 16): a DE window at the loaded end of a long string's continuum
    Param("window", "int", "-", "spheres of the open DE window B^DE at the loaded end", 1, 10**8),
    Param("total_particles", "int", "-", "spheres of the all-particle string the window replaces (clamp at its end)",
          2, 10**8),
    Param("overlap_spacings", "int", "-", "length of an overlap element, in sphere spacings 2R", 2, 10**6),
    Param("overlap_elements", "int", "-", "elements of B-hat and of B-tilde each", 1, 10**6),
    Param("continuum_elements", "int", "-", "equal elements of the pure continuum B-bar up to the clamp", 1, 10**8),
    # dynamics (issue 14)
    Param("dynamics", "bool", "-", "integrate in time with PETSc TS (-ts_type alpha2|basicsymplectic, -ts_dt ...)"),
    Param("preload", "bool", "-", "start at rest from the static solution under Fx (Fx then held)"),
    Param("load_history", "choice", "-", "the end loads in time: a step at t = 0 or a ramp over load_time",
          choices=("step", "ramp")),
    Param("load_time", "real", "s", "duration of the load ramp", 0.0, 1e6),
    Param("pulse", "choice", "-", "initial right-going wave packet on u, v or theta (none: no packet)",
          choices=("none", "u", "v", "theta")),
    Param("pulse_amplitude", "real", "m/s", "peak velocity of the packet (rad/s for theta)", -1e6, 1e6),
    Param("pulse_center", "real", "m", "centre x0 of the packet (default: a quarter along the open string/rod)",
          -1e6, 1e6),
    Param("pulse_width", "real", "m", "Gaussian sigma of the packet (0: five cells)", 0.0, 1e6),
    Param("pulse_wavelength", "real", "m", "carrier wavelength of the packet (0: a plain Gaussian)", 0.0, 1e6),
    Param("damping", "real", "1/s", "mass-proportional Rayleigh damping a (eqs. 91, 105)", 0.0, 1e12),
    Param("relax_tol", "real", "-", "dynamic relaxation: stop at |R| <= relax_tol |F_ext| with T decayed (0: off)",
          0.0, 1.0, hi_open=True),
    Param("output_every", "int", "-", "store every k-th time step (0: about 200 frames)", 0, 10**9),
    Param("allow_flutter", "bool", "-", "dynamics with the printed moment law (contact_moment = seed) and transverse "
          "motion, which flutters: run it anyway (dynamic relaxation, damped by -ts_alpha_radius < 1); without it "
          "a typed seed is refused and the preset's is replaced by consistent"),
    Param("de_rho", "real", "kg/m^3", "density of the spheres", 1e-3, 1e6),
    Param("fe_rho", "real", "kg/m^3", "density of the micropolar rod", 1e-3, 1e6),
    Param("fe_mass", "choice", "-", "FE mass matrix (eqs. 42-48): consistent or row-sum lumped",
          choices=("consistent", "lumped")),
    Param("rhat", "real", "-", "kinetic-energy factor r-hat of the overlap (eqs. 110-113)", 0.0, 1.0),
    Param("mass_split", "choice", "-", "a sphere's kinetic-energy weight: by its centroid's region (the report's) "
          "or averaged over its volume's regions", choices=("centroid", "volume")),
    # waves through the overlap (issue 15): the scene `scene.wave`
    Param("hat_elements", "int", "-", "elements of the full overlap B-hat (wave scene)", 1, 1000),
    Param("element_spheres", "int", "-", "element length h in sphere spacings 2R (wave scene)", 2, 1000),
    Param("wavelength_h", "real", "-", "carrier wavelength of the packet in element lengths, lambda/h (wave scene; "
          "pulse_wavelength wins when given)", 0.0, 1000.0, lo_open=True),
    Param("wave_runs", "choice", "-", "wave scene: the coupled run, the particles-only truth run, or both",
          choices=("both", "coupled", "truth")),
    # run
    Param("output", "str", "-", "results file (HDF5); none if empty"),
    Param("quiet", "bool", "-", "no progress lines on stderr"),
    Param("checkpoint_every", "int", "-", "dynamics: write a checkpoint every k time steps, at the end and before "
          "a signal stops the run (0: none)", 0, 10**9),
    Param("checkpoint", "str", "-", "the checkpoint file (default: STEM.ckpt.h5 of -output)"),
    Param("restart", "str", "-", "continue the dynamic run of this checkpoint (its scene; -ts_max_time the new end)"),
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
_RUN = ("output", "quiet", "allow_large_deformation", "checkpoint_every", "checkpoint", "restart")
#: time integration (issue 14): every model, the densities and masses of the models it has
_DYN = ("dynamics", "preload", "load_history", "load_time", "pulse", "pulse_amplitude", "pulse_center",
        "pulse_width", "pulse_wavelength", "damping", "relax_tol", "output_every", "allow_flutter")
_DYN_DE, _DYN_FE, _DYN_C = ("de_rho",), ("fe_rho", "fe_mass"), ("rhat", "mass_split")
#: the wave scene (issue 15): the string, the overlap's sizes and factors, the packet; the FE
#: and the region bounds are set by the scene from these (`scene.wave`), not given
_WAVE = ("Fx", "load_steps") + _DE + ("qhat", "hat_elements", "element_spheres", "wavelength_h", "wave_runs") \
    + _RUN + _DYN + _DYN_DE + ("fe_mass",) + _DYN_C
#: the parameters each model reads; a scene file or option outside this set is an error
MODEL_KEYS = {
    "beam": _LOADS + _FE + _RUN + _DYN + _DYN_FE,
    "fig4": _LOADS + tuple(k for k in _FE if k != "elements") + ("meshes",) + _RUN + _DYN + _DYN_FE,
    "string": _LOADS + _DE + _RUN + _DYN + _DYN_DE,
    "full": _LOADS + _FE + _DE + ("qhat",) + _RUN + _DYN + _DYN_DE + _DYN_FE + _DYN_C,
    "partial": _LOADS + _FE + _DE + ("qhat", "hat_end", "tilde_end") + _RUN + _DYN + _DYN_DE + _DYN_FE + _DYN_C,
    "fig8": _LOADS + _FE + _DE + _RUN + _DYN + _DYN_DE + _DYN_FE,
    "window": _LOADS + tuple(k for k in _FE if k not in ("elements", "mesh_start", "mesh_end"))
    + tuple(k for k in _DE if k != "particles") + ("qhat", "window", "total_particles", "overlap_spacings",
                                                   "overlap_elements", "continuum_elements")
    + _RUN + _DYN + _DYN_DE + _DYN_FE + _DYN_C,
    "wave": _WAVE,
}
#: the run parameters a scene file need not give
RUN_DEFAULTS = dict(output="", quiet=False, allow_large_deformation=False, checkpoint_every=0, checkpoint="",
                    restart="")
#: the time-integration parameters a scene file need not give (pulse_center: `scene.resolve` puts
#: the packet a quarter along the open string or rod unless it is given)
DYNAMICS_DEFAULTS = dict(dynamics=False, preload=False, load_history="step", load_time=0.0, pulse="none",
                         pulse_amplitude=0.1, pulse_center=0.0, pulse_width=0.0, pulse_wavelength=0.0,
                         damping=0.0, relax_tol=0.0, output_every=0, de_rho=2500.0, fe_rho=2500.0,
                         fe_mass="consistent", rhat=0.0, mass_split="centroid", allow_flutter=False)
