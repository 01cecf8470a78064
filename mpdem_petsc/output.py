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
    if particles and rr.Np:
        p = g.require_group("particles")
        p["x"] = lay.xp
        p["role"] = lay.particle_role
        p["q"] = rr.particles_q
        p["f_de"] = rr.particles_f_de
        p["f_fe"] = rr.particles_f_fe
        c = g.require_group("contacts")
        c["overlap"] = rr.overlap
        c["region"] = lay.contact_region
    if fe and rr.Ne:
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


def write_results(path, results, xdmf: bool = False) -> str:
    """Write ``results`` to ``path`` atomically (and, with ``xdmf``, a ParaView companion
    ``path`` with suffix .xdmf); returns the path."""
    from .assembly import logged

    with logged("mpdemOutput"):
        return _write_results(path, results, xdmf)


def _write_results(path, results, xdmf):
    import h5py
    from petsc4py import PETSc

    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; a results file is not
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
                if results.parameters.get("model") == "fig8":
                    for rr in runs:
                        if rr is not primary:
                            _write_run(h, rr, steps=False)
                if len(runs) > 1:
                    for rr in runs:
                        _write_run(h.require_group("runs").require_group(rr.name), rr)
                if xdmf:
                    _xyz(h)
        os.replace(tmp, path)
        if xdmf:
            write_xdmf(path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def _xyz(h):
    """Point coordinates for ParaView (the 1D model lies on the x axis)."""
    g = h.require_group("xdmf")
    for grp, name in (("particles", "particles_xyz"), ("fe", "fe_xyz")):
        if grp in h:
            x = h[grp]["x"][()]
            g[name] = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)


def write_xdmf(h5path) -> str:
    """An XDMF 3 companion of a results file: per load step a particle cloud (Polyvertex,
    attributes q, f_de, f_fe, role) and the FE mesh (Polyline through the corner nodes,
    attribute d).  Written to a temporary name and renamed, like the HDF5 file."""
    import h5py

    h5path = os.fspath(h5path)
    xpath = os.path.splitext(h5path)[0] + ".xdmf"
    ref = os.path.basename(h5path)
    with h5py.File(h5path, "r") as h:
        S = h["steps/load"].shape[0]
        np_ = h["particles/x"].shape[0] if "particles" in h else 0
        nn = h["fe/x"].shape[0] if "fe" in h else 0
        if "xdmf" not in h:
            raise ValueError(f"{h5path} has no /xdmf coordinates (write it with xdmf=True)")

    def slab(dataset, k, n, width):
        return (
            f'<DataItem ItemType="HyperSlab" Dimensions="{n} {width}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 3" Format="XML">{k} 0 0 1 1 1 1 {n} {width}</DataItem>'
            f'<DataItem Dimensions="{S} {n} {width}" Format="HDF">{ref}:{dataset}</DataItem></DataItem>'
        )

    out = ['<?xml version="1.0"?>', '<Xdmf Version="3.0"><Domain>',
           '<Grid Name="steps" GridType="Collection" CollectionType="Temporal">']
    for k in range(S):
        out.append(f'<Grid Name="step{k + 1}" GridType="Collection" CollectionType="Spatial">')
        out.append(f'<Time Value="{k + 1}"/>')
        if np_:
            out.append(f'<Grid Name="particles"><Topology TopologyType="Polyvertex" NumberOfElements="{np_}"/>')
            out.append(f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{np_} 3" Format="HDF">'
                       f'{ref}:/xdmf/particles_xyz</DataItem></Geometry>')
            for name in ("q", "f_de", "f_fe"):
                out.append(f'<Attribute Name="{name}" AttributeType="Vector" Center="Node">'
                           f'{slab("/particles/" + name, k, np_, 3)}</Attribute>')
            out.append(f'<Attribute Name="role" AttributeType="Scalar" Center="Node"><DataItem Dimensions="{np_}" '
                       f'NumberType="Int" Format="HDF">{ref}:/particles/role</DataItem></Attribute></Grid>')
        if nn:
            out.append(f'<Grid Name="mesh"><Topology TopologyType="Polyline" NodesPerElement="{nn}" NumberOfElements="1"/>')
            out.append(f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{nn} 3" Format="HDF">'
                       f'{ref}:/xdmf/fe_xyz</DataItem></Geometry>')
            out.append(f'<Attribute Name="d" AttributeType="Vector" Center="Node">{slab("/fe/d", k, nn, 3)}</Attribute>')
            out.append("</Grid>")
        out.append("</Grid>")
    out.append("</Grid></Domain></Xdmf>")
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(xpath) + ".", suffix=".tmp",
                               dir=os.path.dirname(os.path.abspath(xpath)))
    os.chmod(tmp, 0o666 & ~_umask())
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(out) + "\n")
    os.replace(tmp, xpath)
    return xpath


def _primary(results):
    runs = results.runs
    if results.parameters.get("model") == "fig4":
        for rr in runs:
            if rr.name == "ne5":
                return rr
    return runs[0]


def read_parameters(h5file) -> dict:
    return json.loads(h5file.attrs["parameters"])


__all__ = ["write_results", "write_xdmf", "read_parameters"]
