"""Time integration of the coupled problem with PETSc TS (report §2.4.2, eqs. 91-113).

The equations of motion in the augmented unknowns x = [P, Ď, Z] of `system.problem`:

    M_aug (ẍ + a ẋ) + R(x, t) = 0,      R = L x + F_w^DE(x) - F_ext(t)

R is the static residual (`CoupledProblem.formFunction`, eqs. 122, 125-126 in augmented
form), M_aug the mass operator of `system.mass` (eqs. 108-113: the inertia of each dof carried
where its force goes), a the mass-proportional Rayleigh coefficient (``-damping``, eqs. 91,
105; applied to the whole kinetic energy, decision DY-2).  The rows of M_aug are zero on the
linear constraints — ghosts (eq. 78), D̂ (eq. 81), fixed spheres, clamped dofs — and its Z
columns are zero: the system is an index-1 DAE whose algebraic unknowns (the constrained
dofs, which are linear functions of the free ones, and Z, a force) are eliminated exactly by
their rows.  Generalized-α integrates it as it is (decision DY-1): the constraints are linear,
so a state, rate and acceleration on the constraint manifold at t₀ (`driving.
consistent_state`) stay on it, the stage equations are those of the method applied to the
reduced equations 108-109, and Z only ever enters at the stage.

`DynamicProblem` holds the PETSc operators (M_aug assembled once, and the Jacobian on the
union of the static Jacobian's pattern and M_aug's) and the TS callbacks

    I2Function(t, U, V, A) = R(base + U, t) + M_aug (A + a V)
    I2Jacobian             = K_T(base + U) + (s_A + a s_V) M_aug

with U the displacement from the base state of `system.precision` (the static preload, or the
undeformed string).  `TimeIntegrator` (`integrate`) runs a TS on it: TSALPHA2 by default,
an explicit velocity Verlet (``-ts_type basicsymplectic``, `dynamic.explicit`) as an option; its
stored frames, energies and stopping rules (`io.frames`, `system.energy`).
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.la.aij import AIJ, csr_pattern
from mpdem_petsc.model.opening import OpeningHertzMindlin
from mpdem_petsc.system.localcontacts import ghost_triplets
from mpdem_petsc.system.mass import MassModel, augmented_mass_triplets
from mpdem_petsc.system.window import storage_of

#: the TS types this application can set up (the implicit default, the explicit option)
TS_TYPES = ("alpha2", "basicsymplectic")



def _ghosts_of(pb, mass):
    """The ghost interpolation of the mass model's particles: every ghost's (`G_ghost`) in
    serial, a rank part's own by range on several ranks (the same triplets in the same order,
    `system.localcontacts.ghost_triplets`)."""
    if mass.p0 == 0 and mass.particle.shape[0] == pb.dofmap.Np:
        return pb.G_ghost
    return ghost_triplets(pb.layout, mass.p0, mass.p0 + mass.particle.shape[0])

class DynamicProblem:
    """The TS callbacks of the module docstring on a `CoupledProblem` ``pb``, with the mass
    model ``mass``, damping coefficient ``damping`` (1/s) and load history ``load`` (t → the
    (Fx, Fy, M) at x = 0).  Owns M_aug, the static Jacobian it refills and the TS Jacobian."""

    def __init__(self, pb, mass: MassModel, damping: float, load):
        self.pb, self.mass, self.damping, self.load = pb, mass, float(damping), load

        dm = pb.dofmap
        pb.allow_opening = True
        if pb.law is not None:
            pb.law = OpeningHertzMindlin.of(pb.law)
        self._objects = []
        # (the masses of the rank's part on several ranks: its rows whole, `system.mass`)
        t = augmented_mass_triplets(dm, mass, _ghosts_of(pb, mass))
        r = storage_of(dm, t.rows)
        own = dm.owned(r)
        r, c, v = r[own] - dm.r0, storage_of(dm, t.cols[own]), t.vals[own]
        shape = (dm.n, dm.n)
        pm = csr_pattern([(r, c)], dm.nloc, dm.r0, values=v)
        self.Mop = AIJ(pm.indptr, pm.indices, pm.summed, shape, comm=pb.comm, row0=dm.r0)
        self._objects.append(self.Mop)
        self.M = self.Mop.mat
        # the TS Jacobian: union of the static Jacobian's pattern and M_aug's
        ji, jj = pb.jacobian_pattern
        rows = np.arange(dm.nloc, dtype=np.int64)
        blocks = [(np.repeat(rows, np.diff(ji)), jj), (np.repeat(rows, np.diff(pm.indptr)), pm.indices)]
        nJ = int(jj.size)
        pat = csr_pattern(blocks, dm.nloc, dm.r0, keep_from=0)
        slots = pat.slots()
        self._posK, self._posM = slots[:nJ], slots[nJ:]
        # M_aug's pattern inside the static Jacobian's (every particle and FE row has its diagonal
        # block there): the union is the static pattern, and K's values go over by a plain copy
        self._same_pattern = bool(pat.nnz == nJ and np.array_equal(self._posK, np.arange(nJ)))
        self._mvals = pm.summed
        self.Jk = pb.create_jacobian()
        self._kvals = pb.jacobian_values(self.Jk)
        self.Jop = AIJ(pat.indptr, pat.indices, np.zeros(pat.nnz), shape, comm=pb.comm, row0=dm.r0)
        self._objects.append(self.Jop)
        self.J = self.Jop.mat
        self.W = pb.create_vec()
        self._kin_jac = np.empty((4, pb.contacts.contacts.size))  # (the Jacobian's kinematics, a work array)
        self._shift = None
        self._load_now = None
        self.n_function = self.n_jacobian = 0

    # ------------------------------------------------------------------ load
    def set_time(self, t: float):
        """The problem's F_ext at time t (`problem.set_load` only when it changes)."""
        f = np.asarray(self.load(t), dtype=float)
        if self._load_now is None or not np.array_equal(f, self._load_now):
            self.pb.set_load(f)
            self._load_now = f

    # ------------------------------------------------------------------ TS callbacks
    def I2Function(self, ts, t, U, V, A, F):
        """F = R(base + U, t) + M_aug (A + a V)."""
        self.n_function += 1
        self.set_time(t)
        self.pb.formFunction(ts.getSNES() if ts is not None else None, U, F)
        if self.damping:
            self.W.waxpy(self.damping, V, A)
            self.M.multAdd(self.W, F, F)
        else:
            self.M.multAdd(A, F, F)

    def I2Jacobian(self, ts, t, U, V, A, shiftV, shiftA, J, P):
        """P = K_T(base + U) + (s_A + a s_V) M_aug on the union pattern; a linear problem's
        unchanged shift leaves P untouched (its factorization is kept)."""
        shift = float(shiftA + self.damping * shiftV)
        if not self.pb.Nc and shift == self._shift:
            return
        self.n_jacobian += 1
        if self.pb.Nc:
            self.pb.fill_jacobian(self.pb.state.kinematics(U, out=self._kin_jac), self.Jk)
        self.assemble_shifted(shift, P)
        if J.handle != P.handle:
            J.assemble()

    def assemble_shifted(self, shift: float, P=None):
        """P (default the TS Jacobian) = the static Jacobian's current values + shift·M_aug."""
        vals = self.Jop.values
        if self._same_pattern:  # (the same values: 0 + k = k)
            np.copyto(vals, self._kvals)
        else:
            vals[:] = 0.0
            vals[self._posK] = self._kvals
        vals[self._posM] += shift * self._mvals
        self._shift = shift
        self.Jop.refresh(P if P is not None else self.J)

    def destroy(self):
        for obj in self._objects:
            obj.destroy()
        self._objects = []
        for obj in (self.Jk, self.W):
            obj.destroy()


__all__ = ["DynamicProblem", "TS_TYPES"]
