"""The public API of every layer: each subpackage's ``__all__`` lists its modules, each module's
``__all__`` lists names it defines, and all of them resolve; the error classes load no PETSc.

The last check is a fresh interpreter (a subprocess): in this one pytest has imported petsc4py
long ago.  A command hands its command line to ``petsc4py.init`` before anything imports
``petsc4py.PETSc``, so ``import mpdem_petsc`` and its error classes must not import it.
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import mpdem_petsc

PACKAGES = sorted(m.name for m in pkgutil.walk_packages(mpdem_petsc.__path__, "mpdem_petsc.") if m.ispkg)
MODULES = sorted(m.name for m in pkgutil.walk_packages(mpdem_petsc.__path__, "mpdem_petsc.")
                 if not m.ispkg and not m.name.endswith("__main__"))


def test_the_layers_are_the_documented_ones():
    assert PACKAGES == ["mpdem_petsc." + p for p in sorted(
        ("cli", "dynamic", "io", "la", "model", "plot", "scene", "solvers", "static", "studies", "system"))]


def test_every_subpackage_lists_exactly_its_modules():
    for name in PACKAGES:
        pkg = importlib.import_module(name)
        assert pkg.__doc__ and len(pkg.__doc__.split()) > 20, f"{name}: a one-paragraph docstring"
        own = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name != "__main__")
        assert sorted(pkg.__all__) == own, name
        for mod in pkg.__all__:
            importlib.import_module(f"{name}.{mod}")


def test_every_name_a_module_exports_is_defined_there():
    for name in MODULES:
        mod = importlib.import_module(name)
        assert mod.__doc__, f"{name} has no docstring"
        assert isinstance(mod.__all__, list) and len(set(mod.__all__)) == len(mod.__all__), name
        for attr in mod.__all__:
            obj = getattr(mod, attr)  # resolves
            home = getattr(obj, "__module__", name)
            assert home == name or not str(home).startswith("mpdem_petsc"), f"{name}.{attr} is {home}'s: export it there"


def test_the_top_level_api_resolves():
    for attr in mpdem_petsc.__all__:
        assert getattr(mpdem_petsc, attr) is not None


def test_the_error_classes_load_no_petsc():
    code = ("import sys, mpdem_petsc\n"
            "e = mpdem_petsc.ConvergenceError, mpdem_petsc.SceneError, mpdem_petsc.ValidityError\n"
            "import mpdem_petsc.errors, mpdem_petsc.model.contact, mpdem_petsc.scene.resolve, mpdem_petsc.__main__\n"
            "print('petsc4py.PETSc' in sys.modules, 'mpi4py.MPI' in sys.modules)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "False"], p.stdout
