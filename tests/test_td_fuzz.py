"""Property-based fuzzing of the tension distribution core (hypothesis, derandomised, bounded).

Arbitrary W (CoGiRo poses inside and far outside the workspace, scaled to huge and tiny magnitudes, random
entries, duplicated / zero / parallel columns, low rank, non-finite entries), wrenches and bounds (scalar or
per-cable, inverted, equal, non-finite). The core must never crash or hang, must always return a known status,
and whenever the status is ok/degenerate the tensions must lie in [t_min, t_max] exactly and solve W t = f.
"""

from __future__ import annotations

import faulthandler
import time

import cspr
import numpy as np
import pytest
import td_reference as ref
from cspr.tension_distribution import METHODS
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

STATUS_NAMES = {s.name.lower() for s in cspr.TDStatus}
CALL_LIMIT_S = 1.0  # a single call is microseconds; anything near a second is a hang in the making
HANG_ABORT_S = 120.0  # faulthandler aborts the whole run (with tracebacks) if a test gets stuck
RESIDUAL_REL = 1e-8
MODERATE = 1e9  # [N, m]: inputs up to this size must not be refused as invalid

FUZZ = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)

_GEO = ref.load_cogiro()

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
weird = st.one_of(
    finite,
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, 1.7e308, np.nan, np.inf, -np.inf]),
)


@pytest.fixture(autouse=True)
def _hang_guard():
    faulthandler.dump_traceback_later(HANG_ABORT_S, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


@st.composite
def cogiro_pose(draw):
    wide = draw(st.booleans())
    lim = 25.0 if wide else 6.0
    x = draw(st.floats(-lim, lim))
    y = draw(st.floats(-lim, lim))
    z = draw(st.floats(-10.0 if wide else 0.2, 15.0 if wide else 4.5))
    ang = draw(st.lists(st.floats(-np.pi, np.pi) if wide else st.floats(-0.6, 0.6), min_size=3, max_size=3))
    return np.array([x, y, z, *ang])


@st.composite
def wrench_matrix(draw, m):
    kind = draw(st.sampled_from(["cogiro", "scaled", "random", "columns", "low_rank", "arbitrary", "poke"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind in ("cogiro", "scaled", "poke") and m == 8:
        pose = draw(cogiro_pose())
        with np.errstate(all="ignore"):
            W = ref.wrench_matrix(_GEO.frame_points, _GEO.platform_points, pose)
        if kind == "scaled":
            W = W * 10.0 ** draw(st.integers(-300, 300))
        elif kind == "poke":
            i, j = draw(st.integers(0, 5)), draw(st.integers(0, m - 1))
            W[i, j] = draw(weird)
        return W
    if kind == "columns":  # duplicated, zero, parallel and anti-parallel columns
        W = rng.normal(size=(6, m))
        for _ in range(draw(st.integers(1, 4))):
            i, j = rng.choice(m, 2, replace=False)
            op = draw(st.sampled_from(["dup", "zero", "scale", "neg"]))
            W[:, i] = {"dup": W[:, j], "zero": 0.0, "scale": 3.0 * W[:, j], "neg": -W[:, j]}[op]
        return W
    if kind == "low_rank":
        r = draw(st.integers(0, 6))
        return rng.normal(size=(6, r)) @ rng.normal(size=(r, m))
    if kind == "arbitrary":
        return draw(hnp.arrays(np.float64, (6, m), elements=weird))
    scale = 10.0 ** draw(st.integers(-12, 12))
    return rng.normal(size=(6, m)) * scale


@st.composite
def wrench(draw, W):
    kind = draw(st.sampled_from(["static", "feasible", "random", "arbitrary", "zero"]))
    m = W.shape[1]
    if kind == "static":
        pose = draw(cogiro_pose())
        return ref.static_wrench(draw(st.floats(0.0, 2000.0)), _GEO.com, pose) + draw(
            hnp.arrays(np.float64, 6, elements=st.floats(-500, 500))
        )
    if kind == "feasible":  # f = W t for some t in [100, 5000]: feasible for those bounds (if W is finite)
        t = draw(hnp.arrays(np.float64, m, elements=st.floats(100.0, 5000.0)))
        with np.errstate(all="ignore"):
            return W @ t
    if kind == "zero":
        return np.zeros(6)
    if kind == "arbitrary":
        return draw(hnp.arrays(np.float64, 6, elements=weird))
    return draw(hnp.arrays(np.float64, 6, elements=finite))


@st.composite
def bounds(draw, m):
    kind = draw(st.sampled_from(["cogiro", "scalar", "vector", "weird"]))
    if kind == "cogiro":
        return 100.0, 5000.0
    if kind == "scalar":
        lo = draw(st.floats(-1e4, 1e4))
        return lo, lo + draw(st.floats(0.0, 1e5))
    if kind == "vector":
        lo = draw(hnp.arrays(np.float64, m, elements=st.floats(-1e4, 1e4)))
        span = draw(hnp.arrays(np.float64, m, elements=st.floats(0.0, 1e4)))
        return lo, lo + span
    lo = draw(st.one_of(weird, hnp.arrays(np.float64, m, elements=weird)))
    hi = draw(st.one_of(weird, hnp.arrays(np.float64, m, elements=weird)))
    return lo, hi


@st.composite
def problems(draw):
    m = draw(st.sampled_from([8, 8, 8, 8, 8, 6, 7, 10, 16]))
    W = draw(wrench_matrix(m))
    f = draw(wrench(W))
    lo, hi = draw(bounds(m))
    return W, f, lo, hi


def scaled_residual_ok(W: np.ndarray, f: np.ndarray, t: np.ndarray) -> bool:
    """W t = f to RESIDUAL_REL of max(|f|, |W| |t|, ||W|| ||t||), evaluated on W and f scaled by a power of two
    (exact) so that huge entries do not overflow the check itself. The normwise term (infinity norms: the
    standard backward error of a product) is there for f = 0 with a zero column in W, which the fuzzer draws:
    t may then put its tension on that cable (0.5 N of free tension), |W| |t| sees only the ~1e-17 N rounding
    left on the others, and a residual of 4e-17 N failed a componentwise check it could never meet."""
    big = max(float(np.max(np.abs(W))), float(np.max(np.abs(f))), np.finfo(float).tiny)
    s = 2.0 ** -np.frexp(big)[1]
    Ws, fs = W * s, f * s
    if ref.residual_ok(Ws, fs, t, RESIDUAL_REL):
        return True
    normwise = float(np.max(np.sum(np.abs(Ws), axis=1))) * float(np.max(np.abs(t)))
    return bool(np.max(np.abs(Ws @ t - fs)) <= RESIDUAL_REL * normwise)


def check_result(r, W, f, lo, hi, method) -> None:
    m = W.shape[1]
    assert r.status in STATUS_NAMES, r.status
    assert r.status_code == int(cspr.TDStatus[r.status.upper()])
    assert isinstance(r.message, str) and r.message
    valid = (
        np.all(np.isfinite(W))
        and np.all(np.isfinite(f))
        and np.all(np.isfinite(lo))
        and np.all(np.isfinite(hi))
        and np.all(np.asarray(lo) < np.asarray(hi))
    )
    if not valid:
        assert r.status == "invalid_input", r.status
    # finite, ordered and of moderate size (the core may refuse absurd magnitudes as invalid input)
    moderate = valid and max(float(np.max(np.abs(x))) for x in (W, f, lo, hi)) <= MODERATE
    if moderate:
        assert r.status != "invalid_input", r.status
        if method != "closed_form" and m != 8:
            assert r.status == "unsupported", r.status
    if method == "closed_form":
        assert r.status not in ("unsupported", "degenerate", "iteration_limit")
    if not r.ok:
        assert r.tensions is None
        return
    t = r.tensions
    assert t.shape == (m,) and np.all(np.isfinite(t))
    lo_v = np.broadcast_to(np.asarray(lo, dtype=float), (m,))
    hi_v = np.broadcast_to(np.asarray(hi, dtype=float), (m,))
    assert np.all(t >= lo_v) and np.all(t <= hi_v), (t, lo_v, hi_v)
    assert scaled_residual_ok(W, f, t), np.abs(W @ t - f).max()


@pytest.mark.parametrize("method", METHODS)
@FUZZ
@given(problem=problems())
def test_fuzz_single_calls(method, problem):
    W, f, lo, hi = problem
    start = time.perf_counter()
    r = cspr.distribute(W, f, lo, hi, method=method)
    assert time.perf_counter() - start < CALL_LIMIT_S
    check_result(r, W, f, lo, hi, method)


@FUZZ
@given(
    problem_list=st.lists(problems(), min_size=1, max_size=12),
    method=st.sampled_from(METHODS),
    data=st.data(),
)
def test_fuzz_sequences_warm_started(problem_list, method, data):
    """Sequences of unrelated problems through a warm-started distributor and the batch call: warm memory
    from an earlier, different (or invalid) problem must never leak into a later answer."""
    m = problem_list[0][0].shape[1]
    seq = [p for p in problem_list if p[0].shape[1] == m]
    lo, hi = data.draw(bounds(m))
    td = cspr.TensionDistributor(lo, hi, method=method)
    singles = []
    for W, f, _, _ in seq:
        start = time.perf_counter()
        r = td.solve(W, f)
        assert time.perf_counter() - start < CALL_LIMIT_S
        check_result(r, W, f, lo, hi, method)
        singles.append(cspr.distribute(W, f, lo, hi, method=method))
    Wb = np.stack([p[0] for p in seq])
    fb = np.stack([p[1] for p in seq])
    b = cspr.distribute_batch(Wb, fb, lo, hi, method=method)
    assert b.status.shape == (len(seq),) and b.tensions.shape == (len(seq), m)
    for k, (W, f, _, _) in enumerate(seq):
        status = cspr.TDStatus(int(b.status[k]))
        ok = status in (cspr.TDStatus.OK, cspr.TDStatus.DEGENERATE)
        assert np.all(np.isnan(b.tensions[k])) != ok
        deterministic = {cspr.TDStatus.INVALID_INPUT, cspr.TDStatus.UNSUPPORTED}
        if status in deterministic or singles[k].status_code in deterministic:
            assert status == singles[k].status_code
        if ok:
            t = b.tensions[k]
            lo_v = np.broadcast_to(np.asarray(lo, dtype=float), (m,))
            hi_v = np.broadcast_to(np.asarray(hi, dtype=float), (m,))
            assert np.all(t >= lo_v) and np.all(t <= hi_v)
            assert scaled_residual_ok(W, f, t)


def pinched_problem(seed: int, pinch: float):
    """A random designed polygon pinched to a slab of width ~pinch [N] (cable 1's row = -s * cable 0's row).
    The other cables sit mid-range (t0 = 2550 N), so when the slab is thin the polygon is nearly symmetric
    and its centroid is close to t0."""
    rng = np.random.default_rng(seed)
    N_d = rng.normal(size=(8, 2)) * 0.05
    N_d[0] = rng.normal(size=2)
    N_d[1] = -N_d[0] * rng.choice([1.0, 10.0 ** rng.uniform(-3, 3)])
    t0 = np.full(8, 2550.0)
    t0[0] = 100.0
    t0[1] = 100.0 + pinch
    W, f = ref.synthetic_problem(N_d, t0, seed % 1000)
    return W, f, t0


PINCHED = {
    "seed": st.integers(0, 2**32 - 1),
    "pinch": st.one_of(st.floats(-1e-6, 1e-6), st.floats(-0.1, 0.1), st.sampled_from([0.0, 1e-9, 1e-12])),
    "method": st.sampled_from(("centroid", "enumeration")),
}


@FUZZ
@given(**PINCHED)
@example(seed=9854, pinch=9.047920520624814e-07, method="centroid")  # found: iteration_limit
def test_fuzz_near_degenerate_polygons(seed, pinch, method):
    """Polygons pinched to within +-0.1 N of a segment: admissible whenever ok, and ok when really feasible."""
    W, f, _ = pinched_problem(seed, pinch)
    r = cspr.distribute(W, f, 100.0, 5000.0, method=method)
    check_result(r, W, f, 100.0, 5000.0, method)
    if pinch > 1e-7:  # 2e-11 of t_max: well above roundoff, the slab is really there
        assert r.ok, (r.status, pinch)
    rr = ref.reference_centroid(W, f, 100.0, 5000.0)
    if rr.chebyshev_radius < -1e-6 * 5000.0:  # empty, away from the boundary (as in test_td_reference)
        assert r.status == "infeasible", (r.status, pinch)


@FUZZ
@given(**PINCHED)
@example(seed=2, pinch=8.379616362889854e-05, method="centroid")  # found: walk skips a vertex, 817 N off
@example(seed=9854, pinch=9.047920520624814e-07, method="enumeration")  # found: 347 N off the centroid
@example(seed=264520493, pinch=1e-06, method="centroid")  # found in CI: walk closed early on a sliver, 817 N off
def test_fuzz_near_degenerate_centroid(seed, pinch, method):
    """A thin polygon's answer stays at its centroid (the reference's; t0 by symmetry when the slab is
    negligible), to 1e-3 t_max: no vertex may be lost on the way round."""
    W, f, _ = pinched_problem(seed, pinch)
    r = cspr.distribute(W, f, 100.0, 5000.0, method=method)
    rr = ref.reference_centroid(W, f, 100.0, 5000.0)
    # Where the reference and the core classify the sliver differently (a polygon a few tolerances wide is a thin
    # quadrilateral for one, a segment for the other) the centroid itself is ill-defined: a wedge's area centroid
    # sits at 1/3 of its length, a segment's midpoint at 1/2. Both answers are admissible (checked elsewhere);
    # compare where both agree on what the polygon is.
    if r.ok and rr.feasible and (r.status == "degenerate") == rr.degenerate:
        np.testing.assert_allclose(r.tensions, rr.tensions, rtol=0, atol=1e-3 * 5000.0)
