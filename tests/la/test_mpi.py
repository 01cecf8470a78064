"""Parallel runs give the serial answer (issues 7, 13): `mpiexec -n 2` and `-n 4` (oversubscribed)
against one process, with the default substructured direct solve (`la.spike`) and with the
redundant LU.  A parallel run's results file is a master of virtual datasets over one piece
per rank (issue 22 step 9, `io.pieces`): every dataset of the master is compared with the
serial file's, through h5py and through the readers."""

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

from mpdem_petsc.errors import OutputError
from mpdem_petsc.io.pieces import ENTITY
from mpdem_petsc.io.results import read_parameters
from mpdem_petsc.plot import dynamic as plot_dynamic
from mpdem_petsc.plot.static import read_results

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


def check_master(path, ranks):
    """``path`` is the master of ``ranks`` pieces, all beside it and no other piece of its
    name; its per-entity datasets are virtual, none reads a fill value (NaN, -1), and the
    readers accept it."""
    folder, name = os.path.split(str(path))
    with h5py.File(path) as h:
        pieces = json.loads(h.attrs["pieces"])
        assert len(pieces) == ranks
        names = []
        h.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in names:
            entity = "/".join(n.split("/")[-2:]) in ENTITY or n.startswith("xdmf/")
            assert h[n].is_virtual == entity, n
            if entity:
                x = h[n][()]
                assert not (np.isnan(x).any() if x.dtype.kind == "f" else (x == -1).any()), n
        dynamic = bool(read_parameters(h).get("dynamics"))
        state = "particles/q" if "particles/q" in h else "fe/d"
        total = h[state].shape[1]
    slabs = []
    for piece in pieces:  # each rank wrote its slab only, and the slabs add up
        with h5py.File(os.path.join(folder, piece)) as g:
            assert "parameters" not in g.attrs and "steps" not in g
            slabs.append(g[state].shape[1])
    assert sum(slabs) == total and max(slabs) < total, slabs
    stem = os.path.splitext(name)[0]
    assert sorted(f for f in os.listdir(folder) if f.startswith(stem + ".") and f.count(".") == 3) == sorted(pieces)
    (plot_dynamic.read if dynamic else read_results)(path)
    return pieces


def compare(a, b, tol_state=1e-10, tol_force=1e-9, ranks=None):
    """Every dataset of ``a`` (a parallel run's: the master of ``ranks`` pieces) against the
    serial file ``b``: the states to ``tol_state``, the forces to ``tol_force``, every other
    floating dataset (positions, q̃, load factors, the XDMF arrays) to ``tol_state``, the
    integer codes equal; only the residuals and iteration counts of the solver may differ."""
    if ranks:
        check_master(a, ranks)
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
            if x.dtype.kind == "f" and not name.endswith("residual"):
                tol = tol_force if name.endswith(FORCES) or "force" in name else tol_state
                scale = max(float(np.max(np.abs(y))), 1e-300) if y.size else 1.0
                assert np.max(np.abs(x - y), initial=0.0) <= tol * scale, name
            elif x.dtype.kind in "iub" and not name.endswith(("iterations", "reason")):
                assert np.array_equal(x, y), name


PRESETS = ["beam", "fig4", "string", "fig8", "fig9", "fig10", "fig12", "fig12_unscaled", "fig13"]


@pytest.fixture(scope="module")
def preset_files(tmp_path_factory):
    """Every preset solved and written with its XDMF companion by one serial launch and one
    2-rank launch of tests/la/preset_runs.py (the API, as ``-output F/SCENE.h5 -xdmf``): the
    serial folder and the 2-rank one (`make test` keeps this module's users on one xdist worker)."""
    base = tmp_path_factory.mktemp("presets")
    env = dict(ENV, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    for folder, launcher in (("s", []), ("p", [MPIEXEC, "-n", "2"])):
        (base / folder).mkdir()
        p = subprocess.run([*launcher, sys.executable, str(TESTS / "la" / "preset_runs.py"), str(base / folder),
                            *PRESETS], capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0, p.stderr[-2000:]
    return base / "s", base / "p"


@pytest.mark.parametrize("scene", PRESETS)
def test_preset_on_two_ranks_matches_serial(preset_files, scene):
    serial, par = preset_files
    for folder in preset_files:
        assert not (folder / f"{scene}.error").exists(), (folder / f"{scene}.error").read_text()
    compare(par / f"{scene}.h5", serial / f"{scene}.h5", ranks=2)
    assert (par / f"{scene}.xdmf").read_text() == (serial / f"{scene}.xdmf").read_text()
    if scene == "fig9":  # a master without one of its pieces is refused, in one line, naming it
        with h5py.File(par / "fig9.h5") as h:
            gone = json.loads(h.attrs["pieces"])[0]
        os.remove(par / gone)
        with pytest.raises(OutputError, match=f"its piece '{gone}' \\(rank 0 of 2\\) is missing") as err:
            read_results(par / "fig9.h5")
        assert "\n" not in str(err.value)


def test_1e5_full_overlap_on_two_ranks(tmp_path):
    args = ["-scene", "full", "-particles", "100001", "-elements", "20000", "-load_steps", "1"]
    run(tmp_path / "s.h5", args)
    run(tmp_path / "p.h5", args, nproc=2)
    compare(tmp_path / "p.h5", tmp_path / "s.h5", ranks=2)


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
def test_1e4_full_overlap_on_more_ranks(serial_1e4, nproc, extra):
    """On 4, 3, then 2 ranks into one name beside the serial file: each run's master names
    exactly its own pieces, the earlier run's are gone (a rerun on fewer ranks)."""
    p = run(serial_1e4.parent / "p.h5", FULL_1E4 + extra + ["-ksp_view"], nproc=nproc)
    compare(serial_1e4.parent / "p.h5", serial_1e4, ranks=nproc)
    assert "type: preonly" in p.stdout  # a direct solve keeps KSP preonly
    if not extra or "python" in extra:
        assert f"substructured direct solve on {nproc} ranks" in p.stdout


def test_scalable_solver_option_reaches_the_same_answer(tmp_path):
    """The documented additive-Schwarz alternative converges to the serial answer too."""
    run(tmp_path / "s.h5", ["-scene", "fig13"])
    run(tmp_path / "p.h5", ["-scene", "fig13", "-ksp_type", "fgmres", "-ksp_gmres_restart", "200",
                            "-pc_type", "asm", "-sub_pc_type", "lu", "-sub_pc_factor_mat_ordering_type", "natural",
                            "-sub_pc_factor_shift_type", "nonzero", "-ksp_rtol", "1e-13"], nproc=2)
    compare(tmp_path / "p.h5", tmp_path / "s.h5", tol_state=1e-9, tol_force=1e-8, ranks=2)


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
    run(tmp_path / "s.h5", args + ["-xdmf"])
    run(tmp_path / "p.h5", args + ["-xdmf"], nproc=2)
    check_master(tmp_path / "p.h5", 2)
    assert (tmp_path / "p.xdmf").read_text() == (tmp_path / "s.xdmf").read_text().replace("s.h5", "p.h5")
    with h5py.File(tmp_path / "s.h5") as A, h5py.File(tmp_path / "p.h5") as B:
        assert np.array_equal(A["time"][()], B["time"][()])
        names = ["energy/kinetic", "energy/potential_excess"]
        B.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) and o.is_virtual else None)
        assert len(names) == 2 + 19  # every per-entity dataset: 13 of the run, 6 for ParaView
        for name in names:
            x, y = A[name][()], B[name][()]
            # the rates are the Newmark differences of states within Newton's tolerance: / Δt; the
            # energies are sums over each rank's own contacts and elements from the increment's
            # kinematics (step 10), the serial ones to round-off
            tol = 1e-8 if name.endswith(("v", "vdot_mid", "velocity")) else 1e-12 if name.startswith("energy") else 1e-10
            assert x.shape == y.shape and np.max(np.abs(x - y)) <= tol * max(np.max(np.abs(y)), 1e-300), name


def test_a_parallel_write_that_meets_a_full_disk_leaves_the_earlier_result(tiny_tmpfs):
    """As root, on a real tiny tmpfs: a complete result, then a 2-rank run of the same name
    whose pieces do not fit: exit 4 with one line naming a piece, and the folder byte for byte
    as before (no new piece stays, the earlier file still reads)."""
    mnt = tiny_tmpfs
    run(mnt / "r.h5", ["-scene", "fig9"])
    free = os.statvfs(mnt).f_bavail * os.statvfs(mnt).f_frsize
    with open(mnt / "filler", "wb") as f:  # leave 40 kB: less than the two pieces and the master
        f.write(b"\0" * ((free - 40 * 1024) // 4096 * 4096))
    before = {f: (mnt / f).read_bytes() for f in os.listdir(mnt)}
    cmd = [MPIEXEC, "-n", "2", sys.executable, "-m", "mpdem_petsc", "-scene", "fig9", "-quiet",
           "-output", str(mnt / "r.h5")]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 4, p.stderr[-2000:]
    line = [ln for ln in p.stderr.splitlines() if ln.startswith("mpdem_petsc: error:")]
    assert len(line) == 1 and "No space left on device" in line[0] and "not replaced" in line[0], p.stderr
    assert {f: (mnt / f).read_bytes() for f in os.listdir(mnt)} == before
    assert read_results(mnt / "r.h5")["complete"]
