"""PETSc options of a run: where each came from, checked before the set-up and after the run.

An option reaches PETSc from the environment (``PETSC_OPTIONS``), a scene file's ``[petsc]``
section, the command line (it wins), or a Python dict (`Simulation(petsc=...)`, under the
simulation's own prefix).  Three checks, as in any PETSc code but earlier and louder:

* **before the set-up, names** (`unknown_names`): an option that is neither a scene parameter
  nor shaped like a PETSc option (no PETSc object or global word in it, e.g. ``-elemnts``) is
  refused at once, with the closest scene parameter as a hint;
* **before the set-up, values** (`check_values`): every ``*snes_type``, ``*ksp_type``,
  ``*pc_type``, ``*snes_linesearch_type`` (any prefix, ``sub_`` and ``redundant_`` too) is
  set on a throwaway object, so PETSc's own registry decides, and the solver objects of the
  run are configured once from the options database on throwaway copies (no matrix, no
  set-up), so an unreadable number or enum value is found in microseconds instead of after
  a set-up that takes 37 s at 10⁶ particles;
* **after the run, use** (`unused`): an option PETSc never queried (``-log_veiw``,
  ``-snes_converged_reasonn``, ``-sub_pc_typo``) is reported from PETSc's own record
  (``PetscOptionsUsed``, the mechanism of ``-options_left``), so options read late (viewers
  at the end of a solve, ``-mat_mumps_icntl_7`` at the factorization) are judged when they
  have been read.

`record` gives every option with its value, its source and whether PETSc used it; it goes
into the results file's ``parameters`` (``petsc_options``) and ``-print_scene``.
"""

from __future__ import annotations

import difflib
import os
import re
import shlex

from petsc4py import PETSc

from mpdem_petsc.errors import PetscOptionError
from mpdem_petsc.la.defaults import configure_direct, default_snes
from mpdem_petsc.la.petsc import petsc_message

__all__ = ["looks_like_petsc", "is_object_option", "unknown_names", "option_value", "check_values",
           "translate", "stray_arguments", "stray_message", "assignment_message", "assignment_words",
           "environment_words", "renamed_from", "sources", "record", "unused", "CLI_FLAGS",
           "ERR_UNKNOWN_TYPE", "ERR_MISSING_FACTOR", "ERR_ARG_WRONG", "ERR_ARG_OUTOFRANGE", "ERR_USER_INPUT",
           "BAD_VALUE_CODES", "FINALIZE_ONLY"]

#: options the driver itself reads (never passed on as PETSc options)
CLI_FLAGS = ("scene", "scene_file", "print_scene", "xdmf", "help")

#: first words of PETSc's global options (PetscInitialize / PetscFinalize, system, viewers)
_GLOBAL_FIRST = {
    "help", "version", "info", "log", "malloc", "options", "on", "start", "stop", "debugger",
    "fp", "no", "objects", "memory", "check", "checkstack", "checkfunctionlist", "nox", "display",
    "skip", "history", "use", "mpi", "viewer", "draw", "device", "petsc", "citations", "sys",
    "omp", "python", "saws", "random", "bag", "vecscatter", "x", "timer", "compare", "matlab",
    "stack", "error", "signal", "options_left", "mat", "vec", "is", "sf", "dm", "da", "ts", "tao",
}
#: PETSc object words: a prefixed option (``proj_ksp_type``, ``sub_pc_type``) has one of them
_OBJECT_WORDS = {
    "snes", "ksp", "pc", "mat", "vec", "ts", "tao", "dm", "da", "is", "sf", "ao", "pf", "viewer",
    "draw", "petscpartitioner", "partitioner", "characteristic", "linesearch", "tsadapt",
}

#: PETSc's error codes that mean "this option value is not a PETSc value"
ERR_UNKNOWN_TYPE = 86  # PETSC_ERR_ARG_UNKNOWN_TYPE
ERR_MISSING_FACTOR = 92  # PETSC_ERR_MISSING_FACTOR (-pc_factor_mat_solver_type)
ERR_ARG_WRONG = 62
ERR_ARG_OUTOFRANGE = 63
ERR_USER_INPUT = 95
BAD_VALUE_CODES = (ERR_UNKNOWN_TYPE, ERR_MISSING_FACTOR, ERR_ARG_WRONG, ERR_ARG_OUTOFRANGE, ERR_USER_INPUT)


def looks_like_petsc(name: str) -> bool:
    """Could ``name`` (no leading dash) be a PETSc option?  Global options start with one of
    PETSc's global words; object options (with any prefix) contain an object word."""
    toks = name.lower().split("_")
    return toks[0] in _GLOBAL_FIRST or any(t in _OBJECT_WORDS for t in toks)


def is_object_option(name: str) -> bool:
    """Is ``name`` (no leading dash, no prefix to strip) an option of a PETSc object (it has an
    object word: ``snes_rtol``, ``sub_pc_type``), not a global one (``log_view``)?  These are
    the options a run of a multi-run scene inherits (`static.solver.RunOptions`)."""
    return any(t in _OBJECT_WORDS for t in name.lower().split("_"))


def unknown_names(names, params_allowed) -> str | None:
    """The error message for the names that are neither scene parameters nor PETSc-shaped,
    or None.  ``params_allowed`` are the scene's parameters (for the did-you-mean hint)."""
    for n in sorted(names):  # -name=value from any source (command line, PETSC_OPTIONS, file)
        msg = assignment_message(n, params_allowed)
        if msg:
            return msg
    bad = sorted(n for n in names if n not in CLI_FLAGS and n not in params_allowed
                 and (n.startswith("-") or not looks_like_petsc(n)))
    if not bad:
        return None
    hints = []
    for n in bad:
        close = difflib.get_close_matches(n, list(params_allowed) + list(CLI_FLAGS), n=1, cutoff=0.6)
        if close:
            hints.append(f"-{n}: did you mean -{close[0]}?")
    msg = "unknown option(s) " + ", ".join("-" + n for n in bad) + ": neither a parameter of the scene (see -help) nor a PETSc option"
    if hints:
        msg += " (" + "; ".join(hints) + ")"
    return msg


def option_value(v) -> str:
    """A Python value as a PETSc option value: True/None → flag, False → "false"."""
    if v is True or v is None:
        return ""
    if v is False:
        return "false"
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v)
    return str(v)


# ---------------------------------------------------------------------- values, before the set-up
def _type_kinds():

    def names(cls):
        return sorted({v for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, str)})

    def probe(cls, set_type):
        """A check that builds a throwaway ``cls`` object and gives it the type (PETSc decides)."""

        def check(v):
            o = cls().create(comm=PETSc.COMM_SELF)
            try:
                set_type(o, v)
            finally:
                o.destroy()

        return check

    snes = probe(PETSc.SNES, lambda o, v: o.setType(v))
    linesearch = probe(PETSc.SNES, lambda o, v: o.getLineSearch().setType(v))
    ksp = probe(PETSc.KSP, lambda o, v: o.setType(v))
    pc = probe(PETSc.PC, lambda o, v: o.setType(v))

    def _tiny(prefix="mpdem_probe_"):
        m = PETSc.Mat().createAIJ([1, 1], nnz=1, comm=PETSc.COMM_SELF)
        m.setOptionsPrefix(prefix)  # no -mat_view or other matrix option reaches the probe
        m.setValue(0, 0, 1.0)
        m.assemble()
        return m

    def ordering(v):
        m = _tiny()
        try:
            for o in m.getOrdering(v):
                o.destroy()
        finally:
            m.destroy()

    def solver_type(v):
        m, o = _tiny(), PETSc.PC().create(comm=PETSc.COMM_SELF)
        try:
            o.setOptionsPrefix("mpdem_probe_")
            o.setType("lu")
            o.setOperators(m)
            o.setFactorSolverType(v)
            o.setUp()
        finally:
            o.destroy()
            m.destroy()

    solvers = [v for v in names(PETSc.Mat.SolverType) if v == "petsc" or PETSc.Sys.hasExternalPackage(v)]
    # longest suffix first: snes_linesearch_type before snes_type
    return [
        ("snes_linesearch_type", "SNES line search type", linesearch, names(PETSc.SNESLineSearch.Type)),
        ("snes_type", "SNES type", snes, names(PETSc.SNES.Type)),
        ("ksp_type", "KSP type", ksp, names(PETSc.KSP.Type)),
        ("pc_factor_mat_ordering_type", "matrix ordering", ordering, names(PETSc.Mat.OrderingType)),
        ("pc_factor_mat_solver_type", "factorization package", solver_type, solvers),
        ("pc_type", "PC type", pc, names(PETSc.PC.Type)),
    ]


def _type_error(name, value, source):

    for suffix, what, probe, allowed in _type_kinds():
        if name == suffix or name.endswith("_" + suffix):
            try:
                probe(value)
            except PETSc.Error as exc:
                why = f" (PETSc: {petsc_message(exc)})" if what == "factorization package" else ""
                return (f"option -{name} {value}{source}: unknown {what} {value!r}; "
                        f"allowed: {', '.join(allowed)}{why}")
            return None
    return None


def _dry_configure(prefix, linear):
    """Configure throwaway copies of the run's solver objects from the options database: the
    SNES with its KSP, PC and line search, and the projection's KSP (no matrix, no set-up)."""

    snes = default_snes(PETSc.COMM_WORLD, prefix, linear)
    proj = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    try:
        configure_direct(proj, "projection")
        proj.setOptionsPrefix(prefix + "proj_")
        snes.setFromOptions()
        proj.setFromOptions()
    finally:
        snes.destroy()
        proj.destroy()


def check_values(prefix="", linear=False, sources=None) -> None:
    """Raise `PetscOptionError` (one line naming the option) for an option value PETSc cannot
    use.  ``sources`` maps names to a " (from ...)" suffix for the message."""

    opts = PETSc.Options()
    sources = sources or {}
    names = [k for k in opts.getAll() if k.startswith(prefix)]
    for name in names:
        value = opts.getAll().get(name) or ""
        msg = _type_error(name, value, sources.get(name, ""))
        if msg:
            raise PetscOptionError(msg)
    try:
        _dry_configure(prefix, linear)
        return
    except PETSc.Error as exc:  # throwaway objects: only an option value can fail here
        first = exc
    # which option is it: the one whose removal lets the configuration through
    saved = opts.getAll()
    for name in names:
        val = saved[name]
        opts.delValue(name)
        try:
            _dry_configure(prefix, linear)
            ok = True
        except PETSc.Error:
            ok = False
        finally:
            opts.setValue(name, "" if val is None else val)
        if ok:
            raise PetscOptionError(
                f"option -{name} {val or ''}{sources.get(name, '')}: PETSc cannot use this value "
                f"({petsc_message(first)})"
            ) from None
    raise PetscOptionError(f"PETSc options: {petsc_message(first)}") from None


def translate(exc) -> PetscOptionError | None:
    """A `PetscOptionError` for a PETSc.Error raised by an option value PETSc read late (at a
    PC's set-up, e.g. an inner solver's type), or None when it is another kind of error."""
    msg = petsc_message(exc)
    if getattr(exc, "ierr", None) not in (ERR_UNKNOWN_TYPE, ERR_MISSING_FACTOR) and not re.search(
            r"[Uu]nknown (or unregistered )?type|Unknown option", msg):
        return None
    return PetscOptionError(f"PETSc option value refused: {petsc_message(exc)}")


# ---------------------------------------------------------------------- sources and use
def stray_arguments(tokens) -> list[str]:
    """The command-line words that are neither an option (``-name``) nor the one value that
    may follow it, as PETSc reads them: ``-scene fig9 foo`` → ["foo"], ``fig12`` → ["fig12"]
    (PETSc would ignore them silently).  A double-dash word (``--scene``, ``--Fx``, ``--``)
    is stray too: PETSc options take one dash, and no scene parameter or PETSc option
    reads ``--scene`` (`stray_message` gives the hint)."""
    tokens = list(tokens)
    return [tokens[i] for i in _stray_positions(tokens)]


def _stray_positions(tokens) -> list[int]:
    stray, value_ok = [], False
    for i, t in enumerate(tokens):
        if t.startswith("--") and not _is_number(t):
            stray.append(i)
            value_ok = True  # (its value is not another stray word: one message is enough)
        elif t.startswith("-") and len(t) > 1 and not _is_number(t):
            value_ok = True
        elif value_ok:
            value_ok = False
        else:
            stray.append(i)
    return stray


def _spelled(name, known):
    """``name`` if it is known, else the nearest of ``known``, else None."""
    if name in known:
        return name
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return close[0] if close else None


def stray_message(word, known=(), tokens=(), lists=(), scenes=()) -> str:
    """The one line for a stray command-line word (`stray_arguments`); ``known`` are the
    names a hint may point to (scene parameters, the driver's flags); ``tokens`` the command
    line and ``lists`` the parameters of several comma-separated values (``-qhat 0 0 0.9``
    gives "did you mean -qhat 0,0,0.9?"); a word in ``scenes`` gets "did you mean -scene
    fig12?"."""
    known = tuple(known) + CLI_FLAGS
    tokens = list(tokens)
    at = [i for i in _stray_positions(tokens) if tokens[i] == word]
    if at and not word.startswith("--"):
        i = at[0]
        k = i - 1
        while k >= 0 and not (tokens[k].startswith("-") and len(tokens[k]) > 1 and not _is_number(tokens[k])):
            k -= 1
        if k >= 0 and tokens[k][1:] in lists:
            vals = tokens[k + 1:i + 1]
            while i + 1 < len(tokens) and _is_number(tokens[i + 1]):
                i += 1
                vals.append(tokens[i])
            return (f"argument {word!r} is neither an option nor an option's value: {tokens[k]} takes its "
                    f"values as one comma-separated word (did you mean {tokens[k]} {','.join(vals)}?)")
    if word.startswith("--"):
        name, eq, value = word[2:].partition("=")
        near = _spelled(name, known) or (name if name and looks_like_petsc(name) else None)
        if near:
            hint = f"did you mean -{near}{' ' + value if eq else ''}?"
        else:
            hint = "options start with one '-' (see -help)"
        return f"argument {word!r} is not an option: options take one dash, not two ({hint})"
    if word in scenes:
        return (f"argument {word!r} is neither an option nor an option's value (did you mean -scene {word}?)")
    return (f"argument {word!r} is neither an option nor an option's value (options start "
            f"with '-', one value each: e.g. -scene fig12)")


def assignment_message(name, known=()) -> str | None:
    """The one line for an option written ``-name=value`` (PETSc reads it as one option named
    ``name=value`` that nothing reads), or None.  ``name`` has no leading dash."""
    if "=" not in name:
        return None
    key, _, value = name.partition("=")
    key = key.lstrip("-")
    near = _spelled(key, tuple(known) + CLI_FLAGS) or (key if looks_like_petsc(key) else None)
    hint = f"did you mean -{near} {value}?" if near else "write -name value"
    return f"option -{name}: an option and its value are two words, not name=value ({hint})"


def assignment_words(tokens) -> list[str]:
    """The command-line options written ``-name=value`` (no leading dash in the result)."""
    return [t[1:] for t in tokens if t.startswith("-") and not t.startswith("--") and "=" in t
            and not _is_number(t)]


def environment_words() -> list[str]:
    """The words of ``PETSC_OPTIONS`` as PETSc splits them (a double-dash word there is
    stored under a name no lookup finds: ``--scene beam`` was ignored as on the command line)."""
    try:
        return shlex.split(os.environ.get("PETSC_OPTIONS", ""))
    except ValueError:
        return []


def _is_number(t) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _token_values(tokens) -> dict[str, str]:
    """Option name → value ("" for a flag) of a command line's words, as PETSc pairs them."""
    out, name = {}, None
    for t in tokens:
        if t.startswith("-") and len(t) > 1 and not _is_number(t):
            name = t[1:]
            out[name] = ""
        elif name is not None:
            out[name], name = t, None
    return out


def _object_word(name: str) -> str:
    return name.split("_", 1)[0]


def renamed_from(name, value, gone) -> tuple[str, str] | None:
    """(old name, its source) when option ``name`` = ``value`` is a deprecated option's new
    name that PETSc put in the database in place of the old one while configuring an object
    (``-ts_dt`` becomes ``-ts_time_step`` in TSSetFromOptions: PetscOptionsDeprecated sets
    the new name and clears the old).  ``gone``: old name → (value, source) of the given
    options no longer in the database.  Same object word and same value identify it."""
    for old, (val, src) in gone.items():
        if old != name and _object_word(old) == _object_word(name) and (val or "") == (value or ""):
            return old, src
    return None


def sources(argv=(), scene_petsc=None, defaults=(), prefix="", argument=None, restored=()) -> dict[str, str]:
    """Name → source of every option in the database under ``prefix`` (not the driver's
    own flags): "command line", "environment PETSC_OPTIONS", "scene file", "argument"
    (a `Simulation`'s ``petsc`` dict), "mpdem_petsc default", "checkpoint" (``restored``: the
    options a restart took from its checkpoint), else "PETSc options file"
    (``-options_file``, ``.petscrc``).  A deprecated option that PETSc renamed in the
    database keeps its source: "command line (as -ts_dt)" for -ts_time_step."""

    cmd_vals = _token_values(argv)
    cmd = set(cmd_vals)
    try:
        env_vals = _token_values(shlex.split(os.environ.get("PETSC_OPTIONS", "")))
    except ValueError:
        env_vals = {}
    env = set(env_vals)
    scene_petsc = scene_petsc or {}
    argument = argument or {}
    allv = PETSc.Options().getAll()
    gone = {}
    if not prefix:
        for vals, src in ((scene_petsc, "scene file"), (env_vals, "environment PETSC_OPTIONS"),
                          (cmd_vals, "command line")):  # (later wins, as in the database)
            gone.update({k: (str(v), src) for k, v in vals.items() if k not in allv})
    out = {}
    for name in allv:
        if not name.startswith(prefix):
            continue
        short = name[len(prefix):]
        if not prefix and short in CLI_FLAGS:
            continue
        if prefix and short in argument:
            src = "argument"
        elif not prefix and name in cmd:
            src = "command line"
        elif not prefix and name in env:
            src = "environment PETSC_OPTIONS"
        elif short in scene_petsc:
            src = "scene file"
        elif name in defaults:
            src = "mpdem_petsc default"
        elif name in restored:
            src = "checkpoint"
        else:
            old = renamed_from(name, allv[name], gone)
            src = f"{old[1]} (as -{old[0]})" if old else "PETSc options file"
        out[name] = src
    return out


def record(srcs: dict[str, str], prefix="") -> dict[str, dict]:
    """Name (without ``prefix``) → {value, source, used} for the results file.  A given
    option that PETSc renamed (a deprecated name, `renamed_from`) is recorded under its new
    name with its own source, "argument (as -ts_dt)"."""

    opts = PETSc.Options()
    allv = opts.getAll()
    srcs = dict(srcs)
    gone = {n[len(prefix):]: (None, src) for n, src in srcs.items()
            if n not in allv and n.startswith(prefix) and src != "mpdem_petsc default"}
    if gone:
        for name, value in allv.items():
            if not name.startswith(prefix) or name in srcs:
                continue
            short = name[len(prefix):]
            for old, (_, src) in gone.items():
                if old != short and _object_word(old) == _object_word(short):
                    srcs[name] = src if "(as -" in src else f"{src} (as -{old})"
                    break
    return {
        name[len(prefix):]: {"value": allv.get(name) or "", "source": src, "used": bool(opts.used(name))}
        for name, src in srcs.items() if name in allv
    }


#: read by PETSc only at PetscFinalize, after any check can run (PetscFinalize's options,
#: minus those PetscInitialize reads too; by experiment, -log_view, -malloc_dump,
#: -objects_dump, -memory_view are read at PetscInitialize and show as used)
FINALIZE_ONLY = ("options_left", "options_view", "citations", "nox", "nox_warning", "get_total_flops",
                 "mpidump", "x_virtual", "stack_view")


def unused(srcs: dict[str, str]) -> list[str]:
    """Names of the user's options in ``srcs`` that PETSc has not read (PetscOptionsUsed);
    this application's own defaults are not the user's (a PC they replace never reads them), nor
    are the options a restart took from its checkpoint (a restart solves no preload)."""

    opts = PETSc.Options()
    return sorted(n for n, src in srcs.items()
                  if src not in ("mpdem_petsc default", "checkpoint") and n not in FINALIZE_ONLY and not opts.used(n))
