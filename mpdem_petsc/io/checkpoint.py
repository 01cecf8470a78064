"""Checkpoint files: everything a run needs to go on exactly, written whole or not at all.

A checkpoint is its own HDF5 file beside the results, ``STEM.ckpt.EXT`` for ``-output
STEM.EXT`` (or ``-checkpoint FILE``; decision IO-12):

    attrs     format ("mpdem_petsc checkpoint"), format_version, version (the package's),
              petsc_version, kind ("dynamic"), ranks, scene, state (JSON: the resolved
              parameters, the PETSc options in effect, the counters and scalars of the run),
              checksum (SHA-256 of the state JSON and of every dataset: name, dtype, shape, bytes)
    /data/<name>  the arrays: the TS state (U, V, TSALPHA2's acceleration), the base state of
              `system.precision` (base + increment), the stored frames so far, the energy
              accumulators

The file is built in memory (h5py on a BytesIO, as the results) and put in place by the one
atomic writer (`io.atomic`: temporary file, fsync, os.replace): a failed write leaves the earlier
checkpoint as it was and raises `OutputError`.  `read_checkpoint` refuses, in one line naming the
file (`SceneError`, exit 2), what is not a checkpoint of this version with intact contents: a
missing, truncated or corrupt file, a foreign HDF5 file, another format or package version, a
checksum that does not match.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from importlib.metadata import version

import h5py
import numpy as np

from mpdem_petsc.errors import OutputError, SceneError
from mpdem_petsc.io.atomic import write_atomically

__all__ = ["FORMAT", "FORMAT_VERSION", "checkpoint_name", "read_checkpoint", "write_checkpoint", "checksum"]

FORMAT = "mpdem_petsc checkpoint"
FORMAT_VERSION = 1


def checkpoint_name(output) -> str:
    """``STEM.ckpt.EXT`` of a results name ``STEM.EXT`` (``run.h5`` → ``run.ckpt.h5``)."""
    stem, ext = os.path.splitext(os.fspath(output))
    return stem + ".ckpt" + (ext or ".h5")


def _package_version() -> str:
    try:
        return version("mpdem_petsc")
    except Exception:  # (run from a source tree that is not installed)
        return "unknown"


def checksum(state_json: str, arrays: dict) -> str:
    """SHA-256 over the state JSON and every array (sorted by name: name, dtype, shape, bytes)."""
    h = hashlib.sha256(state_json.encode("utf-8"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_checkpoint(path, kind: str, scene: str, state: dict, arrays: dict, ranks: int = 1) -> int:
    """Write the checkpoint (module docstring) to ``path`` atomically; returns its size in bytes.
    ``state``: JSON-able dict; ``arrays``: name → numpy array.  Raises `OutputError`."""
    from petsc4py import PETSc

    text = json.dumps(state, sort_keys=True)
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    buf = io.BytesIO()
    with h5py.File(buf, "w", libver="latest") as h:
        h.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, version=_package_version(),
                       petsc_version="%d.%d.%d" % PETSc.Sys.getVersion(), kind=kind, ranks=int(ranks),
                       scene=scene, state=text, checksum=checksum(text, arrays))
        g = h.create_group("data")
        for name, a in arrays.items():
            g.create_dataset(name, data=a)
    image = buf.getbuffer()
    try:
        write_atomically(path, image)
    except OSError as exc:
        raise OutputError(f"checkpoint {os.fspath(path)!r} could not be written ({exc.strerror or exc}); "
                          "the earlier checkpoint, if any, is untouched") from None
    return len(image)


def read_checkpoint(path, kind: str = "dynamic") -> tuple[dict, dict, dict]:
    """(attrs, state, arrays) of the checkpoint ``path`` (module docstring), every refusal one
    `SceneError` line naming the file."""
    where = f"-restart {os.fspath(path)!r}"
    if not os.path.isfile(path):
        raise SceneError(f"{where}: no such file; allowed: a checkpoint written by -checkpoint_every "
                         "(STEM.ckpt.h5 beside the results)")
    try:
        with h5py.File(path, "r") as h:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h.attrs.items()}
            if attrs.get("format") != FORMAT:
                raise SceneError(f"{where}: not a checkpoint of mpdem_petsc (an HDF5 file without its format "
                                 "attribute); allowed: a file written by -checkpoint_every")
            arrays = {k: ds[()] for k, ds in h["data"].items()} if "data" in h else {}
    except SceneError:
        raise
    except Exception as exc:  # (h5py: OSError for a truncated or corrupt file, KeyError, ValueError)
        raise SceneError(f"{where}: not a readable HDF5 file (truncated or corrupt: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    fv, pv = int(attrs.get("format_version", -1)), str(attrs.get("version", "?"))
    if fv != FORMAT_VERSION or pv != _package_version():
        raise SceneError(f"{where}: written by mpdem_petsc {pv} (checkpoint format {fv}); this is "
                         f"{_package_version()} (format {FORMAT_VERSION}), which continues only its own checkpoints")
    text = str(attrs.get("state", ""))
    if checksum(text, arrays) != attrs.get("checksum"):
        raise SceneError(f"{where}: its contents do not match its checksum (the file was changed or damaged "
                         "after it was written)")
    if attrs.get("kind") != kind:
        raise SceneError(f"{where}: a checkpoint of a {attrs.get('kind')} run; allowed: one of a {kind} run")
    return attrs, json.loads(text), arrays
