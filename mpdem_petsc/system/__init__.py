"""The augmented system x = [P, Ď, Z] of report §2.4.3-2.4.4 (eq. 122): the dof map and storage order
(and a rank's rows of it by arithmetic),
the linear operators as COO triplets, where every contact force goes (each rank building only its own contacts, and their rows of the residual added in place), the masses and the kinetic-
energy partition (eqs. 91-113), energies by model and region (a dynamic run's over a rank's window of
the state), the discrete L2 projection (a KSP
solve, eq. 81), the base + increment state (on a rank's own rows) and L·x in difference coordinates, the static results as a rank's slabs, L and the Jacobians as PETSc matrices (one CSR
pattern), the coupled problem as SNES callbacks, the tension-capable axial problem that decides
admissibility, and an extended-precision reference refinement.
"""

__all__ = ["admissible", "contactmap", "contactresidual", "differencerows", "dofmap", "energy", "localcontacts", "mass", "matrices", "operators", "postprocess", "precision", "problem", "projection", "rankmap", "reference", "slabs", "window"]
