"""The fold repair's Chebyshev centres: the exact small-LP solver against HiGHS."""

from __future__ import annotations

import numpy as np
import pytest

from core.param._chebyshev import MAX_ENUMERATED, _linprog_centre, chebyshev_centre


def _ring(rng, m, flip_some):
    """Half-planes of a star-shaped ring around a random centre (some reversed: the
    kernel may be empty), and a box centre near it."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    centre = rng.normal(size=2) * 3
    pts = centre + rng.uniform(0.05, 2) * np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.5, 1.5, (m, 1))
    e = np.roll(pts, -1, 0) - pts
    n = np.column_stack([-e[:, 1], e[:, 0]])
    if flip_some:
        n[rng.random(m) < 0.3] *= -1
    return n, (n * pts).sum(1), centre + rng.normal(size=2) * 0.5


@pytest.mark.parametrize("with_line", [False, True])
def test_matches_highs_on_random_rings(with_line):
    rng = np.random.default_rng(7)
    span = 1.5
    for trial in range(300):
        n, c, p = _ring(rng, int(rng.integers(3, 14)), trial % 3 == 0)
        line = None
        if with_line:
            a = np.array([1.0, 0.0]) if trial % 2 else np.array([0.0, -1.0])
            line = (a, float(a @ (p + rng.normal(size=2) * (0.3 if trial % 5 else 3.0))))
        x_ref, r_ref = _linprog_centre(n, c, p, span, line)
        x, r = chebyshev_centre(n, c, p, span, line)
        assert (x is None) == (x_ref is None)
        if x is None:
            continue
        assert r == pytest.approx(r_ref, abs=1e-9)
        # the point found is feasible with its radius (it may differ from HiGHS' on ties)
        nn = np.linalg.norm(n, axis=1)
        assert (n @ x - nn * r >= c - 1e-8).all()
        assert (np.abs(x - p) <= span + 1e-9).all()
        if line is not None:
            assert line[0] @ x == pytest.approx(line[1], abs=1e-9)


def test_many_constraints_go_to_the_general_solver():
    rng = np.random.default_rng(3)
    n, c, p = _ring(rng, MAX_ENUMERATED + 5, False)
    x, r = chebyshev_centre(n, c, p, 1.5)
    x_ref, r_ref = _linprog_centre(n, c, p, 1.5, None)
    assert r == pytest.approx(r_ref, abs=1e-9)
    np.testing.assert_allclose(x, x_ref, atol=1e-7)
