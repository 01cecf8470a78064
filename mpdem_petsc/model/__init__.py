"""The physics of one body and one contact, numpy only (no petsc4py): the micropolar rod element
(report §2.2, eqs. 38-59), the glued Hertz–Mindlin contact and its opening variant (§2.3, eqs.
60-66), the masses of a sphere and of an element (eqs. 42-48), the regions and energy weights of the
overlap (§2.4.1-2.4.2, eqs. 110-121), the linearised chain's closed forms, the validity bounds of
the small-deformation theories, and the closed-form solutions the tests verify against.
"""

__all__ = ["chain", "contact", "element", "exact", "fields", "inertia", "layoutcheck", "opening", "positions", "regions",
           "validity"]
