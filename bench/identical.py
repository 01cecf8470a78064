"""Same code, same numbers: run a fixed list of runs with one tree, compare two trees' outputs bit for bit.

For a restructuring (a code move, renamed modules) that must not change behaviour: run the list
with the tree before the change and with the tree after it, each into its own folder, then
compare the two folders.  The script imports nothing of `mpdem_petsc` itself; each run is a
subprocess of ``--python`` with ``PYTHONPATH=--pythonpath``, so one copy of this script drives
both trees (keep it outside them, or in either: it does not matter which)::

    git worktree add --detach /tmp/before <commit before the change>
    PY=.venv/bin/python
    $PY bench/identical.py --python $PY --pythonpath /tmp/before --out /tmp/out_before \\
        --calibrate-module mpdem_petsc.calibrate          # the module's old name
    $PY bench/identical.py --python $PY --pythonpath /tmp/before --out /tmp/out_before2 \\
        --calibrate-module mpdem_petsc.calibrate          # once more: what varies run to run?
    $PY bench/identical.py --compare /tmp/out_before /tmp/out_before2
    $PY bench/identical.py --python $PY --pythonpath $PWD --out /tmp/out_after
    $PY bench/identical.py --compare /tmp/out_before /tmp/out_after

``--compare A B`` prints one line per output file (``identical`` or ``differs: <the first
difference>, max abs / rel difference``), one line per run whose exit code or log differs, and
exits 1 if anything differs (0 if all is identical); the runs' wall times are compared as ratios
(`compare_times`: a run of ≥ 1 s more than `--max-slowdown` times slower in B, default 2, is a difference).  ``--selftest DIR`` checks on a copy of
an output folder that the comparison finds single changes (one bit, one attribute, one ulp of
a parameter, a pixel, an exit code …) and nothing else.  ``--list`` prints the runs;
``--only a,b`` runs a subset (into a folder of the same tree and
commit, whose other runs' records are kept).  The whole list takes about 1 minute on 2 cores.

The runs (each in the folder ``--out`` as working directory, so every output name is the bare
file name and the folder's own path appears in no file; ``-output NAME.h5`` there is
``-output DIR/NAME.h5``):

* every preset of the tree (the package's ``presets/*.toml``, ``scene/presets/*.toml`` after
  issue 21's move): ``python -m mpdem_petsc -scene NAME -output NAME.h5``, the driver's
  defaults; the preset list is fixed here (`PRESETS`) and checked against the tree's folder, so
  a preset that disappears or appears is reported, not silently skipped;
* ``full_1e4``: ``-scene full -particles 10000`` (10^4 spheres, full overlap, static);
* ``partial_1e3``: ``-scene partial -particles 1000`` (10^3 spheres, partial overlap, static);
* ``partial_pulse``: the guide's dynamic pulse, ``-scene partial -particles 201 -elements 8
  -dynamics -preload -pulse u -Fy 0 -xdmf`` (also writes ``partial_pulse.xdmf``, compared as text);
  ``string_pulse``: the guide's other one, ``-scene string -particles 201 -dynamics -preload
  -pulse u -Fy 0``;
* ``wave`` is the wave preset with its defaults (above; about 5 s); ``wave_v`` the guide's second
  wave command, ``-scene wave -pulse v -wavelength_h 4 -qhat 0.5 -rhat 1 -hat_elements 2``;
* ``calibration``: ``python -m CALIBRATE -fit_output calibration.toml`` (q-bar on fig8, brgn),
  CALIBRATE = ``--calibrate-module`` (default ``mpdem_petsc.cli.calibrate``, the module after
  issue 21; before it ``mpdem_petsc.calibrate``; words after the module are passed on, so
  ``"mpdem_petsc calibrate"`` runs ``python -m mpdem_petsc calibrate``); its output is a TOML scene file, compared as
  text; ``calibration_run``: that file run by the driver (``-scene_file calibration.toml``);
  ``calibration_moduli``: ``-fit moduli -fit_output calibration_moduli.toml`` (blmvm);
  ``calibration_k0``: ``-fe_kappa 0 -fit_output calibration_k0.toml``, the guide's calibrated rod,
  included by ``window_k0.toml`` (written by this script: ``model = "window"``, ``include =
  "calibration_k0.toml"``), run by the driver (``window_k0``) and by the truth comparison,
  ``python -m TRUTH -scene_file window_k0.toml`` (``truth_k0``; TRUTH = ``--truth-module``,
  default ``mpdem_petsc.cli.truth``, before issue 21 ``mpdem_petsc.truth``), whose stdout is
  its result (``truth_k0.txt``), and ``truth_hand``: ``-window 20 -total_particles 201``;
* beyond the issue's list, paths a move can break without any preset noticing:
  ``string_verlet`` (``-ts_type basicsymplectic``, the explicit integrator),
  ``string_vpulse`` (a v packet: the flutter verdict replaces the preset's moment law),
  ``fig13_relax`` (the guide's dynamic relaxation with ``-allow_flutter``),
  ``fig9_fail`` (``-snes_atol 1e-12 -snes_rtol 0 -snes_stol 0 -snes_max_it 30``: exit 3 at load
  step 3, the two completed steps in ``fig9_fail.partial.h5``; the failure path and its message),
  ``fig9_jacobi`` (``-pc_type jacobi``: the switch to GMRES, which fails at load step 5, exit 3,
  ``fig9_jacobi.partial.h5``), ``fig8_options`` (``-xdmf -fe_ksp_type gmres -fe_pc_type lu`` with
  ``PETSC_OPTIONS=-snes_linesearch_type bt``: per-run prefixes, option sources, a two-run XDMF),
  ``help_fig9`` (``-scene fig9 -help``: every option with its default, stdout kept as
  ``help_fig9.txt``), ``fig9_print_scene`` (``-print_scene -snes_type newtonls``: stdout saved as
  ``fig9_print_scene.toml``), and two runs on 2 MPI ranks, ``mpi2_full_1e3`` (static, the
  parallel default solver) and ``mpi2_partial_pulse`` (dynamic, its parallel default);
  ``plot_fig9``, ``plot_partial_pulse``: ``python -m mpdem_petsc.plot NAME.h5`` (``NAME.png``).

Each run's exit code, command and wall time go to ``DIR/manifest.json``, its stdout and stderr
to ``DIR/logs/NAME.out``/``.err``.  Environment of every run: the caller's, with
``PYTHONPATH`` set, ``PETSC_OPTIONS`` removed, Open MPI allowed to run as root and to
oversubscribe, and ``OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = 1`` (one BLAS thread, so that a
loaded machine cannot change a summation order between the two runs).

What is compared (``--compare``):

* HDF5 (``*.h5``): the same groups and datasets; every dataset's dtype, shape and bytes (a
  string dataset by value) and its storage (chunks, compression, shuffle, fill value); every
  attribute of every object: the same names, each value's dtype, shape and bytes.  A JSON-valued
  attribute (``parameters``, ``names``) is compared parsed, key by key, its numbers exactly, so
  a difference is named by its key.
* Text outputs (``*.toml``, ``*.xdmf``, ``*.txt``): line by line; a differing line is quoted with
  the largest difference of its numbers.
* Figures (``*.png``): byte for byte; if not, pixel by pixel (so that a change of the PNG's
  metadata alone is told apart from a changed picture).
* Exit codes (from the manifests), and the logs after masking the wall times (below).

Excluded, because they legitimately differ between the two trees or between two runs of one
tree (a difference there is printed as ``ignored: …`` on the file's line, never counted):

1. HDF5 root attribute ``version``: the package's version string (a refactor may bump it; it
   carries no result).
2. In the ``parameters`` JSON attribute, the key ``scene_file`` when it is an absolute path: the
   preset file's location inside the tree, which differs between two checkouts
   (``/tmp/before/…`` against ``/tmp/after/…``) and by the move itself
   (the package's ``presets/fig9.toml`` → ``scene/presets/fig9.toml``).  Its file name
   must still agree.  A relative ``scene_file`` (``calibration.toml``) is compared as it is.
   And in every string of ``parameters``, the run folder's absolute path (``--out``) is replaced
   by ``<out>``: an included scene file is recorded by its absolute path (``parameter_sources``
   of ``window_k0``: ``/tmp/out_before/calibration_k0.toml: [parameters] beam_form``).
3. In the calibration's TOML, its first line names the command that writes such a file: ``#
   Calibrated continuum: python -m mpdem_petsc.calibrate`` before issue 21, ``… python -m
   mpdem_petsc calibrate`` after it; the command after ``python -m`` on that first line is cut
   out (the difference is shown as ignored).  Nothing else of the file is normalised.
4. In the logs and the stdout kept as results (stdout, stderr; the wave measurement, the truth
   comparison's errors and the messages are printed only there): the wall times, i.e. a
   fixed-point number with unit ms or s after ``in `` or ``, `` (``8 load steps in 16.1 ms``,
   ``dynamics in 3.70 s``, the truth comparison's ``603 unknowns, 0.0263 s``) or at the end of a
   line (the progress lines' ``2.52 ms``, with the padding before it, whose width follows the
   number's), are replaced by ``<time>``, and the truth comparison's ``speed-up 0.951`` (a ratio
   of two wall times) by ``<ratio>``; each folder's ``--calibrate-module`` and ``--truth-module``
   (from its manifest; the tools' messages name themselves) by ``<calibrate module>`` and
   ``<truth module>``; the run folder (``--out``) by ``<out>``, each tree's root
   (``--pythonpath``) by ``<root>``, and ``/presets/`` or ``/scene/presets/`` after
   ``mpdem_petsc`` by ``/<presets>/`` (messages that name a preset file).
   Simulated times stay compared: they are written ``t= 1.5535e-03 s``, ``dt=4.623e-06 s`` or
   ``t = 0.0038975 s`` (after ``=``).  The truth comparison's stdout files (``truth_*.txt``) are
   masked in the same way.
5. A cited documentation page (``docs/`` + a path + ``.md``, as in the calibration's note "refit
   per axial load (… section 8)"), in the logs, the ``*.txt`` files and the comment lines of the
   TOML files: replaced by ``<doc>`` (issue 21 moves the documentation; the page a message cites
   is no result).  In the files the differing pairs are shown as ignored.
6. The TAG in the piece names of a parallel run's master (its root attribute ``pieces``,
   ``STEM.TAG.rK.h5``, IO-9 of docs/design/decisions/io.md): new for every write; the number of
   pieces and the names without the TAG are compared.  The master's datasets are compared
   through its virtual datasets (the pieces' data); the piece files themselves are not listed.

Measured on the commit before issue 21's move (e56386d), two runs of the same tree into two
folders: 27 of the 28 HDF5 files, both figures, the TOML, XDMF and print-scene files are
identical byte for byte (the files themselves, not only their contents); what differs is only
the wall times of the logs and of the truth comparison's stdout (with its speed-up ratio), and
in ``window_k0.h5`` the run folder's path (2 above).  No attribute holds a date, a host or a
wall time.  Issue 21's move (7e4fa80; 81b756b, 654fbd5, ab0f5ea, a835424 after it; 3a8cebc
with issue 22's band pattern) against e56386d: every file and run identical, besides the
ignored ``scene_file`` paths (presets/ → scene/presets/), the calibration TOML's header command
(``mpdem_petsc.calibrate`` → ``mpdem_petsc calibrate``) and, from ab0f5ea, the page its note
cites (5).
"""

from __future__ import annotations

import argparse
import math
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import time

#: the presets of the tree before issue 21 (the package's presets/*.toml)
PRESETS = ("beam", "fig10", "fig12", "fig12_unscaled", "fig13", "fig4", "fig8", "fig9", "full",
           "partial", "string", "wave", "window")
#: where a tree keeps them, before and after issue 21 (written without slashes: either is absent
#: from the other tree, and the repository's reference checker reads paths in every file)
PRESET_DIRS = (os.path.join("mpdem_petsc", "presets"), os.path.join("mpdem_petsc", "scene", "presets"))
CALIBRATE_DEFAULT = "mpdem_petsc.cli.calibrate"
TRUTH_DEFAULT = "mpdem_petsc.cli.truth"
#: written into the output folder before the runs: the guide's window with the calibrated rod
WINDOW_K0 = 'model = "window"\ninclude = "calibration_k0.toml"\n'
DRIVER = "mpdem_petsc"
PLOT = "mpdem_petsc.plot"
#: extra environment of a run (every other run has PETSC_OPTIONS removed)
RUN_ENV = {"fig8_options": {"PETSC_OPTIONS": "-snes_linesearch_type bt"}}
PULSE = ["-dynamics", "-preload", "-pulse", "u", "-Fy", "0"]


def runs(cal, truth):
    """[(name, mpi ranks or 0, argv after the interpreter, output files, stdout file or None)]."""
    r = [(p, 0, ["-m", DRIVER, "-scene", p, "-output", f"{p}.h5"], [f"{p}.h5"], None) for p in PRESETS]
    drv = lambda name, args, extra=(), n=0, out=None: (  # noqa: E731
        name, n, ["-m", DRIVER, *args, "-output", f"{name}.h5"], [f"{name}.h5", *extra], out)
    r += [
        drv("full_1e4", ["-scene", "full", "-particles", "10000"]),
        drv("partial_1e3", ["-scene", "partial", "-particles", "1000"]),
        drv("partial_pulse", ["-scene", "partial", "-particles", "201", "-elements", "8", *PULSE, "-xdmf"],
            ["partial_pulse.xdmf"]),
        drv("string_pulse", ["-scene", "string", "-particles", "201", *PULSE]),
        drv("wave_v", ["-scene", "wave", "-pulse", "v", "-wavelength_h", "4", "-qhat", "0.5", "-rhat", "1",
                       "-hat_elements", "2"]),
        ("calibration", 0, ["-m", *cal.split(), "-fit_output", "calibration.toml"], ["calibration.toml"], None),
        drv("calibration_run", ["-scene_file", "calibration.toml"]),
        ("calibration_moduli", 0, ["-m", *cal.split(), "-fit", "moduli", "-fit_output", "calibration_moduli.toml"],
         ["calibration_moduli.toml"], None),
        drv("string_verlet", ["-scene", "string", "-particles", "201", *PULSE, "-ts_type", "basicsymplectic"]),
        drv("string_vpulse", ["-scene", "string", "-particles", "101", "-dynamics", "-preload", "-pulse", "v",
                              "-Fy", "0"]),
        drv("fig13_relax", ["-scene", "fig13", "-dynamics", "-preload", "-damping", "1000", "-relax_tol", "1e-8",
                            "-load_history", "ramp", "-load_time", "1e-3", "-ts_time_step", "1e-4",
                            "-ts_max_time", "0.2", "-ts_alpha_radius", "0.5", "-contact_moment", "seed",
                            "-allow_flutter"]),
        ("calibration_k0", 0, ["-m", *cal.split(), "-fe_kappa", "0", "-fit_output", "calibration_k0.toml"],
         ["calibration_k0.toml"], None),
        drv("window_k0", ["-scene_file", "window_k0.toml"]),
        ("truth_k0", 0, ["-m", *truth.split(), "-scene_file", "window_k0.toml"], ["truth_k0.txt"], "truth_k0.txt"),
        ("truth_hand", 0, ["-m", *truth.split(), "-window", "20", "-total_particles", "201"], ["truth_hand.txt"],
         "truth_hand.txt"),
        ("fig9_fail", 0, ["-m", DRIVER, "-scene", "fig9", "-snes_atol", "1e-12", "-snes_rtol", "0", "-snes_stol", "0",
                          "-snes_max_it", "30", "-output", "fig9_fail.h5"], ["fig9_fail.partial.h5"], None),
        ("fig9_jacobi", 0, ["-m", DRIVER, "-scene", "fig9", "-pc_type", "jacobi", "-output", "fig9_jacobi.h5"],
         ["fig9_jacobi.partial.h5"], None),
        drv("fig8_options", ["-scene", "fig8", "-xdmf", "-fe_ksp_type", "gmres", "-fe_pc_type", "lu"],
            ["fig8_options.xdmf"]),
        ("help_fig9", 0, ["-m", DRIVER, "-scene", "fig9", "-help"], ["help_fig9.txt"], "help_fig9.txt"),
        ("fig9_print_scene", 0, ["-m", DRIVER, "-scene", "fig9", "-print_scene", "-snes_type", "newtonls"],
         ["fig9_print_scene.toml"], "fig9_print_scene.toml"),
        drv("mpi2_full_1e3", ["-scene", "full", "-particles", "1000"], n=2),
        drv("mpi2_partial_pulse", ["-scene", "partial", "-particles", "201", "-elements", "8", *PULSE], n=2),
        ("plot_fig9", 0, ["-m", PLOT, "fig9.h5"], ["fig9.png"], None),
        ("plot_partial_pulse", 0, ["-m", PLOT, "partial_pulse.h5"], ["partial_pulse.png"], None),
    ]
    return r


def _command(name, nproc, argv):
    env = "".join(f"{k}='{v}' " for k, v in RUN_ENV.get(name, {}).items())
    return env + ("mpiexec -n %d " % nproc if nproc else "") + " ".join(["python", *argv])


def _env(pythonpath):
    env = dict(os.environ, PYTHONPATH=pythonpath, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop("PETSC_OPTIONS", None)
    return env


def _git(root, *args):
    try:
        return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def do_runs(python, pythonpath, out, cal, truth, only=None):
    pythonpath = os.path.abspath(pythonpath)
    env = _env(pythonpath)
    # the tree that is imported must be the one named (an editable install elsewhere must not win)
    where = subprocess.run([python, "-c", "import mpdem_petsc, os; print(os.path.dirname(mpdem_petsc.__file__))"],
                           capture_output=True, text=True, env=env, cwd="/", check=True).stdout.strip()
    if os.path.realpath(where) != os.path.realpath(os.path.join(pythonpath, "mpdem_petsc")):
        sys.exit(f"--pythonpath {pythonpath}: {python} imports mpdem_petsc from {where}, not from it")
    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    found = sorted(os.path.basename(f)[:-5] for d in PRESET_DIRS
                   for f in glob.glob(os.path.join(pythonpath, d, "*.toml")))
    manifest = {"python": python, "pythonpath": pythonpath, "out": out, "commit": _git(pythonpath, "rev-parse", "HEAD"),
                "dirty": bool(_git(pythonpath, "status", "--porcelain", "--untracked-files=no")),
                "calibrate_module": cal, "truth_module": truth, "presets_in_tree": found,
                "presets_missing": sorted(set(PRESETS) - set(found)),
                "presets_unlisted": sorted(set(found) - set(PRESETS)),
                "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "runs": {}}
    mpiexec = shutil.which("mpiexec")
    t_all = time.perf_counter()
    with open(os.path.join(out, "window_k0.toml"), "w") as fh:
        fh.write(WINDOW_K0)
    for name, nproc, argv, outputs, stdout_file in runs(cal, truth):
        if only and name not in only:
            continue
        for f in outputs:  # a stale file of an earlier run must not pass for this one's
            if os.path.exists(os.path.join(out, f)):
                os.remove(os.path.join(out, f))
        cmd = [python, *argv]
        if nproc:
            cmd = [mpiexec, "-n", str(nproc), *cmd]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=out, env={**env, **RUN_ENV.get(name, {})}, capture_output=True, text=True,
                           timeout=900)
        wall = time.perf_counter() - t0
        if stdout_file:
            with open(os.path.join(out, stdout_file), "w") as fh:
                fh.write(p.stdout)
        for ext, text in ((".out", p.stdout), (".err", p.stderr)):
            with open(os.path.join(out, "logs", name + ext), "w") as fh:
                fh.write(text)
        missing = [f for f in outputs if not os.path.exists(os.path.join(out, f))]
        manifest["runs"][name] = {"command": _command(name, nproc, argv),
                                  "returncode": p.returncode,
                                  "outputs": outputs, "missing": missing, "wall_s": round(wall, 2)}
        print(f"{name:22s} exit {p.returncode}  {wall:6.1f} s" + (f"  MISSING {', '.join(missing)}" if missing else ""),
              flush=True)
    manifest["wall_s"] = round(time.perf_counter() - t_all, 1)
    done = len(manifest["runs"])
    old = os.path.join(out, "manifest.json")
    if only and os.path.exists(old):  # a subset rerun: the other runs' records stay
        prev = json.load(open(old))
        if (prev.get("pythonpath"), prev.get("commit")) != (pythonpath, manifest["commit"]):
            sys.exit(f"--only into {out}: its other runs are of {prev.get('pythonpath')} {prev.get('commit')}")
        manifest["runs"] = {**prev["runs"], **manifest["runs"]}
    with open(os.path.join(out, "manifest.json"), "w") as fh:
        json.dump(manifest, fh, indent=1)
    if manifest["presets_missing"] or manifest["presets_unlisted"]:
        print(f"presets: missing from the tree {manifest['presets_missing']}, in the tree but not run "
              f"{manifest['presets_unlisted']}")
    print(f"{done} runs in {manifest['wall_s']} s into {out} (tree {pythonpath}, commit "
          f"{manifest['commit'][:10]}{' dirty' if manifest['dirty'] else ''})")


# ---------------------------------------------------------------------------------------- comparison
class Diff(Exception):
    pass


def _numdiff(a, b):
    """' max abs d, max rel d (n of N elements)' for two numeric arrays of one shape, else ''."""
    import numpy as np

    try:
        x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    except (TypeError, ValueError):
        return ""
    if x.shape != y.shape:
        return ""
    both_nan = np.isnan(x) & np.isnan(y)
    d = np.where(both_nan, 0.0, np.abs(x - y))
    scale = np.maximum(np.abs(x), np.abs(y))
    rel = np.where(d > 0, d / np.where(scale > 0, scale, 1.0), 0.0)
    neq = int(np.count_nonzero(x.view(np.uint64) != y.view(np.uint64))) if x.size else 0
    return (f"; max abs diff {np.max(d, initial=0.0):.3e}, max rel diff {np.max(rel, initial=0.0):.3e} "
            f"({neq} of {x.size} values differ)")


def _same_array(a, b):
    import numpy as np

    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype:
        return f"dtype {a.dtype} vs {b.dtype}"
    if a.shape != b.shape:
        return f"shape {a.shape} vs {b.shape}"
    if a.dtype.kind == "O":
        la, lb = a.ravel().tolist(), b.ravel().tolist()
        if la != lb:
            i = next(i for i, (u, v) in enumerate(zip(la, lb)) if u != v)
            return f"value [{i}] {la[i]!r} vs {lb[i]!r}"
        return ""
    if a.tobytes() != b.tobytes():
        return "bytes" + (_numdiff(a, b) if a.dtype.kind in "fiub" else "")
    return ""


def _json_diff(a, b, path=""):
    """The first difference of two parsed JSON values, as text ('' if none); numbers exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"key {path}{k} only in {'B' if k not in a else 'A'}"
            d = _json_diff(a[k], b[k], f"{path}{k}.")
            if d:
                return d
        return ""
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path.rstrip('.')}: length {len(a)} vs {len(b)}"
        for i, (u, v) in enumerate(zip(a, b)):
            d = _json_diff(u, v, f"{path}{i}.")
            if d:
                return d
        return ""
    if type(a) is not type(b) or a != b:
        extra = ""
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            extra = f" (abs diff {abs(a - b):.3e}, rel {abs(a - b) / max(abs(a), abs(b)):.3e})"
        return f"{path.rstrip('.')}: {a!r} vs {b!r}{extra}"
    return ""


def _normalise_parameters(p, ignored, out):
    """The excluded parts of `parameters` (docstring, 2): an absolute scene_file -> its file name;
    the run folder's absolute path, in every string, -> ``<out>``."""
    sf = p.get("scene_file")
    if isinstance(sf, str) and os.path.isabs(sf) and not (out and sf.startswith(out + "/")):
        p["scene_file"] = "<tree>/" + os.path.basename(sf)
        ignored.append(sf[sf.find("mpdem_petsc/"):] if "mpdem_petsc/" in sf else sf)

    def sub(v):
        if isinstance(v, str):
            return v.replace(out + "/", "<out>/") if out else v
        if isinstance(v, dict):
            return {k: sub(x) for k, x in v.items()}
        if isinstance(v, list):
            return [sub(x) for x in v]
        return v
    return sub(p)


def _attr_value(v):
    if isinstance(v, bytes):
        return v.decode()
    return v


def _compare_attrs(where, A, B, ignored, outs=(None, None)):
    ka, kb = set(A.attrs), set(B.attrs)
    if ka != kb:
        raise Diff(f"{where}: attributes only in A {sorted(ka - kb)}, only in B {sorted(kb - ka)}")
    for k in sorted(ka):
        a, b = _attr_value(A.attrs[k]), _attr_value(B.attrs[k])
        name = f"{where}@{k}"
        if where == "/" and k == "version":  # excluded (docstring, 1)
            if a != b:
                ignored.append(f"{name} {a!r} vs {b!r}")
            continue
        if where == "/" and k == "pieces" and isinstance(a, str) and isinstance(b, str):  # (docstring, 6)
            tags = re.compile(r"\.[0-9a-f]{8}\.r(\d+)")
            if tags.sub(r".<tag>.r\1", a) != tags.sub(r".<tag>.r\1", b):
                raise Diff(f"{name}: {a[:200]!r} vs {b[:200]!r}")
            if a != b:
                ignored.append(f"{name}: the pieces' tags")
            continue
        if isinstance(a, str) and isinstance(b, str):
            if a == b and k != "parameters":
                continue
            try:
                ja, jb = json.loads(a), json.loads(b)
            except ValueError:
                ja = jb = None
            if ja is not None and (isinstance(ja, (dict, list))):
                ia, ib = [], []
                if k == "parameters" and isinstance(ja, dict) and isinstance(jb, dict):
                    ja, jb = _normalise_parameters(ja, ia, outs[0]), _normalise_parameters(jb, ib, outs[1])
                d = _json_diff(ja, jb)
                if d:
                    raise Diff(f"{name} (JSON): {d}")
                if ia and ib and ia != ib:
                    ignored.append(f"{name} scene_file {ia[0]} vs {ib[0]}")
                continue
            if a != b:
                raise Diff(f"{name}: {a[:200]!r} vs {b[:200]!r}")
            continue
        if type(a) is not type(b) and not (hasattr(a, "dtype") and hasattr(b, "dtype")):
            raise Diff(f"{name}: type {type(a).__name__} vs {type(b).__name__}")
        d = _same_array(a, b)
        if d:
            raise Diff(f"{name}: {d} ({a!r} vs {b!r})" if getattr(a, "size", 1) == 1 else f"{name}: {d}")


STORAGE = ("chunks", "compression", "compression_opts", "shuffle", "fletcher32", "maxshape", "scaleoffset")


def compare_h5(fa, fb, outs=(None, None)):
    """('identical' | 'differs: …', [ignored differences])."""
    import h5py

    ignored = []
    with h5py.File(fa, "r") as A, h5py.File(fb, "r") as B:
        na, nb = {}, {}
        A.visititems(lambda n, o: na.__setitem__(n, type(o).__name__))
        B.visititems(lambda n, o: nb.__setitem__(n, type(o).__name__))
        try:
            if set(na) != set(nb):
                oa, ob = sorted(set(na) - set(nb)), sorted(set(nb) - set(na))
                raise Diff(f"objects only in A {oa[:5]}{' …' if len(oa) > 5 else ''}, only in B "
                           f"{ob[:5]}{' …' if len(ob) > 5 else ''}")
            _compare_attrs("/", A, B, ignored, outs)
            for n in sorted(na):
                if na[n] != nb[n]:
                    raise Diff(f"/{n}: {na[n]} vs {nb[n]}")
                oa, ob = A[n], B[n]
                if isinstance(oa, h5py.Dataset):
                    if oa.dtype != ob.dtype or oa.shape != ob.shape:
                        raise Diff(f"/{n}: dtype/shape {oa.dtype}{oa.shape} vs {ob.dtype}{ob.shape}")
                    va, vb = oa[()], ob[()]
                    d = _same_array(va, vb)
                    if d:
                        raise Diff(f"/{n}: {d}")
                    for s in STORAGE:
                        if getattr(oa, s) != getattr(ob, s):
                            raise Diff(f"/{n}: storage {s} {getattr(oa, s)!r} vs {getattr(ob, s)!r}")
                    d = _same_array(oa.fillvalue, ob.fillvalue) if oa.dtype.kind != "O" else ""
                    if d:
                        raise Diff(f"/{n}: fill value {d}")
                _compare_attrs("/" + n, oa, ob, ignored, outs)
        except Diff as exc:
            return f"differs: {exc}", ignored
    return "identical", ignored


def compare_png(fa, fb):
    """Byte for byte; if not, the pixels (matplotlib's reader) and their largest difference."""
    with open(fa, "rb") as ha, open(fb, "rb") as hb:
        if ha.read() == hb.read():
            return "identical"
    try:
        import matplotlib.image as mpimg
        import numpy as np

        a, b = mpimg.imread(fa), mpimg.imread(fb)
    except Exception as exc:  # noqa: BLE001 (no matplotlib: the bytes are all there is)
        return f"differs: bytes (pixels not read: {exc})"
    if a.shape != b.shape:
        return f"differs: image size {a.shape} vs {b.shape}"
    d = np.abs(a.astype(float) - b.astype(float))
    if not d.any():
        return "differs: bytes only (the PNG's metadata or compression; every pixel identical)"
    n = int(np.count_nonzero(d.max(axis=-1) if d.ndim == 3 else d))
    return f"differs: pixels, {n} of {a.shape[0] * a.shape[1]} differ, max {d.max():.3g}"


_FLOAT = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _line_numdiff(la, lb):
    xa, xb = _FLOAT.findall(la), _FLOAT.findall(lb)
    if len(xa) != len(xb) or not xa:
        return ""
    pairs = [(float(u), float(v)) for u, v in zip(xa, xb) if u != v]
    if not pairs:
        return ""
    d = max(abs(u - v) for u, v in pairs)
    r = max(abs(u - v) / max(abs(u), abs(v)) for u, v in pairs)
    return f"; max abs diff {d:.3e}, max rel diff {r:.3e} ({len(pairs)} numbers)"


def compare_text(ta, tb):
    la, lb = ta.splitlines(), tb.splitlines()
    for i, (u, v) in enumerate(zip(la, lb), 1):
        if u != v:
            k = next((j for j, (x, y) in enumerate(zip(u, v)) if x != y), min(len(u), len(v)))
            at = f" (from column {k + 1})" if k > 60 else ""
            c0 = max(0, k - 60) if k > 60 else 0
            return f"differs: line {i}{at}: {u[c0:c0 + 160]!r} vs {v[c0:c0 + 160]!r}{_line_numdiff(u, v)}"
    if len(la) != len(lb):
        return f"differs: {len(la)} lines vs {len(lb)}"
    return "identical"


_WALL = re.compile(r"(?:(?<=\bin )|(?<=, ))\d+(?:\.\d+)? ?(?:ms|s)\b")
_WALL_EOL = re.compile(r"[ \t]+\d+\.\d+ ?(?:ms|s)$", re.M)  # with its padding (the column's width varies)
_RATIO = re.compile(r"(?<=speed-up )\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _mask(text, m, masks_log):
    if not masks_log:
        return text
    for key in ("calibrate_module", "truth_module"):
        if m.get(key):
            text = re.sub(re.escape(m[key]) + r"(?![\w.])", f"<{key.replace('_', ' ')}>", text)
    for key in ("out", "pythonpath"):
        if m.get(key):
            text = text.replace(m[key].rstrip("/") + "/", f"<{'out' if key == 'out' else 'root'}>/")
    text = re.sub(r"(mpdem_petsc)/(?:scene/)?presets/", r"\1/<presets>/", text)
    text = _docrefs(text, False)[0]
    return _RATIO.sub("<ratio>", _WALL.sub("<time>", _WALL_EOL.sub(" <time>", text)))


_DOCREF = re.compile(r"\bdocs/[\w./-]+\.md\b")


def _docrefs(text, comments_only):
    """(text, [cited pages]): every cited documentation page (docs/…/NAME.md) replaced by
    ``<doc>`` (docstring, 5); in a TOML file only on its comment lines."""
    refs = []

    def sub(line):
        if comments_only and not line.lstrip().startswith("#"):
            return line
        refs.extend(_DOCREF.findall(line))
        return _DOCREF.sub("<doc>", line)
    return "\n".join(sub(ln) for ln in text.split("\n")), refs


_HEADER = re.compile(r"\A(# Calibrated continuum: python -m )(.*)$", re.M)


def _header(text):
    """(text, command): the calibration TOML's first line's command (docstring, 3) cut out."""
    m = _HEADER.match(text)
    return (_HEADER.sub(r"\1<calibrate command>", text, count=1), m.group(2)) if m else (text, None)


def compare_dirs(da, db, max_slowdown: float = 2.0):
    ma, mb = (json.load(open(os.path.join(d, "manifest.json"))) for d in (da, db))
    for m, d in ((ma, da), (mb, db)):
        m.setdefault("out", os.path.abspath(d))
    bad = 0
    print(f"A: {da} (tree {ma['pythonpath']} {ma['commit'][:10]}{' dirty' if ma['dirty'] else ''}, "
          f"{ma['calibrate_module']})")
    print(f"B: {db} (tree {mb['pythonpath']} {mb['commit'][:10]}{' dirty' if mb['dirty'] else ''}, "
          f"{mb['calibrate_module']})")
    for key in ("presets_missing", "presets_unlisted"):
        if ma.get(key) or mb.get(key):
            print(f"presets: {key} A {ma.get(key)} B {mb.get(key)}")
            bad += 1
    files = sorted({f for m in (ma, mb) for r in m["runs"].values() for f in r["outputs"]})
    for f in files:
        pa, pb = os.path.join(da, f), os.path.join(db, f)
        if not (os.path.exists(pa) and os.path.exists(pb)):
            gone = [x for x, q in (("A", pa), ("B", pb)) if not os.path.exists(q)]
            res, ign = "differs: missing in " + " and ".join(gone), []
        elif f.endswith(".h5"):
            res, ign = compare_h5(pa, pb, (ma["out"], mb["out"]))
        elif f.endswith(".png"):
            res, ign = compare_png(pa, pb), []
        else:
            log = f.endswith(".txt")  # a run's stdout kept as a result: masked as the logs
            (ta, ca), (tb, cb) = (_header(_mask(open(q).read(), m, log)) for q, m in ((pa, ma), (pb, mb)))
            (ta, da_), (tb, db_) = _docrefs(ta, f.endswith(".toml")), _docrefs(tb, f.endswith(".toml"))
            res, ign = compare_text(ta, tb), ([f"line 1 command {ca!r} vs {cb!r}"] if ca != cb else [])
            ign += [f"cited page {u} vs {v}" for u, v in zip(da_, db_) if u != v]
        bad += not res.startswith("identical")
        print(f"{f:32s} {res}" + (f"  [ignored: {'; '.join(sorted(set(ign)))[:300]}]" if ign else ""))
    for name in sorted(set(ma["runs"]) | set(mb["runs"])):
        ra, rb = ma["runs"].get(name), mb["runs"].get(name)
        if ra is None or rb is None:
            print(f"run {name}: only in {'A' if rb is None else 'B'}")
            bad += 1
            continue
        notes = []
        if ra["returncode"] != rb["returncode"]:
            notes.append(f"exit code {ra['returncode']} vs {rb['returncode']}")
        for ext in (".out", ".err"):
            ta = _mask(open(os.path.join(da, "logs", name + ext)).read(), ma, True)
            tb = _mask(open(os.path.join(db, "logs", name + ext)).read(), mb, True)
            r = compare_text(ta, tb)
            if not r.startswith("identical"):
                notes.append(f"std{ext[1:]} {r}")
        if notes:
            bad += 1
            print(f"run {name} (exit {ra['returncode']}): " + "; ".join(notes))
    bad += compare_times(ma, mb, max_slowdown)
    print(f"{'all identical' if not bad else f'{bad} difference(s)'} ({len(files)} files, {len(ma['runs'])} runs)")
    return 1 if bad else 0


def compare_times(ma, mb, max_slowdown: float = 2.0, floor: float = 1.0) -> int:
    """The wall times of the runs both manifests have, B against A: the geometric mean of the
    ratios of the runs of at least ``floor`` seconds in A, and every such run slower in B by
    more than ``max_slowdown`` (0: report only), each one line; returns how many were slower.
    (Both folders are meant to be made one after the other on the same machine: a ratio, not
    a time, and a generous threshold, since a shared machine's times scatter.)"""
    pairs = [(n, ma["runs"][n]["wall_s"], mb["runs"][n]["wall_s"]) for n in sorted(set(ma["runs"]) & set(mb["runs"]))
             if ma["runs"][n].get("wall_s", 0) >= floor and mb["runs"][n].get("wall_s")]
    if not pairs:
        return 0
    ratios = [b / a for _, a, b in pairs]
    gm = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
    slow = [(n, a, b) for n, a, b in pairs if max_slowdown > 0 and b > max_slowdown * a]
    print(f"wall time B/A: geometric mean {gm:.2f} over {len(pairs)} runs of ≥ {floor:g} s "
          f"(range {min(ratios):.2f}–{max(ratios):.2f})")
    for n, a, b in slow:
        print(f"run {n}: slower, {b:.1f} s against {a:.1f} s ({b / a:.1f}× > {max_slowdown:g}×)")
    return len(slow)


def selftest(d):
    """The comparison can fail: a copy of the output folder ``d`` compares identical, and each of a
    set of single changes (one bit of one number, one attribute, a JSON parameter by one ulp, a
    dtype, a missing dataset, a number in a text file, a pixel, an exit code, a log line) is found,
    in its own file and no other; a changed ``version`` is ignored and said so.  Exit 0 if so."""
    import contextlib
    import io
    import tempfile

    import h5py
    import numpy as np

    def run_compare(a, b):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = compare_dirs(a, b)
        return rc, buf.getvalue().splitlines()

    fails = []
    with tempfile.TemporaryDirectory() as tmp:
        c = os.path.join(tmp, "copy")
        shutil.copytree(d, c)
        rc, lines = run_compare(d, c)
        if rc or not lines[-1].startswith("all identical"):
            fails.append("an untouched copy does not compare identical: " + lines[-1])

        def h5(name, change):
            with h5py.File(os.path.join(c, name), "r+") as h:
                change(h)

        def flip(h):
            a = h["particles/q"][()]
            a.view(np.uint64).reshape(-1)[-1] ^= 1
            h["particles/q"][...] = a

        def ulp(h):
            p = json.loads(h.attrs["parameters"])
            p["Fx"] = float(np.nextafter(p["Fx"], np.inf))
            h.attrs["parameters"] = json.dumps(p, sort_keys=True)

        def retype(h):
            x, attrs = h["steps/iterations"][()], dict(h["steps/iterations"].attrs)
            del h["steps/iterations"]
            h["steps/iterations"] = x.astype(np.int32)
            h["steps/iterations"].attrs.update(attrs)

        def text(name, old, new):
            path = os.path.join(c, name)
            t = open(path).read()
            if old not in t:
                fails.append(f"selftest: {old!r} not in {name}")
            open(path, "w").write(t.replace(old, new, 1))

        h5("fig9.h5", flip)
        h5("fig10.h5", ulp)
        h5("string.h5", lambda h: h["particles/x"].attrs.__setitem__("units", "mm"))
        h5("beam.h5", lambda h: h.__delitem__("steps/iterations"))
        h5("partial.h5", retype)
        h5("full.h5", lambda h: h.attrs.__setitem__("version", "0.0.0+selftest"))
        t = open(os.path.join(c, "calibration.toml")).read()
        num = re.search(r"^qbar = \[([0-9.]+)", t, re.M).group(1)
        text("calibration.toml", num, repr(float(np.nextafter(float(num), np.inf))))
        text("truth_k0.txt", "displacement ", "displacement 1")
        text("logs/fig8.err", "SNES its", "SNES its 1")
        import matplotlib.image as mpimg

        img = mpimg.imread(os.path.join(c, "fig9.png"))
        img[0, 0, 0] = 1.0 - img[0, 0, 0]
        mpimg.imsave(os.path.join(c, "fig9.png"), img)
        m = json.load(open(os.path.join(c, "manifest.json")))
        m["runs"]["fig13"]["returncode"] += 1
        slowest = max((n for n in m["runs"] if n != "fig13"), key=lambda n: m["runs"][n]["wall_s"])
        if m["runs"][slowest]["wall_s"] < 1.0:
            fails.append(f"selftest: no run of 1 s or more to slow down ({slowest})")
        m["runs"][slowest]["wall_s"] *= 3.0  # three times slower: a timing difference (`compare_times`)
        json.dump(m, open(os.path.join(c, "manifest.json"), "w"))
        rc, lines = run_compare(d, c)
        changed = {"fig9.h5", "fig10.h5", "string.h5", "beam.h5", "partial.h5", "calibration.toml",
                   "truth_k0.txt", "fig9.png", "run fig8", "run fig13", f"run {slowest}"}
        for ln in lines[2:-1]:
            if ln.startswith("wall time B/A"):
                continue
            key = " ".join(ln.split()[:2]) if ln.startswith("run ") else ln.split()[0]
            key = key.rstrip(":")
            found = "identical" not in ln.split(None, 1)[1][:10] if not ln.startswith("run ") else True
            if key in changed and not found:
                fails.append(f"missed: {ln}")
            if key not in changed and found:
                fails.append(f"reported though unchanged: {ln}")
            if key == "full.h5" and "ignored: /@version" not in ln:
                fails.append(f"the version change is not shown as ignored: {ln}")
            if key.startswith("run ") or key in changed:
                print("  found  " + ln[:150])
        seen = {(" ".join(ln.split()[:2]).rstrip(":") if ln.startswith("run ") else ln.split()[0]) for ln in lines}
        fails += [f"no line for {k}" for k in sorted(changed - seen)]
        if rc != 1:
            fails.append(f"exit code {rc} with differences, not 1")
    for f in fails:
        print("SELFTEST FAILED: " + f)
    print("selftest: " + ("every change found, nothing else" if not fails else f"{len(fails)} failure(s)"))
    return 1 if fails else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", default=sys.executable, help="interpreter of the runs (default: this one)")
    ap.add_argument("--pythonpath", help="the tree whose mpdem_petsc is run (its root folder)")
    ap.add_argument("--out", help="output folder of the runs (created)")
    ap.add_argument("--calibrate-module", default=CALIBRATE_DEFAULT,
                    help=f"module (and words after it) of the calibration command (default {CALIBRATE_DEFAULT}; "
                         "mpdem_petsc.calibrate before issue 21)")
    ap.add_argument("--truth-module", default=TRUTH_DEFAULT,
                    help=f"module of the truth comparison (default {TRUTH_DEFAULT}; before issue 21 mpdem_petsc.truth)")
    ap.add_argument("--only", help="comma-separated run names (default: all)")
    ap.add_argument("--list", action="store_true", help="print the runs and exit")
    ap.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"), help="compare two output folders")
    ap.add_argument("--max-slowdown", type=float, default=2.0,
                    help="with --compare: a run of ≥ 1 s slower in B than in A by more than this factor is a "
                         "difference (default 2; 0 reports the ratios only)")
    ap.add_argument("--selftest", metavar="DIR", help="check that the comparison finds single changes made to "
                    "a copy of the output folder DIR (DIR is not touched)")
    a = ap.parse_args(argv)
    if a.list:
        for name, n, argv_, outputs, _ in runs(a.calibrate_module, a.truth_module):
            print(f"{name:22s} {_command(name, n, argv_)}   -> {', '.join(outputs)}")
        return 0
    if a.compare:
        return compare_dirs(*a.compare, max_slowdown=a.max_slowdown)
    if a.selftest:
        return selftest(a.selftest)
    if not (a.pythonpath and a.out):
        ap.error("give --pythonpath and --out (to run), or --compare DIR_A DIR_B")
    do_runs(a.python, a.pythonpath, os.path.abspath(a.out), a.calibrate_module, a.truth_module,
            set(a.only.split(",")) if a.only else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
