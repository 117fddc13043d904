"""The fast path of cspr.distribute / TensionDistributor (checks in C) gives exactly what the validated path gives,
and falls back to it, with its errors, for anything it does not take."""

from __future__ import annotations

import cspr
import numpy as np
import pytest
from cspr import _core
from cspr.tension_distribution import new_warm_start

POSE = np.array([0.3, -0.2, 2.0, 0.05, -0.03, 0.1])  # [m, rad]


@pytest.fixture(scope="module")
def problem():
    robot = cspr.Robot.load("cogiro")
    return np.ascontiguousarray(robot.wrench_matrix(POSE)), np.ascontiguousarray(robot.static_wrench(POSE))


def test_fast_and_validated_paths_agree_bitwise(problem) -> None:
    W, f = problem
    fast = cspr.distribute(W, f, 100.0, 5000.0)
    assert _core.td_solve_fast(W, f, 100.0, 5000.0, 0, None) is not None  # this call did take the fast path
    slow = cspr.distribute(W.tolist(), f.tolist(), np.float64(100.0), np.full(8, 5000.0, dtype=np.float32))
    assert fast.status == slow.status == "ok"
    assert fast.tensions.tobytes() == slow.tensions.tobytes()
    assert fast.vertices.tobytes() == slow.vertices.tobytes()
    np.testing.assert_array_equal(fast.vertex_lines, slow.vertex_lines)
    assert fast.centroid.tobytes() == slow.centroid.tobytes()
    assert fast.area == slow.area and fast.margin_lambda == slow.margin_lambda
    # the physics: W t = f, bounds held
    assert np.max(np.abs(W @ fast.tensions - f)) <= 1e-9 * np.max(np.abs(f))
    assert np.all(fast.tensions >= 100.0) and np.all(fast.tensions <= 5000.0)
    assert fast.compute_ns > 0 and fast.n_vertices == len(fast.vertices) >= 3


def test_fast_path_refuses_what_it_does_not_check(problem) -> None:
    W, f = problem
    assert _core.td_solve_fast(W.T.copy(), f, 100.0, 5000.0, 0, None) is None  # shape (8, 6)
    assert _core.td_solve_fast(W[:, ::2], f, 100.0, 5000.0, 0, None) is None  # not contiguous
    assert _core.td_solve_fast(W.astype(np.float32), f, 100.0, 5000.0, 0, None) is None
    assert _core.td_solve_fast(W, f, True, 5000.0, 0, None) is None  # bool is not a bound
    assert _core.td_solve_fast(W, f, 100.0, np.full(7, 5000.0), 0, None) is None
    assert _core.td_solve_fast(W, f, 100.0, 5000.0, 9, None) is None
    assert _core.td_solve_fast(W, f, 100.0, 5000.0, 0, bytearray(3)) is None
    with pytest.raises(ValueError, match="t_min"):
        cspr.distribute(W, f, True, 5000.0)
    with pytest.raises(ValueError, match="method"):
        cspr.distribute(W, f, 100.0, 5000.0, method="simplex")
    with pytest.raises(ValueError, match="warm_start"):
        cspr.distribute(W, f, 100.0, 5000.0, warm_start=bytearray(3))


def test_result_is_read_only_and_stable(problem) -> None:
    r = cspr.distribute(*problem, 100.0, 5000.0)
    with pytest.raises(AttributeError):
        r.tensions = None  # type: ignore[misc]
    assert r.tensions is r.tensions  # decoded once
    t = r.tensions.copy()
    r.tensions[0] = -1.0  # a writable array, the caller's to change
    assert r.t_p.shape == (8,) and r.N.shape == (8, 2)
    assert np.max(np.abs(r.N.T @ r.N - np.eye(2))) < 1e-12
    assert t[0] > 0


def test_warm_start_buffers_and_distributor_agree(problem) -> None:
    W, f = problem
    warm = new_warm_start()
    a = cspr.distribute(W, f, 100.0, 5000.0, warm_start=warm)
    view = memoryview(bytearray(_core.WARM_START_SIZE))  # any writable buffer of the size works (slow path)
    b = cspr.distribute(W, f, 100.0, 5000.0, warm_start=view)
    assert bytes(view) == bytes(warm)
    assert a.tensions.tobytes() == b.tensions.tobytes()
    td = cspr.TensionDistributor(np.full(8, 100.0), np.full(8, 5000.0))
    first, second = td.solve(W, f), td.solve(W, f)
    assert not first.warm_started and second.warm_started
    assert second.tensions.tobytes() == a.tensions.tobytes()
    c = cspr.distribute(W, f, 100.0, 5000.0, warm_start=warm)
    assert c.warm_started and c.tensions.tobytes() == a.tensions.tobytes()


def test_core_judgements_stay_statuses(problem) -> None:
    W, f = problem
    Wn = W.copy()
    Wn[0, 0] = np.nan
    r = cspr.distribute(Wn, f, 100.0, 5000.0)
    assert r.status == "invalid_input" and r.tensions is None and r.centroid is None
    r = cspr.distribute(W, f, 5000.0, 100.0)
    assert r.status == "invalid_input"
    r = cspr.distribute(W, 50 * f, 100.0, 5000.0)
    assert r.status == "infeasible" and r.tensions is None
