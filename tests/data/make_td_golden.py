"""Store the tension distribution's results as they were before the speed work (issue #14), for test_td_golden.py.

Run once, on the implementation to be preserved: ``.venv/bin/python tests/data/make_td_golden.py``. Writes
tests/data/td_golden.npz: for the 10 000 seeded reference problems (tests/td_reference.py, seed 20130506) and a
Table I trajectory, the status of every problem and method, SHA-256 digests of the full tension arrays (a
bit-for-bit check) and the tensions [N] of a seeded subset of 500 problems (a 1e-9 N check that survives
harmless reordering of floating-point operations). Small enough to keep in git (~0.2 MB).
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import cspr  # noqa: E402
import td_reference as ref  # noqa: E402
from cspr.simulation import TABLE1_WAYPOINTS_DEG  # noqa: E402

SEED = 20130506
N_PROBLEMS = 10_000
N_SUBSET = 500
TICK = 5e-4  # [s]


def digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()


def problems() -> tuple[ref.ProblemSet, np.ndarray, np.ndarray]:
    P = ref.random_problems(N_PROBLEMS, SEED, ref.load_cogiro())
    geo = P.geometry
    wp = np.array(TABLE1_WAYPOINTS_DEG, dtype=float)
    wp[:, 3:] = np.radians(wp[:, 3:])  # Table I gives angles in degrees
    poses = ref.quintic_path(wp, TICK)
    Wt = ref.wrench_matrices(geo.frame_points, geo.platform_points, poses)
    ft = ref.static_wrenches(np.full(len(poses), 150.0), geo.com, poses)
    return P, Wt, ft


def solve_all(P: ref.ProblemSet, Wt: np.ndarray, ft: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for method in ("centroid", "enumeration", "closed_form"):
        b = cspr.distribute_batch(P.W, P.f, P.t_min, P.t_max, method=method, warm_start=False)
        out[method] = (b.status, b.tensions)
    b = cspr.distribute_batch(P.W, P.f, P.t_min, P.t_max, method="centroid", warm_start=True)
    out["centroid_warm_random"] = (b.status, b.tensions)
    b = cspr.distribute_batch(Wt, ft, P.t_min, P.t_max, method="centroid", warm_start=True)
    out["trajectory_warm"] = (b.status, b.tensions)
    b = cspr.distribute_batch(Wt, ft, P.t_min, P.t_max, method="centroid", warm_start=False)
    out["trajectory_cold"] = (b.status, b.tensions)
    return out


def main() -> None:
    P, Wt, ft = problems()
    subset = np.sort(np.random.default_rng(SEED).choice(N_PROBLEMS, size=N_SUBSET, replace=False))
    data: dict[str, np.ndarray] = {"subset": subset.astype(np.int32)}
    for name, (status, T) in solve_all(P, Wt, ft).items():
        data[f"{name}/status"] = status.astype(np.int8)
        data[f"{name}/sha256"] = np.array(digest(T))
        rows = subset if len(T) == N_PROBLEMS else np.arange(0, len(T), max(1, len(T) // N_SUBSET))
        data[f"{name}/rows"] = rows.astype(np.int32)
        data[f"{name}/tensions"] = T[rows]
        print(f"{name}: {len(T)} problems, status counts {np.bincount(status).tolist()}")
    np.savez_compressed(HERE / "td_golden.npz", **data)


if __name__ == "__main__":
    main()
