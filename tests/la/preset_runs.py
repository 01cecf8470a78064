"""The presets of tests/la/test_mpi.py in one launch (serial, or under ``mpiexec -n 2``): each
scene solved through the API and written with its XDMF companion as FOLDER/SCENE.h5, as the
driver writes ``-output FOLDER/SCENE.h5 -xdmf``; a scene that raises leaves FOLDER/SCENE.error
(its traceback) instead, and the next scene runs.  One interpreter and one MPI start for all
scenes instead of one per scene; the test compares the files scene by scene.

    [mpiexec -n 2] python tests/la/preset_runs.py FOLDER SCENE...
"""

import os
import sys
import traceback

import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

from mpdem_petsc.scene.resolve import resolve  # noqa: E402
from mpdem_petsc.simulation import Simulation  # noqa: E402


def main(folder, scenes):
    for scene in scenes:
        out = os.path.join(folder, scene + ".h5")
        try:
            params = resolve(scene, {"output": out, "quiet": True})
            params["xdmf"] = True
            sim = Simulation(params)
            try:
                sim.solve()
            finally:
                sim.destroy()
        except Exception:
            if PETSc.COMM_WORLD.getRank() == 0:
                with open(os.path.join(folder, scene + ".error"), "w") as f:
                    f.write(traceback.format_exc())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
