"""Dynamics with PETSc TS (report §2.4.2, eqs. 91-113): the TS callbacks of the coupled problem
(`system.problem`), the implicit generalized-α run (`dynamic.integrator`) and explicit velocity Verlet
(`dynamic.explicit`) with its split acceleration solve (`dynamic.masssolve`), what drives a run (load history, wave packets; `dynamic.driving`), the record and stops of a
run (`dynamic.recorder`), its time step, final time and excited frequency (`scales`), the stability verdict and growth guard (`dynamic.stability`), and the wave scene's
integrator (`scene.wave`); a run's checkpoints and its restart (`dynamic.checkpoint`); the algebra of a move of the window
(interpolate, project, reset, refine, coarsen, join by global names: `dynamic.move`).
"""

__all__ = ["checkpoint", "driving", "explicit", "integrator", "masssolve", "move", "problem", "recorder", "scales", "stability", "wave"]
