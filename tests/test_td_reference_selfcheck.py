"""Self-checks of the numpy/scipy TD reference (tests/td_reference.py). Runs without cspr.

The reference is checked against the regression values of shared/data/cogiro.json, against the paper's Fig. 1
and Table I, and against itself (LP + qhull vs. vectorised brute force, basis independence, LP/QP baselines).
"""

from __future__ import annotations

import numpy as np
import pytest
import td_reference as ref

T_MIN, T_MAX = 100.0, 5000.0


def test_geometry_sources_agree(cogiro, cogiro_json):
    json_geo = ref.geometry_from_json(cogiro_json)
    toml_geo = ref.geometry_from_toml()
    if toml_geo is None:
        pytest.skip(f"{ref.PROJECT_TOML} absent or without frame_points_m/platform_points_m/[platform]")
    np.testing.assert_allclose(toml_geo.frame_points, json_geo.frame_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(toml_geo.platform_points, json_geo.platform_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(toml_geo.com, json_geo.com, rtol=0, atol=1e-12)
    assert toml_geo.mass == pytest.approx(json_geo.mass, abs=1e-12)
    assert cogiro.m == 8


def test_rotation_and_cable_lengths_match_json(cogiro, cogiro_json):
    """Pose convention check: R = Rx Ry Rz and the JSON's cable lengths |a_i - (p + R b_i)|."""
    for case in cogiro_json["reference_static_cases"]["cases"]:
        q = np.asarray(case["q_caspr_xyz_eulerXYZ"], dtype=float)
        R = ref.rotation_xyz(*q[3:])
        np.testing.assert_allclose(R, np.asarray(case["R"]), atol=1e-8)
        np.testing.assert_allclose(ref.rotations_xyz(q[None, 3:])[0], R, atol=1e-15)
        lengths = np.linalg.norm(cogiro.frame_points - (q[:3] + cogiro.platform_points @ R.T), axis=1)
        np.testing.assert_allclose(lengths, case["cable_lengths_m"], atol=2e-6)


def test_wrench_matrix_columns(cogiro):
    rng = np.random.default_rng(3)
    poses = ref.random_poses(20, rng)
    Wb = ref.wrench_matrices(cogiro.frame_points, cogiro.platform_points, poses)
    for pose, Wk in zip(poses, Wb, strict=True):
        W = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, pose)
        np.testing.assert_allclose(W, Wk, atol=1e-15)
        R = ref.rotation_xyz(*pose[3:])
        for i in range(cogiro.m):
            rb = R @ cogiro.platform_points[i]
            u = cogiro.frame_points[i] - (pose[:3] + rb)
            u /= np.linalg.norm(u)
            np.testing.assert_allclose(W[:, i], np.concatenate([u, np.cross(rb, u)]), atol=1e-14)
    # static wrench: force balances gravity, moment of the weight about P
    f = ref.static_wrench(10.0, np.array([0.0, 0.0, 1.0]), np.array([0, 0, 2, np.pi / 2, 0, 0]))
    np.testing.assert_allclose(f, [0, 0, 98.1, -98.1, 0, 0], atol=1e-12)  # R c = -y: weight moment +x


@pytest.mark.parametrize("idx", [0, 1, 2])
def test_reference_matches_json_cases(static_cases, idx):
    item = static_cases[idx]
    case = item["case"]
    r = ref.reference_centroid(item["W"], item["f"], T_MIN, T_MAX)
    print(
        f"case {idx}: status {r.status}, {r.n_vertices} vertices, area {r.area:.3f} N^2, "
        f"Chebyshev radius {r.chebyshev_radius:.3f} N, margin {r.margin:.3f} N"
    )
    lp = ref.lp_min_1norm(item["W"], item["f"], T_MIN, T_MAX)
    assert lp.ok == case["lp_feasible"]
    if not case["lp_feasible"]:
        assert r.status == "infeasible" and not r.feasible and r.tensions is None
        assert r.chebyshev_radius < -1.0
        return
    assert r.status == "ok"
    assert r.n_vertices == case["polygon_vertices"]
    assert r.area == pytest.approx(case["polygon_area_N2"], rel=1e-6)
    np.testing.assert_allclose(r.tensions, case["centroid_tensions_N"], rtol=0, atol=1e-3)
    assert ref.residual_ok(item["W"], item["f"], r.tensions, 1e-12)
    assert np.all(r.tensions > T_MIN) and np.all(r.tensions < T_MAX)
    # ordered counter-clockwise, and every vertex lies on two of the 16 lines
    assert ref.shoelace(r.vertices)[0] > 0
    t_v = r.t_p + r.vertices @ r.N.T
    on_line = (np.abs(t_v - T_MIN) < 1e-6) | (np.abs(t_v - T_MAX) < 1e-6)
    assert np.all(on_line.sum(axis=1) >= 2)


def test_fig1_case(fig1_problem):
    p = fig1_problem
    r = ref.reference_centroid(p["W"], p["f"], p["t_min"], p["t_max"])
    print(f"Fig. 1: {r.n_vertices} vertices, area {r.area:.1f} N^2, tensions {np.round(r.tensions, 3)}")
    assert r.status == "ok"
    assert r.n_vertices == 6
    assert np.all(r.tensions > p["t_min"]) and np.all(r.tensions < p["t_max"])
    assert ref.residual_ok(p["W"], p["f"], r.tensions, 1e-12)
    brute = ref.enumerate_vertices(*ref.halfplanes(r.N, r.t_p, np.full(8, 10.0), np.full(8, 1000.0)), 1e-7)
    assert brute.shape == r.vertices.shape


def test_table1_waypoints_are_statically_feasible(cogiro):
    W = ref.wrench_matrices(cogiro.frame_points, cogiro.platform_points, ref.TABLE1_POSES)
    f = ref.static_wrenches(cogiro.mass, cogiro.com, ref.TABLE1_POSES)
    b = ref.reference_centroid_batch(W, f, T_MIN, T_MAX)
    assert b.feasible.all()
    assert np.all(b.chebyshev_radius > 10.0)


def test_batch_reference_agrees_with_lp_qhull_reference(cogiro):
    P = ref.random_problems(300, 7, cogiro)
    b = ref.reference_centroid_batch(P.W, P.f, P.t_min, P.t_max)
    n_feas = 0
    for k in range(len(P)):
        r = ref.reference_centroid(P.W[k], P.f[k], P.t_min, P.t_max)
        assert r.chebyshev_radius == pytest.approx(b.chebyshev_radius[k], abs=1e-6 * P.t_max)
        if abs(r.chebyshev_radius) > 1e-6 * P.t_max:
            assert r.feasible == b.feasible[k], k
        if r.feasible and b.feasible[k]:
            n_feas += 1
            np.testing.assert_allclose(b.tensions[k], r.tensions, rtol=0, atol=1e-9 * P.t_max)
            assert b.n_vertices[k] == r.n_vertices
            assert b.area[k] == pytest.approx(r.area, rel=1e-9)
            assert b.margin[k] == pytest.approx(r.margin, abs=1e-9 * P.t_max)
            assert r.margin > 0
    assert 0.2 * len(P) < n_feas < 0.95 * len(P)


def test_random_problems_mix_both_classes(td_problems, td_reference_batch):
    """The generator yields both classes in quantity, mostly far from the boundary."""
    b = td_reference_batch
    thr = 1e-6 * td_problems.t_max
    n_ok = int(np.sum(b.chebyshev_radius > thr))
    n_inf = int(np.sum(b.chebyshev_radius < -thr))
    print(
        f"{len(td_problems)} problems: {n_ok} feasible, {n_inf} infeasible (|radius| > {thr:g} N), "
        f"{len(td_problems) - n_ok - n_inf} near the boundary; vertex counts "
        f"{np.bincount(b.n_vertices[b.feasible]).tolist()}"
    )
    assert n_ok > 0.5 * len(td_problems)
    assert n_inf > 0.1 * len(td_problems)
    assert b.rank_ok.all()


def test_reference_is_basis_independent(cogiro):
    """Same tensions for any basis of null(W) (rotated, reflected, sheared) and any particular solution."""
    P = ref.random_problems(40, 11, cogiro)
    rng = np.random.default_rng(5)
    checked = 0
    for k in range(len(P)):
        r = ref.reference_centroid(P.W[k], P.f[k], P.t_min, P.t_max)
        if not r.feasible:
            continue
        M = rng.normal(size=(2, 2)) + np.eye(2)  # any invertible change of basis
        t_p2 = r.t_p + r.N @ rng.normal(scale=300.0, size=2)
        r2 = ref.polygon_centroid(r.N @ M, t_p2, P.t_min, P.t_max)
        np.testing.assert_allclose(r2.tensions, r.tensions, rtol=0, atol=1e-9 * P.t_max)
        assert ref.polygon_area_in_tension_plane(r2.vertices, r.N @ M) == pytest.approx(r.area, rel=1e-9)
        checked += 1
    assert checked > 10


def test_lp_and_qp_baselines(cogiro):
    P = ref.random_problems(60, 13, cogiro)
    lp_t = ref.lp_vertex_solution_batch(P.W, P.f, P.t_min, P.t_max)
    n_qp = 0
    for k in range(len(P)):
        r = ref.reference_centroid(P.W[k], P.f[k], P.t_min, P.t_max)
        lp = ref.lp_min_1norm(P.W[k], P.f[k], P.t_min, P.t_max)
        if abs(r.chebyshev_radius) > 1e-3:
            assert lp.ok == r.feasible
        if not (lp.ok and r.feasible):
            continue
        assert ref.residual_ok(P.W[k], P.f[k], lp.tensions, 1e-8)
        # the vectorised vertex LP reaches the same optimum; the centroid costs more
        assert lp_t[k].sum() == pytest.approx(lp.tensions.sum(), rel=1e-9)
        assert r.tensions.sum() >= lp.tensions.sum() - 1e-6
        if n_qp < 5:
            qp = ref.qp_min_2norm(P.W[k], P.f[k], P.t_min, P.t_max)
            assert qp.ok, qp.message
            assert ref.residual_ok(P.W[k], P.f[k], qp.tensions, 1e-6)
            assert np.all(qp.tensions >= P.t_min - 1e-4) and np.all(qp.tensions <= P.t_max + 1e-4)
            assert qp.tensions @ qp.tensions <= r.tensions @ r.tensions * (1 + 1e-9)
            n_qp += 1
    assert n_qp == 5


def test_closed_form_reference(cogiro):
    P = ref.random_problems(200, 17, cogiro)
    tb, inb = ref.closed_form_batch(P.W, P.f, P.t_min, P.t_max)
    for k in range(0, len(P), 10):
        t, ok = ref.closed_form(P.W[k], P.f[k], P.t_min, P.t_max)
        np.testing.assert_allclose(tb[k], t, atol=1e-9)
        assert ok == inb[k]
        assert ref.residual_ok(P.W[k], P.f[k], t, 1e-12)
    assert 0.05 < np.mean(~inb) < 0.95


def test_synthetic_problem_has_designed_nullspace():
    rng = np.random.default_rng(0)
    N = rng.normal(size=(8, 2))
    t0 = rng.uniform(100, 5000, 8)
    W, f = ref.synthetic_problem(N, t0)
    assert W.shape == (6, 8) and np.linalg.matrix_rank(W) == 6
    np.testing.assert_allclose(W @ N, 0, atol=1e-12)
    np.testing.assert_allclose(W @ t0, f)


def test_reference_degenerate_segment_and_point():
    """A zero-width slab (cable 1's row = -cable 0's row) pinches the polygon to a segment, two make a point."""
    lo, hi = 100.0, 5000.0
    N = np.array([[1, 0], [-1, 0], [0, 1], [0.05, 0.02], [0.03, -0.04], [-0.02, 0.05], [0.04, 0.01], [0.0, 0.03]])
    t0 = np.array([100, 100, 100, 2550, 2550, 2550, 2550, 2550], dtype=float)
    W, f = ref.synthetic_problem(N, t0)
    r = ref.reference_centroid(W, f, lo, hi)
    assert r.status == "degenerate" and r.area == 0.0
    np.testing.assert_allclose(r.tensions, t0 + N @ [0.0, 2450.0], atol=1e-6)
    N2 = N.copy()
    N2[3] = [0, -1]
    t0b = t0.copy()
    t0b[3] = 100.0
    W, f = ref.synthetic_problem(N2, t0b)
    r = ref.reference_centroid(W, f, lo, hi)
    assert r.status == "degenerate" and r.n_vertices == 1
    np.testing.assert_allclose(r.tensions, t0b, atol=1e-6)
