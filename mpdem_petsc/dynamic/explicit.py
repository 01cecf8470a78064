"""The explicit integrator: velocity Verlet (PETSc TSBASICSYMPLECTIC) with the acceleration
from a constant matrix, and its stable time step.

The TS state is [U; V] (displacement from the base state, velocity), split "position" and
"momentum".  Velocity Verlet needs the acceleration at a given state, i.e. eqs. 108-109
solved for the accelerations with the constraints of the augmented system: the constant
matrix

    A = M_aug  +  L on the algebraic rows (ghost, D̂, fixed, clamped)  +  L's Z columns

(its unknowns: the accelerations of every dof and the Z force of the current state) is
factored once, and each force evaluation is one residual and one solve,

    A [ẍ; Z - Z_base] = -(R(base + U, t) + a M_aug V) on the rows with mass, 0 on the constraints

(R with U's Z part 0: the base's Z stays in R, the solve gives the change).  The constraint
rows keep the accelerations, hence the velocities and displacements, on the constraint
manifold; the Z part of the solution is not integrated (the position update ignores it).
With a diagonal M_aug (the DE string, a lumped rod) A is diagonal on the particle rows;
with the projection it is banded, like the static Jacobian.  The solve takes A's isolated
rows (the spheres of B^DE: all of the string) by one multiply and factors only the coupled
block (`dynamic.masssolve`, DY-27); velocity Verlet's two force evaluations a step at the
same displacement cost one residual (DY-26).

Stable step: velocity Verlet (central differences) is stable for Δt ≤ (2/ω_max)(√(1+ξ²) - ξ),
ξ = a/(2ω_max) the mass-proportional damping ratio of the fastest mode.  ω_max² is the
largest |eigenvalue| of A⁻¹K_T on the constraint manifold, by power iteration at the initial
state (the contact and element frequencies of the assembled, coupled system), plus 1 % for
the iteration's approach from below (on the string it finds 0.998 of the infinite chain's
largest transverse/rotation frequency); the Hertz
contacts stiffen under compression, so the default step is 0.9 of it and a larger
``-ts_dt`` is refused before the run.  The tangent of the power iteration is taken with every
overlap at least the largest one the motion can make (`model.chain.peak_overlap`: the Hertz
impact of the pulse, twice a suddenly applied Fx): an uncompressed chain has no stiffness at
t = 0, and its step must come from the impact that follows (issue 20, item 3).

Massless free rows (r̂ = 1 leaves the free B̂ spheres without mass of their own, eq. 111)
make A singular: such a run is refused before it starts (`massless_free_dofs`).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpdem_petsc.dynamic.driving import free_at
from mpdem_petsc.dynamic.masssolve import AccelerationSolve
from mpdem_petsc.errors import SceneError
from mpdem_petsc.la.aij import AIJ, csr_pattern
from mpdem_petsc.la.petsc import set_velocity_verlet
from mpdem_petsc.model.regions import FE_CLAMPED, FE_PRESCRIBED, FIXED, GHOST
from mpdem_petsc.system.window import owned_logical


def massless_free_dofs(pb, M) -> int:
    """How many freely moving dofs (free particles, free FE dofs) have no mass on their own row of
    the augmented mass M (a PETSc Mat of `dynamic.problem.DynamicProblem`): velocity Verlet needs
    their acceleration from A, which has no diagonal there (a singular A)."""

    d = M.getDiagonal()
    diag = d.getArray(readonly=True)  # the owned rows, in storage order
    n = int(np.count_nonzero(free_at(pb, owned_logical(pb.dofmap)) & (diag == 0.0)))
    d.destroy()
    return int(pb.comm.tompi4py().allreduce(n)) if pb.mpisize > 1 else n


#: the seed of the power iteration's start vector (`start_vector`)
START_SEED = 12345


def start_vector(logical) -> np.ndarray:
    """The power iteration's start vector at logical unknowns ``logical``: SplitMix64 (Steele,
    Lea, Flood 2014) of seed + (j + 1)·γ, γ = 0x9E3779B97F4A7C15, mapped to [-1, 1) by its top
    53 bits.  A function of the logical index alone, so every rank builds its own rows of the
    same vector without building it whole (DY-30)."""
    j = np.asarray(logical, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = np.uint64(START_SEED) + (j + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (2.0 / 2.0**53) - 1.0


class ExplicitVerlet:
    """Velocity Verlet on a `dynamic.problem.DynamicProblem` ``dp`` (module docstring): the matrix
    A and its solve (`dynamic.masssolve`), the split RHS functions, the stable step."""

    #: the path before issue 22 (one factorization of all of A, a residual and a solve at
    #: every force evaluation, boolean masks): the tests' oracle for the fast path (DY-26, DY-27)
    reference = False

    def __init__(self, dp):
        self.dp = dp
        pb = dp.pb
        dm = pb.dofmap
        self.pb, self.dm = pb, dm
        # storage rows of the algebraic (massless, constraint) unknowns and of Z
        alg = np.zeros(dm.n, dtype=bool)
        role = dm.pdof_role
        alg[np.nonzero((role == GHOST) | (role == FIXED))[0]] = True
        if dm.Ne:
            fe = (dm.fe_role == FE_PRESCRIBED) | (dm.fe_role == FE_CLAMPED)
            alg[dm.oD + np.nonzero(fe)[0]] = True
        zcol = np.zeros(dm.n, dtype=bool)
        zcol[dm.oZ :] = True
        alg_s, z_s = np.empty(dm.n, bool), np.empty(dm.n, bool)
        alg_s[dm.perm], z_s[dm.perm] = alg, zcol
        self.alg_local = alg_s[dm.r0 : dm.r1]
        self.z_local = z_s[dm.r0 : dm.r1]
        self.alg_idx, self.z_idx = np.flatnonzero(self.alg_local), np.flatnonzero(self.z_local)
        ai, aj, av = pb.L.getValuesCSR()
        rows = np.repeat(np.arange(dm.nloc), np.diff(ai))
        keep = self.alg_local[rows] | z_s[aj]
        mi, mj, mv = dp.M.getValuesCSR()
        mrows = np.repeat(np.arange(dm.nloc), np.diff(mi))
        vals = np.concatenate([av[keep], mv])
        pat = csr_pattern([(rows[keep], aj[keep]), (mrows, mj)], dm.nloc, dm.r0, values=vals)
        self.Aop = AIJ(pat.indptr, pat.indices, pat.summed, (dm.n, dm.n), comm=pb.comm, row0=dm.r0)
        self.solver = AccelerationSolve(self.Aop, pb, whole=self.reference)
        self.rhs, self.sol = pb.create_vec(), pb.create_vec()
        self.R = pb.create_vec()
        self.dt_stable = None
        self.omega_max = None
        self.X = None
        self._objects = [self.rhs, self.sol, self.R]
        # the last force evaluation (`_cached`): its U, load, residual and acceleration
        self._last, self._have_acc, self._have_R = None, False, False
        self._U, self._Rc, self._acc = pb.create_vec(), pb.create_vec(), pb.create_vec()
        self._objects += [self._U, self._Rc, self._acc]

    # ------------------------------------------------------------------ accelerations
    def acceleration(self, t, U, V, out):
        """``out`` = ẍ at (base + U, V, t) on the constraint manifold (module docstring); its
        Z entries 0.  Velocity Verlet evaluates it twice a step at the same U (the last kick
        of a step, the first of the next): the second time the residual (and, undamped, the
        acceleration) of the first is reused, the same numbers (DY-26)."""
        dp = self.dp
        dp.set_time(t)
        damped = bool(dp.damping) and V is not None
        if self.reference:
            dp.pb.formFunction(None, U, self.R)
            if damped:
                dp.M.multAdd(self._scaled(V), self.R, self.R)
            with self.R as r, self.rhs as b:
                b[:] = -r
                b[self.alg_local] = 0.0
            self.solver.solve(self.rhs, out)
            with out as a:
                a[self.z_local] = 0.0
            return
        hit = self._cached(U)
        if hit and not damped and self._have_acc:
            self._acc.copy(out)
            return
        if hit and damped and self._have_R:
            self._Rc.copy(self.R)
        else:
            dp.pb.formFunction(None, U, self.R)
            self._remember(U, damped)
        if damped:
            dp.M.multAdd(self._scaled(V), self.R, self.R)
        with self.R as r, self.rhs as b:
            np.negative(r, out=b)
            b[self.alg_idx] = 0.0
        self.solver.solve(self.rhs, out)
        with out as a:
            a[self.z_idx] = 0.0
        if not damped:
            out.copy(self._acc)
            self._have_acc = True

    def _cached(self, U) -> bool:
        """Is U (and the load) that of the last force evaluation?"""
        if self._last is None or not np.array_equal(self._last, self.dp._load_now):
            return False
        u, c = U.getArray(readonly=True), self._U.getArray(readonly=True)
        step = max(1, u.size // 64)
        same = bool(np.array_equal(u[::step], c[::step]) and np.array_equal(u, c))
        if self.pb.mpisize > 1:
            same = bool(self.pb.comm.tompi4py().allreduce(same, op=MPI.LAND))
        return same

    def _remember(self, U, damped: bool):
        """The residual self.R just evaluated at U (and the current load) is the cache's."""
        U.copy(self._U)
        self._last = np.array(self.dp._load_now, dtype=float)
        self._have_acc = False
        self._have_R = damped
        if damped:
            self.R.copy(self._Rc)

    def _scaled(self, V):
        W = self.dp.W
        W.set(0.0)
        W.axpy(self.dp.damping, V)
        return W

    # ------------------------------------------------------------------ stable step
    def stable_dt(self, damping: float, iterations: int = 200, rtol: float = 1e-4, U=None,
                  overlap_floor: float = 0.0) -> float:
        """The stable step of the module docstring at the initial state (base + ``U``, default
        U = 0), every contact's overlap raised to at least ``overlap_floor`` (m): the largest
        overlap the motion can make (`model.chain.peak_overlap`).  Without it an uncompressed
        chain (-Fx 0, no preload) has no stiffness at t = 0, hence no finite stable step,
        while the impact that follows stiffens its contacts (Hertz, eq. 60)."""
        pb, dp = self.pb, self.dp
        K = dp.Jk
        if pb.Nc:
            zero = None
            if U is None:
                zero = U = pb.create_vec()
                zero.set(0.0)
            kin = pb.state.kinematics(U)
            kin.dn = np.maximum(kin.dn, float(overlap_floor))
            pb.fill_jacobian(kin, K)
            if zero is not None:
                zero.destroy()
        x, y = pb.create_vec(), pb.create_vec()
        with x as a:  # the same vector on any number of ranks, each its own rows (DY-30)
            a[:] = start_vector(owned_logical(self.dm))
            a[self.z_idx] = 0.0
        lam, history = 0.0, []
        for _ in range(iterations):
            K.mult(x, y)
            with y as b, self.rhs as r:
                np.negative(b, out=r)
                r[self.alg_idx] = 0.0
            self.solver.solve(self.rhs, y)
            with y as b:
                b[self.z_idx] = 0.0
            nx, ny = x.norm(), y.norm()
            lam = ny / max(nx, 1e-300)
            history.append(lam)
            y.copy(x)
            x.scale(1.0 / max(ny, 1e-300))
            if len(history) > 10 and abs(history[-1] - history[-6]) <= rtol * history[-1]:
                break
        x.destroy()
        y.destroy()
        # the power iteration approaches ω_max from below: 1 % margin
        omega = float(np.sqrt(max(lam, 0.0))) * 1.01
        if not (np.isfinite(omega) and omega > 0.0):
            raise SceneError("explicit integrator (-ts_type basicsymplectic): the initial state has no stiffness, "
                             "so no stable time step (give -preload, an axial load -Fx > 0 or an axial pulse "
                             "-pulse u), or use the implicit -ts_type alpha2")
        self.omega_max = omega
        xi = damping / (2.0 * omega)
        self.dt_stable = float(2.0 / omega * (np.sqrt(1.0 + xi * xi) - xi))
        return self.dt_stable

    def check_dt(self, dt: float, prefix: str = ""):
        """Refuse a step above the stable one (bad input, exit 2)."""
        if dt > self.dt_stable:
            raise SceneError(
                f"option -{prefix}ts_time_step (-ts_dt) {dt:.6g}: above the stable time step of the explicit integrator, "
                f"{self.dt_stable:.6g} s (largest frequency {self.omega_max:.6g} rad/s of the initial state, its contacts at "
                f"the largest overlap the motion can make); "
                f"allowed: -{prefix}ts_time_step <= {self.dt_stable:.6g} (the default is 0.9 of it), or the implicit "
                "-ts_type alpha2")

    # ------------------------------------------------------------------ the TS
    def setup(self, ts, U, V) -> PETSc.Vec:
        """Give ``ts`` (type basicsymplectic) the [U; V] state, its splits and RHS functions;
        returns the state vector."""
        dm, pb = self.dm, self.pb
        n, nloc = dm.n, dm.nloc
        X = PETSc.Vec().createMPI((2 * nloc, 2 * n), comm=pb.comm)
        s = X.getOwnershipRange()[0]
        with X as a, U as u, V as v:
            a[:nloc] = u
            a[nloc:] = v
        self.X = X
        self.is_q = PETSc.IS().createStride(nloc, s, 1, comm=pb.comm)
        self.is_p = PETSc.IS().createStride(nloc, s + nloc, 1, comm=pb.comm)
        self._objects += [X, self.is_q, self.is_p]
        self.Ubuf, self.Vbuf = pb.create_vec(), pb.create_vec()
        self._objects += [self.Ubuf, self.Vbuf]
        set_velocity_verlet(ts)  # PETSc's default is the first-order symplectic Euler
        ts.setRHSSplitIS("position", self.is_q)
        ts.setRHSSplitIS("momentum", self.is_p)
        ts.setRHSSplitRHSFunction("position", self._position)
        ts.setRHSSplitRHSFunction("momentum", self._momentum)
        ts.setSolution(X)
        return X

    def _position(self, ts, t, P, F):
        P.copy(F)
        if self.z_idx.size:
            with F as f:
                f[self.z_idx] = 0.0

    def _momentum(self, ts, t, Q, F):
        V = None
        if self.dp.damping:
            nloc = self.dm.nloc
            with self.Vbuf as v:
                v[:] = self.X.getArray(readonly=True)[nloc:]
            V = self.Vbuf
        self.acceleration(t, Q, V, F)

    def split(self, X):
        """(U, V) of the state X (copies in this integrator's buffers)."""
        nloc = self.dm.nloc
        a = X.getArray(readonly=True)
        with self.Ubuf as u, self.Vbuf as v:
            u[:] = a[:nloc]
            v[:] = a[nloc:]
        return self.Ubuf, self.Vbuf

    def destroy(self):
        for obj in self._objects:
            obj.destroy()
        self._objects = []
        self.solver.destroy()
        self.Aop.destroy()


__all__ = ["ExplicitVerlet", "massless_free_dofs", "start_vector", "START_SEED"]
