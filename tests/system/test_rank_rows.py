"""Each rank builds the contributions of its own rows only (per-rank.md §6 step 5,
`system.operators.rank_part`): on 2 and 4 ranks (one mpiexec launch each, the script
tests/system/rank_rows.py) every rank's L (pattern, rounded entries, their lost parts:
`L_exact`), its Jacobian pattern and a refilled Jacobian's values, and L·base of the difference
rows equal the serial problem's rows [r0, r1) built on the same rank, for full (with and without
node–sphere ties), partial (fig13: q̂ ≠ 0), window and fig8 (a string alone, a rod alone) scenes; and what the rank built is its
share, not the scene."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from paths import ROOT, TESTS  # noqa: F401 (tests/conftest.py puts tests/ on sys.path)

MPIEXEC = shutil.which("mpiexec")
pytestmark = pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1",
           PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


@pytest.mark.parametrize("nproc", [2, 4])
def test_rank_rows_equal_the_serial_rows(nproc):
    p = subprocess.run([MPIEXEC, "-n", str(nproc), sys.executable, str(TESTS / "system" / "rank_rows.py")],
                       capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RANKS ")]
    assert len(lines) == 1, p.stdout[-2000:]
    ranks = json.loads(lines[0][6:])
    assert sorted(r["rank"] for r in ranks) == list(range(nproc))
    for r in ranks:
        assert len(r["scenes"]) == 7, r["scenes"].keys()
        for name, s in r["scenes"].items():
            where = f"rank {r['rank']} of {nproc}, {name}"
            assert s["L_pattern"] and s["J_pattern"], where
            assert s["L_values"] <= 1e-15 and s["J_values"] <= 1e-15 and s["L_base"] <= 1e-15, (where, s)
            assert s["L_lo_equal"] and s["L_base_bits"], where  # the extended-precision parts: equal
            assert s["from_band"], where  # the band, no sort, in parallel too
            # the rank's share: in a full overlap (rows spread evenly along x) its elements and
            # particles are ~1/nproc of the scene's, plus the margins (one element, a few spheres)
            ne, Ne = s["elements"]
            npart, Np = s["particles"]
            assert s["K_local"] == ne == s["diff_rows_elements"], where
            nfe, span = s["diff_rows_fe"]
            assert nfe == span and (span == 0 or span == 4 * ne + 3), (where, s["diff_rows_fe"])
            if name.startswith("full"):
                assert ne <= Ne // nproc + 4, (where, s["elements"])
                assert npart <= ne * ((Np - 1) // Ne) + 3, (where, s["particles"])  # 5 spheres an element
