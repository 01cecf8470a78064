"""Install and repository hygiene (issue 10, items 1-3).

* a wheel built from the tree, installed into an empty folder and run from elsewhere, solves
  the default scene (the presets are package data, not files beside the source tree);
* no wheel or other build product is committed, and the ignore rules keep them out;
* every file the code, tests and docs cite exists inside the repository, and nothing
  points outside it.
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


# ------------------------------------------------------------------ 1. non-editable install
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The project built as a wheel from a copy of its sources and installed (no deps) into a
    fresh folder; returns that folder."""
    pytest.importorskip("setuptools")
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "mpdem_petsc", src / "mpdem_petsc",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = base / "dist"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(dist), str(src)], capture_output=True, text=True, env=ENV,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    (wheel,) = dist.glob("mpdem_petsc-*.whl")
    target = base / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                        str(wheel)], capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    return target


def _run_installed(target, cwd, *args):
    env = dict(ENV, PYTHONPATH=str(target))
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=cwd,
                          timeout=120)


def test_wheel_ships_every_preset(installed):
    from mpdem_petsc.scene.files import SCENE_NAMES

    presets = installed / "mpdem_petsc" / "scene" / "presets"
    assert sorted(p.stem for p in presets.glob("*.toml")) == sorted(SCENE_NAMES)
    # the installed copy is what runs, and it reads its own presets
    here = installed.parent / "elsewhere"
    here.mkdir(exist_ok=True)
    r = _run_installed(installed, here, "-c", "import mpdem_petsc.scene.resolve as s; "
                       "print(s.__file__); print(s.scene_file_for('fig9'))")
    assert r.returncode == 0, r.stderr
    mod, preset = r.stdout.split()
    assert Path(mod).is_relative_to(installed) and Path(preset).is_relative_to(installed)


def test_wheel_install_runs_the_default_scene_from_another_folder(installed):
    """`python -m mpdem_petsc -scene fig9 -quiet` with only the installed folder on the path,
    run from a folder that holds nothing of the project; its answer is the source tree's."""
    here = installed.parent / "elsewhere"
    here.mkdir(exist_ok=True)
    r = _run_installed(installed, here, "-m", "mpdem_petsc", "-scene", "fig9", "-quiet")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("scene fig9: ")
    m = re.search(r"particle 1 \(x = [^)]*\) q = \(([-+.e0-9]+) m, ([-+.e0-9]+) m, ([-+.e0-9]+) rad\)", r.stdout)
    assert m, r.stdout
    from mpdem_petsc import solve

    q = solve("fig9").runs[0].particles_q[-1, 0]
    np.testing.assert_allclose([float(v) for v in m.groups()], q, rtol=1e-6)
    assert list(here.iterdir()) == []  # nothing written where it ran


# ------------------------------------------------------------------ 2. no build products
def test_no_wheels_or_build_products_in_the_repository():
    skip = {".git", ".venv", "results", "build", "dist", ".pytest_cache"}
    found = [p.relative_to(ROOT) for p in ROOT.rglob("*.whl")
             if not skip & set(p.relative_to(ROOT).parts)]
    assert found == []


def test_ignore_rules_keep_build_products_out_and_figures_in():
    if not (ROOT / ".git").exists() or shutil.which("git") is None:
        pytest.skip("not a git checkout")
    ignored = ["numpy-2.4.6-cp311-cp311-manylinux_2_28_x86_64.whl", "run.xdmf", "dist/x.tar.gz",
               "build/lib/x.py", "fig9.png", "run.h5"]
    kept = ["docs/figures/fig9.png", "bench/pareto.png", "docs/design/decisions/README.md", "mpdem_petsc/scene/presets/fig9.toml"]
    r = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "--no-index", *ignored, *kept],
                       capture_output=True, text=True)
    assert sorted(r.stdout.split()) == sorted(ignored)


# ------------------------------------------------------------------ 3. references resolve
#: a cited path: starts with one of the repository's folders or climbs out of it, up to a blank,
#: quote, bracket or backtick; trailing punctuation is not part of it
_PATH = re.compile(r"(?<![\w./-])((?:\.\./)+[\w./-]*|(?:docs|bench|examples|tests|mpdem_petsc|\.ci)/[\w./*-]*)")  # noref
#: a bare document name (a capitalised NAME.md)
_DOC = re.compile(r"(?<![\w./-])([A-Z][A-Za-z0-9_]*\.md)\b")
#: a Markdown link or image target (checked in .md files, relative to the file)
_LINK = re.compile(r"\]\(([^)\s]+)\)")
#: the machine's shared folders outside the repository
_OUTSIDE = re.compile(r"/work/|(?<![\w])shared/(?:notes|seed)")  # noref
_GENERATED = ("bench/out/", "docs/_build")  # written by `make bench` / `make docs`, ignored by git
_PLACEHOLDERS = ("NAME", "*")  # NAME.toml, FILE.h5 ... stand for any file of that folder
_SKIP_LINE = "# noref"  # a line that shows a bad reference on purpose (this file's self-test)


def references(text, markdown=True):
    """(kind, target) of every path-like reference in ``text``."""
    out = []
    for line in text.splitlines():
        if line.rstrip().endswith(_SKIP_LINE):
            continue
        # a Markdown link's target is checked as a link, relative to its file (it may climb
        # to the repository's root from docs/), not as a path from the root
        plain = _LINK.sub("]()", line) if markdown else line
        out += [("path", m.group(1).rstrip(".,;:")) for m in _PATH.finditer(plain)]
        out += [("doc", m.group(1)) for m in _DOC.finditer(plain)]
        if markdown:
            out += [("link", m.group(1)) for m in _LINK.finditer(line)]
        out += [("outside", m.group(0)) for m in _OUTSIDE.finditer(line)]
    return out


def problems(text, where: Path):
    """The references of ``text`` (a file at ``where``) that do not resolve in the repository."""
    bad = []
    for kind, ref in references(text, markdown=where.suffix == ".md"):
        if kind == "outside" or (ref.startswith("..") and kind != "link"):
            bad.append(ref)
        elif kind == "link":
            if re.match(r"[a-z]+:", ref) or ref.startswith("#"):
                continue
            target = (where.parent / ref.split("#")[0]).resolve()
            if not (target.is_relative_to(ROOT) and target.exists()):
                bad.append(ref)
        elif kind == "doc":
            if not ref.startswith(_PLACEHOLDERS) and not any(
                    (d / ref).is_file() for d in (where.parent, ROOT, ROOT / "docs")):
                bad.append(ref)
        elif not ref.startswith(_GENERATED):
            if any(t in ref for t in _PLACEHOLDERS):
                folder = ROOT / ref.rsplit("/", 1)[0]
                ok = folder.is_dir() and ("*" not in ref or any(ROOT.glob(ref)))
            else:
                ok = (ROOT / ref).exists()
            if not ok:
                bad.append(ref)
    return bad


def _repo_files():
    skip = {".git", ".venv", "results", "build", "dist", ".pytest_cache", "__pycache__"}
    for p in sorted(ROOT.rglob("*")):
        rel = p.relative_to(ROOT)
        if p.is_file() and not skip & set(rel.parts) and not rel.parts[0].endswith(".egg-info") and (
                p.suffix in (".py", ".md", ".toml") or p.name in ("Makefile", "run")):
            yield p


def test_reference_checker_finds_what_it_must():
    md, py = ROOT / "README.md", ROOT / "tests" / "x.py"
    assert problems("see docs/NOPE.md.", py) == ["docs/NOPE.md"]  # noref
    assert problems("derived in NOPE.md", py) == ["NOPE.md"]  # noref
    # (a link's target is checked once, as a link relative to its file)
    assert problems("![x](docs/figures/none.png)", md) == ["docs/figures/none.png"]  # noref
    assert "../shared/notes/X.md" in problems("`../shared/notes/X.md`", md)  # noref
    assert problems("read /work/shared/seed/a.txt", py) == ["/work/", "shared/seed"]  # noref
    assert problems("examples/scenes/fig9.toml", py) == ["examples/scenes/fig9.toml"]  # noref
    assert problems("docs/design/architecture.md, README.md, ![](docs/figures/fig9.png), bench/*.png", md) == []
    assert problems("`mpdem_petsc/scene/presets/NAME.toml`; tests/, bench/out/x.json", py) == []
    assert problems("a line shown on purpose: docs/NOPE.md  # noref", py) == []  # noref
    guide = ROOT / "docs" / "guide" / "driver.md"
    assert problems("[front page](../../README.md), ![](../../bench/pareto.png)", guide) == []  # noref
    assert problems("[out](../../../x.md)", guide) == ["../../../x.md"]  # noref


def test_every_cited_file_exists_inside_the_repository():
    bad = {}
    for p in _repo_files():
        found = problems(p.read_text(encoding="utf-8", errors="replace"), p)
        if found:
            bad[str(p.relative_to(ROOT))] = found
    assert bad == {}
