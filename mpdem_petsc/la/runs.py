"""Fancy indexing by slices: a fixed index array split into its long contiguous runs (numpy
slices, no gather) and the rest (one fancy index), for work done every residual or time step
(issue 22, item 4).  The values are the same as ``a[idx]``; only the memory traffic differs."""

from __future__ import annotations

import numpy as np

__all__ = ["IndexRuns"]

#: a contiguous run of at least this many indices is taken as a slice
MIN_RUN = 96


class IndexRuns:
    """The positions ``idx`` (int array, any order) of an array as slices and a rest: item k of
    a gathered vector is a[idx[k]]."""

    def __init__(self, idx, min_run: int = MIN_RUN):
        idx = np.asarray(idx, dtype=np.int64)
        self.size = int(idx.size)
        self.slices = []  # (a0, a1, k0, k1): a[a0:a1] is items k0:k1
        rest = np.ones(idx.size, dtype=bool)
        if idx.size:
            brk = np.flatnonzero(np.diff(idx) != 1) + 1
            starts = np.concatenate([[0], brk])
            stops = np.concatenate([brk, [idx.size]])
            for k0, k1 in zip(starts.tolist(), stops.tolist()):
                if k1 - k0 >= min_run:
                    self.slices.append((int(idx[k0]), int(idx[k1 - 1]) + 1, k0, k1))
                    rest[k0:k1] = False
        self.rest_items = np.flatnonzero(rest)
        self.rest_idx = idx[rest]
        self.whole = len(self.slices) == 1 and not self.rest_idx.size and self.slices[0][2] == 0

    def get(self, a, out):
        """out[k] = a[idx[k]]."""
        for a0, a1, k0, k1 in self.slices:
            out[k0:k1] = a[a0:a1]
        if self.rest_idx.size:
            out[self.rest_items] = a[self.rest_idx]
        return out

    def set(self, a, values):
        """a[idx[k]] = values[k]."""
        for a0, a1, k0, k1 in self.slices:
            a[a0:a1] = values[k0:k1]
        if self.rest_idx.size:
            a[self.rest_idx] = values[self.rest_items]

    def fill(self, a, value: float):
        """a[idx] = value."""
        for a0, a1, _, _ in self.slices:
            a[a0:a1] = value
        if self.rest_idx.size:
            a[self.rest_idx] = value

    def add(self, a, values):
        """a[idx[k]] += values[k] (the indices distinct)."""
        for a0, a1, k0, k1 in self.slices:
            a[a0:a1] += values[k0:k1]
        if self.rest_idx.size:
            a[self.rest_idx] += values[self.rest_items]

    def multiply(self, a, factors, out):
        """out[idx[k]] = a[idx[k]] · factors[k]."""
        for a0, a1, k0, k1 in self.slices:
            np.multiply(a[a0:a1], factors[k0:k1], out=out[a0:a1])
        if self.rest_idx.size:
            out[self.rest_idx] = a[self.rest_idx] * factors[self.rest_items]
