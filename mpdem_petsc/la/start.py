"""Start PETSc with a command line: the one `petsc4py.init` of the application's commands.

PETSc reads its options database from the command line once, when petsc4py is first
initialised, so a command calls `init_petsc` before anything imports ``petsc4py.PETSc``; this
module imports the petsc4py package only (not PETSc), and nothing else of mpdem_petsc.
"""

from __future__ import annotations

import sys

import petsc4py

__all__ = ["init_petsc"]


def init_petsc(argv, program: str) -> None:
    """``petsc4py.init`` with ``argv`` (the words after the program name) and
    ``-options_left 0``: the commands report unused options themselves (exit 2)."""
    petsc4py.init([sys.argv[0] if sys.argv else program] + list(argv) + ["-options_left", "0"])
