"""Scenes: a preset or scene file, with overrides, resolved into validated parameters.

A scene is a flat dict of resolved parameters (SI units).  `resolve` composes the parts:

  schema      the parameters, their units, ranges and conversion (`PARAMS`, `MODEL_KEYS`)
  scenefile   the TOML scene files and the packaged presets (`load_scene_file`, `to_toml`)
  layouts     the automatic region bounds (`scene.geometry.full`, `scene.geometry.partial`)
  models      the runs of a resolved scene (`build_runs`)

Resolving reads files and touches none: whether the results file can be created
(`check_output_path`) is checked where a run starts (the driver, `Simulation`), not here.
This module re-exports the public names of the four, so ``from mpdem_petsc.scene.resolve import X``
keeps working for all of them.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene import geometry as layouts
from mpdem_petsc.scene.files import (
    closest,
    load_scene_file,
    scene_file_for,
)
from mpdem_petsc.scene.schema import DYNAMICS_DEFAULTS, MODEL_KEYS, PARAMS, RUN_DEFAULTS
from mpdem_petsc.scene.wave import resolve_wave

__all__ = ["resolve", "check_output_path"]


def _scene_values(name, scene_file):
    """(name, path, model, values, petsc, keys the user's file gives) of a preset or a file;
    a user file's missing keys come from the preset of its model."""
    if scene_file is None:
        name = name or "fig9"
        path = scene_file_for(name)
        model, values, petsc = load_scene_file(path)
        return name, path, model, values, petsc, set()
    path = Path(scene_file)
    model, values, petsc = load_scene_file(path)
    _, base, base_petsc = load_scene_file(scene_file_for(model))
    return name or path.stem, path, model, {**base, **values}, {**base_petsc, **petsc}, set(values)


def resolve(name: str | None = None, overrides: dict | None = None, where: str = "option",
            scene_file=None) -> dict:
    """The fully resolved, validated parameters of a scene with ``overrides``.

    The scene is a preset ``name`` (the packaged file mpdem_petsc/scene/presets/NAME.toml) or ``scene_file``;
    a user file's missing keys come from the preset of its model (beam, fig4, string,
    full, partial, fig8).  Overrides (options, keyword arguments) win over the file.  The
    region bounds follow the string's size when a size but no bound is given
    (`scene.geometry.automatic`).  Creates no file (see `check_output_path`).
    """
    name, path, model, values, petsc, given = _scene_values(name, scene_file)
    allowed = MODEL_KEYS[model]
    p = dict(RUN_DEFAULTS, model=model, scene=name, scene_file=str(path), petsc=petsc)
    p.update({k: v for k, v in DYNAMICS_DEFAULTS.items() if k in allowed})
    # where each parameter the user gave came from (option, argument, their scene file's key)
    sources = {k: w for k, (v, w) in values.items() if k in given}
    for k, (v, w) in values.items():
        p[k] = PARAMS[k].convert(v, w)
    missing = [k for k in allowed if k not in p]
    if missing:
        raise SceneError(f"{path}: missing key(s) {', '.join(missing)} for model {model!r}")
    for key, value in (overrides or {}).items():
        if key not in PARAMS:
            raise SceneError(_unknown_key(key, name, model, where))
        if key not in allowed:
            raise SceneError(f"{where}: parameter {key!r} does not apply to scene {name!r} (model {model!r})")
        p[key] = PARAMS[key].convert(value, where)
        given.add(key)
        sources[key] = where
    p["parameter_sources"] = sources
    p.update(layouts.automatic(p, given))
    if model == "wave":  # the rod, bounds, packet and window follow from the string (issue 15)

        p.update(resolve_wave(p, given, where))
    _check_dynamics(p, given, where)
    _check_consistency(p, given)
    return p


def _unknown_key(key, name, model, where) -> str:
    """The one line for an override that is no scene parameter (a keyword of `solve`, a key
    of a dict given to `resolve`), with the nearest parameter of the scene as a hint."""
    allowed = MODEL_KEYS[model]
    near = closest(key, allowed) or closest(key, PARAMS)
    hint = f"; did you mean {near!r}?" if near else f"; allowed: {', '.join(allowed)}"
    if near and near not in allowed:
        hint += f" (it does not apply to scene {name!r} either)"
    return f"{where}: unknown parameter {key!r} for scene {name!r} (model {model!r}){hint}"


def _extent(p) -> tuple[float, float]:
    """[x_min, x_max] of a scene's spheres and mesh (from its parameters)."""
    if p["model"] == "window":  # (its spheres and mesh follow from the window's sizes)
        w = layouts.window_of(p)
        return 0.0, max(2.0 * p["de_radius"] * (w.particles - 1), w.regions.mesh_end)
    lo, hi = [], []
    if "particles" in p:
        lo.append(0.0)
        hi.append(2.0 * p["de_radius"] * (p["particles"] - 1))
    if "mesh_start" in p:
        lo.append(p["mesh_start"])
        hi.append(p["mesh_end"])
    return min(lo), max(hi)


def _check_dynamics(p: dict, given: set, where: str) -> None:
    """The time-integration parameters: only with ``dynamics`` (a value other than the
    default without it is bad input), a packet inside the scene (its centre a quarter
    along the open string or rod unless given), a ramp with a duration, relaxation with
    damping, a preload with Fx > 0."""
    if "dynamics" not in p:
        return
    if not p["dynamics"]:
        for k in DYNAMICS_DEFAULTS:
            if k != "dynamics" and k in given and k in p and p[k] != DYNAMICS_DEFAULTS[k]:
                raise SceneError(f"{where}: {k} = {p[k]!r} applies to time integration only: give dynamics "
                                 f"(-dynamics) too, or leave {k} at its default {DYNAMICS_DEFAULTS[k]!r}")
        return
    lo, hi = _extent(p)
    if p["pulse"] != "none":
        if "pulse_center" not in given and p["model"] != "wave":  # (the wave scene sets its own)
            if p["model"] == "window":  # the open window B^DE, as partial's
                end = layouts.window_of(p).regions.mesh_start
            else:
                end = p.get("mesh_start", hi) if p["model"] == "partial" else hi
            p["pulse_center"] = lo + 0.25 * (end - lo)
        if not lo <= p["pulse_center"] <= hi:
            raise SceneError(f"{where}: pulse_center = {p['pulse_center']:g} m lies outside the scene; allowed: "
                             f"a position in [{lo:g}, {hi:g}] m")
    if p["load_history"] == "ramp" and not p["load_time"] > 0.0:
        raise SceneError(f"{where}: load_time = {p['load_time']:g} s with load_history = 'ramp'; allowed: "
                         "load_time > 0 (the ramp's duration)")
    if p["relax_tol"] > 0.0 and not p["damping"] > 0.0:
        raise SceneError(f"{where}: relax_tol = {p['relax_tol']:g} (dynamic relaxation) needs damping > 0; "
                         "allowed: -damping a with a > 0 (1/s)")


#: the shortest element (m): as the radii's lower bound, 1 nm (shorter ones lose the element's
#: stiffness to round-off: a 1e-320 m mesh gave a NaN residual)
MIN_ELEMENT = 1e-9


def _check_consistency(p: dict, given=frozenset()) -> None:
    model = p["model"]
    if "mesh_start" in p and not p["mesh_end"] > p["mesh_start"]:
        raise SceneError(f"mesh_end = {p['mesh_end']:g} m must be > mesh_start = {p['mesh_start']:g} m")
    if "mesh_start" in p:  # elements of at least 1 nm, resolved by the node coordinates (issue 20)
        x0, xL = p["mesh_start"], p["mesh_end"]
        ne = max(p.get("meshes", ())) if "elements" not in p else p["elements"]
        h_min = max(MIN_ELEMENT, 1e-9 * max(abs(x0), abs(xL)))
        if (xL - x0) / ne < h_min:
            raise SceneError(
                f"mesh [{x0:g}, {xL:g}] m in {ne} elements: element length {(xL - x0) / ne:.3g} m; allowed: an "
                f"element length >= {h_min:.3g} m (mesh_end >= mesh_start + {ne} x {h_min:.3g} m; lengths in metres)")
    no_preload = p.get("dynamics") and not p.get("preload")  # in time a contact may open
    if model in ("string", "full", "partial", "fig8", "window") and p["Fx"] <= 0.0 and not no_preload:
        raise SceneError(
            f"Fx = {p['Fx']:g} N would open contact 1 at load step 1; allowed: Fx > 0 "
            "(Hertz contacts carry no tension and the axial preload carries the transverse load)"
        )
    if model in ("string", "full", "partial", "fig8", "window") and 0.0 < p["Fx"] < sys.float_info.min:
        raise SceneError(  # (its Hertz overlap underflows to 0: an infinite residual, issue 20)
            f"Fx = {p['Fx']:g} N is a subnormal number, too small for the Hertz contacts' overlap "
            f"(F^(2/3)) to be represented; allowed: Fx >= {sys.float_info.min:.3g} N")
    if model in ("full", "partial"):
        _check_spheres_per_element(p, given)
    if model == "window":
        layouts.check_window(p)
    if model in ("partial", "wave"):
        if not (p["mesh_start"] < p["hat_end"] <= p["tilde_end"] <= p["mesh_end"]):
            raise SceneError(
                "regions out of order: need mesh_start < hat_end <= tilde_end <= mesh_end, got "
                f"{p['mesh_start']:g} < {p['hat_end']:g} <= {p['tilde_end']:g} <= {p['mesh_end']:g} m"
            )


def _check_spheres_per_element(p: dict, given=frozenset()) -> None:
    """The sphere radius against the element length (issue 20): the L2 projection of the
    free B-hat particles onto the prescribed nodes (eq. 81) fixes an element's quadratic v
    only through 3 distinct centroids (2 next to the clamp), so an element must be at
    least (3 - 1) sphere spacings 2R long.  A radius typed in mm for m (``-de_radius 5``)
    fails here, naming de_radius, instead of in the projection's rank check; a mesh made
    too fine (``-elements``) names elements."""
    R, Ne = p["de_radius"], p["elements"]
    x0, xL = p["mesh_start"], p["mesh_end"]
    h = (xL - x0) / Ne
    D = 2.0 * R
    hat_end = p.get("hat_end", xL)
    n_hat = max(1, int(round((hat_end - x0) / h)))
    need = 2 if (n_hat == 1 and abs(hat_end - xL) <= 1e-9 * max(1.0, abs(xL))) else 3
    if (need - 1) * D <= h * (1.0 + 1e-9):
        return
    why = (f"a B-hat element holds at most {int(h / D + 1e-9) + 1} sphere centre(s) and the L2 projection "
           f"needs {need}")
    ne_max = int((xL - x0) / ((need - 1) * D) * (1.0 + 1e-9))
    r_max = f"de_radius <= {h / (2 * (need - 1)):g} m for this mesh"
    if "de_radius" in given or not (given & {"elements", "mesh_start", "mesh_end", "hat_end", "tilde_end"}):
        alt = f", or elements <= {ne_max} (element length >= {(need - 1) * D:g} m)" if ne_max >= 1 else ""
        raise SceneError(
            f"de_radius = {R:g} m: the sphere spacing 2R = {D:g} m is too long for the element length h = {h:g} m "
            f"(mesh [{x0:g}, {xL:g}] m in {Ne} elements): {why}; allowed: {r_max} (lengths in metres: 5 mm is "
            f"0.005){alt}")
    raise SceneError(
        f"elements = {Ne}: the element length h = {h:g} m (mesh [{x0:g}, {xL:g}] m) is shorter than "
        f"{need - 1} sphere spacings 2R = {D:g} m (de_radius = {R:g} m): {why}; allowed: elements <= {ne_max} "
        f"for this mesh, or {r_max}")


def check_output_path(path: str) -> None:
    """The results file must be creatable: an existing, writable folder, not a folder name.

    Not part of `resolve` (which creates nothing): the only sure test of a writable folder
    creates (and removes) a probe file there, so it runs where a run starts — the driver,
    right after resolving, and `Simulation` before its set-up."""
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
