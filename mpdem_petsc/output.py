"""HDF5 results (h5py), written to a temporary name and renamed when complete.

Contract (README "Results file"; later versions extend it, never rename it):

    attrs  scene, version, petsc_version, parameters (JSON, SI), complete (bool)
    /steps/load (S,3) applied (Fx, Fy, M) at x = 0;  /steps/iterations (S,);  /steps/reason (S,)
    /steps/residual (S,) final ‖R‖ of each step
    /fe/x (Nn,)  /fe/d (S,Nn,3) u, v, θ at corner nodes  /fe/v_mid (S,Ne)  /fe/role (Nn,)
    /fe/qtilde (Ne,)
    /particles/x (Np,)  /particles/q (S,Np,3)  /particles/f_de (S,Np,3)  /particles/f_fe (S,Np,3)
    /particles/role (Np,)   /contacts/overlap (S,Nc)
    /runs/<name>/...  the same groups for every run of a multi-run scene (fig4, fig8)

A multi-run scene's root holds its primary run (fig4: the 5-element mesh the report keeps;
fig8: the DE string in /particles and the FE rod in /fe).
"""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np

from . import __version__


def _write_run(g, rr, particles=True, fe=True, steps=True):
    if steps:
        s = g.require_group("steps")
        s["load"] = rr.load
        s["iterations"] = rr.iterations
        s["reason"] = rr.reason
        s["residual"] = rr.residual
    lay = rr.layout
    pb = rr.problem
    if particles and pb.Np:
        p = g.require_group("particles")
        p["x"] = lay.xp
        p["role"] = lay.particle_role
        p["q"] = rr.particles_q
        p["f_de"] = rr.particles_f_de
        p["f_fe"] = rr.particles_f_fe
        c = g.require_group("contacts")
        c["overlap"] = rr.overlap
        c["region"] = lay.contact_region
    if fe and pb.Ne:
        f = g.require_group("fe")
        f["x"] = lay.nodes
        f["role"] = lay.node_role
        f["qtilde"] = lay.qtilde
        f["region"] = lay.element_region
        f["d"] = rr.fe_d
        f["v_mid"] = rr.fe_v_mid


def _jsonable(params):
    out = {}
    for k, v in params.items():
        if isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


def write_results(path, results) -> str:
    """Write ``results`` to ``path`` atomically; returns the path."""
    import h5py
    from petsc4py import PETSc

    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as h:
            h.attrs["scene"] = results.scene
            h.attrs["version"] = __version__
            h.attrs["petsc_version"] = "%d.%d.%d" % PETSc.Sys.getVersion()
            h.attrs["parameters"] = json.dumps(_jsonable(results.parameters), sort_keys=True)
            h.attrs["complete"] = bool(results.complete)
            if results.error is not None:
                h.attrs["error"] = str(results.error)
            runs = results.runs
            if runs:
                primary = _primary(results)
                _write_run(h, primary)
                if results.scene == "fig8":
                    for rr in runs:
                        if rr is not primary:
                            _write_run(h, rr, steps=False)
                if len(runs) > 1:
                    for rr in runs:
                        _write_run(h.require_group("runs").require_group(rr.name), rr)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _primary(results):
    runs = results.runs
    if results.scene == "fig4":
        for rr in runs:
            if rr.name == "ne5":
                return rr
    return runs[0]


def read_parameters(h5file) -> dict:
    return json.loads(h5file.attrs["parameters"])


__all__ = ["write_results", "read_parameters", "np"]
