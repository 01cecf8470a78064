"""The coupled DE–FE problem (report §2.4.3-2.4.4, eqs. 122 and 125-126) as SNES callbacks.

Unknowns.  The reduced equations of the report are written in the free particle dofs Q and
the free nodal dofs D only; the prescribed quantities follow from them,

    D̂ = B_D̂Q Q = M⁻¹ N_QD̂ᵀ Q                      (eqs. 81, 88-90)
    Q̂ = B_Q̂Q Q + B_Q̂D D = N_Q̂D̂ D̂ + N_Q̂D D          (eqs. 78, 82, 89)

and eqs. 125-126 (eq. 122 is the special case B̃ = ∅) read

    R^Q = F^INT,Q + B_Q̂Qᵀ F^INT,Q̂ + B_D̂Qᵀ F^INT,D̂ - F^EXT,Q = 0
    R^D = B_Q̂Dᵀ F^INT,Q̂ + F^INT,D - F^EXT,D = 0.

B_D̂Q = M⁻¹N_QD̂ᵀ is dense (M⁻¹ is), so is its product with K^D: forming them cannot scale.
We solve instead the *augmented sparse system* in x = [P, Ď, Z], where P holds every
particle's (q_x, q_y, ω) (free, ghost and fixed), Ď every FE dof, and Z = k_s⁻¹ M⁻¹ G the
force on the prescribed nodes carried back to the particles:

    P rows   free:   F_w^DE(P)_Q + k_s N_QD̂ Z - F^EXT,Q                  (= R^Q)
             ghost:  k_s (P - N_Q̂D̂ D̂ - N_Q̂D D)                           (eq. 78)
             fixed:  k_s P
    Ď rows   free D: N_Q̂Dᵀ F_w^DE(P)_Q̂ + (K_w Ď)_D - F^EXT,D              (= R^D)
             D̂:      k_s (M D̂ - N_QD̂ᵀ P)                                 (eq. 81)
             clamped: k_s Ď
    Z rows           k_s M Z - N_Q̂D̂ᵀ F_w^DE(P)_Q̂ - (K_w Ď)_D̂             (B_D̂Qᵀ·)

Eliminating the linear rows gives back exactly eqs. 122/125-126 (so Newton takes the same
steps), the Jacobian is sparse (every block is banded), and its nonzero pattern is fixed:
it is preallocated once and refilled in place.  k_s is a stiffness scale that makes every
row a force.  F_w^DE is the DE internal force with the contact weights of eq. 114-115
(1 or 1-q̂_c) and K_w the FE stiffness with the element weights of eqs. 118-119 (q̂_c,
q̂_c+q̃_e, 1) and the row scaling q̄_c; see `model.regions`.

Where each part lives: the fields P, Ď, Z, their offsets, the storage order and the ranks in
`system.dofmap`; the linear rows (everything above but F_w^DE) as triplets in
`system.operators.constraint_triplets`; the F_w^DE rows in `system.contactmap`; the base/increment
precision scheme in `system.precision`; forces and the reduced residual of a state in
`system.postprocess`; L and the Jacobians as PETSc matrices in `matrices`.  This module puts them
together and owns the SNES callbacks.

The single-model scenes are the same system with one block empty: the string is P alone
(the last sphere fixed), the beam is Ď alone (linear, one KSP solve).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from mpdem_petsc.la.petsc import set_function_domain_error
from mpdem_petsc.la.selection import median
from mpdem_petsc.model.contact import HertzMindlin
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.regions import GHOST, Layout
from mpdem_petsc.system import postprocess
from mpdem_petsc.system.contactmap import Kinematics, global_contact_map
from mpdem_petsc.system.contactresidual import ContactResidual
from mpdem_petsc.system.differencerows import DifferenceRows
from mpdem_petsc.system.dofmap import DofMap
from mpdem_petsc.system.localcontacts import rank_contacts
from mpdem_petsc.system.matrices import SystemMatrices
from mpdem_petsc.system.operators import (
    Triplets,
    blocks_to_triplets,
    constraint_parts,
    constraint_triplets,
    fe_stiffness_blocks,
    interpolation_triplets,
    rank_constraint_parts,
    rank_part,
    stiffness_scale,
)
from mpdem_petsc.system.precision import IncrementalState
from mpdem_petsc.system.projection import L2Projection

__all__ = ["CoupledProblem"]


def _mpi():

    return MPI


def _from(part: str, name: str):
    """A read-only attribute of the problem that is ``part.name`` (the names solver.py and
    simulation.py use, kept on the problem)."""
    return property(lambda self: getattr(getattr(self, part), name), doc=f"``{part}.{name}``")


def _every_element_blocks(pb):
    """K_w of every element (dofs (Ne, 7), kw (Ne, 7, 7)): in serial `K_local`; in parallel made
    on first use for the readers of every element (`postprocess.fe_force`, `system.energy`,
    `system.reference`, `K_triplets`) until the results are per rank."""
    if pb.part is not None and pb.K_local is not None and pb._K_global is None:
        pb._K_global = fe_stiffness_blocks(pb.layout, pb.section, pb.beam_form, pb.qhat, pb.qbar)
    return pb._K_global or pb.K_local


def _whole_load(pb) -> np.ndarray:
    """F^EXT in storage order, every row (made on each use: the serial readers)."""
    b = np.zeros(pb.dofmap.n)
    b[pb._load_rows] = pb.load
    return b


def _post(name: str):
    """The method ``name`` of the problem: `system.postprocess`'s function of that name."""
    f = getattr(postprocess, name)

    def method(self, x):
        return f(self, x)

    method.__name__, method.__doc__ = name, f.__doc__
    return method


def _median_overlap(pb):
    """`CoupledProblem.median_overlap`: on several ranks each contact counted by the owner of its
    sphere α (`RankMap.contact_range`) and the median by a distributed selection
    (`la.selection.median`: one allreduce of a count per halving, no gather of the δn); the
    allgather of every (contact, δn) only if those counts do not add up to Nc."""
    k = pb.last_kinematics
    c, dn = (pb.contacts.contacts, k.dn) if k is not None else (np.zeros(0, np.int64), np.zeros(0))
    if pb.mpisize == 1:
        return float(np.median(dn)) if dn.size else None
    comm = pb.comm.tompi4py()
    if pb.dofmap.rankmap is not None:
        lo, hi = pb.dofmap.rankmap.contact_range()
        mine = dn[(c >= lo) & (c < hi)]
        if comm.allreduce(int(mine.size)) == (pb.Nc if k is not None else 0):
            return median(mine, comm)
    parts = comm.allgather((c, dn))
    c = np.concatenate([p[0] for p in parts])
    dn = np.concatenate([p[1] for p in parts])
    c, first = np.unique(c, return_index=True)
    dn = dn[first]
    return float(np.median(dn)) if dn.size else None


class CoupledProblem:
    """Residual and Jacobian of the augmented coupled system (module docstring): the PETSc
    operators L (linear rows) and J (L + contact tangents), the SNES callbacks and the
    line-search pre-check, built from a `DofMap`, the `system.operators`, this rank's contacts
    (`system.localcontacts.LocalContacts`) and an `IncrementalState`."""

    #: dynamics (`dynamic.problem`): an overlap δn ≤ 0 is an open contact (its law carries nothing,
    #: `model.opening.OpeningHertzMindlin`), not a domain error
    allow_opening = False
    #: False: `formFunction` by the old path's arrays (the tests' oracle, issue 22 item 4)
    fast_residual = True

    def __init__(
        self,
        layout: Layout,
        law: HertzMindlin | None,
        section: MicropolarSection | None,
        beam_form: str = "seed",
        qbar=(1.0, 1.0, 1.0),
        qhat=(0.0, 0.0, 0.0),
        step_fraction: float = 0.9,
        options_prefix: str = "",
        comm=None,
    ):
        self.layout, self.law, self.section, self.beam_form = layout, law, section, beam_form
        self.qbar = np.asarray(qbar, dtype=float)
        self.qhat = np.asarray(qhat, dtype=float)
        self.step_fraction = step_fraction
        self.comm = comm or PETSc.COMM_WORLD  # (COMM_SELF: the serial problem on any rank, a test's oracle)
        self.mpisize, self.rank = self.comm.getSize(), self.comm.getRank()
        self.dofmap = dm = DofMap(layout, self.comm)
        self.Nc = max(dm.Np - 1, 0) if law is not None else 0
        self.ks = stiffness_scale(law, section, layout)
        self.projection = L2Projection(layout, dm.fe_role if self.mpisize == 1 else None,
                                       options_prefix=options_prefix + "proj_", dofmap=dm) \
            if dm.coupled else None
        # operators (logical numbering); `part`: the particles and elements whose rows this rank
        # builds (`system.operators.rank_part`; None in serial: all); `K_local` their K_w blocks
        self.part, self._K_global = rank_part(dm, layout), None
        self.K_local = fe_stiffness_blocks(layout, section, beam_form, self.qhat, self.qbar,
                                           self.part and self.part.elements) if dm.Ne else None
        self.contacts = rank_contacts(dm, layout, self.Nc, self.qhat)  # this rank's share, from its rows
        self._gather = dm.gather(self.contacts.gathered)
        self._build_storage()
        if self.projection is not None:
            self.projection.forget_triplets()
        self.load = np.zeros(3)
        self.load_dofs = dm.load_dofs()
        self._load_rows = dm.storage_index(self.load_dofs)  # their storage rows
        self.b_loc = np.zeros(dm.nloc)
        self.last_kinematics: Kinematics | None = None
        self.difference_rows = DifferenceRows(dm, layout, self.ks, self.K_local, part=self.part)
        self.state = IncrementalState(dm, self.contacts, law, self.L_exact, self.L, self._gather,
                                      self.difference_rows)
        self.n_jacobian = 0
        self._contact_residual = ContactResidual(self.cjac, self.contacts.consecutive) if self.Nc else None

    contact_map = property(global_contact_map)  # (its docstring: built on each use, never kept)

    @cached_property
    def G_ghost(self) -> Triplets:
        """The ghost interpolation N_Q̂D̂, N_Q̂D of every ghost (eqs. 74-77), made on first use:
        the serial readers (the global contact map, the dense rows, the post-processing); the
        rank's rows take their part's (`operators.rank_constraint_parts`)."""
        if not self.dofmap.Ne:
            return Triplets.empty()
        return interpolation_triplets(self.layout, roles=(GHOST,))

    def _projection_triplets(self):
        return (self.projection.N_triplets, self.projection.M_triplets) if self.dofmap.coupled \
            else (Triplets.empty(), Triplets.empty())

    K_blocks = property(_every_element_blocks, doc=_every_element_blocks.__doc__)

    @property
    def K_triplets(self) -> Triplets:
        """K_w as triplets (logical FE numbering), made on each use (`K_blocks` is kept)."""
        return blocks_to_triplets(*self.K_blocks) if self.K_blocks is not None else Triplets.empty()

    @property
    def L_triplets(self) -> Triplets:
        """L, the linear rows, as triplets in logical numbering (`system.operators.constraint_triplets`),
        made on each use: the problem keeps L assembled only (storage order, owned rows)."""
        return constraint_triplets(self.dofmap, self.ks, self.K_triplets, self.G_ghost, *self._projection_triplets())

    def _build_storage(self):
        """L and the Jacobian in storage order (`matrices.SystemMatrices`)."""
        parts = constraint_parts(self.dofmap, self.ks, self.K_triplets, self.G_ghost, *self._projection_triplets()) \
            if self.part is None else rank_constraint_parts(self.dofmap, self.layout, self.ks, self.K_local, self.part)
        self.matrices = m = SystemMatrices(self.dofmap, parts, self.contacts, self.Nc, self.comm)
        self.cjac, self.L_exact, self.Lop, self.L = m.cjac, m.L_exact, m.Lop, m.L

    def create_jacobian(self) -> PETSc.Mat:
        """A new Jacobian matrix (the pattern of every contribution) holding L; `fill_jacobian`
        (and so `formJacobian`) refills its contact slots in place."""
        return self.matrices.create_jacobian()

    def jacobian_values(self, P: PETSc.Mat) -> np.ndarray:
        """The value array (CSR order, owned rows) of a matrix of `create_jacobian`."""
        return self.matrices.jacobian_values(P)

    #: (indptr, indices) of the Jacobian's CSR pattern, owned rows (global columns)
    jacobian_pattern = _from("matrices", "jacobian_pattern")

    def fill_jacobian(self, k: Kinematics, P: PETSc.Mat):
        """The Jacobian at contact kinematics k into P (a matrix of `create_jacobian`)."""
        self.matrices.fill_jacobian(self.law, k, P)

    # ------------------------------------------------------------------ the frozen interface
    # dof layout (`system.dofmap`)
    n, nP, nD, nZ, oD, oZ = (_from("dofmap", k) for k in ("n", "nP", "nD", "nZ", "oD", "oZ"))
    Np, Ne, coupled = _from("dofmap", "Np"), _from("dofmap", "Ne"), _from("dofmap", "coupled")
    hat_dofs, zidx, perm = _from("dofmap", "hat_dofs"), _from("dofmap", "zidx"), _from("dofmap", "perm")
    fe_role, pdof_role = _from("dofmap", "fe_role"), _from("dofmap", "pdof_role")
    r0, r1, nloc = _from("dofmap", "r0"), _from("dofmap", "r1"), _from("dofmap", "nloc")
    # the base state (`system.precision`)
    base_x, base_kin = _from("state", "base_x"), _from("state", "base_kin")
    L_base, base_s = _from("state", "L_base"), _from("state", "base_s")

    # the dof map's conversions (whole vectors: the readers not yet per rank) and blocks
    to_storage, to_logical, gather_all, particles, split = (
        _from("dofmap", k) for k in ("to_storage", "to_logical", "gather_all", "particles", "split"))

    def reset_base(self, x):
        self.state.reset(x)

    def reset_base_rows(self, rows):
        """The base from this rank's owned rows (storage order; collective)."""
        self.state.reset_rows(rows)

    def set_base_overlaps(self, x, dn, rows: bool = False):
        self.state.set_overlaps(x, dn, rows)

    def rebase(self, w):  # w: this rank's owned rows (storage order), `Solver.solve_increment`'s
        self.state.rebase(w)

    def base_state(self):
        return self.state.snapshot()

    def restore_base(self, state):
        self.state.restore(state)

    # post-processing (`system.postprocess`: each ``f(x)`` is ``postprocess.f(problem, x)``)
    fe_force, contact_forces, weighted_de_force, projected_fe_force, reduced_residual = (
        _post(k) for k in ("fe_force", "contact_forces", "weighted_de_force", "projected_fe_force", "reduced_residual"))

    # ------------------------------------------------------------------ PETSc objects
    def create_vec(self) -> PETSc.Vec:
        return self.L.createVecRight()

    def set_load(self, load):
        """F^EXT: the three load dofs (`DofMap.load_dofs`) on the owned rows ``b_loc``."""
        self.load = np.asarray(load, dtype=float)
        dm, s = self.dofmap, self._load_rows
        own = dm.owned(s)
        self.b_loc = np.zeros(dm.nloc)
        self.b_loc[s[own] - dm.r0] = self.load[own]

    b = property(_whole_load, doc=_whole_load.__doc__)

    @property
    def is_linear(self) -> bool:
        return self.Nc == 0

    # ------------------------------------------------------------------ residual / Jacobian
    def _any(self, flag: bool) -> bool:
        if self.mpisize == 1:
            return bool(flag)
        return bool(self.comm.tompi4py().allreduce(bool(flag), op=_mpi().LOR))

    def formFunction(self, snes, X, F):
        """F = L (base + X) - b + F_w^DE(base + X), owned rows, storage order; the contact rows
        and the increment correction added in place (`system.contactresidual`)."""
        fast = self.fast_residual
        self.L.mult(X, F)
        with F as r:
            self.state.add_increment_correction(X, r, fast)  # L·X in difference coordinates
            self.state.linear_residual(r, self.b_loc)
            if self.Nc:
                k = self.state.kinematics(X, out=self._contact_residual.kin if fast else None)
                self.last_kinematics = k
                if not self.allow_opening and self._any(k.dn.min(initial=np.inf) <= 0.0):
                    # Hertz is undefined for δn ≤ 0: a domain error, never a NaN
                    set_function_domain_error(snes)
                    r[:] = np.inf
                    return
                self._contact_residual.add(self.law, k, r, fast)

    def formJacobian(self, snes, X, J, P):
        """P (a matrix of `create_jacobian`): L, and the contact tangents at base + X.  A
        linear problem's P already holds L, which never changes."""
        self.n_jacobian += 1
        if self.Nc:
            self.fill_jacobian(self.state.kinematics(X), P)
        if J.handle != P.handle:
            J.assemble()

    def precheck(self, X, Y):
        """Fraction-to-boundary: scale the Newton step so no overlap falls below a fraction
        (1 - step_fraction) of its current value.  δn is linear in x, so every trial point
        x - λY, 0 ≤ λ ≤ 1, of a backtracking line search then keeps δn > 0."""
        if not self.Nc:
            return False
        dn = self.state.kinematics(X).dn
        ddn = self.state.increment_kinematics(Y)[0]  # x_new = x - λ y ⇒ δn - λ ddn
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ratio = np.where(ddn > 0.0, self.step_fraction * dn / ddn, np.inf)
        alpha = float(np.min(ratio)) if ratio.size else np.inf
        if self.mpisize > 1:
            alpha = self.comm.tompi4py().allreduce(alpha, op=_mpi().MIN)
        if alpha < 1.0:
            Y.scale(alpha)
            return True
        return False

    # ------------------------------------------------------------------ diagnosis
    def worst_contact(self):
        """(contact number, overlap) of the smallest overlap at the last residual, all ranks."""
        k = self.last_kinematics
        if k is None or not np.size(k.dn):
            best = (np.inf, -1)
        else:
            i = int(np.argmin(k.dn))
            best = (float(k.dn[i]), int(self.contacts.contacts[i]) + 1)
        if self.mpisize > 1:
            best = self.comm.tompi4py().allreduce(best, op=_mpi().MIN)
        return None if best[1] < 0 else (best[1], best[0])

    def median_overlap(self):
        """Median overlap δn over every contact at the last residual (all ranks; a contact
        two ranks evaluate counted once), or None before any residual / without contacts."""
        return _median_overlap(self)

    def destroy(self):
        self.state.destroy()
        self.matrices.destroy()
        self._gather.destroy()
        self.dofmap.destroy()
        if self.projection is not None:
            self.projection.destroy()
