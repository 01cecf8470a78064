"""An exact parallel direct solve of the banded Jacobian by substructuring (SPIKE-like), as a
petsc4py python PC: ``-pc_type python -pc_python_type mpdem_petsc.la.spike.SpikePC``, the
parallel default.

With the separators G between neighbouring ranks and the interiors I_p of `la.substructure`,
A x = f is block-arrow shaped and eliminates exactly:

    S = A_GG − Σ_p A_{G I_p} A_{I_p I_p}⁻¹ A_{I_p G}          (the separator system)
    S y = f_G − Σ_p A_{G I_p} A_{I_p I_p}⁻¹ f_{I_p}
    x_{I_p} = A_{I_p I_p}⁻¹ (f_{I_p} − A_{I_p G} y).

Each rank factors its local matrix M_p = [[A_II, A_IG], [A_GI, Γ]] once per Jacobian with
PETSc's natural-order LU (the serial default's factorization, on ≈ n/P rows).  G comes last,
so the trailing block of the factor is a Schur complement, L₂₂U₂₂ = K_p = Γ − X_p with
X_p = A_GI A_II⁻¹ A_IG (`la.seqaij.trailing_lu`): the |G| spikes A_II⁻¹A_IG are never formed.
S (the minimum separators, 9–12 rows per rank boundary, and the shift unknowns) is block
tridiagonal, each rank adding to the blocks of its two separators; its blocks are summed on
one rank and factored there by block LU (`la.blocktri`: O(P) small blocks, never a dense S).
One application costs two local solves, one gather and one scatter of |G| + shifts numbers
per rank:

    [x¹; η¹] = M_p⁻¹ [f_I; 0]           ⇒  c_p := A_GI A_II⁻¹ f_I = −K_p η¹
    y = S⁻¹ (f_G − Σ_p c_p)              (the block-tridiagonal sweeps on the root)
    [x; y]   = M_p⁻¹ [f_I; K_p y + c_p]   ⇒  x = A_II⁻¹ (f_I − A_IG y).

The factorization work is divided by P, the triangular solves are not (two solves of n/P
rows each).  On one rank the PC is the serial natural-order LU itself.

Pivots.  Unpivoted LU works on the whole Jacobian because elimination starts at particle
1's free end: the interior ω rows of the seed moment law have a zero diagonal (the two
contacts' ∂M/∂ω cancel, eq. 66) and only the chain of eliminations from the free end makes
their pivots nonzero.  A block that starts at a rank boundary or at the clamp meets a zero
pivot at its first such row (and its interior block A_II may even be singular: the ω rows
alone form a skew tridiagonal, singular for an odd number of them).  There the pivot is
shifted, M' = A_II + δ e_k e_kᵀ (δ = the row's largest entry), after which the chain carries
on as from a free end, and the shift is undone exactly by one more unknown z = e_kᵀx placed
after G, with the row δe_kᵀx − δz = 0 and −δe_k z added to row k: z joins the separator
system (its −δ goes to S like A_GG), so only M', never A_II, is inverted.  The leading
pivots of each local block, up to `WINDOW` past its first (nearly) zero diagonal, are
simulated densely to find those rows (|pivot| < `SHIFT_TOL` × the row's largest entry);
pivots beyond are the chain's; the first factorization of each local matrix is
checked for backward stability.  Γ = diag(γ) keeps the trailing pivots safe: γ_i starts at
`GAMMA` × row i's largest entry and is raised to 4 ∑_j |X_ij| (Γ − X diagonally dominant)
when the trailing block's LU grows by more than `GROWTH`.  A problem that does not have this shape (too few rows per rank, not
banded) or fails a check falls back on a redundant LU of the whole matrix on every rank
(``-pc_view`` says why).
"""

from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpdem_petsc.la import seqaij
from mpdem_petsc.la.blocktri import BlockTridiagonal
from mpdem_petsc.la.petsc import logged
from mpdem_petsc.la.substructure import Substructure

__all__ = ["SpikePC", "is_spike", "shifted_pivots", "WINDOW", "SHIFT_TOL", "GAMMA"]

#: leading pivots of each local block simulated densely to find the zero ones
WINDOW = 64
#: a pivot below SHIFT_TOL × its row's largest entry is shifted
SHIFT_TOL = 1e-8
#: the first γ_i: GAMMA × the largest entry of separator row i (not 1: module docstring)
GAMMA = 2.5
#: the largest growth accepted in the trailing block's unpivoted LU (else γ is raised)
GROWTH = 1e3


def is_spike(pc: PETSc.PC) -> bool:
    """Is ``pc`` this module's PC (type python with a `SpikePC` context)?"""
    return pc.getType() == PETSc.PC.Type.PYTHON and isinstance(pc.getPythonContext(), SpikePC)


def shifted_pivots(B: np.ndarray, rowmax: np.ndarray, shifted=()) -> list[int]:
    """Unpivoted LU of the leading block B with the pivots of rows ``shifted`` raised by their
    ``rowmax``: the further rows whose pivot is below SHIFT_TOL × rowmax (each then shifted
    too, and the elimination carried on)."""
    B = B.copy()
    for k in shifted:
        B[k, k] += rowmax[k]
    new = []
    for k in range(B.shape[0]):
        if abs(B[k, k]) < SHIFT_TOL * rowmax[k]:
            B[k, k] += rowmax[k]
            new.append(k)
        B[k + 1:, k] /= B[k, k]
        B[k + 1:, k + 1:] -= np.outer(B[k + 1:, k], B[k, k + 1:])
    return new


def _lu(mat: PETSc.Mat) -> PETSc.PC:
    pc = PETSc.PC().create(comm=mat.getComm())
    pc.setType(PETSc.PC.Type.LU)
    pc.setFactorOrdering(PETSc.Mat.OrderingType.NATURAL)
    pc.setOperators(mat)
    return pc


class _GatherLU:
    """The fallback: the whole matrix on every rank, factored there (as PCREDUNDANT does)."""

    def __init__(self, P: PETSc.Mat):
        n = P.getSize()[0]
        self.iset = PETSc.IS().createStride(n, 0, 1, comm=PETSc.COMM_SELF)
        self.sub = P.createSubMatrices(self.iset, self.iset)
        self.lu = _lu(self.sub[0])
        self.full_b, self.full_x = self.sub[0].createVecs()
        self.scatter = None

    def setUp(self, P) -> bool:
        self.sub = P.createSubMatrices(self.iset, self.iset, submats=self.sub)
        self.sub[0].assemble()  # (MAT_REUSE_MATRIX leaves the object state: the LU would not refactor)
        self.lu.setUp()
        return self.lu.getFailedReason() == 0

    def apply(self, b, x):
        if self.scatter is None:
            self.scatter = PETSc.Scatter().create(b, self.iset, self.full_b, self.iset)
        self.scatter.scatter(b, self.full_b, PETSc.InsertMode.INSERT_VALUES, PETSc.ScatterMode.FORWARD)
        self.lu.apply(self.full_b, self.full_x)
        r0, r1 = x.getOwnershipRange()
        x.setArray(self.full_x.getArray(readonly=True)[r0:r1])

    def destroy(self):
        for obj in (self.lu, self.full_b, self.full_x, self.iset, self.scatter, *self.sub):
            if obj is not None:
                obj.destroy()


class _SerialLU(_GatherLU):
    """One rank: the natural-order LU of the matrix itself."""

    def __init__(self, P: PETSc.Mat):
        self.lu = _lu(P)

    def setUp(self, P) -> bool:
        self.lu.setUp()
        return self.lu.getFailedReason() == 0

    def apply(self, b, x):
        self.lu.apply(b, x)

    def destroy(self):
        self.lu.destroy()


class SpikePC:
    """The python context of the substructured direct solve (module docstring)."""

    def __init__(self):
        self.sub: Substructure | None = None
        self.reason: str | None = None  # why the fallback, if any
        self.fallback = None  # _GatherLU, or _SerialLU on one rank
        self.M = self.lu = self.rhs = self.sol = None
        self.S = None  # the separator system (la.blocktri)
        self.shifts: list[int] = []  # interior rows (M positions) with a shifted pivot
        self.gamma = self.window = None
        self.verified = False
        self.factorizations = 0
        self.factor_cpu = 0.0  # CPU seconds of this rank's factorizations (-ksp_view)

    # ------------------------------------------------------------------ set-up
    def setUp(self, pc: PETSc.PC):
        P = pc.getOperators()[1]
        if self.sub is None and self.fallback is None:
            if P.getComm().getSize() == 1:
                self.reason = "one rank: the serial LU"
                self.fallback = _SerialLU(P)
            else:
                with logged("spikeAnalysis"):
                    self.sub, self.reason = Substructure.build(P)
                if self.sub is None:
                    self.fallback = _GatherLU(P)
        if self.fallback is not None:
            if not self.fallback.setUp(P):
                pc.setFailedReason(PETSc.PC.FailedReason.FACTOR_NUMERIC_ZEROPIVOT)
            return
        with logged("spikeRefill"):
            self._refill(P)
        with logged("spikeFactor"):
            ok = self._factor()
            if ok and not self.verified:
                ok = self.verified = self._verify()
        with logged("spikeWait"):  # the slowest rank's factorization
            ok = self.sub.comm.allreduce(bool(ok), op=_mpi().LAND)
        if not ok:
            self._give_up(pc, P, "a local factorization failed its check")
            return
        with logged("spikeSchur"):
            if not self._schur():
                self._give_up(pc, P, "a diagonal block of the separator system is singular")

    def _give_up(self, pc, P, why):
        self.reason = why
        self._destroy_local()
        self.sub = None
        self.fallback = _GatherLU(P)
        self.setUp(pc)

    def _refill(self, P: PETSc.Mat):
        """M's values from this Jacobian; a new M when a leading pivot needs a new shift."""
        sub = self.sub
        ad = seqaij.csr(P.getDiagonalBlock())
        ad_vals = ad[2]
        self.bvals = sub.boundary_values(P)
        self.rvals = sub.received_values(self.bvals)
        w = self._window(P)
        B, rowmax = sub.window_block(ad, w)
        new = shifted_pivots(B, rowmax, self.shifts)
        if self.M is None or new:
            self.shifts = sorted(self.shifts + new)
            self.delta = rowmax[self.shifts]
            self._new_matrix(ad)
        self.layout.fill(self.vals, ad_vals)
        self._fill_patches()
        if self.gamma is None:
            self.gamma = self._first_gamma()
        self._set_gamma()
        #: this rank's entries of A_GG: (separator row, separator column, value)
        self.S_own = (np.concatenate([sub.S_d.row, sub.S_b.row]), np.concatenate([sub.S_d.col, sub.S_b.col]),
                      np.concatenate([ad_vals[sub.S_d.src], self.bvals[sub.S_b.src]]))

    def _window(self, P: PETSc.Mat) -> int:
        """How many leading pivots to simulate: `WINDOW` past the first (nearly) zero diagonal
        of the local order (an ω row), at most 4 `WINDOW`."""
        if self.window is None:
            d = np.abs(P.getDiagonalBlock().getDiagonal().getArray()[self.sub.interior])
            small = np.flatnonzero(d <= 1e-6 * d.max(initial=0.0))
            first = int(small[0]) if small.size else 0
            self.window = min(self.sub.nI, max(WINDOW, min(first + WINDOW // 2, 4 * WINDOW)))
        return self.window

    def _new_matrix(self, ad):
        self._destroy_local()
        with logged("spikeLayout"):
            lay = self.layout = self.sub.layout(ad, self.shifts)
        self.vals = np.zeros(lay.indices.size)
        self.M = PETSc.Mat().createAIJWithArrays((lay.n, lay.n), (lay.indptr, lay.indices, self.vals),
                                                 comm=PETSc.COMM_SELF)
        self.lu = _lu(self.M)
        self.rhs, self.sol = self.M.createVecs()
        self.gamma = None
        self.verified = False

    def _fill_patches(self):
        """M's entries that are not the diagonal block's (boundary rows, received rows, the
        shifts ±δ), right after the diagonal block's values were taken."""
        lay = self.layout
        for kind, arr in ((1, self.bvals), (2, self.rvals), (5, -self.delta), (6, self.delta)):
            m = lay.patch_kind == kind
            self.vals[lay.patch_pos[m]] = arr[lay.patch_src[m]]
        self.vals[lay.shifted] += self.delta

    def _set_gamma(self):
        """Γ into M, and PETSc told that M's values changed."""
        m = self.layout.patch_kind == 3
        self.vals[self.layout.patch_pos[m]] = self.gamma[self.layout.patch_src[m]]
        self.M.assemble()

    def _first_gamma(self) -> np.ndarray:
        """γ_i: `GAMMA` × the largest entry of trailing row i of M (1 for a row without any):
        not the entry itself, which X_ii can equal exactly (a spring k from a floating chain's
        end to the separator: X_ii = k · (1/k) · k)."""
        lay = self.layout
        nT = self.sub.nG + len(self.shifts)
        ip, gamma = lay.indptr, np.ones(nT)
        for i in range(nT):
            r = lay.n - nT + i
            row = np.abs(self.vals[ip[r]:ip[r + 1]])
            row[lay.indices[ip[r]:ip[r + 1]] == r] = 0.0
            if row.size and row.max() > 0:
                gamma[i] = GAMMA * row.max()
        return gamma

    def _factor(self) -> bool:
        """Numeric factorization of M; X from its trailing block K = Γ − X.  When that block's
        own unpivoted LU grew (max |L₂₂||U₂₂| > `GROWTH` max |K|: Γ too small against X), γ is
        raised to 4 ∑_j |X_ij| (K then diagonally dominant) and M factored again."""
        for _ in range(3):
            t = time.process_time()
            try:
                self.lu.setUp()
            except PETSc.Error:
                return False
            self.factor_cpu += time.process_time() - t
            self.factorizations += 1
            if self.lu.getFailedReason() != 0:
                return False
            L, U = seqaij.trailing_lu(self.lu.getFactorMatrix(), self.gamma.size)
            self.K = L @ U
            self.X = np.diag(self.gamma) - self.K
            if not np.all(np.isfinite(self.K)):
                return False
            if (np.abs(L) @ np.abs(U)).max(initial=0.0) <= GROWTH * np.abs(self.K).max(initial=0.0):
                return True
            self.gamma = np.maximum(self.gamma, 4.0 * np.abs(self.X).sum(axis=1))
            self._set_gamma()
        return False

    def _verify(self) -> bool:
        """The first factorization of a new M is backward stable: the normwise backward error of
        a solve with a random right-hand side, ‖Mx − b‖ / (‖M‖‖x‖ + ‖b‖) (∞-norms, ‖M‖ bounded
        by the largest entry times the longest row), is ≤ 1e-10 (an unstable pivot gives O(1))."""
        b = np.random.default_rng(self.sub.rank).standard_normal(self.layout.n)
        self.rhs.setArray(b)
        self.lu.apply(self.rhs, self.sol)
        r = self.M.createVecLeft()
        self.M.mult(self.sol, r)
        ip = self.layout.indptr
        norm_m = max(self.vals.max(), -self.vals.min()) * np.max(np.diff(ip))  # ≥ ‖M‖∞
        x = self.sol.getArray(readonly=True)
        err = np.max(np.abs(r.getArray() - b)) / (norm_m * np.max(np.abs(x)) + np.max(np.abs(b)))
        r.destroy()
        return bool(err <= 1e-10)

    def _schur(self) -> bool:
        """S over the separators and every rank's shift unknowns z, in the blocks B_k = [G_k, z_k]
        of `la.blocktri`: A_GG, the z rows' own −δ (the true trailing block T₀) and −X_p of
        each rank, summed into the blocks on the root and factored there."""
        sub = self.sub
        nz = sub.comm.allgather(len(self.shifts))
        gsz = [s.size for s in sub.seps] + [0]
        sizes = [g + z for g, z in zip(gsz, nz)]
        off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        blk = np.repeat(np.arange(sub.size), gsz)  # separator number → its block
        s_index = off[blk] + np.arange(sub.nGt) - sub.sep_offsets[blk]  # separator number → S number
        p = sub.rank
        self.tidx = np.concatenate([s_index[sub.gidx], off[p] + gsz[p] + np.arange(nz[p])]).astype(np.int64)
        self.own_pos = np.searchsorted(sub.gidx, sub.own_gidx)  # own separator rows' place in tidx
        C = -self.X.copy()
        C[sub.nG:, sub.nG:] -= np.diag(self.delta)
        rows, cols, vals = self.S_own
        if self.S is None or self.S.sizes != sizes:  # (kept otherwise: its CPU counters run on)
            self.S = BlockTridiagonal(sub.comm, sizes)
        self.S.assemble(self.tidx, C, s_index[rows], s_index[cols], vals)
        return self.S.factor()

    # ------------------------------------------------------------------ application
    def apply(self, pc: PETSc.PC, b: PETSc.Vec, x: PETSc.Vec):
        if self.fallback is not None:
            self.fallback.apply(b, x)
            return
        sub = self.sub
        nI = sub.nI
        f = b.getArray(readonly=True)
        r = self.rhs.getArray()
        for i, j, sl in sub.interior_runs:
            r[i:j] = f[sl]
        r[nI:] = 0.0
        self.lu.apply(self.rhs, self.sol)
        c = -(self.K @ self.sol.getArray(readonly=True)[nI:])
        g = -c
        g[self.own_pos] += f[sub.own_g]
        with logged("spikeSweep"):  # gather, the block sweeps on the root, scatter
            y = self.S.solve(g)  # y at tidx
        r = self.rhs.getArray()
        for i, j, sl in sub.interior_runs:
            r[i:j] = f[sl]
        r[nI:] = self.K @ y + c
        self.lu.apply(self.rhs, self.sol)
        out, sol = x.getArray(), self.sol.getArray(readonly=True)
        for i, j, sl in sub.interior_runs:
            out[sl] = sol[i:j]
        out[sub.own_g] = y[self.own_pos]

    # ------------------------------------------------------------------ the rest
    def view(self, pc: PETSc.PC, viewer: PETSc.Viewer):
        if self.sub is None:
            viewer.printfASCII(f"  substructured direct solve: fallback ({self.reason})\n")
            return
        sizes = [s.size for s in self.sub.seps]
        per_rank = self.sub.comm.allgather((self.layout.n, len(self.shifts), self.factorizations, self.factor_cpu,
                                            int(self.lu.getFactorMatrix().getInfo()["nz_used"])))
        rows, shifts, nfac, cpu, nnz = zip(*per_rank)
        viewer.printfASCII(f"  substructured direct solve on {self.sub.size} ranks: separators of {sizes} rows; "
                           f"natural-order LU of each rank's local matrix\n"
                           f"    rows per rank {list(rows)}, shifted pivots {list(shifts)}, factor nonzeros "
                           f"{list(nnz)}\n    factorizations {list(nfac)}, their CPU seconds "
                           f"{[round(c, 3) for c in cpu]}\n")
        if self.sub.rank == self.S.root:
            _view_schur(self.S, viewer)

    def _destroy_local(self):
        for name in ("lu", "M", "rhs", "sol"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
            setattr(self, name, None)

    def destroy(self, pc: PETSc.PC | None = None):
        self._destroy_local()
        if self.fallback is not None:
            self.fallback.destroy()
            self.fallback = None


def _view_schur(S: BlockTridiagonal, viewer: PETSc.Viewer):
    viewer.printfASCII(f"    separator system: block tridiagonal, blocks of {S.sizes} rows, {S.stored} numbers "
                       f"on rank {S.root}; its CPU seconds: block LU {S.cpu_factor:.6f}, {S.solves} sweeps "
                       f"{S.cpu_solve:.6f}\n")


def _mpi():

    return MPI
