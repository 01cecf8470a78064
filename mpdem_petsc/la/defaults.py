"""The solver defaults of mpdem_petsc, in one table: every KSP, PC and SNES type the application
sets before the options database is read (any ``-[prefix]ksp_type`` etc. overrides them).

========================  ==========  ====================================  ================================
solve (role)              KSP         PC, one rank / several ranks          why
========================  ==========  ====================================  ================================
``static`` eq. 122 Newton preonly     lu natural / SpikePC (python PC)      exact; banded in storage order
``dynamic`` TS Newton     preonly     lu natural / redundant lu             SpikePC is verified on the static
                                                                            Jacobian only (see below)
``explicit`` mass solve   preonly     lu natural / redundant lu             the augmented mass is constant:
                                                                            one factorization per run
``projection`` M_D̂D̂       preonly /   lu (COMM_SELF, PETSc's ordering) /    SPD, banded, condition ≈ 3: a
                          cg          bjacobi (an LU block a rank)          few CG steps, rows distributed
``reference``             preonly     lu natural (one rank only)            the extended-precision check
``axial`` (admissible)    preonly     lu natural; gmres + shifted lu when   the tension-capable axial
                                      the plain factorization fails         problem (COMM_SELF)
``sharp`` (wave baseline) preonly     lu (COMM_SELF)                        the sharp-interface baseline
========================  ==========  ====================================  ================================

Natural ordering: the unknowns are stored in spatial order (banded operators), so a
natural-order LU fills only the band and, unlike nested dissection, meets no zero pivot at the
zero diagonal of the seed moment law (interior ω rows, eq. 66).  The parallel static default is
the substructured direct solve (`mpdem_petsc.la.spike.SpikePC`, exact: parallel runs keep the
serial iteration counts); the parallel dynamic solves keep the redundant LU, every rank
factoring the whole matrix, until the substructuring is checked on the TS Jacobian
(shift·M + K) and the augmented mass: the difference is deliberate, not an oversight.
The static SNES is ``ksponly`` for a linear problem (K is constant: one factorization), else
``newtonls`` with the ``bt`` line search; the dynamic SNES is ``newtonls`` with ``basic`` (linear)
or ``bt`` (TSALPHA2 takes the new rates from the last residual evaluation, which ksponly makes at
the initial guess).
"""

from __future__ import annotations

from petsc4py import PETSc

from mpdem_petsc.la.spike import SpikePC

__all__ = ["ROLES", "configure_direct", "configure_snes", "default_snes"]

#: role → (KSP type, serial PC, parallel PC, natural ordering)
ROLES = {
    "static": ("preonly", "lu", "spike", True),
    "dynamic": ("preonly", "lu", "redundant", True),
    "explicit": ("preonly", "lu", "redundant", True),
    "projection": ("preonly", "lu", "bjacobi", False),
    "reference": ("preonly", "lu", None, True),
    "axial": ("preonly", "lu", "lu", True),
    "sharp": ("preonly", "lu", "lu", False),
}

#: role → KSP type on several ranks, where it is not the one of `ROLES`
PARALLEL_KSP = {"projection": "cg"}


def configure_direct(ksp: PETSc.KSP, role: str, mpisize: int = 1) -> PETSc.KSP:
    """Set the default KSP and PC of solve ``role`` (the table above) on ``ksp``."""
    ksp_type, serial, parallel, natural = ROLES[role]
    ksp.setType(PARALLEL_KSP.get(role, ksp_type) if mpisize > 1 else ksp_type)
    pc = ksp.getPC()
    kind = serial if mpisize == 1 else parallel
    if kind is None:
        raise RuntimeError(f"the {role} solve runs on one rank")
    if kind == "spike":
        pc.setType("python")
        pc.setPythonContext(SpikePC())
        return ksp
    pc.setType(kind)
    if natural and kind == "lu":
        pc.setFactorOrdering("natural")
    return ksp


def configure_snes(snes: PETSc.SNES, role: str, linear: bool) -> PETSc.SNES:
    """Set the default SNES and line search of ``role`` (``static`` or ``dynamic``)."""
    if role == "static" and linear:
        # K is constant: the problem assembles it once and never touches it again, so
        # the PC sees an unchanged matrix and keeps its one factorization
        snes.setType("ksponly")
        return snes
    snes.setType("newtonls")
    snes.getLineSearch().setType("basic" if (role == "dynamic" and linear) else "bt")
    return snes


def default_snes(comm, options_prefix: str, linear: bool, mpisize: int | None = None) -> PETSc.SNES:
    """A static SNES with this application's default types (``static`` in the table)."""
    snes = PETSc.SNES().create(comm=comm)
    snes.setOptionsPrefix(options_prefix)
    configure_snes(snes, "static", linear)
    configure_direct(snes.getKSP(), "static", comm.getSize() if mpisize is None else mpisize)
    return snes
