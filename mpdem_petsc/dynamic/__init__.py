"""Dynamics with PETSc TS (report §2.4.2, eqs. 91-113): the TS callbacks of the coupled problem
(`problem`), the implicit generalized-α run (`integrator`) and explicit velocity Verlet
(`explicit`), what drives a run (load history, wave packets; `driving`), the record and stops of a
run (`recorder`), its time step, final time and excited frequency (`scales`), the stability verdict and growth guard (`stability`), and the wave scene's
integrator (`wave`).
"""

__all__ = ["driving", "explicit", "integrator", "problem", "recorder", "scales", "stability", "wave"]
