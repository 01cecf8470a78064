"""Parallel runs give the serial answer (issues 7, 13): `mpiexec -n 2` and `-n 4` (oversubscribed)
against one process, with the default substructured direct solve (`spike`) and with the
redundant LU."""

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

MPIEXEC = shutil.which("mpiexec")
pytestmark = pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")
STATES = ("particles/q", "fe/d", "fe/v_mid")
FORCES = ("particles/f_de", "particles/f_fe", "contacts/overlap")


def run(out, args, nproc=None):
    cmd = [sys.executable, "-m", "mpdem_petsc", *args, "-quiet", "-output", str(out)]
    if nproc:
        cmd = [MPIEXEC, "-n", str(nproc), *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return p


def compare(a, b, tol_state=1e-10, tol_force=1e-9):
    with h5py.File(a) as A, h5py.File(b) as B:
        assert A.attrs["complete"] and B.attrs["complete"]
        pa, pb = json.loads(A.attrs["parameters"]), json.loads(B.attrs["parameters"])
        pa.pop("output"), pb.pop("output")
        pa.pop("petsc_options"), pb.pop("petsc_options")  # the parallel default solver differs
        assert pa == pb
        assert np.array_equal(A["steps/load"][()], B["steps/load"][()])
        names = []
        A.visit(names.append)
        for name in names:
            if not isinstance(A[name], h5py.Dataset):
                continue
            x, y = A[name][()], B[name][()]
            assert x.shape == y.shape, name
            if name.endswith(STATES) or name.endswith(FORCES):
                tol = tol_state if name.endswith(STATES) else tol_force
                scale = max(float(np.max(np.abs(y))), 1e-300) if y.size else 1.0
                assert np.max(np.abs(x - y), initial=0.0) <= tol * scale, name
            elif x.dtype.kind in "iub" and not name.endswith(("iterations", "reason")):
                assert np.array_equal(x, y), name


@pytest.mark.parametrize("scene", ["beam", "fig4", "string", "fig8", "fig9", "fig10", "fig12",
                                   "fig12_unscaled", "fig13"])
def test_preset_on_two_ranks_matches_serial(tmp_path, scene):
    run(tmp_path / "s.h5", ["-scene", scene])
    run(tmp_path / "p.h5", ["-scene", scene], nproc=2)
    compare(tmp_path / "p.h5", tmp_path / "s.h5")


def test_1e5_full_overlap_on_two_ranks(tmp_path):
    args = ["-scene", "full", "-particles", "100001", "-elements", "20000", "-load_steps", "1"]
    run(tmp_path / "s.h5", args)
    run(tmp_path / "p.h5", args, nproc=2)
    compare(tmp_path / "p.h5", tmp_path / "s.h5")


FULL_1E4 = ["-scene", "full", "-particles", "10001", "-elements", "2000", "-load_steps", "1"]


@pytest.fixture(scope="module")
def serial_1e4(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "s.h5"
    run(out, FULL_1E4)
    return out


@pytest.mark.parametrize("nproc,extra", [
    (4, []),  # the default: the substructured direct solve on 4 ranks
    (3, ["-pc_type", "python", "-pc_python_type", "mpdem_petsc.spike.SpikePC"]),  # chosen by name
    (2, ["-pc_type", "redundant"]),  # the former default, every rank factoring everything
])
def test_1e4_full_overlap_on_more_ranks(tmp_path, serial_1e4, nproc, extra):
    p = run(tmp_path / "p.h5", FULL_1E4 + extra + ["-ksp_view"], nproc=nproc)
    compare(tmp_path / "p.h5", serial_1e4)
    assert "type: preonly" in p.stdout  # a direct solve keeps KSP preonly
    if not extra or "python" in extra:
        assert f"substructured direct solve on {nproc} ranks" in p.stdout


def test_scalable_solver_option_reaches_the_same_answer(tmp_path):
    """The documented additive-Schwarz alternative converges to the serial answer too."""
    run(tmp_path / "s.h5", ["-scene", "fig13"])
    run(tmp_path / "p.h5", ["-scene", "fig13", "-ksp_type", "fgmres", "-ksp_gmres_restart", "200",
                            "-pc_type", "asm", "-sub_pc_type", "lu", "-sub_pc_factor_mat_ordering_type", "natural",
                            "-sub_pc_factor_shift_type", "nonzero", "-ksp_rtol", "1e-13"], nproc=2)
    compare(tmp_path / "p.h5", tmp_path / "s.h5", tol_state=1e-9, tol_force=1e-8)
