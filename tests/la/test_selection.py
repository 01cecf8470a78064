"""`la.selection`: the k-th smallest by bisection on the floats' bit patterns, against a sort."""

import numpy as np

from mpdem_petsc.la.selection import kth_smallest, median


def test_kth_smallest_is_the_sorted_value_bit_for_bit():
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.standard_normal(200) * 1e-6, [-0.0, 0.0, 3e-300, -5e-310, 1e300], np.full(5, 2.5e-7)])
    s = np.sort(v)
    for k in list(range(0, v.size, 7)) + [v.size - 1]:
        assert kth_smallest(v, k) == s[k], k
    assert median(v) == np.median(v) and median(v[:-1]) == np.median(v[:-1]) and median(np.zeros(0)) is None
