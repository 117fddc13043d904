"""The tension distribution gives today what it gave before the speed work of issue #14.

tests/data/td_golden.npz was written by tests/data/make_td_golden.py on the implementation before that work: the
10 000 seeded reference problems (the same as test_td_reference's default set) with every method, cold and
warm-started, and a Table I trajectory at the 0.5 ms tick. Statuses must match exactly, tensions to 1e-9 N (the
speed-ups were made bit-identical; the tolerance only admits a different but equally exact operation order).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
sys.path.insert(0, str(DATA))

import make_td_golden as golden  # noqa: E402

TOL_N = 1e-9  # [N]


@pytest.fixture(scope="module")
def solved() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    P, Wt, ft = golden.problems()
    return golden.solve_all(P, Wt, ft)


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(DATA / "td_golden.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    "name", ["centroid", "enumeration", "closed_form", "centroid_warm_random", "trajectory_warm", "trajectory_cold"]
)
def test_results_match_the_stored_ones(name, solved, stored) -> None:
    status, T = solved[name]
    np.testing.assert_array_equal(status.astype(np.int8), stored[f"{name}/status"])
    rows = stored[f"{name}/rows"]
    old = stored[f"{name}/tensions"]
    new = T[rows]
    assert np.array_equal(np.isnan(new), np.isnan(old))
    ok = ~np.isnan(old)
    assert ok.any()
    assert np.max(np.abs(new[ok] - old[ok])) <= TOL_N


def test_the_stored_results_are_not_vacuous(stored) -> None:
    # feasible and infeasible problems both occur, and the trajectory is feasible throughout
    counts = np.bincount(stored["centroid/status"])
    assert counts[0] > 5000 and counts[2] > 1000
    assert np.all(stored["trajectory_warm/status"] == 0)
