"""The substructured parallel direct solve (issue 13): the Schur complement read off PETSc's
LU factor, the shifted pivots, and one application against a serial LU on 2–4 ranks."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from petsc4py import PETSc

from mpdem_petsc.la import seqaij
from mpdem_petsc.la.spike import SHIFT_TOL, shifted_pivots
from mpdem_petsc.la.substructure import index_runs

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

HERE = str(TESTS)  # spike_apply.py, the independent reference
MPIEXEC = shutil.which("mpiexec")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def banded(n, bw, seed):
    """A nonsymmetric banded matrix whose natural-order LU needs no pivoting (diagonally
    dominant), as dense numpy and as a PETSc SeqAIJ."""
    rng = np.random.default_rng(seed)
    A = np.zeros((n, n))
    for d in range(-bw, bw + 1):
        A += np.diag(rng.uniform(-1, 1, n - abs(d)), d)
    A += np.diag(2.0 * bw + 2.0 + rng.uniform(0, 1, n))
    A[-3:, 5:9] = rng.uniform(-1, 1, (3, 4))  # separator rows reading early columns: fill
    M = PETSc.Mat().createAIJ((n, n), comm=PETSc.COMM_SELF)
    M.setPreallocationNNZ(n)
    rows, cols = np.nonzero(A)
    for r, c in zip(rows, cols):
        M.setValue(int(r), int(c), A[r, c])
    M.assemble()
    return A, M


def test_csr_views_are_the_matrix():
    A, M = banded(40, 3, 0)
    ia, ja, a = seqaij.csr(M)
    ref = M.getValuesCSR()
    assert np.array_equal(ia, ref[0]) and np.array_equal(ja, ref[1]) and np.array_equal(a, ref[2])


@pytest.mark.parametrize("k", [1, 4, 7])
def test_trailing_block_of_the_factor_is_the_schur_complement(k):
    """L₂₂U₂₂ of PETSc's natural-order LU = D − C A⁻¹ B (dense), fill from early columns too."""
    A, M = banded(120, 4, k)
    pc = PETSc.PC().create(PETSc.COMM_SELF)
    pc.setType("lu")
    pc.setFactorOrdering("natural")
    pc.setOperators(M)
    pc.setUp()
    L, U = seqaij.trailing_lu(pc.getFactorMatrix(), k)
    s = 120 - k
    schur = A[s:, s:] - A[s:, :s] @ np.linalg.solve(A[:s, :s], A[:s, s:])
    assert np.allclose(np.tril(L), L) and np.allclose(np.diag(L), 1.0) and np.allclose(np.triu(U), U)
    assert np.max(np.abs(L @ U - schur)) <= 1e-12 * np.max(np.abs(schur))
    pc.destroy()
    M.destroy()


def test_the_zero_pivot_of_a_skew_chain_is_shifted_once():
    """The ω rows of an interior chain (seed moment law): zero diagonal, ±c to the
    neighbours.  Eliminated from a cut, the first pivot is zero; shifted, the recursion
    d_{k+1} = c²/d_k keeps every later pivot at c."""
    c, n = 3.0, 9
    B = np.diag(np.full(n - 1, c), 1) + np.diag(np.full(n - 1, -c), -1)
    assert shifted_pivots(B, np.full(n, c)) == [0]
    assert shifted_pivots(B, np.full(n, c), [0]) == []
    B[0, 0] = c  # a free end: the chain's first pivot is the contact's own
    assert shifted_pivots(B, np.full(n, c)) == []
    B[0, 0] = 0.5 * SHIFT_TOL * c  # below the tolerance
    assert shifted_pivots(B, np.full(n, c)) == [0]


@pytest.mark.parametrize("idx", [np.arange(7), np.arange(7)[::-1], np.array([0, 1, 2, 5, 6, 9, 8, 7, 3]),
                                 np.array([9, 5, 4, 3, 0]), np.random.default_rng(1).permutation(25)])
def test_index_runs_reproduce_fancy_indexing(idx):
    a = np.random.default_rng(2).standard_normal(30)
    out = np.empty(idx.size)
    for i, j, sl in index_runs(idx):
        out[i:j] = a[sl]
    assert np.array_equal(out, a[idx])


def apply_once(nproc, scene, particles):
    p = subprocess.run([MPIEXEC, "-n", str(nproc), sys.executable, os.path.join(HERE, "spike_apply.py"), scene,
                        str(particles)], capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(next(ln for ln in p.stdout.splitlines() if ln.startswith("SPIKE"))[5:])


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
@pytest.mark.parametrize("nproc,scene,particles", [(2, "full", 2001), (3, "string", 3001), (4, "full", 2001),
                                                   (3, "partial", 3001)])
def test_one_application_is_an_exact_solve(nproc, scene, particles):
    """Backward stable like the serial LU (normwise backward error at round-off, where an
    inexact PC such as one-level ASM is at 1e-3), and the serial LU's answer to the
    condition number's resolution; the rank boundaries need shifted pivots."""
    r = apply_once(nproc, scene, particles)
    assert r["reason"] is None  # the substructured solve, not the fallback
    assert r["backward"] <= 1e-14 and r["backward_lu"] <= 1e-14
    assert r["difference"] <= 1e-9
    assert r["shifts"] >= 1


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
def test_too_few_rows_per_rank_fall_back_on_a_redundant_lu():
    r = apply_once(4, "string", 101)
    assert "too few rows per rank" in r["reason"]
    assert r["backward"] <= 1e-14 and r["difference"] <= 1e-12
