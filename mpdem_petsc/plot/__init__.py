"""Figures from results files, as the report draws them: static runs (`static`), dynamic runs
(`dynamic`), the one figure factory (`figure`) and the command ``python -m mpdem_petsc.plot``
(`command`).  Matplotlib is an optional dependency, imported only inside `figure.new_figure` and the
command's check.
"""

__all__ = ["command", "dynamic", "figure", "static"]
