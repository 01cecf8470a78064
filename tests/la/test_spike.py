"""The substructured parallel direct solve (issues 13, 22): the Schur complement read off PETSc's
LU factor, the shifted pivots, the minimum separators, the block-tridiagonal separator system,
and one application against a serial LU on 2–4 ranks."""

import itertools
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
from mpdem_petsc.la.blocktri import BlockTridiagonal
from mpdem_petsc.la.substructure import index_runs, min_vertex_cover

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

HERE = str(TESTS)  # spike_apply.py, the independent reference
pytestmark = pytest.mark.xdist_group("tests/la/test_spike.py")  # one launch per rank count, shared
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


CASES = [(n, scene, N) for n in (2, 3, 4) for scene, N in (("full", 2001), ("partial", 3001), ("string", 3001))]
FALLBACK = (4, "string", 101)  # too few rows per rank
_APPLIED = {}


def apply_once(nproc, scene, particles):
    """The report of spike_apply.py for one case; the cases of one rank count run in one
    launch, on first use (`make test` keeps this module on one xdist worker)."""
    if (nproc, scene, particles) not in _APPLIED:
        cases = [c for c in CASES + [FALLBACK] if c[0] == nproc]
        args = [str(w) for _, sc, n in cases for w in (sc, n)]
        p = subprocess.run([MPIEXEC, "-n", str(nproc), sys.executable, os.path.join(HERE, "spike_apply.py"), *args],
                           capture_output=True, text=True, env=ENV, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        lines = [ln for ln in p.stdout.splitlines() if ln.startswith("SPIKE")]
        assert len(lines) == len(cases), p.stdout[-2000:]
        _APPLIED.update((c, json.loads(ln[5:])) for c, ln in zip(cases, lines))
    return _APPLIED[(nproc, scene, particles)]


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
@pytest.mark.parametrize("nproc,scene,particles", CASES)
def test_one_application_is_an_exact_solve(nproc, scene, particles):
    """Backward stable like the serial LU (normwise backward error at round-off, where an
    inexact PC such as one-level ASM is at 1e-3), and the exact solution (the serial LU's,
    iteratively refined in extended precision) to the condition number's resolution, as the
    serial LU itself (whose own forward error is 2e-13 … 6e-11 here); a middle rank's block
    starts at a rank boundary, where a pivot must be shifted."""
    r = apply_once(nproc, scene, particles)
    assert r["reason"] is None  # the substructured solve, not the fallback
    assert r["backward"] <= 1e-14 and r["backward_lu"] <= 1e-14
    assert r["error"] <= 1e-10 and r["difference"] <= 1e-10
    assert r["shifts"] >= nproc - 2


def max_matching(edges):
    """The size of a maximum matching of the bipartite graph (scipy's Hopcroft–Karp)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    e = np.asarray(edges)
    lo, li = np.unique(e[:, 0], return_inverse=True)
    hi, hj = np.unique(e[:, 1], return_inverse=True)
    G = csr_matrix((np.ones(len(e)), (li, hj)), shape=(lo.size, hi.size))
    return int((maximum_bipartite_matching(G, perm_type="column") >= 0).sum())


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
@pytest.mark.parametrize("nproc,scene,particles", CASES)
def test_separators_are_minimum_vertex_separators(nproc, scene, particles):
    """From the Jacobian's pattern alone: each rank boundary's separator touches every edge
    across the boundary (removing it leaves the two sides uncoupled), and it has as many
    unknowns as a maximum matching of those edges has edges, which no vertex separator can
    undercut (König): 9–12 in the full overlap, where the former one-sided separator (every
    lower-side unknown of a crossing edge) had 10–23."""
    r = apply_once(nproc, scene, particles)
    assert len(r["separators"]) == len(r["cross_edges"]) == nproc - 1
    for sep, edges in zip(r["separators"], r["cross_edges"]):
        e = np.asarray(edges)
        assert e.size and np.isin(e, sep).any(axis=1).all()
        assert len(sep) == max_matching(edges)
        assert len(sep) <= min(np.unique(e[:, 0]).size, np.unique(e[:, 1]).size)


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
@pytest.mark.parametrize("nproc,scene,particles", [c for c in CASES if c[0] >= 3])
def test_the_separator_system_does_not_grow_with_the_middle_ranks(nproc, scene, particles):
    """What each rank holds of S and sends per application is its two separators and its
    shifts, whatever the number of ranks; the root holds S's block-tridiagonal blocks only
    (D'_k, L_k, W_k: Σ b_k² + 2 Σ b_k b_{k+1}, b_k = |G_k| + shifts of rank k), the other
    ranks none.  The separator sizes are the maximum matchings of the pattern's crossing
    edges (previous test)."""
    r = apply_once(nproc, scene, particles)
    g = [max_matching(e) for e in r["cross_edges"]]
    below, above = [0] + g, g + [0]
    z = r["rank_shifts"]
    assert r["trailing"] == [below[p] + above[p] for p in range(nproc)]
    assert r["message"] == [below[p] + above[p] + z[p] for p in range(nproc)]
    b = [above[p] + z[p] for p in range(nproc)]
    assert r["stored"] == [sum(x * x for x in b) + 2 * sum(x * y for x, y in zip(b, b[1:]))] + [0] * (nproc - 1)


def _brute_min_cover(edges, verts):
    for k in range(len(verts) + 1):
        for c in itertools.combinations(verts, k):
            if all(a in c or b in c for a, b in edges):
                return k


@pytest.mark.parametrize("seed", range(12))
def test_min_vertex_cover_is_a_minimum_cover(seed):
    """Random bipartite graphs (≤ 6 + 6 vertices): a cover, of the size of the smallest one
    found by enumeration."""
    rng = np.random.default_rng(seed)
    lo, hi = rng.integers(1, 7, 2)
    edges = np.array([(a, 100 + b) for a in range(lo) for b in range(hi) if rng.random() < 0.4] or [(0, 100)])
    cover = min_vertex_cover(edges)
    assert all(a in cover or b in cover for a, b in edges)
    assert cover.size == _brute_min_cover([tuple(e) for e in edges], sorted(set(edges.ravel())))


@pytest.mark.parametrize("sizes", [[3, 4, 2, 5], [9, 10, 10, 1], [4, 0, 3], [2], [6, 1]])
def test_block_tridiagonal_solve_is_the_dense_solve(sizes):
    """`BlockTridiagonal` (one rank) against numpy's dense solve of the same S, contributions
    given both as dense blocks over index sets and as triplets."""
    from mpi4py import MPI

    rng = np.random.default_rng(sum(sizes))
    off = np.concatenate([[0], np.cumsum(sizes)])
    n = int(off[-1])
    S = np.zeros((n, n))
    for k in range(len(sizes)):
        lo, hi = off[max(k - 1, 0)], off[min(k + 2, len(sizes))]
        S[off[k]:off[k + 1], lo:hi] = rng.standard_normal((sizes[k], hi - lo))
    S += 4 * np.sqrt(n) * np.eye(n)
    idx = np.arange(off[min(2, len(sizes))])  # a first contribution: the leading blocks, dense
    dense = S[np.ix_(idx, idx)] / 2
    rest = S.copy()
    rest[np.ix_(idx, idx)] -= dense
    r, c = np.nonzero(rest)
    T = BlockTridiagonal(MPI.COMM_SELF, sizes)
    T.assemble(idx, dense, r, c, rest[r, c])
    assert T.factor()
    g = np.zeros(n)
    g[idx] = rng.standard_normal(idx.size)  # the right-hand side and the answer at the contributor's numbers
    y = T.solve(g[idx])
    assert np.max(np.abs(y - np.linalg.solve(S, g)[idx])) <= 1e-13 * np.max(np.abs(y))
    assert T.stored == sum(b * b for b in sizes) + 2 * sum(a * b for a, b in zip(sizes, sizes[1:]))


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
def test_too_few_rows_per_rank_fall_back_on_a_redundant_lu():
    r = apply_once(*FALLBACK)
    assert "too few rows per rank" in r["reason"]
    assert r["backward"] <= 1e-14 and r["difference"] <= 1e-12
