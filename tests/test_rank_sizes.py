"""No rank holds an array of global length (issue 22, item 2): what each rank of a 2- and a
4-rank run holds, walked by `tests/rank_walk.py` after the set-up, after a static solve and
during a dynamic run, against the allow-list of holders not yet built per rank
(docs/design/per-rank.md §6).  The list must shrink as the migration lands: a holder that no
longer holds a global array fails the test until it is taken off the list, and a new holder
fails it until its arrays are local."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from paths import ROOT, TESTS

MPIEXEC = shutil.which("mpiexec")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=str(ROOT))

#: the holders of per-rank.md §1 that still hold arrays of global length, by phase: none (the
#: layout and the dof map, the last ones, make theirs on first use only: the serial readers)
ALLOWED = {
    "setup": set(),
    "static": set(),
    "dynamic": set(),
}


def test_the_walk_sees_a_planted_global_array():
    """The walk is not blind: an array of a global count's length is found, a local one is not."""
    import rank_walk

    counts = {"n": 9206, "Np": 2001}
    held = rank_walk.globals_held({"planted": np.zeros((9206,)), "local": np.zeros(4603)}, counts)
    assert held == {"planted": ["planted n"]}


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
@pytest.mark.parametrize("nproc", [2, 4])
def test_what_each_rank_holds(nproc):
    cmd = [MPIEXEC, "-n", str(nproc), sys.executable, str(TESTS / "rank_walk.py"), "2001", "--dynamic", "2"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    report = json.loads(p.stdout.strip().splitlines()[-1])
    assert report["ranks"] == nproc
    for rank, phases in enumerate(report["per_rank"]):
        assert set(phases) == set(ALLOWED), phases.keys()
        for phase, held in phases.items():
            extra = set(held) - ALLOWED[phase]
            gone = ALLOWED[phase] - set(held)
            assert not extra, f"rank {rank}, {phase}: new global arrays {[held[h] for h in extra]}"
            assert not gone, f"rank {rank}, {phase}: {sorted(gone)} hold nothing global now: take them off ALLOWED"
