"""Independent numpy/scipy reference for the tension distribution (TD) tests.

Nothing here imports ``cspr``: this module is the yardstick the C core is measured against.

Problem: given the wrench matrix W (6 x m), the wrench f (6) and per-cable bounds t_min < t_max, find t with
W t = f and t_min <= t <= t_max. With m = 8 the solutions form a polygon in the 2-D nullspace plane,
t = t_p + N lambda, t_p = W+ f, N an orthonormal basis of null(W); the centroid method returns the area centroid
of the polygon {lambda : t_min - t_p <= N lambda <= t_max - t_p} (Lamaury & Gouttefarde, Section II).

Two independent ways of computing it live here:

* :func:`reference_centroid` -- one problem at a time, the "textbook" way: SVD nullspace (scipy.linalg.null_space),
  least-squares particular solution, HiGHS LP for the Chebyshev ball (signed radius: negative when the polygon is
  empty), qhull half-space intersection and convex hull for the vertices, shoelace centroid.
* :func:`reference_centroid_batch` -- many problems at once, vectorised brute force: batched SVD, every
  2-line intersection (vertex enumeration), every 3-constraint vertex of the Chebyshev LP. Used where thousands of
  problems must be checked quickly; cross-checked against :func:`reference_centroid` in
  tests/test_td_reference_selfcheck.py.

Conventions (the project's): pose = [x, y, z, phi, theta, psi] [m, rad], R = Rx(phi) Ry(theta) Rz(psi);
W column i = [u_i ; (R b_i) x u_i], u_i the unit vector from the platform point p + R b_i to the frame point a_i;
static equilibrium f = -[M g ; (R c) x M g], g = (0, 0, -9.81) m/s^2.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import linprog, minimize
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

try:  # optional: a real QP solver for the 2-norm baseline
    import osqp  # type: ignore[import-not-found]
    from scipy import sparse
except ImportError:  # pragma: no cover - depends on the environment
    osqp = None

GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2]

REPO_ROOT = Path(__file__).resolve().parents[1]
# The published CoGiRo data (geometry, mass, reference static cases), kept in the repository with its sources.
COGIRO_JSON = REPO_ROOT / "shared" / "data" / "cogiro.json"
PROJECT_TOML = REPO_ROOT / "shared" / "robots" / "cogiro.toml"

# The paper's Fig. 1: pose [1 3 2.5 15 35 25] (m, deg), 40.9 kg platform, t in [10, 1000] N.
FIG1_POSE = np.array([1.0, 3.0, 2.5, *np.radians([15.0, 35.0, 25.0])])
FIG1_MASS = 40.9
FIG1_T_MIN = 10.0
FIG1_T_MAX = 1000.0

# The paper's Table I (poses [m], zero angles), z measured from the ground as in the CoGiRo base frame.
TABLE1_POSES = np.array(
    [
        [0.0, 0.0, 0.0, 0, 0, 0],
        [0.5, 0.5, 2.0, 0, 0, 0],
        [2.5, 2.5, 2.0, 0, 0, 0],
        [3.0, 3.0, 0.0, 0, 0, 0],
        [3.0, 2.5, 2.0, 0, 0, 0],
        [2.5, -2.5, 2.0, 0, 0, 0],
        [2.5, -3.0, 2.0, 0, 0, 0],
        [-3.0, -3.0, 0.0, 0, 0, 0],
        [-2.5, -2.5, 2.0, 0, 0, 0],
        [-0.5, -0.5, 2.0, 0, 0, 0],
    ],
    dtype=float,
)

STATUS_OK = "ok"
STATUS_DEGENERATE = "degenerate"
STATUS_INFEASIBLE = "infeasible"
STATUS_RANK_DEFICIENT = "rank_deficient"
STATUS_UNSUPPORTED = "unsupported"


# --------------------------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    """A cable robot: frame points a_i (m x 3) [m], platform points b_i (m x 3) [m], platform mass and COM."""

    frame_points: np.ndarray  # (m, 3) [m], base frame
    platform_points: np.ndarray  # (m, 3) [m], platform frame
    mass: float  # [kg]
    com: np.ndarray  # (3,) [m], platform frame
    t_min: float  # [N]
    t_max: float  # [N]
    source: str  # where the numbers came from

    @property
    def m(self) -> int:
        return int(self.frame_points.shape[0])


def load_cogiro_json(path: Path | None = None) -> dict[str, Any]:
    """The raw CoGiRo data file (geometry and reference_static_cases)."""
    p = Path(path) if path is not None else COGIRO_JSON
    with p.open(encoding="utf-8") as fh:
        return json.load(fh)


def _find_key(tree: Any, key: str) -> Any:
    """Depth-first search of a nested dict for ``key`` (the toml layout is still being written)."""
    if isinstance(tree, dict):
        if key in tree:
            return tree[key]
        for value in tree.values():
            found = _find_key(value, key)
            if found is not None:
                return found
    return None


def geometry_from_json(data: dict[str, Any] | None = None) -> Geometry:
    data = load_cogiro_json() if data is None else data
    return Geometry(
        frame_points=np.asarray(data["frame_points_m"], dtype=float),
        platform_points=np.asarray(data["platform_points_m"], dtype=float),
        mass=float(data["mass_kg"]),
        com=np.asarray(data["com_m"], dtype=float),
        t_min=float(data.get("t_min_N", 100.0)),
        t_max=float(data.get("t_max_N", 5000.0)),
        source=str(COGIRO_JSON),
    )


def geometry_from_toml(path: Path = PROJECT_TOML) -> Geometry | None:
    """The project's robot config, or None if it is absent or does not (yet) hold the keys we need."""
    if not path.is_file():
        return None
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):
        return None
    a = _find_key(data, "frame_points_m")
    b = _find_key(data, "platform_points_m")
    platform = data.get("platform", {}) if isinstance(data.get("platform"), dict) else {}
    mass = platform.get("mass_kg", _find_key(data, "mass_kg"))
    com = platform.get("com_m", _find_key(data, "com_m"))
    if a is None or b is None or mass is None or com is None:
        return None
    try:
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        com = np.asarray(com, dtype=float)
        mass = float(mass)
    except (TypeError, ValueError):
        return None
    if a.ndim != 2 or a.shape[1] != 3 or b.shape != a.shape or com.shape != (3,):
        return None
    t_min = _find_key(data, "t_min_N")
    t_max = _find_key(data, "t_max_N")
    return Geometry(
        frame_points=a,
        platform_points=b,
        mass=mass,
        com=com,
        t_min=float(t_min) if isinstance(t_min, int | float) else 100.0,
        t_max=float(t_max) if isinstance(t_max, int | float) else 5000.0,
        source=str(path),
    )


def load_cogiro(prefer_toml: bool = True) -> Geometry:
    """CoGiRo geometry: the project's shared/robots/cogiro.toml if usable, else the shared JSON."""
    if prefer_toml:
        geo = geometry_from_toml()
        if geo is not None:
            return geo
    return geometry_from_json()


# --------------------------------------------------------------------------------------------------------------
# Kinematics and statics
# --------------------------------------------------------------------------------------------------------------
def rotation_xyz(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rx(phi) Ry(theta) Rz(psi)."""
    cx, sx = math.cos(phi), math.sin(phi)
    cy, sy = math.cos(theta), math.sin(theta)
    cz, sz = math.cos(psi), math.sin(psi)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


def rotations_xyz(angles: np.ndarray) -> np.ndarray:
    """Batched Rx Ry Rz for angles (K, 3) -> (K, 3, 3)."""
    angles = np.asarray(angles, dtype=float)
    cx, sx = np.cos(angles[:, 0]), np.sin(angles[:, 0])
    cy, sy = np.cos(angles[:, 1]), np.sin(angles[:, 1])
    cz, sz = np.cos(angles[:, 2]), np.sin(angles[:, 2])
    k = angles.shape[0]
    one, zero = np.ones(k), np.zeros(k)
    rx = np.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], axis=1).reshape(k, 3, 3)
    ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], axis=1).reshape(k, 3, 3)
    rz = np.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], axis=1).reshape(k, 3, 3)
    return rx @ ry @ rz


def wrench_matrix(a: np.ndarray, b: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """W (6 x m): column i = [u_i ; (R b_i) x u_i], u_i unit vector from p + R b_i to a_i."""
    pose = np.asarray(pose, dtype=float)
    return wrench_matrices(a, b, pose[None, :])[0]


def wrench_matrices(a: np.ndarray, b: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Batched :func:`wrench_matrix` for poses (K, 6) -> (K, 6, m)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    rot = rotations_xyz(poses[:, 3:6])  # (K, 3, 3)
    rb = np.einsum("kij,mj->kmi", rot, b)  # (K, m, 3)
    d = a[None, :, :] - (poses[:, None, :3] + rb)
    u = d / np.linalg.norm(d, axis=2, keepdims=True)
    mom = np.cross(rb, u)
    return np.concatenate([u, mom], axis=2).transpose(0, 2, 1)


def static_wrench(mass: float, com: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Wrench the cables must produce for static equilibrium: f = -[M g ; (R c) x M g]."""
    pose = np.asarray(pose, dtype=float)
    return static_wrenches(np.array([mass], dtype=float), com, pose[None, :])[0]


def static_wrenches(masses: np.ndarray, com: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Batched :func:`static_wrench`: masses (K,) or scalar, poses (K, 6) -> (K, 6)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    masses = np.broadcast_to(np.asarray(masses, dtype=float), (poses.shape[0],))
    rot = rotations_xyz(poses[:, 3:6])
    rc = rot @ np.asarray(com, dtype=float)
    weight = masses[:, None] * GRAVITY[None, :]
    return -np.concatenate([weight, np.cross(rc, weight)], axis=1)


# --------------------------------------------------------------------------------------------------------------
# The reference centroid (one problem, LP + qhull)
# --------------------------------------------------------------------------------------------------------------
@dataclass
class RefResult:
    """Reference answer for one problem. Units: tensions [N]; lambda coordinates [N] (N orthonormal)."""

    status: str  # "ok", "degenerate", "infeasible", "rank_deficient", "unsupported"
    feasible: bool  # True for "ok" and "degenerate"
    tensions: np.ndarray | None  # (m,) centroid tensions, None if not feasible
    area: float  # polygon area in the lambda plane [N^2] (0 if degenerate or empty)
    vertices: np.ndarray  # (k, 2) counter-clockwise, in this result's basis N
    N: np.ndarray  # (m, 2) orthonormal nullspace basis (scipy.linalg.null_space)
    t_p: np.ndarray  # (m,) minimum-norm particular solution
    margin: float  # min over cables of min(t - t_min, t_max - t) at the tensions [N] (nan if infeasible)
    chebyshev_radius: float  # signed: > 0 inradius of the polygon, < 0 the polygon is empty [N]
    centroid: np.ndarray | None = None  # (2,) lambda_c in this result's basis
    degenerate: bool = False  # polygon is a segment or a point
    notes: list[str] = field(default_factory=list)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])


def _bounds(t_min: Any, t_max: Any, m: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.broadcast_to(np.asarray(t_min, dtype=float), (m,)).copy()
    hi = np.broadcast_to(np.asarray(t_max, dtype=float), (m,)).copy()
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise ValueError("reference: bounds must be finite with t_min < t_max")
    return lo, hi


def shoelace(vertices: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed area and area centroid of a polygon given by its ordered vertices (k, 2)."""
    v = np.asarray(vertices, dtype=float)
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * float(np.sum(cross))
    if area == 0.0:
        return 0.0, v.mean(axis=0)
    cx = float(np.sum((x + xn) * cross)) / (6.0 * area)
    cy = float(np.sum((y + yn) * cross)) / (6.0 * area)
    return area, np.array([cx, cy])


def halfplanes(N: np.ndarray, t_p: np.ndarray, t_min: np.ndarray, t_max: np.ndarray) -> tuple[np.ndarray, ...]:
    """The 2m half-planes A lambda <= c of (4); row 2k is t_k <= t_max_k, row 2k+1 is t_k >= t_min_k."""
    m = N.shape[0]
    A = np.empty((2 * m, 2))
    c = np.empty(2 * m)
    A[0::2] = N
    c[0::2] = t_max - t_p
    A[1::2] = -N
    c[1::2] = t_p - t_min
    return A, c


def chebyshev_lp(A: np.ndarray, c: np.ndarray) -> tuple[float, np.ndarray]:
    """max r s.t. A lambda + r |A_i| <= c (r free): signed Chebyshev radius and centre (HiGHS)."""
    norms = np.linalg.norm(A, axis=1)
    res = linprog(
        c=np.array([0.0, 0.0, -1.0]),
        A_ub=np.column_stack([A, norms]),
        b_ub=c,
        bounds=[(None, None)] * 3,
        method="highs",
    )
    if res.status != 0:  # bounded by construction (A has rank 2), so this is numerical trouble
        raise RuntimeError(f"reference Chebyshev LP failed: {res.message}")
    return float(res.x[2]), np.asarray(res.x[:2], dtype=float)


def _lp_extremes(A: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Points of {A lambda <= c} extreme along +-x, +-y, +-(x+y), +-(x-y) (for degenerate polygons)."""
    pts = []
    for d in ([1, 0], [0, 1], [1, 1], [1, -1]):
        for s in (1.0, -1.0):
            res = linprog(
                c=s * np.asarray(d, dtype=float),
                A_ub=A,
                b_ub=c,
                bounds=[(None, None)] * 2,
                method="highs",
            )
            if res.status == 0:
                pts.append(res.x)
    return np.asarray(pts)


def enumerate_vertices(A: np.ndarray, c: np.ndarray, tol: float) -> np.ndarray:
    """Brute-force vertices of {A lambda <= c}: all feasible 2-line intersections, deduplicated, CCW."""
    pts = []
    for i, j in itertools.combinations(range(A.shape[0]), 2):
        M = A[[i, j]]
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        if abs(det) <= 1e-12 * max(1.0, np.abs(M).max() ** 2):
            continue
        lam = np.linalg.solve(M, c[[i, j]])
        if np.all(A @ lam <= c + tol):
            pts.append(lam)
    if not pts:
        return np.zeros((0, 2))
    return order_ccw(np.asarray(pts), tol)


def order_ccw(pts: np.ndarray, tol: float) -> np.ndarray:
    """Deduplicate points within tol and order them counter-clockwise around their mean."""
    uniq: list[np.ndarray] = []
    for p in pts:
        if all(np.max(np.abs(p - q)) > tol for q in uniq):
            uniq.append(p)
    u = np.asarray(uniq)
    if u.shape[0] < 3:
        return u
    ctr = u.mean(axis=0)
    ang = np.arctan2(u[:, 1] - ctr[1], u[:, 0] - ctr[0])
    return u[np.argsort(ang)]


def reference_centroid(
    W: np.ndarray,
    f: np.ndarray,
    t_min: Any,
    t_max: Any,
    *,
    degenerate_tol: float = 1e-9,
) -> RefResult:
    """Centroid of the feasible polygon (LP + qhull reference). m - rank(W) must be 2.

    N = scipy.linalg.null_space(W) (SVD, orthonormal), t_p = lstsq(W, f) (minimum norm). degenerate_tol is
    relative to max(t_max - t_min): a Chebyshev radius below it in absolute value means the polygon is a segment
    or a point (feasible, "degenerate", tensions = segment midpoint / the point).
    """
    W = np.asarray(W, dtype=float)
    f = np.asarray(f, dtype=float)
    m = W.shape[1]
    lo, hi = _bounds(t_min, t_max, m)
    N = null_space(W)  # SVD-based, orthonormal columns
    t_p = np.linalg.lstsq(W, f, rcond=None)[0]
    if N.shape[1] != 2:
        status = STATUS_RANK_DEFICIENT if np.linalg.matrix_rank(W) < W.shape[0] else STATUS_UNSUPPORTED
        nan = float("nan")
        return RefResult(status, False, None, 0.0, np.zeros((0, 2)), N, t_p, nan, nan)
    return polygon_centroid(N, t_p, lo, hi, degenerate_tol=degenerate_tol)


def polygon_centroid(
    N: np.ndarray,
    t_p: np.ndarray,
    t_min: Any,
    t_max: Any,
    *,
    degenerate_tol: float = 1e-9,
) -> RefResult:
    """Centroid of {lambda : t_min - t_p <= N lambda <= t_max - t_p} for a given basis N (m x 2, any full-rank
    basis, not necessarily orthonormal) and particular solution t_p. The returned area and vertices are in
    these lambda coordinates; the tensions t_p + N lambda_c do not depend on the choice of (N, t_p)."""
    N = np.asarray(N, dtype=float)
    t_p = np.asarray(t_p, dtype=float)
    m = N.shape[0]
    lo, hi = _bounds(t_min, t_max, m)
    scale = float(np.max(hi - lo))
    tiny = degenerate_tol * scale
    empty = np.zeros((0, 2))
    nan = float("nan")
    A, c = halfplanes(N, t_p, lo, hi)
    norms = np.linalg.norm(A, axis=1)
    zero = norms <= 1e-12 * max(1.0, float(norms.max()))
    notes: list[str] = []
    if np.any(zero):  # a cable whose tension W alone fixes: feasible only if t_p,k is in bounds
        notes.append(f"zero rows of N: cables {sorted(set((np.flatnonzero(zero) // 2).tolist()))}")
        worst = float(np.min(c[zero]))
        if worst < -tiny:
            return RefResult(STATUS_INFEASIBLE, False, None, 0.0, empty, N, t_p, nan, worst, notes=notes)
    A_nz, c_nz = A[~zero], c[~zero]
    radius, center = chebyshev_lp(A_nz, c_nz)
    if radius < -tiny:
        return RefResult(STATUS_INFEASIBLE, False, None, 0.0, empty, N, t_p, nan, radius, notes=notes)

    degenerate = radius <= tiny
    if not degenerate:
        nz = norms[~zero]
        hs = np.column_stack([A_nz / nz[:, None], -c_nz / nz])
        try:
            inter = HalfspaceIntersection(hs, center).intersections
            hull = ConvexHull(inter)
            vertices = inter[hull.vertices]  # counter-clockwise in 2-D
        except QhullError:
            notes.append("qhull failed; brute-force vertex enumeration used")
            vertices = enumerate_vertices(A_nz, c_nz, 1e-9 * scale)
        area, lam_c = shoelace(vertices)
        if area < 0.0:  # ordering safeguard; ConvexHull returns CCW in 2-D
            vertices = vertices[::-1]
            area, lam_c = shoelace(vertices)
    else:
        # relaxed by tiny so that a polygon empty by less than the tolerance still yields its segment / point
        pts = _lp_extremes(A_nz, c_nz + tiny * norms[~zero])
        dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
        if dist[i, j] <= 100.0 * tiny:  # the relaxation blurs a point into a tiny polygon
            vertices = pts[[i]]
            lam_c = pts[i]
        else:
            vertices = pts[[i, j]]
            lam_c = 0.5 * (pts[i] + pts[j])
        area = 0.0
        notes.append("degenerate polygon (segment or point): tensions at its midpoint")
    t = t_p + N @ lam_c
    margin = float(np.min(np.minimum(t - lo, hi - t)))
    return RefResult(
        STATUS_DEGENERATE if degenerate else STATUS_OK,
        True,
        t,
        float(area),
        vertices,
        N,
        t_p,
        margin,
        radius,
        centroid=lam_c,
        degenerate=bool(degenerate),
        notes=notes,
    )


# --------------------------------------------------------------------------------------------------------------
# The reference centroid, vectorised over many problems (brute-force enumeration)
# --------------------------------------------------------------------------------------------------------------
@dataclass
class BatchRef:
    """Reference answers for K problems (m = 8). NaN where not feasible."""

    feasible: np.ndarray  # (K,) bool
    tensions: np.ndarray  # (K, m) centroid tensions (NaN rows when infeasible)
    area: np.ndarray  # (K,) [N^2], 0 when infeasible
    n_vertices: np.ndarray  # (K,) int
    chebyshev_radius: np.ndarray  # (K,) signed [N]
    margin: np.ndarray  # (K,) min distance of the tensions to the bounds [N] (NaN when infeasible)
    N: np.ndarray  # (K, m, 2)
    t_p: np.ndarray  # (K, m)
    rank_ok: np.ndarray  # (K,) bool: rank(W) == 6


_PAIRS8 = np.array(list(itertools.combinations(range(16), 2)))
_TRIPLES8 = np.array(list(itertools.combinations(range(16), 3)))


def batch_nullspace(W: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched SVD: orthonormal N (K, m, m-6), minimum-norm t_p (K, m) and the smallest singular value ratio."""
    U, S, Vt = np.linalg.svd(W, full_matrices=True)
    n = W.shape[1]
    N = Vt[:, n:, :].transpose(0, 2, 1)
    utf = np.einsum("kji,kj->ki", U, f)  # U^T f
    with np.errstate(divide="ignore", invalid="ignore"):
        t_p = np.einsum("kij,kj->ki", Vt[:, :n, :].transpose(0, 2, 1), utf / S)
    return N, t_p, S[:, -1] / S[:, 0]


def reference_centroid_batch(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any, *, chunk: int = 500) -> BatchRef:
    """Centroid for K problems (W (K, 6, 8), f (K, 6)) by brute-force enumeration, vectorised.

    Vertices: every intersection of two of the 16 lines of (4) that satisfies all 16 inequalities (to 1e-9 of the
    bound span), ordered by angle around their mean; area and centroid by the shoelace formula. Signed Chebyshev
    radius: the best of the vertices of the LP max r s.t. A lambda + r |A_i| <= c (all 3-constraint subsets).
    Degenerate (zero-area) polygons get the midpoint of their two farthest vertices.
    """
    W = np.asarray(W, dtype=float)
    f = np.asarray(f, dtype=float)
    K, n, m = W.shape
    if n != 6 or m != 8:
        raise ValueError("reference_centroid_batch supports W of shape (K, 6, 8)")
    lo, hi = _bounds(t_min, t_max, m)
    out = BatchRef(
        feasible=np.zeros(K, bool),
        tensions=np.full((K, m), np.nan),
        area=np.zeros(K),
        n_vertices=np.zeros(K, int),
        chebyshev_radius=np.full(K, np.nan),
        margin=np.full(K, np.nan),
        N=np.zeros((K, m, 2)),
        t_p=np.zeros((K, m)),
        rank_ok=np.zeros(K, bool),
    )
    for s in range(0, K, chunk):
        sl = slice(s, min(K, s + chunk))
        _batch_chunk(W[sl], f[sl], lo, hi, out, sl)
    return out


def _batch_chunk(W: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: BatchRef, sl: slice) -> None:
    K = W.shape[0]
    span = float(np.max(hi - lo))
    tol = 1e-9 * span
    N, t_p, srel = batch_nullspace(W, f)
    rank_ok = srel > 1e-12
    # half-planes A lambda <= c, rows 2k (t_max) and 2k + 1 (t_min)
    A = np.empty((K, 16, 2))
    A[:, 0::2] = N
    A[:, 1::2] = -N
    c = np.empty((K, 16))
    c[:, 0::2] = hi - t_p
    c[:, 1::2] = t_p - lo
    norms = np.linalg.norm(A, axis=2)
    zero = norms <= 1e-12
    zero_bad = np.any(zero & (c < -tol), axis=1)

    # -- signed Chebyshev radius: vertices of {(lambda, r) : A lambda + r |A| <= c}
    B = np.concatenate([A, norms[:, :, None]], axis=2)  # (K, 16, 3)
    b0, b1, b2 = (B[:, _TRIPLES8[:, i]] for i in range(3))  # (K, T, 3) each
    ct = c[:, _TRIPLES8]  # (K, T, 3)
    x12, x20, x01 = np.cross(b1, b2), np.cross(b2, b0), np.cross(b0, b1)
    det = np.einsum("kti,kti->kt", b0, x12)
    good = np.abs(det) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        sol = (ct[..., 0:1] * x12 + ct[..., 1:2] * x20 + ct[..., 2:3] * x01) / det[..., None]  # Cramer
    sol = np.where(good[..., None], sol, 0.0)
    lhs = np.matmul(sol, B.transpose(0, 2, 1))  # (K, T, 16)
    ok = good & np.all((lhs <= c[:, None, :] + tol) | zero[:, None, :], axis=2)
    r = np.where(ok, sol[..., 2], -np.inf)
    radius = r.max(axis=1)

    # -- vertices: all feasible 2-line intersections
    Ap = A[:, _PAIRS8]  # (K, P, 2, 2)
    cp = c[:, _PAIRS8]  # (K, P, 2)
    detp = Ap[..., 0, 0] * Ap[..., 1, 1] - Ap[..., 0, 1] * Ap[..., 1, 0]
    goodp = np.abs(detp) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        lx = (cp[..., 0] * Ap[..., 1, 1] - Ap[..., 0, 1] * cp[..., 1]) / detp
        ly = (Ap[..., 0, 0] * cp[..., 1] - cp[..., 0] * Ap[..., 1, 0]) / detp
    lam = np.stack([lx, ly], axis=2)  # (K, P, 2)
    lhs = np.einsum("kij,kpj->kpi", A, np.where(goodp[..., None], lam, 0.0))
    feas_p = goodp & np.all(lhs <= c[:, None, :] + tol, axis=2)
    feasible = (radius >= -tol) & rank_ok & ~zero_bad & np.any(feas_p, axis=1)

    for k in np.flatnonzero(feasible):
        pts = lam[k, feas_p[k]]
        v = order_ccw(pts, 1e-7 * span)
        if v.shape[0] >= 3:
            area, lam_c = shoelace(v)
        else:
            area = 0.0
            lam_c = v.mean(axis=0)
        if area < 1e-9 * span**2:  # degenerate: midpoint of the farthest pair
            dist = np.linalg.norm(v[:, None] - v[None, :], axis=2)
            i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
            lam_c = 0.5 * (v[i] + v[j])
            area = 0.0
        t = t_p[k] + N[k] @ lam_c
        idx = sl.start + k
        out.tensions[idx] = t
        out.area[idx] = area
        out.n_vertices[idx] = v.shape[0]
        out.margin[idx] = float(np.min(np.minimum(t - lo, hi - t)))
    base = sl.start
    out.feasible[base : base + K] = feasible
    out.chebyshev_radius[base : base + K] = np.where(zero_bad, -np.inf, radius)
    out.N[base : base + K] = N
    out.t_p[base : base + K] = t_p
    out.rank_ok[base : base + K] = rank_ok


# --------------------------------------------------------------------------------------------------------------
# Baselines
# --------------------------------------------------------------------------------------------------------------
@dataclass
class BaselineResult:
    ok: bool
    tensions: np.ndarray | None
    message: str


def lp_min_1norm(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any) -> BaselineResult:
    """min sum(t) s.t. W t = f, t_min <= t <= t_max (HiGHS). With t >= t_min >= 0 this is the 1-norm."""
    W = np.asarray(W, dtype=float)
    m = W.shape[1]
    lo, hi = _bounds(t_min, t_max, m)
    res = linprog(np.ones(m), A_eq=W, b_eq=np.asarray(f, float), bounds=list(zip(lo, hi, strict=True)), method="highs")
    if res.status != 0:
        return BaselineResult(False, None, str(res.message))
    return BaselineResult(True, np.asarray(res.x), str(res.message))


def qp_min_2norm(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any) -> BaselineResult:
    """min |t|^2 s.t. W t = f, t_min <= t <= t_max (OSQP if installed, else SLSQP)."""
    W = np.asarray(W, dtype=float)
    f = np.asarray(f, dtype=float)
    m = W.shape[1]
    lo, hi = _bounds(t_min, t_max, m)
    if osqp is not None:
        P = sparse.csc_matrix(np.eye(m))
        Acon = sparse.csc_matrix(np.vstack([W, np.eye(m)]))
        solver = osqp.OSQP()
        solver.setup(
            P=P,
            q=np.zeros(m),
            A=Acon,
            l=np.concatenate([f, lo]),
            u=np.concatenate([f, hi]),
            verbose=False,
            eps_abs=1e-9,
            eps_rel=1e-9,
            polishing=True,
            max_iter=20000,
        )
        res = solver.solve(raise_error=False)
        ok = str(res.info.status).lower().startswith("solved")
        return BaselineResult(ok, np.asarray(res.x) if ok else None, str(res.info.status))
    x0 = np.clip(np.linalg.lstsq(W, f, rcond=None)[0], lo, hi)
    res = minimize(
        lambda t: float(t @ t),
        x0,
        jac=lambda t: 2.0 * t,
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "eq", "fun": lambda t: W @ t - f, "jac": lambda t: W}],
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )
    return BaselineResult(bool(res.success), np.asarray(res.x) if res.success else None, str(res.message))


def closed_form(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any) -> tuple[np.ndarray, bool]:
    """Pott's closed form t = t_m + W+ (f - W t_m), t_m = (t_min + t_max) / 2; returns (t, in_bounds)."""
    W = np.asarray(W, dtype=float)
    lo, hi = _bounds(t_min, t_max, W.shape[1])
    t_m = 0.5 * (lo + hi)
    t = t_m + np.linalg.pinv(W) @ (np.asarray(f, float) - W @ t_m)
    return t, bool(np.all((t >= lo) & (t <= hi)))


def closed_form_batch(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any) -> tuple[np.ndarray, np.ndarray]:
    """Batched :func:`closed_form`: (K, m) tensions and (K,) in-bounds flags."""
    W = np.asarray(W, dtype=float)
    lo, hi = _bounds(t_min, t_max, W.shape[2])
    t_m = 0.5 * (lo + hi)
    rhs = np.asarray(f, float) - W @ t_m
    t = t_m + np.einsum("kij,kj->ki", np.linalg.pinv(W), rhs)
    return t, np.all((t >= lo) & (t <= hi), axis=1)


# --------------------------------------------------------------------------------------------------------------
# Problem generators
# --------------------------------------------------------------------------------------------------------------
@dataclass
class ProblemSet:
    poses: np.ndarray  # (K, 6) [m, rad]
    masses: np.ndarray  # (K,) [kg]
    extra: np.ndarray  # (K, 6) perturbation added to the static wrench [N, N m]
    W: np.ndarray  # (K, 6, m)
    f: np.ndarray  # (K, 6)
    t_min: float  # [N]
    t_max: float  # [N]
    seed: int
    geometry: Geometry

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """Poses across the CoGiRo workspace: x in [-6, 6], y in [-4.5, 4.5], z in [0.2, 4.5] m; angles up to
    +-30 deg per axis (a quarter exactly zero, a quarter within +-1 deg)."""
    pos = np.column_stack([rng.uniform(-6.0, 6.0, n), rng.uniform(-4.5, 4.5, n), rng.uniform(0.2, 4.5, n)])
    ang = rng.uniform(-np.radians(30.0), np.radians(30.0), (n, 3))
    kind = rng.uniform(size=n)
    ang[kind < 0.25] = 0.0
    near = (kind >= 0.25) & (kind < 0.5)
    ang[near] = rng.uniform(-np.radians(1.0), np.radians(1.0), (int(near.sum()), 3))
    return np.column_stack([pos, ang])


def random_problems(n: int, seed: int, geometry: Geometry | None = None) -> ProblemSet:
    """Seeded TD problems on CoGiRo: random poses, static wrenches for masses in [40, 500] kg, plus (on 70 % of
    the problems) a random extra wrench with forces up to +-300 N and moments up to +-150 N m.
    Bounds: the geometry's [t_min, t_max] (CoGiRo: [100, 5000] N). Feasible and infeasible problems both occur."""
    geo = load_cogiro() if geometry is None else geometry
    rng = np.random.default_rng(seed)
    poses = random_poses(n, rng)
    masses = rng.uniform(40.0, 500.0, n)
    extra = np.column_stack([rng.uniform(-300.0, 300.0, (n, 3)), rng.uniform(-150.0, 150.0, (n, 3))])
    extra[rng.uniform(size=n) < 0.3] = 0.0
    W = wrench_matrices(geo.frame_points, geo.platform_points, poses)
    f = static_wrenches(masses, geo.com, poses) + extra
    return ProblemSet(poses, masses, extra, W, f, geo.t_min, geo.t_max, seed, geo)


def quintic_path(waypoints: np.ndarray, dt: float, v_max: float = 0.5, w_max: float = 0.5) -> np.ndarray:
    """Straight segments between waypoints (K, 6) with quintic time scaling (zero velocity and acceleration at
    every waypoint), each segment timed so that its peak speed is v_max [m/s] and its peak angular rate (per
    Euler angle) w_max [rad/s]. Sampled every dt [s]; returns poses (T, 6)."""
    wp = np.asarray(waypoints, dtype=float)
    out = [wp[:1]]
    for p0, p1 in itertools.pairwise(wp):
        d = p1 - p0
        lin = float(np.linalg.norm(d[:3]))
        rot = float(np.max(np.abs(d[3:])))
        duration = max(1.875 * lin / v_max, 1.875 * rot / w_max, dt)  # quintic peak rate = 1.875 L / T
        steps = max(1, math.ceil(duration / dt))
        s = np.arange(1, steps + 1) / steps
        h = 10 * s**3 - 15 * s**4 + 6 * s**5
        out.append(p0 + h[:, None] * d)
    return np.concatenate(out, axis=0)


def lp_vertex_solution_batch(W: np.ndarray, f: np.ndarray, t_min: Any, t_max: Any) -> np.ndarray:
    """The 1-norm LP optimum for K problems (W (K, 6, 8)), vectorised: the feasible 2-line intersection with the
    smallest sum of tensions (an LP optimum is attained at a vertex). NaN rows when infeasible."""
    W = np.asarray(W, dtype=float)
    K, _, m = W.shape
    lo, hi = _bounds(t_min, t_max, m)
    tol = 1e-9 * float(np.max(hi - lo))
    N, t_p, _ = batch_nullspace(W, f)
    A = np.empty((K, 16, 2))
    A[:, 0::2] = N
    A[:, 1::2] = -N
    c = np.empty((K, 16))
    c[:, 0::2] = hi - t_p
    c[:, 1::2] = t_p - lo
    Ap = A[:, _PAIRS8]
    cp = c[:, _PAIRS8]
    detp = Ap[..., 0, 0] * Ap[..., 1, 1] - Ap[..., 0, 1] * Ap[..., 1, 0]
    goodp = np.abs(detp) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        lx = (cp[..., 0] * Ap[..., 1, 1] - Ap[..., 0, 1] * cp[..., 1]) / detp
        ly = (Ap[..., 0, 0] * cp[..., 1] - cp[..., 0] * Ap[..., 1, 0]) / detp
    lam = np.where(goodp[..., None], np.stack([lx, ly], axis=2), 0.0)
    lhs = np.einsum("kij,kpj->kpi", A, lam)
    feas = goodp & np.all(lhs <= c[:, None, :] + tol, axis=2)
    t = t_p[:, None, :] + np.einsum("kij,kpj->kpi", N, lam)  # (K, P, m)
    cost = np.where(feas, t.sum(axis=2), np.inf)
    best = np.argmin(cost, axis=1)
    sol = t[np.arange(K), best]
    sol[~np.any(feas, axis=1)] = np.nan
    return sol


def residual_ok(W: np.ndarray, f: np.ndarray, t: np.ndarray, rel: float) -> bool:
    """|W t - f|_inf <= rel * max(|f|_inf, max(|W| |t|)) (the backward-error scale of the product)."""
    W = np.asarray(W, dtype=float)
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    scale = max(float(np.max(np.abs(f))), float(np.max(np.abs(W) @ np.abs(t))), np.finfo(float).tiny)
    return bool(np.max(np.abs(W @ t - f)) <= rel * scale)


def synthetic_problem(N_design: np.ndarray, t0: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 6 x m wrench matrix whose nullspace is range(N_design) (rank 2) and f = W t0.

    With this W, the solutions of W t = f are exactly t0 + N_design mu: the polygon can be designed in mu
    coordinates and its centroid t0 + N_design mu_c is the expected answer (centroids follow affine maps)."""
    N_design = np.asarray(N_design, dtype=float)
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(N_design, mode="complete")  # first 2 columns span range(N_design)
    comp = Q[:, 2:]  # (m, m-2) orthonormal complement
    mix = rng.normal(size=(comp.shape[1], comp.shape[1]))
    mix += 3.0 * np.eye(comp.shape[1])  # keep it well conditioned
    W = mix @ comp.T
    return W, W @ np.asarray(t0, dtype=float)


def polygon_area_in_tension_plane(vertices: np.ndarray, N: np.ndarray) -> float:
    """Area in the tension plane of the image of a lambda-polygon under lambda -> N lambda."""
    if vertices.shape[0] < 3:
        return 0.0
    area, _ = shoelace(vertices)
    gram = N.T @ N
    return abs(area) * math.sqrt(max(float(np.linalg.det(gram)), 0.0))
