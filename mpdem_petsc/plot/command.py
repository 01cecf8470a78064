"""``python -m mpdem_petsc.plot FILE.h5 ...`` (console script ``mpdem-plot``): a PNG beside each
results file, static or dynamic (`mpdem_petsc.plot.static.figure` chooses)."""

from __future__ import annotations

import os
import sys

import h5py

from mpdem_petsc.errors import OutputError
from mpdem_petsc.io.pieces import check_pieces
from mpdem_petsc.plot.static import figure

__all__ = ["main", "plot_file"]


def plot_file(path, out=None) -> str:
    """Write the figure of ``path`` as a PNG (default: beside it, suffix .png)."""
    out = out or str(path).rsplit(".", 1)[0] + ".png"
    figure(path).savefig(out, dpi=110)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        sys.stderr.write("usage: python -m mpdem_petsc.plot FILE.h5 [FILE.h5 ...]\n")
        return 2
    try:
        import matplotlib  # noqa: F401  (optional dependency: checked here, used by the plot modules)
    except ImportError:
        sys.stderr.write("mpdem_petsc.plot: error: matplotlib is not installed (pip install '.[plot]')\n")
        return 2
    for path in argv:
        if not os.path.isfile(path):
            sys.stderr.write(f"mpdem_petsc.plot: error: {path}: no such file\n")
            return 2
        ours = h5py.is_hdf5(path)
        if ours:
            with h5py.File(path, "r") as f:
                ours = "parameters" in f.attrs
                try:
                    check_pieces(f, path)
                except OutputError as exc:
                    sys.stderr.write(f"mpdem_petsc.plot: error: {exc}\n")
                    return 2
        if not ours:
            sys.stderr.write(f"mpdem_petsc.plot: error: {path}: not a results file of mpdem_petsc "
                             "(HDF5 with a 'parameters' attribute)\n")
            return 2
    for path in argv:
        print(plot_file(path))
    return 0
