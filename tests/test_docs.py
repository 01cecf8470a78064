"""The documentation builds as a website with warnings as errors (`make docs`), and its API
reference covers every module of the package.

The build is the whole of `make docs` (Sphinx with MyST Markdown, autodoc importing every
module), into a temporary folder; a broken cross-reference, a page outside every toctree or a
docstring docutils cannot read fails it."""

import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import mpdem_petsc

ROOT = Path(mpdem_petsc.__file__).resolve().parent.parent
DOCS = ROOT / "docs"

pytest.importorskip("sphinx", reason="the docs extra (pip install -e '.[docs]'; make install does)")
pytest.importorskip("myst_parser", reason="the docs extra (pip install -e '.[docs]'; make install does)")


def _modules():
    """Every module of the package but the `python -m` entry points."""
    found = set()
    for m in pkgutil.walk_packages(mpdem_petsc.__path__, "mpdem_petsc."):
        if m.name.rsplit(".", 1)[-1] != "__main__":
            found.add(m.name)
    return found


def test_api_reference_names_every_module():
    documented = set()
    for page in (DOCS / "api").glob("*.md"):
        documented |= set(re.findall(r"^\.\. automodule:: (\S+)", page.read_text(encoding="utf-8"), re.M))
    assert documented == _modules() | {"mpdem_petsc"}, documented ^ (_modules() | {"mpdem_petsc"})


def test_docs_build_without_warnings(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
                       capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "WARNING" not in p.stderr and "ERROR" not in p.stderr, p.stderr
    assert (tmp_path / "html" / "index.html").is_file()
    assert (tmp_path / "html" / "design" / "architecture.html").is_file()
