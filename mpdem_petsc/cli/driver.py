"""``python -m mpdem_petsc``: the driver.

    python -m mpdem_petsc -scene fig9 -load_steps 8 -output fig9.h5 -snes_monitor

Scene parameters are PETSc-style options (``-name value``; ``-help`` lists those of the
chosen scene with defaults and units); every other option goes to PETSc as in any PETSc
code.  A word that is neither an option nor its value, a double-dash word (``--scene``) and
an option written ``-name=value`` are refused first, each with a did-you-mean hint.
Options are checked twice (`solvers.options`): before the set-up, a name that is neither a
scene parameter nor shaped like a PETSc option, and a value PETSc cannot use (unknown
type, unreadable number), are bad input; after the run, an option PETSc never read
(PETSc's own record, as -options_left) is bad input too, reported once the results are
written.

Exit codes: 0 success; 2 bad input (one line on stderr); 3 solver failure; 4 the results
could not be written (full disk, quota, I/O error: one line, no temporary file left, every
earlier file untouched); 130 interrupted by SIGINT or SIGTERM, at any time from the start
(set-up included).  A run that does not complete (2 found while solving, 3, 130) never
replaces an earlier ``-output NAME``: its completed load steps go to ``STEM.partial.EXT``
(marked incomplete) and stderr says so; with no completed step nothing is written.  A complete
run replaces NAME atomically and removes a stale ``STEM.partial.*`` (`mpdem_petsc.io.results`).

PETSc reads its command line when petsc4py is first initialised, so `main` starts PETSc
(`mpdem_petsc.la.start.init_petsc`) before anything imports ``petsc4py.PETSc``: the layers that
do (simulation, io, solvers, studies) are imported inside the functions that run after it, the
one reason besides optional dependencies (matplotlib) for an import inside a function here.
"""

from __future__ import annotations

import os
import signal
import sys
import time

from mpdem_petsc.cli.signals import SignalGuard
from mpdem_petsc.errors import ContactOpeningError, ConvergenceError, OutputError, SceneError, ValidityError
from mpdem_petsc.la.start import init_petsc
from mpdem_petsc.scene.files import SCENE_NAMES, scene_summary, to_toml
from mpdem_petsc.scene.resolve import check_output_path, resolve
from mpdem_petsc.scene.schema import MODEL_KEYS, PARAMS

__all__ = ["main", "singleton_mpi_defaults", "USAGE"]

USAGE = "usage: python -m mpdem_petsc [-scene NAME] [-<parameter> VALUE ...] [PETSc options]"

def _print_help(name, params, out):

    out.write(f"{USAGE}\n\nscene {name!r} (model {params['model']!r}, file {params['scene_file']}) "
              "parameters (SI units):\n")
    for key in MODEL_KEYS[params["model"]]:
        p = PARAMS[key]
        val = params.get(key)
        if isinstance(val, tuple):
            val = ",".join(f"{v:g}" for v in val)
        out.write(f"  -{key:<24s} {str(val):>14s} [{p.unit}]  {p.help}; {p.describe_range()}\n")
    out.write("  -scene_file FILE.toml     load the scene from a TOML file (options override it)\n")
    out.write("  -print_scene              print the resolved scene as TOML and exit\n")
    out.write("  -xdmf                     also write an XDMF companion of -output for ParaView\n")
    out.write("scenes (-scene NAME; the presets in mpdem_petsc/scene/presets/):\n")
    for scene in SCENE_NAMES:
        out.write(f"  {scene:<16s} {scene_summary(scene)}\n")
    out.write("\n")


_ROOT = [True]  # rank 0 prints and writes; every rank computes and returns the same code
#: a -restart's checkpoint: resume (state, arrays), restored (the options taken from it)
_RESTART: dict = {}


def _fail(msg, code=2):
    if _ROOT[0]:
        sys.stderr.write(f"mpdem_petsc: error: {msg}\n")
    return code


def main(argv=None) -> int:
    guard = SignalGuard().install()  # first of all: a signal in the set-up ends as in the solve
    try:
        return _main(argv, guard)
    except BaseException:
        if guard.signum is None:
            raise
        if _ROOT[0]:
            sys.stderr.write(f"mpdem_petsc: interrupted by signal {guard.signum} before the first load step; "
                             "nothing written\n")
        return 130
    finally:
        guard.restore()


#: environment variables an MPI launcher sets in the processes it starts
_LAUNCHED = ("OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE", "HYDRA_CONTROL_FD")
#: Open MPI components a single process needs: itself (no network transport to probe)
_SINGLETON_MCA = {"OMPI_MCA_pml": "ob1", "OMPI_MCA_btl": "self"}


def singleton_mpi_defaults(environ=os.environ) -> dict:
    """Defaults for a run without ``mpiexec``: Open MPI then initialises only its ``self``
    transport instead of probing every network component it was built with (InfiniBand,
    OFI, PSM, TCP), which took ~0.25 s of a ~0.7 s start on the test machine.  A value the
    user set wins, a launched process is left alone, other MPIs ignore OMPI_ variables.
    Returns what was set."""
    if any(k in environ for k in _LAUNCHED):
        return {}
    added = {k: v for k, v in _SINGLETON_MCA.items() if k not in environ}
    environ.update(added)
    return added


def _quiet_broken_pipe():
    """A closed pipe (``… | head``) ends the process the Unix way (SIGPIPE, shell status 141)
    instead of PETSc's "Caught signal number 13" report and an MPI abort.  Nothing is
    written then, as after any interruption: an earlier results file stays as it was."""

    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)


def _main(argv, guard) -> int:
    """The driver's three phases: scene and option checks (no set-up yet), the run, the
    report (results file, messages, exit code)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    singleton_mpi_defaults()
    # -options_left 0: the driver reports unused options itself (after the run, exit 2)
    init_petsc(argv, "mpdem_petsc")
    guard.install()
    _quiet_broken_pipe()
    from petsc4py import PETSc

    from mpdem_petsc.simulation import Simulation

    _ROOT[0] = PETSc.COMM_WORLD.getRank() == 0
    root = _ROOT[0]
    out = sys.stdout if root else open(os.devnull, "w")
    err = sys.stderr if root else out
    opts = PETSc.Options()
    want_help = opts.hasName("help")
    params = _prepare(opts, argv, out, want_help)
    if isinstance(params, int):
        return params
    try:
        sim = Simulation(params, monitor=_progress(params["quiet"] or not root), options_prefix="",
                         notify=(lambda line: None) if want_help else (lambda line: out.write(line + "\n")),
                         resume=_RESTART.get("resume"), signals=guard)
    except SceneError as exc:
        return _fail(str(exc))
    if want_help:
        return 0
    latest = {}
    t0 = time.perf_counter()
    try:
        results = sim.solve(on_step=lambda r: latest.update(r=r), write=False)
    except BaseException:  # a signal: KeyboardInterrupt, or PETSc.Error from a SNES callback
        if guard.signum is None:
            sim.destroy()
            raise
        results = latest.get("r")  # the completed steps, or None
    guard.hold()  # from here a signal is only remembered: the results are written whole
    try:
        return _report(params, sim, results, time.perf_counter() - t0, argv, guard, out, err)
    finally:
        sim.destroy()


def _prepare(opts, argv, out, want_help):
    """Resolve the scene from the options and check everything that can be checked before
    the set-up: parameters, output names, option names and values.  Returns the resolved
    parameters, or the exit code (-print_scene, bad input)."""
    from petsc4py import PETSc

    from mpdem_petsc.io.results import check_output_names
    from mpdem_petsc.solvers import options as petsc_options

    lists = [k for k, p in PARAMS.items() if p.kind in ("triple", "intlist")]
    for words, where in ((argv, ""), (petsc_options.environment_words(), "PETSC_OPTIONS: ")):
        stray = petsc_options.stray_arguments(words)
        if stray:
            return _fail(where + petsc_options.stray_message(stray[0], PARAMS, words, lists, SCENE_NAMES))
        assigned = petsc_options.assignment_words(words)  # -qhat=0.5,0.5,0.5: one option nobody reads
        if assigned:
            return _fail(where + petsc_options.assignment_message(assigned[0], PARAMS))
    scene_file = opts.getString("scene_file", "") or None
    scene = opts.getString("scene", "") or None
    overrides = {key: opts.getString(key, "") for key in PARAMS if opts.hasName(key)}
    _RESTART.clear()
    try:
        if overrides.get("restart"):  # the checkpoint's scene and options (`dynamic.checkpoint`)
            from mpdem_petsc.io.checkpoint import restart_parameters

            params, state, arrays = restart_parameters(overrides["restart"], scene, scene_file, overrides)
            _RESTART.update(resume=(state, arrays), restored=[k for k in state["options"] if not opts.hasName(k)])
            for k in _RESTART["restored"]:
                opts.setValue(k, state["options"][k])
        else:
            params = resolve(scene, overrides, where="option", scene_file=scene_file)
        check_output_path(params["output"])  # (resolving creates no file; this probe does)
    except SceneError as exc:
        return _fail(str(exc))
    try:
        params["xdmf"] = opts.getBool("xdmf", False) if opts.hasName("xdmf") else False
        print_scene = opts.getBool("print_scene", False) if opts.hasName("print_scene") else False
    except PETSc.Error:
        return _fail("-xdmf and -print_scene take no value or one of true/false")
    if params["xdmf"] and not params["output"]:
        return _fail("-xdmf writes a companion of the results file: give -output FILE.h5 too")
    try:
        check_output_names(params["output"], params["xdmf"])
    except SceneError as exc:
        return _fail(str(exc))
    # the scene file's PETSc options, unless the command line (or PETSC_OPTIONS) gives them
    for key, val in params["petsc"].items():
        if not opts.hasName(key):
            opts.setValue(key, val)
    # before the set-up: names that are neither scene parameters nor PETSc options
    msg = petsc_options.unknown_names(
        [k for k in opts.getAll() if k not in PARAMS and k != "options_left"], MODEL_KEYS[params["model"]])
    if msg:
        return _fail(msg)
    if not params.get("dynamics"):
        ts = sorted(k for k in opts.getAll() if k.startswith("ts_") or "_ts_" in k)
        if ts:
            return _fail(f"-{ts[0]}: the TS (time integrator) options are read only with -dynamics; "
                         "add -dynamics or drop them")
    srcs = _sources(petsc_options, argv, params)
    if print_scene:
        allv = opts.getAll()
        params["petsc"] = {k: allv[k] or "" for k in srcs}
        out.write(to_toml(params, sources=srcs))
        return 0
    if want_help:
        _print_help(params["scene"], params, out)
        return params
    # before the set-up: values PETSc cannot use (types, numbers, enums)
    try:
        petsc_options.check_values("", linear=params["model"] in ("beam", "fig4"),
                                   sources={k: f" (from {v})" for k, v in srcs.items()})
    except petsc_options.PetscOptionError as exc:
        return _fail(str(exc))
    return params


def _progress(quiet):
    """The per-step progress line on stderr (none with -quiet or on ranks other than 0)."""

    def progress(run, k, rec):
        if quiet:
            return
        if hasattr(rec, "time"):  # a dynamic run's line (`dynamic.recorder.TimeRecord`)
            sys.stderr.write(
                f"[{run}] step {rec.step:6d}  t={rec.time:11.4e} s  dt={rec.dt:9.3e} s  Newton its {rec.iterations:4d}"
                f"  energy balance error {rec.balance:9.2e}  {rec.seconds:8.2f} s\n")
            return
        if rec.note:
            sys.stderr.write(f"[{run}] {rec.note}\n")
        Fx, Fy, M = rec.load
        sys.stderr.write(
            f"[{run}] step {k:3d}  Fx={Fx:11.4e} N  Fy={Fy:11.4e} N  M={M:10.3e} N*m  "
            f"SNES its {rec.iterations:2d}  |R|={rec.residual:9.3e}  {rec.seconds * 1e3:8.2f} ms\n"
        )

    return progress


def _report(params, sim, results, elapsed, argv, guard, out, err) -> int:
    """After the run: record the options, write the results (complete or partial policy of
    `io.results`), say what happened and return the exit code."""
    from mpdem_petsc.io.results import write_results_safely
    from mpdem_petsc.solvers import options as petsc_options

    # options PETSc never read (recorded in the results file with their use)
    srcs = _sources(petsc_options, argv, params, sim)
    params["petsc_options"] = petsc_options.record(srcs)
    unknown = petsc_options.unused(srcs)
    saved, failed = None, None
    if params["output"] and results is not None:  # collective: every rank writes its piece
        try:
            saved = write_results_safely(params["output"], results, xdmf=params["xdmf"])
        except OutputError as exc:
            failed = _fail(str(exc), 4)
    kept = saved.note if saved else "results not written (see above)" if failed else None
    if params["output"] and results is None:
        kept = f"no load step completed: nothing written, {params['output']!r} untouched"
    if guard.signum is not None:
        ck = _last_checkpoint(sim)
        err.write(f"mpdem_petsc: interrupted by signal {guard.signum}; {kept or 'no -output given'}{ck}\n")
        return failed or 130
    if results.error is not None:
        code = _report_failure(results.error, kept, unknown, err)
        return failed or code
    if failed:
        return failed
    _summary(results, elapsed, out)
    if unknown:
        where = f"; results written to {params['output']}" if params["output"] else ""
        return _fail("unknown option(s) " + ", ".join("-" + k for k in unknown)
                     + f": not read by PETSc nor a parameter of scene {params['scene']!r} (see -help){where}")
    return 0


def _last_checkpoint(sim) -> str:
    """'; last checkpoint …' when the run wrote one (-checkpoint_every), else ''."""
    if not sim.params.get("checkpoint_every"):
        return ""
    from mpdem_petsc.io.checkpoint import default_path

    path = default_path(sim.params)
    return f"; last checkpoint in {path!r} (continue with -restart {path})" if os.path.isfile(path) else ""


def _report_failure(exc, kept, unknown, err) -> int:
    """Exit 2 for a load that needs tension, an answer outside the models' validity or an
    option value PETSc read only while solving (bad input found while solving); exit 3 for
    a solver failure, with its SNES/KSP reasons and residual history."""

    if isinstance(exc, (ContactOpeningError, ValidityError, SceneError)):
        return _fail(f"{exc}; {kept}" if kept else str(exc))
    if isinstance(exc, OutputError):  # a checkpoint that could not be written
        return _fail(f"{exc}; {kept}" if kept else str(exc), 4)
    if isinstance(exc, ConvergenceError):
        hist = ", ".join(f"{v:.2e}" for v in exc.history[-6:])
        err.write(
            f"mpdem_petsc: solver failure: {exc}\n  SNES reason {exc.reason_name}, KSP reason {exc.ksp_reason}, "
            f"{getattr(exc, 'step_kind', 'load step')} {exc.step}, {exc.iterations} iterations\n  residual history (last): {hist}\n"
        )
    else:
        err.write(f"mpdem_petsc: solver failure: {exc}\n")
    if kept:
        err.write(f"  {kept}\n")
    if unknown:
        err.write("  warning: option(s) " + ", ".join("-" + k for k in unknown) + " not read by PETSc\n")
    return 3


def _sources(petsc_options, argv, params, sim=None):
    """Where each PETSc option came from (command line, PETSC_OPTIONS, scene file, default)."""

    defaults = [k for s in (sim.solvers if sim else ()) for k in s.inserted_options]
    srcs = petsc_options.sources(argv, scene_petsc=params["petsc"], defaults=defaults,
                                 restored=_RESTART.get("restored", ()))
    return {k: v for k, v in srcs.items() if k not in PARAMS and k != "options_left"}


def _summary_dynamic(results, elapsed, out):
    out.write(f"scene {results.scene}: dynamics in {elapsed:.2f} s\n")
    for rr in results.runs:
        if not rr.frames:
            continue
        last = rr.frames[-1]
        bal = rr.balance[-1]
        out.write(f"  [{rr.name}] {rr.integrator}: {rr.steps_taken} time steps of {rr.dt:.4g} s to t = {last.time:.6g} s"
                  f" ({rr.stop_reason}); {len(rr.frames)} frames stored\n")
        if getattr(rr, "dt_note", ""):
            out.write(f"      note: {rr.dt_note}\n")
        if getattr(rr, "balance_note", ""):
            out.write(f"      note: {rr.balance_note}\n")
        out.write(f"      energies at the end: kinetic {last.kinetic.sum():.6e} J, potential {last.potential.sum():.6e} J, "
                  f"external work {last.work.sum():.6e} J, dissipated {last.dissipated.sum():.6e} J; "
                  f"balance T+U+D-W {bal:+.3e} J\n")
        if rr.Np and rr.particles_q.shape[1]:  # (rank 0's slab: particle 1 unless it owns none)
            q = rr.particles_q[-1, 0]
            out.write(f"      particle 1 (x = {rr.layout.xp[0]:g} m) q = ({q[0]:.6e} m, {q[1]:.6e} m, {q[2]:.6e} rad)\n")
    if results.parameters.get("model") == "wave" and results.complete:
        from mpdem_petsc.studies.waves import summary

        out.write(summary(results))


def _summary(results, elapsed, out):
    if getattr(results, "dynamic", False):
        return _summary_dynamic(results, elapsed, out)
    out.write(f"scene {results.scene}: {sum(len(r.steps) for r in results.runs)} load steps in {elapsed * 1e3:.1f} ms\n")
    for rr in results.runs:
        its = int(rr.iterations.sum())
        line = f"  [{rr.name}] SNES iterations {its}, final |R| {rr.residual[-1]:.2e}"
        if rr.Np:
            q = rr.head("particles_q")
            line += (f"; particle 1 (x = {rr.layout.xp[0]:g} m) q = ({q[0]:.6e} m, {q[1]:.6e} m, "
                     f"{q[2]:.6e} rad)")
        if rr.Ne:
            d = rr.head("fe_d")  # the first FE node: at the load only where the mesh starts at x = 0
            line += (f"; FE node 1 (x = {rr.layout.nodes[0]:g} m) d = ({d[0]:.6e} m, {d[1]:.6e} m, "
                     f"{d[2]:.6e} rad)")
        out.write(line + "\n")
        if rr.coupled:
            fde, ffe = rr.head("particles_f_de"), rr.head("particles_f_fe")
            out.write(
                f"      particle 1 force split: DE (1-q^)F_INT = ({fde[0]:.1f}, {fde[1]:.1f}) N, "
                f"projected FE = ({ffe[0]:.1f}, {ffe[1]:.1f}) N\n"
            )
