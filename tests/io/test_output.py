"""Results are never lost or damaged, and describe themselves (issue 10, items 4-7, 18, 19).

Names, the complete/partial policy, a full disk (injected and, as root, a real tiny tmpfs),
signals during the set-up, units/components/names attributes, and the XDMF companion.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from mpdem_petsc import solve
from mpdem_petsc.errors import OutputError
from mpdem_petsc.io.results import check_output_names, output_names, write_results, write_results_safely
from mpdem_petsc.errors import SceneError

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True,
                          env=ENV, timeout=timeout)


def snapshot(folder):
    """Every file of ``folder`` with its bytes."""
    return {f: open(os.path.join(folder, f), "rb").read() for f in sorted(os.listdir(folder))
            if os.path.isfile(os.path.join(folder, f))}


# ----------------------------------------------------------------------------- item 4: names
@pytest.mark.parametrize("name, xdmf, words", [
    ("run.xdmf", True, "its XDMF companion"),
    ("run.XDMF", False, "is the XDMF companion's"),
    ("run.partial.h5", False, "is the name kept for the partial results of -output"),
    ("run.partial", True, "is the name kept for the partial results of -output"),
])
def test_colliding_output_names_are_refused(tmp_path, name, xdmf, words):
    with pytest.raises(SceneError, match=words):
        check_output_names(str(tmp_path / name), xdmf)
    (tmp_path / "run.xdmf").write_bytes(b"an earlier companion")
    before = snapshot(tmp_path)
    p = cli("-scene", "string", "-load_steps", "1", "-output", str(tmp_path / name), *(["-xdmf"] if xdmf else []))
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and words in p.stderr
    assert "[string] step" not in p.stderr  # refused before the run
    assert snapshot(tmp_path) == before


def test_companion_that_is_a_folder_is_refused(tmp_path):
    (tmp_path / "x.xdmf").mkdir()
    p = cli("-scene", "string", "-load_steps", "1", "-output", str(tmp_path / "x.h5"), "-xdmf")
    assert p.returncode == 2 and "'" + str(tmp_path / "x.xdmf") + "' is a folder" in p.stderr
    assert p.stderr.count("\n") == 1
    assert not (tmp_path / "x.h5").exists()
    check_output_names(str(tmp_path / "x.h5"), False)  # without -xdmf there is no companion


def test_four_distinct_names():
    for path in ("a/run.h5", "run", "a.b/run.hdf5", "x.h5"):
        n = output_names(path)
        assert len(set(n.values())) == 4, n
        check_output_names(path, True)
    assert output_names("d/run.h5") == dict(h5="d/run.h5", xdmf="d/run.xdmf", partial="d/run.partial.h5",
                                            partial_xdmf="d/run.partial.xdmf")


# ----------------------------------------------------------------------------- item 5: policy
def test_failed_run_never_replaces_a_complete_file(tmp_path):
    out = tmp_path / "run.h5"
    assert cli("-scene", "string", "-load_steps", "2", "-quiet", "-output", str(out), "-xdmf").returncode == 0
    before = snapshot(tmp_path)
    assert sorted(before) == ["run.h5", "run.xdmf"]
    # the Fx stage needs no Newton iteration (closed-form guess), the Fy stage needs one: exit 3 at step 2
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-snes_max_it", "0", "-output", str(out), "-xdmf")
    assert p.returncode == 3, p.stderr
    part = tmp_path / "run.partial.h5"
    assert f"1 completed load step(s) kept in '{part}'" in p.stderr and f"'{out}' untouched" in p.stderr
    after = snapshot(tmp_path)
    assert sorted(after) == ["run.h5", "run.partial.h5", "run.partial.xdmf", "run.xdmf"]
    assert after["run.h5"] == before["run.h5"] and after["run.xdmf"] == before["run.xdmf"]
    with h5py.File(part) as h:
        assert not h.attrs["complete"] and h["steps/load"].shape == (1, 3) and "DIVERGED_MAX_IT" in h.attrs["error"]
    assert b"run.partial.h5:" in after["run.partial.xdmf"] and b"run.h5:" not in after["run.partial.xdmf"]
    # a complete run of the same name replaces the file and removes the stale partial results
    assert cli("-scene", "string", "-load_steps", "1", "-quiet", "-output", str(out), "-xdmf").returncode == 0
    assert sorted(os.listdir(tmp_path)) == ["run.h5", "run.xdmf"]
    with h5py.File(out) as h:
        assert h.attrs["complete"] and h["steps/load"].shape == (2, 3)


def test_refusal_before_the_first_step_writes_nothing(tmp_path):
    """Contact 2 of this full overlap would open at load step 1 (test_robustness): exit 2 and
    neither the earlier file nor anything else is touched or created."""
    out = tmp_path / "o.h5"
    out.write_bytes(b"an earlier file")
    p = cli("-scene", "full", "-particles", "3", "-elements", "1", "-de_E", "1e8", "-fe_E", "1e8", "-Fx", "1",
            "-Fy", "0", "-qhat", "0.5,0,0", "-qbar", "1", "-load_steps", "1", "-quiet", "-output", str(out), "-xdmf")
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "would open" in p.stderr
    assert f"no load step completed: nothing written, '{out}' untouched" in p.stderr
    assert snapshot(tmp_path) == {"o.h5": b"an earlier file"}


def test_policy_in_process(tmp_path):
    """`write_results_safely` (the Python API's writer): complete / partial / zero steps."""
    res = solve("string", load_steps=1)
    out = tmp_path / "r.h5"
    s = write_results_safely(out, res, xdmf=True)
    assert (s.path, s.xdmf, s.partial, s.steps) == (str(out), str(tmp_path / "r.xdmf"), False, 2)
    before = snapshot(tmp_path)
    res.complete = False
    s = write_results_safely(out, res)
    assert s.partial and s.path == str(tmp_path / "r.partial.h5") and s.xdmf is None
    assert "2 completed load step(s) kept in" in s.note
    assert {k: v for k, v in snapshot(tmp_path).items() if k in before} == before
    res.runs = []  # a run refused before its first step: zero completed steps
    s = write_results_safely(tmp_path / "new.h5", res, xdmf=True)
    assert s.path is None and "nothing written" in s.note
    assert not (tmp_path / "new.h5").exists() and not (tmp_path / "new.partial.h5").exists()


# ----------------------------------------------------------------------------- item 6: full disk
def _fail_writes_to(kind, monkeypatch):
    """os.write in output.py fails with ENOSPC on the temporary file of ``kind`` (h5 or xdmf),
    after writing a first part of it (a disk that fills up half way)."""
    import mpdem_petsc.io.results as o

    real = os.write

    def write(fd, data):
        name = os.readlink(f"/proc/self/fd/{fd}")
        if name.endswith(".tmp") and f".{kind}." in os.path.basename(name):
            if os.fstat(fd).st_size == 0 and len(data) > 1:
                return real(fd, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(o.os, "write", write)


@pytest.mark.parametrize("kind", ["h5", "xdmf"])
def test_full_disk_injected_in_process(tmp_path, monkeypatch, kind):
    res = solve("fig12", load_steps=1)
    out = tmp_path / "r.h5"
    write_results_safely(out, res, xdmf=True)
    before = snapshot(tmp_path)
    _fail_writes_to(kind, monkeypatch)
    with pytest.raises(OutputError) as e:
        write_results_safely(out, res, xdmf=True)
    msg = str(e.value)
    assert msg == (f"cannot write results file '{out}': No space left on device; "
                   "no file written, earlier files untouched")
    assert snapshot(tmp_path) == before  # no temporary file, the earlier files byte-identical
    res.complete = False  # the partial file of a failed run: the same
    with pytest.raises(OutputError):
        write_results_safely(out, res, xdmf=True)
    assert snapshot(tmp_path) == before


_INJECT = textwrap.dedent("""
    import errno, os, sys
    kind = sys.argv[1]
    real = os.write
    def write(fd, data):
        name = os.readlink(f"/proc/self/fd/{fd}")
        if name.endswith(".tmp") and f".{kind}." in os.path.basename(name):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)
    os.write = write  # before anything imports petsc4py: the driver must start PETSc itself
    from mpdem_petsc.cli.driver import main
    sys.argv = ["mpdem_petsc"] + sys.argv[2:]  # not "-c": petsc4py reads argv[0] as the program
    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.parametrize("kind", ["h5", "xdmf"])
def test_full_disk_injected_exit_4(tmp_path, kind):
    out = tmp_path / "r.h5"
    args = ["-scene", "fig12", "-load_steps", "1", "-quiet", "-output", str(out), "-xdmf"]
    assert cli(*args).returncode == 0
    before = snapshot(tmp_path)
    p = subprocess.run([sys.executable, "-c", _INJECT, kind, *args], capture_output=True, text=True, env=ENV,
                       timeout=120)
    assert p.returncode == 4, p.stderr
    assert p.stderr == (f"mpdem_petsc: error: cannot write results file '{out}': No space left on device; "
                        "no file written, earlier files untouched\n")
    assert snapshot(tmp_path) == before


def _fill(folder, keep):
    """Fill ``folder``'s file system up to ``keep`` free bytes (a page-rounded filler file)."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    page = st.f_frsize
    size = max(free - keep, 0) // page * page
    with open(os.path.join(folder, "filler"), "wb") as f:
        f.write(b"\0" * size)


@pytest.mark.parametrize("kind", ["h5", "xdmf"])
def test_full_disk_for_real(tmp_path, tiny_tmpfs, kind):
    """A real full file system (a 1 MB tmpfs): one line, exit 4, no temporary file, the
    earlier results and companion byte-identical; then the same on a failed run's partial file."""
    ref = tmp_path / "ref"
    ref.mkdir()
    args = ["-scene", "string", "-load_steps", "8", "-quiet", "-xdmf"]
    assert cli(*args, "-output", str(ref / "r.h5")).returncode == 0
    h5_size, xdmf_size = os.path.getsize(ref / "r.h5"), os.path.getsize(ref / "r.xdmf")
    out = tiny_tmpfs / "r.h5"
    shutil.copy(ref / "r.h5", out)
    shutil.copy(ref / "r.xdmf", tiny_tmpfs / "r.xdmf")
    page = os.statvfs(tiny_tmpfs).f_frsize
    assert xdmf_size > 4 * page  # so that half of it is more than the page rounding
    # room for the HDF5 file but only half its companion, or for a quarter of the HDF5 file
    _fill(tiny_tmpfs, -(-h5_size // page) * page + xdmf_size // 2 if kind == "xdmf" else h5_size // 4)
    before = snapshot(tiny_tmpfs)
    p = cli(*args, "-output", str(out))
    assert p.returncode == 4, p.stderr
    assert p.stderr == (f"mpdem_petsc: error: cannot write results file '{out}': No space left on device; "
                        "no file written, earlier files untouched\n")
    assert snapshot(tiny_tmpfs) == before
    if kind == "h5":  # a failed run (exit 3 at step 9) cannot write its partial file either
        p = cli(*args, "-output", str(out), "-snes_max_it", "0")
        assert p.returncode == 4, p.stderr
        assert f"cannot write results file '{tiny_tmpfs / 'r.partial.h5'}': No space left on device" in p.stderr
        assert "solver failure" in p.stderr and "results not written" in p.stderr and "Traceback" not in p.stderr
        assert snapshot(tiny_tmpfs) == before


# ----------------------------------------------------------------------------- item 7: signals in the set-up
def _rss_mb(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_set_up(tmp_path, sig):
    """Half a million spheres: seconds of set-up (scene, layout, operators, preallocation)
    before the first load step.  The signal comes when the set-up has allocated its first
    few hundred MB, well before the first step (asserted: no progress line)."""
    out = tmp_path / "big.h5"
    out.write_bytes(b"an earlier file")
    proc = subprocess.Popen([sys.executable, "-m", "mpdem_petsc", "-scene", "string", "-particles", "500000",
                             "-load_steps", "1", "-output", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    t0 = time.time()
    while _rss_mb(proc.pid) < 250 and proc.poll() is None and time.time() - t0 < 60:
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "[string] step" not in err  # it was the set-up that was interrupted
    assert err == f"mpdem_petsc: interrupted by signal {int(sig)} before the first load step; nothing written\n"
    assert snapshot(tmp_path) == {"big.h5": b"an earlier file"}


# ----------------------------------------------------------------------------- item 18: units
SCENES = ["beam", "string", "fig9", "fig12", "fig4", "fig8"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("kinds")
    paths = {}
    for name in SCENES:
        paths[name] = write_results_safely(d / f"{name}.h5", solve(name, load_steps=2), xdmf=True).path
    return paths


def _datasets(h):
    out = []
    h.visititems(lambda name, obj: out.append((name, obj)) if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.mark.parametrize("scene", SCENES)
def test_every_dataset_has_units_and_components(files, scene):
    from petsc4py import PETSc

    with h5py.File(files[scene]) as h:
        sets = _datasets(h)
        assert len(sets) >= 10
        for name, ds in sets:
            units = ds.attrs.get("units")
            assert isinstance(units, str) and units, name
            if ds.ndim >= 2 and ds.shape[-1] == 3:
                comps = ds.attrs["components"].split(", ")
                assert len(comps) == 3 and len(units.split(", ")) == 3, name
            if name.split("/")[-1] in ("role", "region", "reason"):
                names = json.loads(ds.attrs["names"])
                assert set(map(str, np.unique(ds[()]))) <= set(names), name
        assert h["particles/q" if "particles" in h else "fe/d"].attrs["units"] == "m, m, rad"
        if "particles" in h:
            assert h["particles/q"].attrs["components"] == "qx, qy, omega"
            assert h["particles/f_de"].attrs["units"] == "N, N, N*m"
            roles = json.loads(h["particles/role"].attrs["names"])
            # the last sphere: on the clamp, or a ghost in B-tilde of the partial overlap
            assert roles[str(int(h["particles/role"][-1]))] == ("ghost" if scene == "fig12" else "fixed")
        if "fe" in h:
            assert h["fe/d"].attrs["components"] == "u, v, theta"
            assert json.loads(h["fe/role"].attrs["names"])[str(int(h["fe/role"][-1]))] == "clamped"
        reasons = json.loads(h["steps/reason"].attrs["names"])
        R = PETSc.SNES.ConvergedReason
        assert reasons[str(R.CONVERGED_FNORM_ABS)] == "CONVERGED_FNORM_ABS"
        assert reasons[str(R.DIVERGED_MAX_IT)] == "DIVERGED_MAX_IT"


# ----------------------------------------------------------------------------- item 19: XDMF
@pytest.mark.parametrize("scene, runs", [("fig4", ["ne2", "ne5", "ne10", "ne20"]), ("fig8", ["de", "fe"]),
                                         ("fig12", ["partial"]), ("beam", ["ne5"]), ("string", ["string"])])
def test_xdmf_grids_precision_time_and_paths(files, scene, runs):
    h5 = files[scene]
    root = ET.parse(os.path.splitext(h5)[0] + ".xdmf").getroot()
    domain = root.find("Domain")
    tops = domain.findall("Grid")
    assert [g.get("Name") for g in tops] == runs  # every mesh of a multi-mesh scene
    items = root.iter("DataItem")
    with h5py.File(h5) as h:
        p = json.loads(h.attrs["parameters"])
        for top in tops:
            assert top.get("CollectionType") == "Temporal"
            base = "/" if len(runs) == 1 else f"/runs/{top.get('Name')}/"
            load = h[base + "steps/load"][()]
            # the load path of load_steps = 2: Fx/2, Fx, then Fy/2, Fy with Fx held
            assert np.allclose(load, [[p["Fx"] / 2, 0, 0], [p["Fx"], 0, 0], [p["Fx"], p["Fy"] / 2, 0],
                                      [p["Fx"], p["Fy"], 0]], rtol=1e-15, atol=0)
            times = [float(g.find("Time").get("Value")) for g in top.findall("Grid")]
            assert times == [0.5, 1.0, 1.5, 2.0]
            assert np.array_equal(h[base + "steps/load_factor"][()], times)
            for step, g in enumerate(top.findall("Grid")):
                for leaf in g.findall("Grid"):
                    attrs = {a.get("Name"): a for a in leaf.findall("Attribute")}
                    assert attrs["displacement"].get("AttributeType") == "Vector"
                    assert attrs["rotation"].get("AttributeType") == "Scalar"
                    _check_vector(h, base, leaf.get("Name"), attrs, step)
        for it in items:
            assert it.get("Precision") == "8", ET.tostring(it)
            if it.get("Format") == "HDF":
                ref, path = it.text.strip().split(":", 1)
                assert ref == os.path.basename(h5)
                dims = tuple(int(d) for d in it.get("Dimensions").split())
                assert h[path].shape == dims, path
            if it.get("ItemType") == "HyperSlab":
                sel, src = list(it)
                start, stride, count = np.array(sel.text.split(), dtype=int).reshape(3, 3)
                shape = h[src.text.split(":", 1)[1]].shape
                assert np.all(start + (count - 1) * stride < shape)
                assert np.prod(count) == np.prod([int(d) for d in it.get("Dimensions").split()])


def _slab(h, item, step):
    """The values an XDMF HyperSlab DataItem selects."""
    sel, src = list(item)
    start, stride, count = np.array(sel.text.split(), dtype=int).reshape(3, 3)
    assert start[0] == step
    a = h[src.text.split(":", 1)[1]][()]
    idx = tuple(slice(s, s + c * st, st) for s, st, c in zip(start, stride, count))
    return a[idx].reshape([int(d) for d in item.get("Dimensions").split()])


def _check_vector(h, base, kind, attrs, step):
    """displacement = (u, v, 0) lengths, rotation = θ (or ω): against /fe/d, /particles/q."""
    q = h[base + ("particles/q" if kind == "particles" else "fe/d")][step]
    disp = _slab(h, attrs["displacement"].find("DataItem"), step)
    rot = _slab(h, attrs["rotation"].find("DataItem"), step)
    assert np.array_equal(disp[:, :2], q[:, :2]) and np.all(disp[:, 2] == 0.0)
    assert np.array_equal(rot, q[:, 2])


def test_write_results_exact_name(tmp_path):
    """`write_results` writes exactly the name given, whatever the completeness."""
    res = solve("beam", load_steps=1)
    res.complete = False
    assert write_results(tmp_path / "x.h5", res) == str(tmp_path / "x.h5")
    with h5py.File(tmp_path / "x.h5") as h:
        assert not h.attrs["complete"]
    assert os.listdir(tmp_path) == ["x.h5"]
