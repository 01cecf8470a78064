"""The PETSc C library where petsc4py does not reach: every ctypes call of mpdem_petsc, and the
PETSc log events (``-log_view``) the modules time their phases with.

The library is opened once (`library`; the one cache of it).  Each wrapper names the PETSc
function it calls; a wrapper that cannot reach the library returns the documented fallback
(False, or PETSc's default) rather than failing, except where no fallback exists
(`seqaij_arrays`, `update_mpiaij`).
"""

from __future__ import annotations

import ctypes
import glob
import os
import re

import numpy as np
import petsc4py
from petsc4py import PETSc

__all__ = ["ALPHA2_LAYOUT_VERIFIED", "alpha2_params", "alpha2_acceleration", "alpha2_layout_refusal", "keep_step_history", "library", "logged", "petsc_message", "seqaij_arrays", "vec_to_all",
           "set_function_domain_error", "set_lag_jacobian", "set_velocity_verlet", "update_mpiaij"]

_LIBRARY: list = []  # [CDLL or None] once opened


def library():
    """The PETSc shared library petsc4py was built against (ctypes.CDLL), or None."""
    if not _LIBRARY:
        _LIBRARY.append(_open())
    return _LIBRARY[0]


def _open():
    pdir = petsc4py.get_config()["PETSC_DIR"]
    parch = petsc4py.get_config().get("PETSC_ARCH", "") or ""
    for pattern in (
        os.path.join(pdir, parch, "lib", "libpetsc.so*"),
        os.path.join(pdir, "lib", "libpetsc.so*"),
    ):
        for path in sorted(glob.glob(pattern), key=len, reverse=True):
            try:
                lib = ctypes.CDLL(path)
                getattr(lib, "SNESSetFunctionDomainError")
                return lib
            except (OSError, AttributeError):
                continue
    return None


def _pint():
    return ctypes.c_int64 if np.dtype(PETSc.IntType).itemsize == 8 else ctypes.c_int32


def _function(name: str, argtypes, restype=ctypes.c_int):
    """The C function ``name`` with its signature set, or None without the library."""
    lib = library()
    if lib is None:
        return None
    fn = getattr(lib, name)
    fn.argtypes, fn.restype = argtypes, restype
    return fn


def set_function_domain_error(snes: PETSc.SNES) -> bool:
    """SNESSetFunctionDomainError (not wrapped by petsc4py): the line search backtracks."""
    fn = _function("SNESSetFunctionDomainError", [ctypes.c_void_p])
    if fn is None:
        return False
    fn(ctypes.c_void_p(snes.handle))
    return True


def set_lag_jacobian(snes: PETSc.SNES, lag: int) -> bool:
    """SNESSetLagJacobian (not wrapped by petsc4py): -1 reuses the current Jacobian and its
    factorization at the next iteration, 1 computes one at every iteration.  False when the
    PETSc library cannot be reached from here (then nothing is reused)."""
    fn = _function("SNESSetLagJacobian", [ctypes.c_void_p, _pint()])
    if fn is None:
        return False
    return fn(snes.handle, int(lag)) == 0


def update_mpiaij(mat: PETSc.Mat, values: np.ndarray):
    """MatUpdateMPIAIJWithArray (not wrapped by petsc4py): new values of a matrix made by
    MatCreateMPIAIJWithArrays, in its CSR order."""
    fn = _function("MatUpdateMPIAIJWithArray", [ctypes.c_void_p, ctypes.c_void_p])
    v = np.ascontiguousarray(values, dtype=PETSc.ScalarType)
    if fn(mat.handle, v.ctypes.data):
        raise PETSc.Error(1)


def alpha2_params(ts: PETSc.TS) -> tuple[float, float, float, float]:
    """(α_m, α_f, γ, β) of a TSALPHA2 (TSAlpha2GetParams; petsc4py's getAlphaParams is
    TSALPHA's)."""
    fn = _function("TSAlpha2GetParams", [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_double)] * 4)
    if fn is None:  # PETSc's default: the trapezoidal rule
        return 0.5, 0.5, 0.5, 0.25
    vals = [ctypes.c_double() for _ in range(4)]
    if fn(ctypes.c_void_p(ts.handle), *(ctypes.byref(v) for v in vals)) != 0:
        raise RuntimeError("TSAlpha2GetParams failed")
    return tuple(float(v.value) for v in vals)


# TSALPHA2's private state (src/ts/impls/implicit/alpha/alpha2.c, struct TS_Alpha): four reals
# (stage_time, shift_V, shift_A, scale_F), the Vecs X0 Xa X1 V0 Va V1 A0 Aa A1 vec_dot, then the
# reals Alpha_m Alpha_f Gamma Beta.  The step starts with A0 = A1 (the last step's acceleration).
_ALPHA_A1, _ALPHA_PARAMS = 4 * 8 + 8 * 8, 4 * 8 + 10 * 8
#: the PETSc versions whose struct _p_TS and TS_Alpha were read against these offsets (the
#: headers and alpha2.c of 3.26.1, the version pyproject.toml pins); any other is refused
#: before a byte is read, whatever the checks below would say
ALPHA2_LAYOUT_VERIFIED = ((3, 26, 1),)


def alpha2_layout_refusal() -> str | None:
    """Why TSALPHA2's private state cannot be read here (another PETSc version than
    `ALPHA2_LAYOUT_VERIFIED`, a PetscReal that is not a double, a complex PetscScalar, no
    library), or None."""
    ver = tuple(PETSc.Sys.getVersion())
    if ver not in ALPHA2_LAYOUT_VERIFIED:
        return ("PETSc %s: TSALPHA2's private state is read at offsets verified for PETSc %s only"
                % (".".join(map(str, ver)), ", ".join(".".join(map(str, v)) for v in ALPHA2_LAYOUT_VERIFIED)))
    if np.dtype(PETSc.RealType) != np.float64 or np.dtype(PETSc.ScalarType) != np.float64:
        return "a PETSc whose PetscReal/PetscScalar is not a real double: TSALPHA2's private state is not read"
    if library() is None:
        return "the PETSc library cannot be opened from here (ctypes): TSALPHA2's private state is not read"
    return None


def _ts_data_offset(ts: PETSc.TS) -> int:
    """The offset of ``data`` (the type's private struct) in struct _p_TS (petsc/private/tsimpl.h):
    found from ``snes``, the first field equal to the TS's SNES handle, followed by usessnes
    (PetscBool: a C bool, one byte), eight PetscInt counters and setupcalled (PetscBool)."""
    why = alpha2_layout_refusal()
    if why is not None:
        raise RuntimeError(why)
    snes = ts.getSNES().handle
    words = (ctypes.c_uint64 * 1024).from_address(ts.handle)
    at = next((i for i in range(1024) if words[i] == snes), None)
    if at is None:
        raise RuntimeError("the SNES of the TS is not found in struct _p_TS")
    pint = np.dtype(PETSc.IntType).itemsize
    off = 8 * at + 8 + pint + 8 * pint + 1  # (usessnes padded to a PetscInt, setupcalled)
    return (off + 7) // 8 * 8


def _alpha2_data(ts: PETSc.TS) -> tuple[int, int]:
    """(address of the TS_Alpha struct, offset of ``data`` in _p_TS), checked: the struct's four
    parameters must be those TSAlpha2GetParams returns, else RuntimeError (another layout)."""
    if ts.getType() != "alpha2":
        raise RuntimeError(f"the TS is {ts.getType()}, not alpha2")
    off = _ts_data_offset(ts)
    data = ctypes.c_void_p.from_address(ts.handle + off).value
    if not data:
        raise RuntimeError("the TS has no type data")
    params = tuple((ctypes.c_double * 4).from_address(data + _ALPHA_PARAMS))
    if params != alpha2_params(ts):
        raise RuntimeError("TSALPHA2's private struct has another layout in this PETSc")
    return data, off


def _vec_copy(src: int, dst: int) -> None:
    fn = _function("VecCopy", [ctypes.c_void_p, ctypes.c_void_p])
    if fn is None or fn(ctypes.c_void_p(src), ctypes.c_void_p(dst)) != 0:
        raise RuntimeError("VecCopy failed")


def alpha2_acceleration(ts: PETSc.TS, vec: PETSc.Vec, restore: bool = False) -> None:
    """The acceleration a TSALPHA2 carries from one step to the next (its A1, which the next
    step takes as A0; not reachable through petsc4py): copied into ``vec``, or with ``restore``
    from ``vec`` into the TS (after TSSetUp: the checkpoint's restart, `keep_step_history`).
    RuntimeError, before any byte is read or written, on a PETSc other than
    `ALPHA2_LAYOUT_VERIFIED` or a struct whose parameters are not TSAlpha2GetParams'."""
    data, _ = _alpha2_data(ts)
    a1 = ctypes.c_void_p.from_address(data + _ALPHA_A1).value
    if not a1:
        raise RuntimeError("TSALPHA2 is not set up")
    if restore:
        _vec_copy(vec.handle, a1)
    else:
        _vec_copy(a1, vec.handle)


def keep_step_history(ts: PETSc.TS) -> None:
    """ts->steprestart = PETSC_FALSE: the next step continues from the TS's state (TSALPHA2 then
    takes its A0 from A1) instead of restarting the method (TSALPHA2's two backward-Euler
    half steps for a new A0).  TSSolve sets the flag at its start; a checkpoint's restart clears
    it in the first step's pre-step.  _p_TS after ``data``: ctx (a pointer), steprollback,
    steprestart, stepresize (C bools), steps (PetscInt), ptime, time_step (PetscReal).  The
    write is refused (RuntimeError) unless, read at these offsets, steprollback and stepresize
    are false, steprestart true (as TSSolve leaves it before the first step) and steps, ptime,
    time_step are TSGetStepNumber's, TSGetTime's and TSGetTimeStep's."""
    _, off = _alpha2_data(ts)
    base = ts.handle + off + 16
    flags = (ctypes.c_uint8 * 3).from_address(base)
    pint = _pint()
    at = (3 + ctypes.sizeof(pint) - 1) // ctypes.sizeof(pint) * ctypes.sizeof(pint)
    steps = pint.from_address(base + at).value
    at = (at + ctypes.sizeof(pint) + 7) // 8 * 8
    ptime, time_step = tuple((ctypes.c_double * 2).from_address(base + at))
    if (tuple(flags) != (0, 1, 0) or steps != ts.getStepNumber() or ptime != ts.getTime()
            or time_step != ts.getTimeStep()):
        raise RuntimeError("struct _p_TS has another layout in this PETSc (steprestart not where it was verified)")
    flags[1] = 0


def set_velocity_verlet(ts: PETSc.TS) -> None:
    """TSBasicSymplecticSetType(ts, "2") (not wrapped by petsc4py); -ts_basicsymplectic_type wins."""
    fn = _function("TSBasicSymplecticSetType", [ctypes.c_void_p, ctypes.c_char_p])
    if fn is not None:
        fn(ctypes.c_void_p(ts.handle), b"2")


def seqaij_arrays(mat: PETSc.Mat, nnz: int | None):
    """Numpy views of (i, j, a) of a SeqAIJ (MatSeqAIJGetCSRAndMemType; ``nnz`` entries of j and
    a; i[n] when None), valid while the matrix lives and is not preallocated again."""
    if PETSc.ScalarType is not np.float64:
        raise TypeError("seqaij: a real double-precision PETSc is needed")
    pint = ctypes.POINTER(_pint())
    fn = _function("MatSeqAIJGetCSRAndMemType", [ctypes.c_void_p, ctypes.POINTER(pint), ctypes.POINTER(pint),
                                                 ctypes.POINTER(ctypes.POINTER(ctypes.c_double)), ctypes.c_void_p])
    if fn is None:
        raise RuntimeError("the PETSc library cannot be opened with ctypes")
    pi, pj, pa = pint(), pint(), ctypes.POINTER(ctypes.c_double)()
    err = fn(ctypes.c_void_p(mat.handle), ctypes.byref(pi), ctypes.byref(pj), ctypes.byref(pa), None)
    if err:
        raise PETSc.Error(err)
    n = mat.getSize()[0]
    ia = np.ctypeslib.as_array(pi, shape=(n + 1,))
    nnz = int(ia[n]) if nnz is None else int(nnz)
    if nnz == 0:
        return ia, np.zeros(0, dtype=PETSc.IntType), np.zeros(0)
    return ia, np.ctypeslib.as_array(pj, shape=(nnz,)), np.ctypeslib.as_array(pa, shape=(nnz,))


def vec_to_all(X: PETSc.Vec) -> np.ndarray:
    """The whole of a Vec on every rank, a numpy copy (a `VecScatterCreateToAll` on more than
    one rank).  Global length on every rank: only for the code not yet per rank."""
    if X.getComm().getSize() == 1:
        return X.getArray(readonly=True).copy()
    sc, full = PETSc.Scatter.toAll(X)
    sc.scatter(X, full, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
    out = full.getArray().copy()
    sc.destroy()
    full.destroy()
    return out


def petsc_message(exc) -> str:
    """The last line of PETSc's own message of a PETSc.Error (not its traceback)."""
    lines = [ln.split("] ", 1)[-1].strip() for ln in str(exc).splitlines()[1:]]
    lines = [ln for ln in lines if ln and not re.match(r"^\w+\(\) at \S+:\d+$", ln)]
    return lines[-1] if lines else f"PETSc error code {getattr(exc, 'ierr', '?')}"


class logged:
    """Context manager: a PETSc log event around a block (shows in -log_view and in
    `PETSc.Log.Event(name).getPerfInfo()`, which the benchmarks read)."""

    _events: dict = {}

    def __init__(self, name: str):
        ev = self._events.get(name)
        if ev is None:
            ev = self._events[name] = PETSc.Log.Event(name)
        self.event = ev

    def __enter__(self):
        self.event.begin()
        return self

    def __exit__(self, *exc):
        self.event.end()
        return False
