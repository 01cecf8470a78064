"""Parallel runs give the serial answer (issues 7, 13): `mpiexec -n 2` and `-n 4` (oversubscribed)
against one process, with the default substructured direct solve (`la.spike`) and with the
redundant LU."""

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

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
    (3, ["-pc_type", "python", "-pc_python_type", "mpdem_petsc.la.spike.SpikePC"]),  # chosen by name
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


_PATTERN_SCRIPT = r"""
import numpy as np, petsc4py
petsc4py.init([])
from petsc4py import PETSc
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
sim = Simulation(resolve("full", dict(particles=101, elements=20, load_steps=1, quiet=True)), options_prefix="")
pb = sim.problems[0]
dm = pb.dofmap
T = pb.L_triplets  # the raw contributions, logical numbering
r, c = dm.perm[T.rows], dm.perm[T.cols]
own = (r >= dm.r0) & (r < dm.r1)
truth = np.zeros((dm.nloc, dm.n))
np.add.at(truth, (r[own] - dm.r0, c[own]), T.vals[own])
def dense(indptr, indices, vals):
    A = np.zeros((dm.nloc, dm.n))
    A[np.repeat(np.arange(dm.nloc), np.diff(indptr)), indices] = vals
    return A
ip, ind, hi, lo = pb.L_exact
scale = np.max(np.abs(truth))
errs = [np.max(np.abs(dense(ip, ind, hi) - truth)) / scale, np.max(np.abs(dense(*pb.L.getValuesCSR()) - truth)) / scale]
x = np.zeros(pb.n); x[0:pb.nP:3] = 1e-5 * np.arange(pb.Np - 1, -1, -1)
pb.reset_base(x)
X = pb.create_vec(); X.set(0.0)
mats = [pb.create_jacobian() for _ in range(3)]
for J in mats:
    pb.formJacobian(None, X, J, J)
first = dense(*mats[0].getValuesCSR())
errs += [np.max(np.abs(dense(*J.getValuesCSR()) - first)) / np.max(np.abs(first)) for J in mats[1:]]
worst = PETSc.COMM_WORLD.tompi4py().allreduce(max(errs), op=__import__("mpi4py.MPI").MPI.MAX)
if PETSc.COMM_WORLD.rank == 0:
    print("ERRS", worst, flush=True)
"""


def test_every_parallel_operator_holds_its_own_entries(tmp_path):
    """On 2 ranks: the pattern the problem keeps of L (its exact entries for L·base), PETSc's
    L, and every Jacobian made after the first (on the same pattern arrays) hold the
    contributions' own sums in their own columns.  (PETSc may reorder the index arrays it is
    given; a reordered pattern paired L's entries with other columns on rank 1.)"""
    script = tmp_path / "pattern.py"
    script.write_text(_PATTERN_SCRIPT)
    env = dict(ENV, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([MPIEXEC, "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    errs = [float(ln.split()[1]) for ln in p.stdout.splitlines() if ln.startswith("ERRS")]
    assert len(errs) == 1 and errs[0] <= 1e-15, p.stdout


def test_dynamics_on_two_ranks_gives_the_serial_trajectory(tmp_path):
    """-dynamics (implicit, the partial overlap under a packet): the same frames on 2 ranks."""
    args = ["-scene", "partial", "-particles", "61", "-dynamics", "-preload", "-pulse", "u", "-Fy", "0",
            "-load_steps", "1", "-ts_max_steps", "60", "-output_every", "20"]
    run(tmp_path / "s.h5", args)
    run(tmp_path / "p.h5", args, nproc=2)
    with h5py.File(tmp_path / "s.h5") as A, h5py.File(tmp_path / "p.h5") as B:
        assert np.array_equal(A["time"][()], B["time"][()])
        for name in ("particles/q", "particles/v", "fe/d", "fe/v", "energy/kinetic", "energy/potential_excess"):
            x, y = A[name][()], B[name][()]
            # the rates are the Newmark differences of states within Newton's tolerance: / Δt
            tol = 1e-10 if name.endswith(("q", "d")) else 1e-8
            assert np.max(np.abs(x - y)) <= tol * np.max(np.abs(y)), name
