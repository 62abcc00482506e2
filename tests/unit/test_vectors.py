"""The per-tick vector checks (``hmpc_cli.vectors``) decide as numpy's reductions do."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.vectors import finite, max_abs_difference


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_finite_catches_every_non_finite_entry(bad):
    v = np.linspace(-3.0, 3.0, 12)
    assert finite(v)
    for i in range(v.size):
        w = v.copy()
        w[i] = bad
        assert not finite(w)


def test_the_largest_difference_is_numpys_exactly():
    rng = np.random.default_rng(0)
    for _ in range(100):
        a, b = rng.normal(size=6) * 10.0 ** rng.integers(-12, 6), rng.normal(size=6)
        assert max_abs_difference(a, b) == np.abs(a - b).max()
