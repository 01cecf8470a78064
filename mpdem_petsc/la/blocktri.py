"""The separator system S of `la.spike` by its block-tridiagonal structure.

S couples the unknowns of a rank boundary only with those of the boundaries beside it: rank p
eliminates its interior onto G_{p-1} ∪ G_p ∪ z_p (its separators and its shift unknowns), so
with the blocks B_k = [G_k, z_k] (k = 0 … P−1, G_{P−1} = ∅) S is block tridiagonal, each rank
adding to the diagonal blocks B_{p-1}, B_p and the two off-diagonal blocks between them.  The
blocks are of order |G| + shifts (≈ 9–20), independent of P; S is never formed densely.

`BlockTridiagonal` holds the blocks on one root rank, factors them by block LU in the natural
block order (the order in which the serial LU eliminates the chain, from particle 1's free
end), with partial pivoting inside each diagonal block (LAPACK's ``gesv`` through numpy):

    D'_0 = D_0,   W_k = D'_k⁻¹ U_k,   D'_{k+1} = D_{k+1} − L_k W_k,

and solves S y = g by one forward and one backward sweep.  Cost: P·O(b³) flops per Jacobian and
P·O(b²) per solve on the root (b the block order), storage P·3b²; each rank sends its
contribution (its |G_{p-1}| + |G_p| + shifts numbers) to the root and gets its part of y back
(one ``MPI_Gatherv``, one ``MPI_Scatterv`` per application).  Measured (root CPU, numpy's
per-call overhead included): ≈ 0.22 ms per block per Jacobian (summing and block LU) and
≈ 55 µs per block per sweep, so ≈ 20 ms and 5 ms at P = 100, where a dense S of
(Σb)² numbers cost ≈ 0.5 s on every rank.  Block cyclic reduction would do the work in log₂P
parallel steps instead of P sequential ones; it pays back only at thousands of ranks
(decision PA-13).
"""

from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI

_DOUBLE = MPI.DOUBLE

__all__ = ["BlockTridiagonal"]


class BlockTridiagonal:
    """S in blocks on the root rank (module docstring): `assemble`, `factor`, `solve`."""

    def __init__(self, comm, sizes, root: int = 0):
        self.comm, self.root = comm, root
        self.sizes = [int(b) for b in sizes]  # the order of every block B_k
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)
        self.n = int(self.offsets[-1])
        self.block_of = np.repeat(np.arange(len(self.sizes)), self.sizes)
        self.index = None  # on the root: every rank's S numbers (the order of its contributions)
        self.D = self.U = self.L = self.W = None
        #: CPU seconds of the root's own work (summing the blocks and the block LU; the sweeps) and
        #: the number of solves (`la.spike`'s -ksp_view)
        self.cpu_factor = self.cpu_solve = 0.0
        self.solves = 0

    @property
    def stored(self) -> int:
        """The numbers of S held on this rank after `factor` (the blocks D'_k, L_k, W_k: Σ b_k² +
        2 Σ b_k b_{k+1} on the root, 0 elsewhere)."""
        if self.W is None:
            return 0
        return int(sum(a.size for blocks in (self.Dp, self.L, self.W) for a in blocks))

    def assemble(self, idx: np.ndarray, dense: np.ndarray, rows, cols, vals) -> None:
        """Collective: rank p's contribution, a dense block over the S numbers ``idx`` and the
        triplets (rows, cols, vals), summed into the blocks on the root."""
        parts = self.comm.gather((idx, dense, rows, cols, vals), root=self.root)
        self.count = self.comm.bcast([p[0].size for p in parts] if parts else None, root=self.root)
        self.displ = np.concatenate([[0], np.cumsum(self.count)]).astype(np.int64)
        if self.comm.rank != self.root:
            return
        t = time.process_time()
        sz = self.sizes
        nb = len(sz)
        self.D = [np.zeros((sz[k], sz[k])) for k in range(nb)]
        self.U = [np.zeros((sz[k], sz[k + 1])) for k in range(nb - 1)]
        self.L = [np.zeros((sz[k + 1], sz[k])) for k in range(nb - 1)]
        self.index = [p[0] for p in parts]
        self.all_index = np.concatenate(self.index).astype(np.int64)
        for idx_p, dense_p, r, c, v in parts:
            ii, jj = np.meshgrid(idx_p, idx_p, indexing="ij")
            self._add(ii.ravel(), jj.ravel(), np.asarray(dense_p).ravel())
            self._add(np.asarray(r), np.asarray(c), np.asarray(v))
        self.cpu_factor += time.process_time() - t

    def _add(self, r, c, v):
        br, bc = self.block_of[r], self.block_of[c]
        if np.any(np.abs(br - bc) > 1):
            raise ValueError("S is not block tridiagonal")
        rr, cc = r - self.offsets[br], c - self.offsets[bc]
        for k in np.unique(br):
            for kind, target in ((0, self.D), (1, self.U), (-1, self.L)):
                m = (br == k) & (bc == k + kind)
                if m.any():
                    blk = target[k] if kind >= 0 else target[k - 1]
                    np.add.at(blk, (rr[m], cc[m]), v[m])

    def factor(self) -> bool:
        """Block LU on the root (False on a singular diagonal block); the verdict on every rank."""
        ok = True
        if self.comm.rank == self.root:
            t = time.process_time()
            nb = len(self.sizes)
            self.Dp, self.W = [None] * nb, [None] * (nb - 1)
            try:
                self.Dp[0] = self.D[0]
                for k in range(nb - 1):
                    self.W[k] = _solve(self.Dp[k], self.U[k])
                    self.Dp[k + 1] = self.D[k + 1] - self.L[k] @ self.W[k]
                ok = all(np.all(np.isfinite(w)) for w in self.W) and np.all(np.isfinite(_solve(self.Dp[-1], None)))
            except np.linalg.LinAlgError:
                ok = False
            self.D = self.U = None  # the sweeps need D', L and W only
            self.cpu_factor += time.process_time() - t
        return bool(self.comm.bcast(ok, root=self.root))

    def solve(self, idx_vals: np.ndarray) -> np.ndarray:
        """Collective: S y = g, g the sum of every rank's ``idx_vals`` (at its S numbers given to
        `assemble`); returns y at this rank's S numbers."""
        root = self.comm.rank == self.root
        cnt, dsp = self.count, self.displ[:-1]
        buf = np.empty(int(self.displ[-1])) if root else None
        self.comm.Gatherv(np.ascontiguousarray(idx_vals, dtype=np.float64), [buf, cnt, dsp, _DOUBLE] if root else None,
                          root=self.root)
        if root:
            t = time.process_time()
            g = np.zeros(self.n)
            np.add.at(g, self.all_index, buf)
            o, nb = self.offsets, len(self.sizes)
            h = [None] * nb
            for k in range(nb):
                rhs = g[o[k]:o[k + 1]] - (self.L[k - 1] @ h[k - 1] if k else 0.0)
                h[k] = _solve(self.Dp[k], rhs)
            y = np.empty(self.n)
            y[o[nb - 1]:] = h[nb - 1]
            for k in range(nb - 2, -1, -1):
                y[o[k]:o[k + 1]] = h[k] - self.W[k] @ y[o[k + 1]:o[k + 2]]
            buf = y[self.all_index]
            self.cpu_solve += time.process_time() - t
            self.solves += 1
        out = np.empty(cnt[self.comm.rank])
        self.comm.Scatterv([buf, cnt, dsp, _DOUBLE] if root else None, out, root=self.root)
        return out


def _solve(A, B):
    """A⁻¹B by LAPACK (B None: the identity's first column, only to test A); empty A allowed."""
    if A.shape[0] == 0:
        return np.zeros((0,) + (() if B is None or B.ndim == 1 else (B.shape[1],)))
    if B is None:
        B = np.eye(A.shape[0])[:, 0]
    return np.linalg.solve(A, B)
