"""Order statistics of values spread over the ranks, without gathering them.

`median` finds the k-th smallest of all ranks' values by bisection on the values' bit patterns
(a float64 maps to an int64 key whose order is the floats' order), one allreduce of a count per
halving: at most 64, whatever the number of values (docs/design/per-rank.md §2: a distributed
selection instead of an allgather of every δn).  The result is one of the values exactly, so
the median is `numpy.median`'s: the middle value, or the mean of the two middle values.
"""

from __future__ import annotations

import numpy as np

__all__ = ["median", "kth_smallest"]

_SIGN = np.int64(0x7FFFFFFFFFFFFFFF)


def _keys(values) -> np.ndarray:
    """int64 keys in the order of the float64 values (negative floats' magnitude bits flipped)."""
    k = np.ascontiguousarray(values, dtype=np.float64).view(np.int64)
    return np.where(k < 0, k ^ _SIGN, k)


def _value(key: int) -> float:
    k = np.int64(key)
    k = k ^ _SIGN if k < 0 else k
    return float(np.array([k], dtype=np.int64).view(np.float64)[0])


def _allreduce(comm, v, op):
    return comm.allreduce(v, op=op) if comm is not None else v


def kth_smallest(values, k: int, comm=None) -> float:
    """The k-th smallest (0-based) of every rank's ``values`` (mpi4py ``comm``; None: this
    process alone).  Collective; the values must not be NaN."""
    from mpi4py import MPI

    keys = _keys(values)
    lo = _allreduce(comm, int(keys.min()) if keys.size else 2**63 - 1, MPI.MIN)
    hi = _allreduce(comm, int(keys.max()) if keys.size else -(2**63), MPI.MAX)
    while lo < hi:  # the smallest key t with #{key <= t} > k
        mid = lo + (hi - lo) // 2
        if _allreduce(comm, int(np.count_nonzero(keys <= mid)), MPI.SUM) > k:
            hi = mid
        else:
            lo = mid + 1
    return _value(lo)


def median(values, comm=None) -> float | None:
    """`numpy.median` of every rank's ``values`` (None when there are none), collective."""
    from mpi4py import MPI

    values = np.asarray(values, dtype=float)
    n = _allreduce(comm, int(values.size), MPI.SUM)
    if n == 0:
        return None
    if comm is None:
        return float(np.median(values))
    a = kth_smallest(values, (n - 1) // 2, comm)
    if n % 2:
        return a
    return float(np.mean([a, kth_smallest(values, n // 2, comm)]))
