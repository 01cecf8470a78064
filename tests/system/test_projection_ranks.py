"""The distributed L2 projection (issue 22, per-rank step 6) on 2 and 4 ranks against the serial
LU of the same layout: one `mpiexec` launch per rank count (tests/system/projection_ranks.py)."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from paths import ROOT, TESTS  # noqa: E402 (tests/conftest.py puts tests/ on sys.path)

MPIEXEC = shutil.which("mpiexec")
pytestmark = pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1",
           PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def launch(nproc):
    p = subprocess.run([MPIEXEC, "-n", str(nproc), sys.executable, str(TESTS / "system" / "projection_ranks.py")],
                       capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("JSON ")]
    assert len(lines) == 1, p.stdout[-2000:]
    return json.loads(lines[0][5:])


@pytest.fixture(scope="module", params=[2, 4])
def report(request):
    return launch(request.param)


def scenes(report):
    return {k: v for k, v in report.items() if k != "ranks"}


def test_every_scene_ran_on_every_rank(report):
    assert set(scenes(report)) == {"full", "partial", "window", "fig9"}
    assert all(len(v) == report["ranks"] for v in scenes(report).values())


def test_projection_equals_the_serial_lu(report):
    """project / apply_BT (whole vectors) and their Vec variants (owned rows) within 1e-13
    (relative) of today's serial LU, for CG + block Jacobi and for a parallel LU by options."""
    for name, ranks in scenes(report).items():
        for r in ranks:
            for solve in (r, r["alt"]):
                for key in ("project", "apply_BT", "project_vec", "apply_BT_vec"):
                    assert solve[key] <= 1e-13, (name, key, solve[key])


def test_each_rank_holds_its_own_rows_only(report):
    """N (3Np × nZ) and M (nZ × nZ) hold the owned rows of the P and Z fields, equal bit for bit
    to the serial matrices' rows; the ranges partition the rows."""
    nr = report["ranks"]
    for name, ranks in scenes(report).items():
        (nP, nZ) = ranks[0]["N_local"][1]
        assert [r["owned_P"] for r in ranks][0][0] == 0 and ranks[-1]["owned_P"][1] == nP
        assert ranks[-1]["owned_Z"][1] == nZ
        for a, b in zip(ranks, ranks[1:]):
            assert a["owned_P"][1] == b["owned_P"][0] and a["owned_Z"][1] == b["owned_Z"][0]
        for r in ranks:
            (pa, pb), (za, zb) = r["owned_P"], r["owned_Z"]
            assert r["N_local"] == [[pb - pa, zb - za], [nP, nZ]], name
            assert r["M_local"] == [[zb - za, zb - za], [nZ, nZ]], name
            assert r["N_rows_equal"] and r["M_rows_equal"], name
            assert r["arrays"] == {}, name  # no index map of global length (serial: zidx, hat_dofs)
            assert r["vec_local"] == [pb - pa, zb - za, zb - za], name
        if name == "full":  # D̂ spans the whole chain: every rank has a share, none the whole
            assert all(0 < r["M_local"][0][0] < nZ for r in ranks)
            assert all(r["N_local"][0][0] <= -(-nP // nr) + 2 for r in ranks)


def test_no_rank_factors_the_whole_of_M(report):
    """The default: CG with block Jacobi, one LU block a rank, each the rank's own rows."""
    for name, ranks in scenes(report).items():
        for r in ranks:
            (za, zb) = r["owned_Z"]
            assert (r["ksp"], r["pc"], r["sub_pc"]) == ("cg", "bjacobi", ["lu"]), name
            assert r["sub_sizes"] == [[zb - za, zb - za]], name
            assert r["alt"]["ksp"] == "preonly" and r["alt"]["pc"] == "lu"  # -proj_ksp_type preonly -proj_pc_type lu
        # CG ends in at most nZ steps (exact arithmetic); on the chain, the preconditioned
        # condition number κ ≈ 2.8 (docs/design/per-rank.md §2) bounds the error by
        # 2((√κ - 1)/(√κ + 1))^k: below 1e-14 from k = 24, whatever N
        nZ = ranks[0]["M_local"][1][0]
        assert max(r["iterations"] for r in ranks) <= (24 if name == "full" else nZ), name
