"""cspr's tension distribution against the independent numpy/scipy reference (tests/td_reference.py).

Seeded random CoGiRo problems (CSPR_TD_PROBLEMS, default 10000; CSPR_TD_SEED), both feasible and infeasible;
smooth trajectories sampled at the controller's 0.5 ms tick. Tolerances: tensions 1e-6 t_max, W t = f to 1e-9
relative to max(|f|, |W| |t|), bounds exact.
"""

from __future__ import annotations

import cspr
import numpy as np
import pytest
import td_reference as ref

TICK = 5e-4  # [s] the paper's control period
SPEED = 0.5  # [m/s] peak translational speed along the trajectories
STEP_BOUND = 0.5  # [N] largest admissible tension change per tick at SPEED (measured: < 0.08 N)


def rel_tol(P) -> float:
    return 1e-6 * P.t_max


def residuals(W: np.ndarray, f: np.ndarray, t: np.ndarray) -> np.ndarray:
    """|W t - f|_inf / max(|f|_inf, max(|W| |t|)) per problem (batched)."""
    r = np.abs(np.einsum("kij,kj->ki", W, t) - f).max(axis=1)
    scale = np.maximum(np.abs(f).max(axis=1), np.einsum("kij,kj->ki", np.abs(W), np.abs(t)).max(axis=1))
    return r / scale


def check_status_fields(r) -> None:
    assert isinstance(r.status, str) and r.status
    assert r.status_code == int(cspr.TDStatus[r.status.upper()])
    assert isinstance(r.message, str) and r.message
    assert r.ok == (r.status in ("ok", "degenerate"))


@pytest.fixture(scope="module")
def batch_centroid(td_problems):
    P = td_problems
    return cspr.distribute_batch(P.W, P.f, P.t_min, P.t_max, method="centroid")


def test_batch_agrees_with_reference(td_problems, td_reference_batch, batch_centroid):
    P, R, b = td_problems, td_reference_batch, batch_centroid
    K, m = len(P), P.W.shape[2]
    assert b.tensions.shape == (K, m) and b.status.shape == (K,) and b.compute_ns.shape == (K,)
    ok = (b.status == cspr.TDStatus.OK) | (b.status == cspr.TDStatus.DEGENERATE)
    thr = rel_tol(P)
    away_ok = R.chebyshev_radius > thr
    away_inf = R.chebyshev_radius < -thr
    n_ok, n_inf = int(away_ok.sum()), int(away_inf.sum())
    print(
        f"\n{K} problems: reference {n_ok} feasible / {n_inf} infeasible away from the boundary "
        f"({K - n_ok - n_inf} within {thr:g} N); cspr status counts {np.bincount(b.status).tolist()}; "
        f"median compute {np.median(b.compute_ns):.0f} ns, max {b.compute_ns.max()} ns"
    )
    # the test would be vacuous if the problems were all of one class
    assert n_ok > 0.5 * K and n_inf > 0.1 * K
    assert not np.any(ok[away_inf]), f"cspr ok on {np.flatnonzero(ok & away_inf)[:10]} (reference infeasible)"
    assert np.all(ok[away_ok]), f"cspr failed on {np.flatnonzero(~ok & away_ok)[:10]} (reference feasible)"
    assert np.all(b.status[away_inf] == cspr.TDStatus.INFEASIBLE)
    assert np.all(np.isnan(b.tensions[~ok]))
    both = ok & R.feasible
    err = np.abs(b.tensions[both] - R.tensions[both]).max(axis=1)
    print(f"largest tension difference to the reference: {err.max():.3e} N")
    assert err.max() <= 1e-6 * P.t_max
    T = b.tensions[ok]
    assert np.all(T >= P.t_min) and np.all(T <= P.t_max), "bounds must hold exactly"
    res = residuals(P.W[ok], P.f[ok], T)
    print(f"largest relative residual |W t - f|: {res.max():.3e}")
    assert res.max() <= 1e-9
    assert np.all(b.compute_ns > 0)


def test_distribute_agrees_with_lp_qhull_reference(td_problems, td_subsample, td_reference_single):
    """Single calls on a subsample against the HiGHS + qhull reference, field by field."""
    P = td_problems
    lo = np.full(8, P.t_min)
    hi = np.full(8, P.t_max)
    thr = rel_tol(P)
    n_cmp = 0
    for k in td_subsample:
        k = int(k)
        W, f = P.W[k], P.f[k]
        rr = td_reference_single[k]
        r = cspr.distribute(W, f, P.t_min, P.t_max, method="centroid")
        check_status_fields(r)
        assert not r.warm_started  # a lone call has no previous polygon
        assert isinstance(r.iterations, int) and r.iterations >= 0
        assert isinstance(r.compute_ns, int) and r.compute_ns > 0
        assert r.t_p.shape == (8,) and r.N.shape == (8, 2)
        # orthonormal nullspace basis, minimum-norm particular solution
        np.testing.assert_allclose(r.N.T @ r.N, np.eye(2), atol=1e-12)
        np.testing.assert_allclose(W @ r.N, 0.0, atol=1e-12)
        np.testing.assert_allclose(r.t_p, rr.t_p, rtol=0, atol=1e-9 * P.t_max)
        if abs(rr.chebyshev_radius) > thr:
            assert r.ok == rr.feasible, (k, r.status, rr.chebyshev_radius)
        if not r.ok:
            assert r.tensions is None and r.centroid is None
            assert r.vertices.shape == (0, 2)
            continue
        if not rr.feasible:
            continue
        n_cmp += 1
        t = r.tensions
        assert t.shape == (8,)
        assert np.all(t >= lo) and np.all(t <= hi)
        assert ref.residual_ok(W, f, t, 1e-9)
        np.testing.assert_allclose(t, rr.tensions, rtol=0, atol=1e-6 * P.t_max)
        # t = t_p + N lambda_c in cspr's own basis; the reference centroid in that basis is the same point
        np.testing.assert_allclose(r.t_p + r.N @ r.centroid, t, rtol=0, atol=1e-9 * P.t_max)
        in_cspr_basis = ref.polygon_centroid(r.N, r.t_p, P.t_min, P.t_max)
        np.testing.assert_allclose(in_cspr_basis.tensions, rr.tensions, rtol=0, atol=1e-9 * P.t_max)
        np.testing.assert_allclose(r.centroid, in_cspr_basis.centroid, rtol=0, atol=1e-6 * P.t_max)
        # polygon: counter-clockwise, same vertex count and area, every vertex on its two lines
        v = r.vertices
        assert v.shape == (rr.n_vertices, 2) and r.vertex_lines.shape == (rr.n_vertices, 2)
        area, _ = ref.shoelace(v)
        assert area > 0, "vertices must be counter-clockwise"
        assert r.area == pytest.approx(rr.area, rel=1e-6)
        assert area == pytest.approx(r.area, rel=1e-6)
        t_v = r.t_p + v @ r.N.T
        assert np.all(t_v >= lo - 1e-6 * P.t_max) and np.all(t_v <= hi + 1e-6 * P.t_max)
        ids = r.vertex_lines
        assert np.all((ids >= 0) & (ids < 16)) and np.all(ids[:, 0] != ids[:, 1])
        for q in range(v.shape[0]):
            for line in ids[q]:
                cable, is_min = divmod(int(line), 2)
                bound = lo[cable] if is_min else hi[cable]
                assert abs(t_v[q, cable] - bound) <= 1e-6 * P.t_max, (k, q, line)
        # margins
        assert r.margin_tension == pytest.approx(rr.margin, abs=1e-6 * P.t_max)
        A, c = ref.halfplanes(r.N, r.t_p, lo, hi)
        norms = np.linalg.norm(A, axis=1)
        dist = (c - A @ r.centroid)[norms > 1e-12] / norms[norms > 1e-12]
        assert r.margin_lambda == pytest.approx(dist.min(), abs=1e-6 * P.t_max)
    assert n_cmp > 0.5 * len(td_subsample)


def test_enumeration_agrees_with_centroid(td_problems, td_reference_batch, batch_centroid):
    P, R = td_problems, td_reference_batch
    e = cspr.distribute_batch(P.W, P.f, P.t_min, P.t_max, method="enumeration")
    away = np.abs(R.chebyshev_radius) > rel_tol(P)
    assert np.array_equal(e.status[away], batch_centroid.status[away])
    ok = (e.status <= 1) & (batch_centroid.status <= 1)
    err = np.abs(e.tensions[ok] - batch_centroid.tensions[ok]).max()
    print(
        f"\nenumeration vs centroid walk: largest difference {err:.3e} N; median compute "
        f"{np.median(e.compute_ns):.0f} ns vs {np.median(batch_centroid.compute_ns):.0f} ns"
    )
    assert err <= 1e-6 * P.t_max
    T = e.tensions[e.status <= 1]
    assert np.all(T >= P.t_min) and np.all(T <= P.t_max)
    for k in range(0, len(P), max(1, len(P) // 100)):  # single calls: same polygon
        rc = cspr.distribute(P.W[k], P.f[k], P.t_min, P.t_max, method="centroid")
        re = cspr.distribute(P.W[k], P.f[k], P.t_min, P.t_max, method="enumeration")
        check_status_fields(re)
        assert re.status == rc.status
        if re.ok and rc.ok:
            assert re.vertices.shape == rc.vertices.shape
            assert re.area == pytest.approx(rc.area, rel=1e-9)


def test_closed_form(td_problems, td_reference_batch):
    P, R = td_problems, td_reference_batch
    c = cspr.distribute_batch(P.W, P.f, P.t_min, P.t_max, method="closed_form")
    ok = c.status == cspr.TDStatus.OK
    bv = c.status == cspr.TDStatus.BOUNDS_VIOLATED
    assert np.all(ok | bv), np.bincount(c.status)
    T = c.tensions[ok]
    assert np.all(T >= P.t_min) and np.all(T <= P.t_max)
    assert residuals(P.W[ok], P.f[ok], T).max() <= 1e-9
    # Pott's closed form t = t_m + W+ (f - W t_m)
    t_ref, in_box = ref.closed_form_batch(P.W, P.f, P.t_min, P.t_max)
    slack = np.minimum(t_ref - P.t_min, P.t_max - t_ref).min(axis=1)
    away = np.abs(slack) > rel_tol(P)
    assert np.array_equal(ok[away], in_box[away])
    assert np.abs(T - t_ref[ok]).max() <= 1e-6 * P.t_max
    # it is only ever ok where the problem is feasible, and it misses part of the feasible workspace
    assert not np.any(ok & (R.chebyshev_radius < -rel_tol(P)))
    feas = R.chebyshev_radius > rel_tol(P)
    frac = float(np.mean(bv[feas]))
    print(f"\nclosed form: bounds_violated on {np.mean(bv):.1%} of all problems, on {frac:.1%} of the feasible ones")
    assert 0.05 < frac < 0.95
    # single calls report the same
    for k in range(0, len(P), max(1, len(P) // 50)):
        r = cspr.distribute(P.W[k], P.f[k], P.t_min, P.t_max, method="closed_form")
        check_status_fields(r)
        assert r.status_code == c.status[k]
        if r.ok:
            np.testing.assert_allclose(r.tensions, c.tensions[k], rtol=0, atol=1e-9 * P.t_max)
        else:
            assert r.status == "bounds_violated" and r.tensions is None


def test_closed_form_on_static_cogiro_poses(cogiro):
    """Static poses only (no extra wrench, the 2016 platform): the fraction the closed form cannot serve."""
    rng = np.random.default_rng(99)
    poses = ref.random_poses(1000, rng)
    W = ref.wrench_matrices(cogiro.frame_points, cogiro.platform_points, poses)
    f = ref.static_wrenches(cogiro.mass, cogiro.com, poses)
    c = cspr.distribute_batch(W, f, cogiro.t_min, cogiro.t_max, method="closed_form")
    g = cspr.distribute_batch(W, f, cogiro.t_min, cogiro.t_max, method="centroid")
    feasible = g.ok
    frac = float(np.mean(c.status[feasible] == cspr.TDStatus.BOUNDS_VIOLATED))
    print(
        f"\nstatic CoGiRo poses: {feasible.mean():.1%} feasible; closed form bounds_violated on {frac:.1%} "
        "of the feasible ones"
    )
    assert frac > 0.05


def test_batch_equals_single_calls(td_problems):
    P = td_problems
    n = min(300, len(P))
    b_warm = cspr.distribute_batch(P.W[:n], P.f[:n], P.t_min, P.t_max)
    b_cold = cspr.distribute_batch(P.W[:n], P.f[:n], P.t_min, P.t_max, warm_start=False)
    assert np.array_equal(b_warm.status, b_cold.status)
    np.testing.assert_allclose(b_warm.tensions, b_cold.tensions, rtol=0, atol=1e-9 * P.t_max, equal_nan=True)
    td = cspr.TensionDistributor(P.t_min, P.t_max)
    for k in range(n):
        r = cspr.distribute(P.W[k], P.f[k], P.t_min, P.t_max)
        s = td.solve(P.W[k], P.f[k])
        assert r.status_code == b_warm.status[k] == s.status_code
        if r.ok:
            np.testing.assert_allclose(r.tensions, b_warm.tensions[k], rtol=0, atol=1e-9 * P.t_max)
            np.testing.assert_allclose(s.tensions, r.tensions, rtol=0, atol=1e-9 * P.t_max)


def test_per_cable_bound_vectors(td_problems):
    """Per-cable bounds (m,) on CoGiRo problems: same agreement with the reference."""
    P = td_problems
    rng = np.random.default_rng(4)
    lo = rng.uniform(50.0, 150.0, 8)
    hi = rng.uniform(3000.0, 6000.0, 8)
    n = min(2000, len(P))
    R = ref.reference_centroid_batch(P.W[:n], P.f[:n], lo, hi)
    b = cspr.distribute_batch(P.W[:n], P.f[:n], lo, hi)
    away = np.abs(R.chebyshev_radius) > 1e-6 * hi.max()
    assert np.array_equal(b.ok[away], R.feasible[away])
    both = b.ok & R.feasible
    assert np.abs(b.tensions[both] - R.tensions[both]).max() <= 1e-6 * hi.max()
    assert np.all(b.tensions[b.ok] >= lo) and np.all(b.tensions[b.ok] <= hi)
    for k in range(0, n, 97):
        r = cspr.distribute(P.W[k], P.f[k], lo, hi)
        assert r.ok == b.ok[k]
        if r.ok:
            np.testing.assert_allclose(r.tensions, b.tensions[k], rtol=0, atol=1e-9 * hi.max())


# --------------------------------------------------------------------------------------------------------------
# Continuity along smooth trajectories
# --------------------------------------------------------------------------------------------------------------
ROTATING_WAYPOINTS = np.array(
    [
        [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        [1.5, -1.0, 2.5, *np.radians([10.0, -15.0, 20.0])],
        [-1.5, 1.5, 1.5, *np.radians([-15.0, 10.0, -25.0])],
        [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
    ]
)

TRAJECTORIES = {
    # Table I points 2 -> 3 -> 4 -> 5 -> 6 ([0.5,0.5,2] -> [2.5,2.5,2] -> [3,3,0] -> [3,2.5,2] -> [2.5,-2.5,2])
    "table1": ref.TABLE1_POSES[1:6],
    "rotating": ROTATING_WAYPOINTS,
}


@pytest.fixture(scope="module", params=sorted(TRAJECTORIES))
def trajectory(request, cogiro):
    poses = ref.quintic_path(TRAJECTORIES[request.param], TICK, v_max=SPEED, w_max=0.5)
    W = ref.wrench_matrices(cogiro.frame_points, cogiro.platform_points, poses)
    f = ref.static_wrenches(cogiro.mass, cogiro.com, poses)
    return {"name": request.param, "poses": poses, "W": W, "f": f}


def test_trajectory_is_continuous(trajectory, cogiro):
    W, f, name = trajectory["W"], trajectory["f"], trajectory["name"]
    lo, hi = cogiro.t_min, cogiro.t_max
    b = cspr.distribute_batch(W, f, lo, hi)
    assert np.all(b.status == cspr.TDStatus.OK), np.bincount(b.status)
    steps = np.abs(np.diff(b.tensions, axis=0)).max(axis=1)
    margins = np.minimum(b.tensions - lo, hi - b.tensions).min(axis=1)
    # the 1-norm LP jumps between vertices (evaluated every 10th tick, vectorised vertex enumeration)
    lp = ref.lp_vertex_solution_batch(W[::10], f[::10], lo, hi)
    lp_steps = np.abs(np.diff(lp, axis=0)).max(axis=1)
    print(
        f"\n{name}: {len(W)} ticks of {TICK * 1e3:g} ms; largest centroid step {steps.max():.4f} N/tick "
        f"(bound {STEP_BOUND} N), smallest margin {margins.min():.1f} N; LP 1-norm largest step "
        f"{lp_steps.max():.1f} N per 10 ticks"
    )
    assert steps.max() < STEP_BOUND
    # a switch to another vertex moves some cable by at least the margin: the bound would catch it
    assert margins.min() > 10 * STEP_BOUND
    assert lp_steps.max() > 20 * STEP_BOUND
    # warm-started batch agrees with the reference along the path
    sub = slice(0, None, 250)
    R = ref.reference_centroid_batch(W[sub], f[sub], lo, hi)
    assert R.feasible.all()
    assert np.abs(b.tensions[sub] - R.tensions).max() <= 1e-6 * hi


def test_tension_distributor_warm_starts(trajectory, cogiro):
    W, f = trajectory["W"], trajectory["f"]
    lo, hi = cogiro.t_min, cogiro.t_max
    n = min(len(W), 12000)
    b = cspr.distribute_batch(W[:n], f[:n], lo, hi)
    td = cspr.TensionDistributor(lo, hi, method="centroid")
    warm = np.zeros(n, bool)
    T = np.empty((n, W.shape[2]))
    for k in range(n):
        r = td.solve(W[k], f[k])
        assert r.ok
        warm[k] = r.warm_started
        T[k] = r.tensions
    print(f"\n{trajectory['name']}: {warm.mean():.2%} of {n} TensionDistributor calls warm-started")
    assert not warm[0]
    assert warm.mean() > 0.99
    np.testing.assert_allclose(T, b.tensions, rtol=0, atol=1e-9 * hi)
    td.reset()
    r = td.solve(W[0], f[0])
    assert r.ok and not r.warm_started
    r = td.solve(W[1], f[1])
    assert r.warm_started
