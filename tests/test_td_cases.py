"""Tension distribution: regression cases, constructed degenerate polygons, bad inputs, other cable counts.

Degenerate polygons are built with a synthetic W (6 x 8) whose nullspace is a chosen N_d (td_reference.
synthetic_problem): the solutions of W t = f = W t0 are t0 + N_d mu, so the polygon is designed in mu coordinates
and the expected answer is t0 + N_d mu_c (centroids follow affine maps, whatever basis cspr picks).
With the scalar bounds [100, 5000] N, cable k's tension is t0_k + n_k . mu.
"""

from __future__ import annotations

import math

import cspr
import numpy as np
import pytest
import td_reference as ref
from cspr.tension_distribution import METHODS
from scipy.linalg import null_space

T_MIN, T_MAX = 100.0, 5000.0
SPAN = T_MAX - T_MIN  # 4900
TOL = 1e-6 * T_MAX
METHODS_POLY = ("centroid", "enumeration")


def assert_admissible(r, W, f, lo=T_MIN, hi=T_MAX, rel=1e-9) -> None:
    assert r.ok, (r.status, r.message)
    t = r.tensions
    lo = np.broadcast_to(lo, t.shape)
    hi = np.broadcast_to(hi, t.shape)
    assert np.all(t >= lo) and np.all(t <= hi), f"bounds must hold exactly: {t}"
    assert ref.residual_ok(W, f, t, rel), np.abs(W @ t - f).max()


def assert_vertices_on_lines(r, lo=T_MIN, hi=T_MAX) -> None:
    m = r.t_p.shape[0]
    lo = np.broadcast_to(lo, (m,))
    hi = np.broadcast_to(hi, (m,))
    t_v = r.t_p + r.vertices @ r.N.T
    for q, pair in enumerate(r.vertex_lines):
        assert pair[0] != pair[1]
        for line in pair:
            cable, is_min = divmod(int(line), 2)
            assert 0 <= cable < m
            bound = lo[cable] if is_min else hi[cable]
            assert abs(t_v[q, cable] - bound) <= TOL, (q, line, t_v[q, cable])
    assert np.all(t_v >= lo - TOL) and np.all(t_v <= hi + TOL)


def designed(N_d, t0, seed=0):
    N_d = np.asarray(N_d, dtype=float)
    t0 = np.asarray(t0, dtype=float)
    W, f = ref.synthetic_problem(N_d, t0, seed)
    return N_d, t0, W, f


def check_design(W, f, expected_t, status, lo=T_MIN, hi=T_MAX) -> None:
    """The independent reference must agree with the designed answer (guards the test's own construction)."""
    rr = ref.reference_centroid(W, f, lo, hi)
    assert rr.status == status, (rr.status, rr.chebyshev_radius)
    if expected_t is not None:
        np.testing.assert_allclose(rr.tensions, expected_t, rtol=0, atol=TOL)


def tension_area(mu_area: float, N_d: np.ndarray) -> float:
    """Area in the tension plane (= cspr's lambda area, N orthonormal) of a mu-area mapped by N_d."""
    return mu_area * math.sqrt(np.linalg.det(N_d.T @ N_d))


# --------------------------------------------------------------------------------------------------------------
# Regression values: shared/data/cogiro.json and the paper's Fig. 1
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS_POLY)
@pytest.mark.parametrize("idx", [0, 1, 2])
def test_json_reference_static_cases(static_cases, idx, method):
    item = static_cases[idx]
    case, W, f = item["case"], item["W"], item["f"]
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    if not case["lp_feasible"]:
        assert r.status == "infeasible" and not r.ok
        assert r.status_code == cspr.TDStatus.INFEASIBLE
        assert r.tensions is None and r.centroid is None
        return
    print(
        f"\ncase {idx} ({method}): {r.vertices.shape[0]} vertices, area {r.area:.3f} N^2, "
        f"tensions {np.round(r.tensions, 3)}"
    )
    assert r.status == "ok"
    np.testing.assert_allclose(r.tensions, case["centroid_tensions_N"], rtol=0, atol=1e-3)
    assert r.vertices.shape == (case["polygon_vertices"], 2)
    assert r.area == pytest.approx(case["polygon_area_N2"], rel=1e-3)
    assert_admissible(r, W, f)
    assert_vertices_on_lines(r)


def test_json_static_cases_closed_form(static_cases):
    for item in static_cases:
        r = cspr.distribute(item["W"], item["f"], T_MIN, T_MAX, method="closed_form")
        t_ref, in_box = ref.closed_form(item["W"], item["f"], T_MIN, T_MAX)
        assert r.status == ("ok" if in_box else "bounds_violated")
        if r.ok:
            np.testing.assert_allclose(r.tensions, t_ref, rtol=0, atol=TOL)
            assert_admissible(r, item["W"], item["f"])


def test_fig1_case(fig1_problem):
    p = fig1_problem
    r = cspr.distribute(p["W"], p["f"], p["t_min"], p["t_max"])
    rr = ref.reference_centroid(p["W"], p["f"], p["t_min"], p["t_max"])
    print(
        f"\nFig. 1: cspr {r.vertices.shape[0]} vertices (reference {rr.n_vertices}), area {r.area:.1f} N^2, "
        f"tensions {np.round(r.tensions, 3)}, {r.iterations} iterations, {r.compute_ns} ns"
    )
    assert r.status == "ok"
    assert r.vertices.shape[0] == rr.n_vertices == 6
    np.testing.assert_allclose(r.tensions, rr.tensions, rtol=0, atol=1e-6 * p["t_max"])
    assert r.area == pytest.approx(rr.area, rel=1e-6)
    assert_admissible(r, p["W"], p["f"], p["t_min"], p["t_max"])
    assert_vertices_on_lines(r, p["t_min"], p["t_max"])


# --------------------------------------------------------------------------------------------------------------
# (a) three or more lines through one vertex
# --------------------------------------------------------------------------------------------------------------
# Triangle (0,0), (4900,0), (0,4900) in mu. Through (0,0): t_min lines of cables 0, 1, 2, 4, 5, 6 (six lines);
# through (4900,0): cable 0 max, 1 min, 2 max, 3 min; through (0,4900): cable 0 min, 1 max, 2 max, 3 max.
TRIANGLE_N = [[1, 0], [0, 1], [1, 1], [-0.5, 0.5], [0.2, 0.4], [0.4, 0.2], [0.25, 0.35], [0.05, -0.07]]
TRIANGLE_T0 = [100, 100, 100, 2550, 100, 100, 100, 2550]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("method", METHODS_POLY)
def test_many_lines_through_one_vertex(method, seed):
    N_d, t0, W, f = designed(TRIANGLE_N, TRIANGLE_T0, seed)
    check_design(W, f, t0 + N_d @ [SPAN / 3, SPAN / 3], "ok")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "ok", r.message
    assert_admissible(r, W, f)
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [SPAN / 3, SPAN / 3], rtol=0, atol=TOL)
    assert r.vertices.shape == (3, 2), r.vertices
    assert r.area == pytest.approx(tension_area(SPAN**2 / 2, N_d), rel=1e-9)
    assert ref.shoelace(r.vertices)[0] > 0
    assert_vertices_on_lines(r)


def test_many_lines_through_one_vertex_warm_started():
    """Repeated and slightly moved problems warm-started from a polygon whose vertices all have ties."""
    N_d, t0, W, _ = designed(TRIANGLE_N, TRIANGLE_T0, 3)
    td = cspr.TensionDistributor(T_MIN, T_MAX)
    for k in range(20):
        shift = np.zeros(8)
        shift[7] = 1e-3 * k  # moves t0 along a non-binding cable: same polygon
        r = td.solve(W, W @ (t0 + shift))
        assert r.status == "ok"
        assert r.vertices.shape == (3, 2)
        np.testing.assert_allclose(r.tensions, t0 + shift + N_d @ [SPAN / 3, SPAN / 3], rtol=0, atol=TOL)
        assert r.warm_started == (k > 0)


# --------------------------------------------------------------------------------------------------------------
# (b) parallel and coincident lines
# --------------------------------------------------------------------------------------------------------------
# Rectangle [0, 2450] x [0, 4900]: cable 2 duplicates cable 0 (identical rows, coincident lines), cable 3 is
# parallel to cable 0 with twice its row (lines mu1 = 0 and mu1 = 2450), cable 4 = -cable 1's row (the same two
# lines with opposite orientation).
RECT_N = [[1, 0], [0, 1], [1, 0], [2, 0], [0, -1], [0.05, 0.02], [-0.03, 0.04], [0.02, -0.05]]
RECT_T0 = [100, 100, 100, 100, 5000, 2550, 2550, 2550]


@pytest.mark.parametrize("method", METHODS_POLY)
def test_parallel_and_coincident_lines(method):
    N_d, t0, W, f = designed(RECT_N, RECT_T0)
    check_design(W, f, t0 + N_d @ [1225.0, 2450.0], "ok")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "ok", r.message
    assert_admissible(r, W, f)
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [1225.0, 2450.0], rtol=0, atol=TOL)
    assert r.vertices.shape == (4, 2)
    assert r.area == pytest.approx(tension_area(2450.0 * 4900.0, N_d), rel=1e-9)
    assert_vertices_on_lines(r)


def test_identical_cables_with_per_cable_bounds():
    """Two cables with identical nullspace rows and different per-cable bounds: the tighter pair binds."""
    N_d, t0, W, f = designed(RECT_N, RECT_T0)
    lo = np.full(8, T_MIN)
    hi = np.full(8, T_MAX)
    hi[2] = 1325.0  # cable 2 = cable 0: mu1 <= 1225 instead of 2450
    check_design(W, f, t0 + N_d @ [612.5, 2450.0], "ok", lo, hi)
    r = cspr.distribute(W, f, lo, hi)
    assert r.status == "ok"
    assert_admissible(r, W, f, lo, hi)
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [612.5, 2450.0], rtol=0, atol=TOL)
    assert_vertices_on_lines(r, lo, hi)


# --------------------------------------------------------------------------------------------------------------
# (c) a zero row of N: a cable whose tension W alone fixes
# --------------------------------------------------------------------------------------------------------------
SQUARE_N = [[1, 0], [0, 1], [0.05, 0.02], [-0.03, 0.04], [0.02, -0.05], [0.04, 0.03], [-0.01, -0.02], [0, 0]]
SQUARE_T0 = [100, 100, 2550, 2550, 2550, 2550, 2550, 2000]


@pytest.mark.parametrize("method", METHODS_POLY)
@pytest.mark.parametrize("fixed", [2000.0, 100.5, 4999.5, 6000.0, 50.0])
def test_zero_nullspace_row(method, fixed):
    t0 = np.array(SQUARE_T0, dtype=float)
    t0[7] = fixed
    N_d, t0, W, f = designed(SQUARE_N, t0, 5)
    assert np.abs(null_space(W)[7]).max() < 1e-12  # e_7 is orthogonal to null(W): W alone fixes t_7
    feasible = T_MIN <= fixed <= T_MAX
    check_design(W, f, t0 + N_d @ [2450.0, 2450.0] if feasible else None, "ok" if feasible else "infeasible")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    if feasible:
        assert r.status == "ok", r.message
        assert_admissible(r, W, f)
        assert r.tensions[7] == pytest.approx(fixed, abs=1e-9 * T_MAX)
        np.testing.assert_allclose(r.tensions, t0 + N_d @ [2450.0, 2450.0], rtol=0, atol=TOL)
        assert r.vertices.shape == (4, 2)
        assert_vertices_on_lines(r)
    else:
        assert r.status == "infeasible", r.status
        assert r.tensions is None


# --------------------------------------------------------------------------------------------------------------
# (d) polygons shrunk to a segment or a point
# --------------------------------------------------------------------------------------------------------------
# cable 1's row = -cable 0's row: t_0 = 100 + mu1 >= 100 and t_1 = 100 - mu1 >= 100 pinch mu1 to 0.
SEGMENT_N = [[1, 0], [-1, 0], [0, 1], [0.05, 0.02], [0.03, -0.04], [-0.02, 0.05], [0.04, 0.01], [0.0, 0.03]]
SEGMENT_T0 = [100, 100, 100, 2550, 2550, 2550, 2550, 2550]


@pytest.mark.parametrize("method", METHODS_POLY)
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_polygon_is_a_segment(method, seed):
    N_d, t0, W, f = designed(SEGMENT_N, SEGMENT_T0, seed)
    check_design(W, f, t0 + N_d @ [0.0, SPAN / 2], "degenerate")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "degenerate", (r.status, r.message)
    assert_admissible(r, W, f)
    assert r.area <= 1e-6 * T_MAX**2
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [0.0, SPAN / 2], rtol=0, atol=TOL)  # segment midpoint


@pytest.mark.parametrize("method", METHODS_POLY)
def test_polygon_is_a_segment_per_cable_bounds(method):
    """Cables 0 and 2 share a row; per-cable bounds [100, 3000] and [3000, 5000] pinch mu1 to 2900."""
    N_d = np.array(RECT_N, dtype=float)
    N_d[3] = [0.5, 0]  # keep cable 3 (parallel to cable 0) out of the way: mu1 <= 9800
    N_d, t0, W, f = designed(N_d, RECT_T0, 4)
    lo = np.full(8, T_MIN)
    hi = np.full(8, T_MAX)
    hi[0] = 3000.0  # t_0 = 100 + mu1 <= 3000: mu1 <= 2900
    lo[2] = 3000.0  # t_2 = 100 + mu1 >= 3000: mu1 >= 2900
    check_design(W, f, t0 + N_d @ [2900.0, 2450.0], "degenerate", lo, hi)
    r = cspr.distribute(W, f, lo, hi, method=method)
    assert r.status == "degenerate", (r.status, r.message)
    assert_admissible(r, W, f, lo, hi)
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [2900.0, 2450.0], rtol=0, atol=TOL)


@pytest.mark.parametrize("method", METHODS_POLY)
def test_polygon_is_a_point(method):
    N_d = np.array(SEGMENT_N, dtype=float)
    N_d[3] = [0, -1]  # t_2 = 100 + mu2 >= 100 and t_3 = 100 - mu2 >= 100 pinch mu2 to 0
    t0 = np.array(SEGMENT_T0, dtype=float)
    t0[3] = 100.0
    N_d, t0, W, f = designed(N_d, t0, 6)
    check_design(W, f, t0, "degenerate")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "degenerate", (r.status, r.message)
    assert_admissible(r, W, f)
    np.testing.assert_allclose(r.tensions, t0, rtol=0, atol=TOL)


@pytest.mark.parametrize("method", METHODS_POLY)
@pytest.mark.parametrize("width", [1e-3, 1e-7, 1e-10])
def test_thin_polygon(method, width):
    """A rectangle [0, width] x [0, 4900]: ok or degenerate, admissible, at its centroid."""
    t0 = np.array(SEGMENT_T0, dtype=float)
    t0[1] += width
    N_d, t0, W, f = designed(SEGMENT_N, t0, 7)
    check_design(W, f, t0 + N_d @ [width / 2, SPAN / 2], "ok" if width > 1e-5 else "degenerate")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status in ("ok", "degenerate"), (r.status, r.message)
    assert_admissible(r, W, f)
    np.testing.assert_allclose(r.tensions, t0 + N_d @ [width / 2, SPAN / 2], rtol=0, atol=TOL)


@pytest.mark.parametrize("method", METHODS_POLY)
def test_slightly_empty_slab_is_infeasible(method):
    t0 = np.array(SEGMENT_T0, dtype=float)
    t0[1] -= 0.1  # mu1 >= 0 and mu1 <= -0.1
    _, _, W, f = designed(SEGMENT_N, t0, 8)
    check_design(W, f, None, "infeasible")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "infeasible"


# --------------------------------------------------------------------------------------------------------------
# (e) empty polygon, (f) rank-deficient W
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS_POLY)
def test_empty_polygon(method):
    t0 = np.array(SQUARE_T0, dtype=float)
    N_d = np.array(SQUARE_N, dtype=float)
    N_d[7] = [1, 0]
    t0[7] = 5500.0  # t_7 = 5500 + mu1 <= 5000 needs mu1 <= -500, cable 0 needs mu1 >= 0
    N_d, t0, W, f = designed(N_d, t0, 9)
    check_design(W, f, None, "infeasible")
    r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
    assert r.status == "infeasible" and not r.ok
    assert r.tensions is None and r.centroid is None
    assert r.vertices.shape == (0, 2)
    b = cspr.distribute_batch(W[None], f[None], T_MIN, T_MAX, method=method)
    assert b.status[0] == cspr.TDStatus.INFEASIBLE and np.all(np.isnan(b.tensions[0]))


def rank_deficient_W(cogiro, rank=5):
    W = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, np.array([0, 0, 2.0, 0, 0, 0]))
    U, S, Vt = np.linalg.svd(W)
    S[rank:] = 0.0
    return U @ np.diag(S) @ Vt[:6]


@pytest.mark.parametrize("method", METHODS)
def test_rank_deficient(cogiro, method):
    Wd = rank_deficient_W(cogiro)
    cases = {
        "f in range(W)": Wd @ np.full(8, 400.0),
        "f not in range(W)": np.array([0, 0, 900.0, 10, -20, 5]),
    }
    W0 = np.zeros((6, 8))
    W_row = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, np.array([0, 0, 2.0, 0, 0, 0]))
    W_row[5] = 0.0  # no moment about z
    W_par = np.tile(W_row[:, :1], (1, 8))  # all cables parallel
    for label, f in cases.items():
        r = cspr.distribute(Wd, f, T_MIN, T_MAX, method=method)
        assert r.status == "rank_deficient", (label, r.status)
        assert r.tensions is None
    for label, W in {"zero W": W0, "zero row": W_row, "parallel cables": W_par}.items():
        r = cspr.distribute(W, np.array([0, 0, 900.0, 0, 0, 0]), T_MIN, T_MAX, method=method)
        assert r.status == "rank_deficient", (label, r.status)
        check = cspr.distribute_batch(W[None], np.array([[0, 0, 900.0, 0, 0, 0]]), T_MIN, T_MAX, method=method)
        assert check.status[0] == cspr.TDStatus.RANK_DEFICIENT


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("s_min", [1e-9, 1e-13, 1e-17])
def test_nearly_rank_deficient(cogiro, method, s_min):
    """Tiny smallest singular value: any status, but an ok answer must be admissible and solve W t = f."""
    W = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, np.array([0, 0, 2.0, 0, 0, 0]))
    U, S, Vt = np.linalg.svd(W)
    S[-1] = s_min * S[0]
    Wn = U @ np.diag(S) @ Vt[:6]
    f = Wn @ np.full(8, 400.0)
    r = cspr.distribute(Wn, f, T_MIN, T_MAX, method=method)
    assert r.status in ("ok", "degenerate", "infeasible", "rank_deficient", "bounds_violated")
    if r.ok:
        assert_admissible(r, Wn, f, rel=1e-8)


# --------------------------------------------------------------------------------------------------------------
# Bad inputs
# --------------------------------------------------------------------------------------------------------------
@pytest.fixture
def good(static_cases):
    return static_cases[0]["W"], static_cases[0]["f"]


@pytest.mark.parametrize("method", METHODS)
def test_wrong_shapes_and_dtypes_raise(good, method):
    W, f = good
    bad_calls = {
        "W (5, 8)": (W[:5], f, T_MIN, T_MAX),
        "W (8, 6)": (W.T, f, T_MIN, T_MAX),
        "W 1-D": (W.ravel(), f, T_MIN, T_MAX),
        "W 3-D": (W[None], f, T_MIN, T_MAX),
        "f (7,)": (W, np.ones(7), T_MIN, T_MAX),
        "f (6, 1)": (W, f[:, None], T_MIN, T_MAX),
        "W complex": (W.astype(complex), f, T_MIN, T_MAX),
        "f complex": (W, f + 1j, T_MIN, T_MAX),
        "W strings": (W.astype(str), f, T_MIN, T_MAX),
        "f strings": (W, ["a"] * 6, T_MIN, T_MAX),
        "W object": (np.array([[object()] * 8] * 6), f, T_MIN, T_MAX),
        "t_min (7,)": (W, f, np.full(7, T_MIN), T_MAX),
        "t_max (9,)": (W, f, T_MIN, np.full(9, T_MAX)),
        "t_min (8, 1)": (W, f, np.full((8, 1), T_MIN), T_MAX),
        "t_max complex": (W, f, T_MIN, T_MAX + 0j),
        "t_min string": (W, f, "100", T_MAX),
    }
    for label, args in bad_calls.items():
        with pytest.raises(ValueError) as info:
            cspr.distribute(*args, method=method)
        assert str(info.value), label
    with pytest.raises(ValueError):
        cspr.distribute(W, f, T_MIN, T_MAX, method="simplex")


def test_batch_wrong_shapes_raise(good):
    W, f = good
    Wb = np.stack([W, W, W])
    fb = np.stack([f, f, f])
    for args in [
        (W, f),  # not batched
        (Wb, fb[:2]),  # K mismatch
        (Wb[:, :5], fb),  # 5 rows
        (Wb, fb[:, :5]),
        (Wb.astype(complex), fb),
        (Wb, fb.astype(str)),
    ]:
        with pytest.raises(ValueError):
            cspr.distribute_batch(*args, T_MIN, T_MAX)
    with pytest.raises(ValueError):
        cspr.distribute_batch(Wb, fb, np.full(7, T_MIN), T_MAX)
    td = cspr.TensionDistributor(T_MIN, T_MAX)
    with pytest.raises(ValueError):
        td.solve(W[:5], f)
    with pytest.raises(ValueError):
        cspr.TensionDistributor(T_MIN, T_MAX, method="simplex")


@pytest.mark.parametrize("method", METHODS)
def test_invalid_values_give_invalid_input(good, method):
    W, f = good
    lo8 = np.full(8, T_MIN)
    hi8 = np.full(8, T_MAX)
    cases = {}
    for bad in (np.nan, np.inf, -np.inf):
        Wb = W.copy()
        Wb[2, 3] = bad
        fb = f.copy()
        fb[4] = bad
        lob = lo8.copy()
        lob[5] = bad
        hib = hi8.copy()
        hib[6] = bad
        cases[f"W {bad}"] = (Wb, f, T_MIN, T_MAX)
        cases[f"f {bad}"] = (W, fb, T_MIN, T_MAX)
        cases[f"t_min {bad}"] = (W, f, lob, hi8)
        cases[f"t_max {bad}"] = (W, f, lo8, hib)
        cases[f"scalar t_min {bad}"] = (W, f, bad, T_MAX)
    hi_eq = hi8.copy()
    hi_eq[3] = T_MIN
    lo_gt = lo8.copy()
    lo_gt[0] = 6000.0
    cases["t_min == t_max"] = (W, f, 500.0, 500.0)
    cases["t_min > t_max"] = (W, f, T_MAX, T_MIN)
    cases["one cable t_min == t_max"] = (W, f, lo8, hi_eq)
    cases["one cable t_min > t_max"] = (W, f, lo_gt, hi8)
    for label, args in cases.items():
        r = cspr.distribute(*args, method=method)
        assert r.status == "invalid_input", (label, r.status)
        assert r.status_code == cspr.TDStatus.INVALID_INPUT and not r.ok and r.tensions is None
        assert r.message


def test_invalid_rows_in_a_batch_do_not_disturb_the_others(good):
    W, f = good
    Wb = np.stack([W] * 5)
    fb = np.stack([f] * 5)
    Wb[1, 0, 0] = np.nan
    fb[3, 2] = np.inf
    b = cspr.distribute_batch(Wb, fb, T_MIN, T_MAX)
    assert b.status.tolist() == [0, 3, 0, 3, 0]
    assert np.all(np.isnan(b.tensions[[1, 3]]))
    ok_rows = b.tensions[[0, 2, 4]]
    np.testing.assert_allclose(ok_rows, np.tile(ok_rows[0], (3, 1)), rtol=0, atol=1e-9 * T_MAX)
    # a stateful distributor recovers after an invalid call
    td = cspr.TensionDistributor(T_MIN, T_MAX)
    assert td.solve(W, f).ok
    assert td.solve(Wb[1], f).status == "invalid_input"
    r = td.solve(W, f)
    assert r.ok
    np.testing.assert_allclose(r.tensions, ok_rows[0], rtol=0, atol=1e-9 * T_MAX)


def test_scalar_and_vector_bounds_agree(static_cases):
    W, f = static_cases[1]["W"], static_cases[1]["f"]
    a = cspr.distribute(W, f, T_MIN, T_MAX)
    b = cspr.distribute(W, f, np.full(8, T_MIN), np.full(8, T_MAX))
    c = cspr.distribute(W.tolist(), f.tolist(), [T_MIN] * 8, [T_MAX] * 8)  # plain lists are accepted
    np.testing.assert_array_equal(a.tensions, b.tensions)
    np.testing.assert_array_equal(a.tensions, c.tensions)


# --------------------------------------------------------------------------------------------------------------
# Other cable counts
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [6, 7, 10])
def test_other_cable_counts(m):
    rng = np.random.default_rng(m)
    W = rng.normal(size=(6, m))
    t_m = np.full(m, 0.5 * (T_MIN + T_MAX))
    delta = rng.uniform(-800.0, 800.0, m)
    f = W @ (t_m + delta)
    for method in METHODS_POLY:
        r = cspr.distribute(W, f, T_MIN, T_MAX, method=method)
        assert r.status == "unsupported", (m, method, r.status)
        assert r.tensions is None
        b = cspr.distribute_batch(W[None], f[None], T_MIN, T_MAX, method=method)
        assert b.status[0] == cspr.TDStatus.UNSUPPORTED
    r = cspr.distribute(W, f, T_MIN, T_MAX, method="closed_form")
    t_ref, in_box = ref.closed_form(W, f, T_MIN, T_MAX)
    assert in_box and r.status == "ok", r.status
    assert r.tensions.shape == (m,)
    assert_admissible(r, W, f)
    np.testing.assert_allclose(r.tensions, t_ref, rtol=0, atol=TOL)
    if m == 6:
        np.testing.assert_allclose(r.tensions, t_m + delta, rtol=0, atol=1e-9 * T_MAX)
    # out of the box: bounds_violated
    f_far = W @ (t_m + 10.0 * delta)
    _, in_box = ref.closed_form(W, f_far, T_MIN, T_MAX)
    assert not in_box
    r = cspr.distribute(W, f_far, T_MIN, T_MAX, method="closed_form")
    assert r.status == "bounds_violated" and r.tensions is None
    # per-cable bounds and the batch
    lo = rng.uniform(50.0, 150.0, m)
    hi = rng.uniform(4500.0, 5500.0, m)
    Wb = np.stack([W, W])
    fb = np.stack([f, f_far])
    b = cspr.distribute_batch(Wb, fb, lo, hi, method="closed_form")
    t_ref, in_box = ref.closed_form(W, f, lo, hi)
    assert in_box
    assert b.status.tolist() == [cspr.TDStatus.OK, cspr.TDStatus.BOUNDS_VIOLATED]
    np.testing.assert_allclose(b.tensions[0], t_ref, rtol=0, atol=TOL)
    assert np.all(np.isnan(b.tensions[1]))


def test_cogiro_cable_subsets(cogiro, static_cases):
    """CoGiRo with cables removed (m = 6, 7): centroid unsupported, closed form per its box test."""
    W, f = static_cases[0]["W"], static_cases[0]["f"]
    for keep in ([0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5, 6], [1, 2, 3, 5, 6, 7]):
        Ws = W[:, keep]
        assert cspr.distribute(Ws, f, T_MIN, T_MAX).status == "unsupported"
        r = cspr.distribute(Ws, f, T_MIN, T_MAX, method="closed_form")
        t_ref, in_box = ref.closed_form(Ws, f, T_MIN, T_MAX)
        assert r.status == ("ok" if in_box else "bounds_violated")
        if r.ok:
            np.testing.assert_allclose(r.tensions, t_ref, rtol=0, atol=TOL)
