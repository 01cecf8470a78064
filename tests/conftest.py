"""Test-suite set-up: the independent references beside this file (`dense`, `eq122`,
`mechanics`, `spike_apply`, `paths`, `probes`) are importable from every test folder.  The folders mirror
the package's layers (tests/model/ for mpdem_petsc/model/, ...).

`make test` runs the suite on pytest-xdist workers (``-n logical --dist loadgroup``, decision PK-3 in
docs/design/decisions/packaging.md); the hook below keeps the tests that share a module-scoped
fixture (one launch, one set of files) on one worker, so that fixture runs once, as without
xdist.  A failure under xdist reproduces without it: ``python -m pytest -p no:xdist NODEID``."""

import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

# Two workers each running a 2-rank mpiexec put 4 ranks on the 2 cores; an Open MPI rank that
# waits for a message then polls without giving up its core unless told to (it does so by
# itself only when one launch has more ranks than cores).  Answers do not depend on it.
os.environ.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")


def shared_fixture_group(item):
    """The xdist group of ``item``: its file (and the parameters of the shared fixtures it uses)
    when it uses a fixture of the test files with a scope wider than the function, else None."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    shared, params = False, []
    callspec = getattr(item, "callspec", None)
    for name in info.names_closure:
        if any(d.scope != "function" and d.baseid for d in info.name2fixturedefs.get(name) or ()):
            shared = True
            if callspec is not None and name in callspec.params:
                params.append(f"{name}={callspec.params[name]}")
    if not shared:
        return None
    return "::".join([item.nodeid.split("::", 1)[0], *sorted(params)])


def pytest_configure(config):  # (pytest-xdist registers it too; not with -p no:xdist)
    config.addinivalue_line("markers", "xdist_group(name): the tests of one group run on one xdist worker")


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        group = shared_fixture_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A 1 MB tmpfs under tmp_path (a real full disk; needs root, else the test is skipped)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True,
                           timeout=30)
    except (OSError, subprocess.SubprocessError):
        r = None
    if r is None or r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], timeout=30)
