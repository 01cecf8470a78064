"""PETSc linear algebra underneath the coupled system: the one module of ctypes calls and log events
(`petsc`), the start of PETSc with a command line (`start`), AIJ matrices from a CSR pattern built
in numpy by one sort (`aij`) or from its band without a sort (`band`), the raw CSR of a SeqAIJ
(`la.seqaij`), rank boundaries as separators (`la.substructure`), their block-tridiagonal system
(`la.blocktri`) and the exact parallel direct solve built on them (`la.spike`), the one table of
solver defaults (`defaults`), fixed index arrays as slices (`runs`), order statistics over the ranks without a gather (`selection`), and a bound-constrained least-squares fit with TAO (`tao`).
"""

__all__ = ["aij", "band", "blocktri", "defaults", "petsc", "runs", "selection", "seqaij", "spike", "start", "substructure", "tao"]
