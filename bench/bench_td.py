"""Benchmarks of the tension distribution (``make bench``).

Times, on CoGiRo problems, every stage in C (wrench matrix, nullspace, centroid walk cold and warm-started,
the enumeration baseline, the closed form) through ``cspr._core.bench`` (loops in C, the clock read around each
pass), then the Python entry points, then scipy's HiGHS LP (minimum 1-norm) and OSQP (minimum 2-norm) per call.
Prints a table and the ratios from this same run; writes ``out/bench_td.json``.

Usage: python bench/bench_td.py [--problems K] [--passes P] [--lp-problems N] [--quick]
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import cspr
import numpy as np
import scipy
import scipy.optimize
import scipy.sparse
from bench_machine import machine_line as machine
from cspr import _core
from cspr.robot import Robot

log = logging.getLogger("bench_td")
STAGES = {
    "wrench_matrix": 0,
    "nullspace_qr": 1,
    "centroid_cold": 2,
    "centroid_warm": 3,
    "enumeration": 4,
    "closed_form": 5,
}


def trajectory_poses(k: int, dt: float = 5e-4) -> np.ndarray:
    """A smooth closed path through the workspace sampled at the 2 kHz tick [m, rad] (about 0.5 m/s)."""
    s = np.arange(k) * dt
    w = 2 * np.pi / 40.0  # one loop in 40 s
    poses = np.zeros((k, 6))
    poses[:, 0] = 3.0 * np.sin(w * s)
    poses[:, 1] = 2.0 * np.sin(2 * w * s)
    poses[:, 2] = 2.0 + 0.8 * np.sin(3 * w * s)
    poses[:, 3] = np.radians(5) * np.sin(w * s)
    poses[:, 4] = np.radians(5) * np.cos(w * s)
    poses[:, 5] = np.radians(10) * np.sin(0.5 * w * s)
    return poses


def random_poses(k: int, rng: np.random.Generator) -> np.ndarray:
    """Poses spread over the central workspace, statically feasible for the platform alone (mostly)."""
    poses = np.column_stack(
        [
            rng.uniform(-4, 4, k),
            rng.uniform(-3, 3, k),
            rng.uniform(0.5, 3.5, k),
            rng.uniform(-0.2, 0.2, k),
            rng.uniform(-0.2, 0.2, k),
            rng.uniform(-0.3, 0.3, k),
        ]
    )
    return poses


def problems(robot: Robot, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    W = np.stack([robot.wrench_matrix(p) for p in poses])
    f = np.stack([robot.static_wrench(p) for p in poses])
    return W, f


def c_stage_ns(stage: str, robot: Robot, poses: np.ndarray, W: np.ndarray, f: np.ndarray, passes: int) -> dict:
    """Per-pass mean [ns per call]; returns median and best over passes."""
    lo = np.full(robot.m, float(robot.t_min[0]))
    hi = np.full(robot.m, float(robot.t_max[0]))
    out = np.zeros(passes)
    a = np.ascontiguousarray(robot.frame_points)
    b = np.ascontiguousarray(robot.platform_points)
    _core.bench(STAGES[stage], W, f, lo, hi, a, b, np.ascontiguousarray(poses), robot.m, len(poses), passes, out)
    return {"median_ns": float(np.median(out)), "best_ns": float(out.min())}


def per_call_ns(fn, items: list, repeats: int = 1) -> float:
    """Median wall time of fn(item) over the items [ns]."""
    times = []
    for _ in range(repeats):
        for it in items:
            t0 = time.perf_counter_ns()
            fn(it)
            times.append(time.perf_counter_ns() - t0)
    return float(np.median(times))


def lp_highs(W: np.ndarray, f: np.ndarray, lo: float, hi: float) -> np.ndarray | None:
    m = W.shape[1]
    res = scipy.optimize.linprog(np.ones(m), A_eq=W, b_eq=f, bounds=[(lo, hi)] * m, method="highs")
    return res.x if res.status == 0 else None


class OsqpQP:
    """Minimum 2-norm tensions by OSQP, set up once and updated per problem (its fastest use)."""

    def __init__(self, W0: np.ndarray, lo: float, hi: float) -> None:
        import osqp

        m = W0.shape[1]
        self.m = m
        self.lo, self.hi = lo, hi
        A = scipy.sparse.csc_matrix(np.vstack([W0, np.eye(m)]) + 0.0)
        # keep a dense pattern for W's block so updates keep the structure
        self.A_pattern = scipy.sparse.csc_matrix(np.vstack([np.ones_like(W0), np.eye(m)]))
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=scipy.sparse.eye(m, format="csc"),
            q=np.zeros(m),
            A=self._values(W0),
            l=np.r_[np.zeros(6), np.full(m, lo)],
            u=np.r_[np.zeros(6), np.full(m, hi)],
            verbose=False,
            eps_abs=1e-6,
            eps_rel=1e-9,
            max_iter=20000,
            polish=True,
        )
        del A

    def _values(self, W: np.ndarray) -> scipy.sparse.csc_matrix:
        dense = np.vstack([W, np.eye(self.m)])
        Apat = self.A_pattern.copy()
        Apat.data = dense.T.ravel()[np.flatnonzero(np.vstack([np.ones_like(W), np.eye(self.m)]).T.ravel())]
        return Apat

    def solve(self, W: np.ndarray, f: np.ndarray) -> np.ndarray | None:
        self.solver.update(
            Ax=self._values(W).data,
            l=np.r_[f, np.full(self.m, self.lo)],
            u=np.r_[f, np.full(self.m, self.hi)],
        )
        res = self.solver.solve()
        return res.x if res.info.status_val in (1, 2) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problems", type=int, default=4000, help="problems per pass (trajectory ticks)")
    ap.add_argument("--passes", type=int, default=30)
    ap.add_argument("--lp-problems", type=int, default=300)
    ap.add_argument("--quick", action="store_true", help="a short run (CI smoke)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_td.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.quick:
        args.problems, args.passes, args.lp_problems = 500, 5, 30

    robot = Robot.load("cogiro")
    t_lo, t_hi = float(robot.t_min[0]), float(robot.t_max[0])
    rng = np.random.default_rng(12345)
    traj = trajectory_poses(args.problems)
    rand = random_poses(args.problems, rng)
    W_traj, f_traj = problems(robot, traj)
    W_rand, f_rand = problems(robot, rand)
    batch = cspr.distribute_batch(W_traj, f_traj, t_lo, t_hi)
    feasible = int(batch.ok.sum())
    log.info("machine: %s", machine())
    log.info(
        "CoGiRo, t in [%g, %g] N; trajectory of %d ticks (%d feasible); %d passes",
        t_lo,
        t_hi,
        args.problems,
        feasible,
        args.passes,
    )

    rows: dict[str, dict] = {}
    rows["wrench_matrix"] = c_stage_ns("wrench_matrix", robot, traj, W_traj, f_traj, args.passes)
    rows["nullspace_qr"] = c_stage_ns("nullspace_qr", robot, traj, W_traj, f_traj, args.passes)
    rows["centroid_warm"] = c_stage_ns("centroid_warm", robot, traj, W_traj, f_traj, args.passes)
    rows["centroid_cold"] = c_stage_ns("centroid_cold", robot, rand, W_rand, f_rand, args.passes)
    rows["centroid_cold_traj"] = c_stage_ns("centroid_cold", robot, traj, W_traj, f_traj, args.passes)
    rows["enumeration"] = c_stage_ns("enumeration", robot, traj, W_traj, f_traj, args.passes)
    rows["closed_form"] = c_stage_ns("closed_form", robot, traj, W_traj, f_traj, args.passes)
    # the core's own per-call clock (includes two clock reads per call)
    rows["centroid_warm_self_reported"] = {
        "median_ns": float(np.median(batch.compute_ns)),
        "p99_ns": float(np.percentile(batch.compute_ns, 99)),
        "max_ns": float(batch.compute_ns.max()),
    }
    t0 = time.perf_counter_ns()
    reps = 5
    for _ in range(reps):
        cspr.distribute_batch(W_traj, f_traj, t_lo, t_hi)
    rows["distribute_batch_per_problem"] = {"median_ns": (time.perf_counter_ns() - t0) / (reps * args.problems)}
    idx = list(range(0, args.problems, max(1, args.problems // 1000)))
    rows["distribute_python_per_call"] = {
        "median_ns": per_call_ns(lambda i: cspr.distribute(W_traj[i], f_traj[i], t_lo, t_hi), idx)
    }
    lp_idx = list(range(0, args.problems, max(1, args.problems // args.lp_problems)))[: args.lp_problems]
    rows["scipy_highs_lp_per_call"] = {
        "median_ns": per_call_ns(lambda i: lp_highs(W_traj[i], f_traj[i], t_lo, t_hi), lp_idx),
        "scipy": scipy.__version__,
    }
    qp = OsqpQP(W_traj[0], t_lo, t_hi)
    rows["osqp_qp_per_call"] = {"median_ns": per_call_ns(lambda i: qp.solve(W_traj[i], f_traj[i]), lp_idx)}

    full = rows["centroid_warm"]["median_ns"]
    ratios = {
        "enumeration / centroid_warm": rows["enumeration"]["median_ns"] / full,
        "centroid_cold / centroid_warm (same trajectory)": rows["centroid_cold_traj"]["median_ns"] / full,
        "scipy_highs_lp / centroid_warm": rows["scipy_highs_lp_per_call"]["median_ns"] / full,
        "osqp_qp / centroid_warm": rows["osqp_qp_per_call"]["median_ns"] / full,
        "scipy_highs_lp / distribute (Python call)": rows["scipy_highs_lp_per_call"]["median_ns"]
        / rows["distribute_python_per_call"]["median_ns"],
    }
    print()
    print(f"{'stage':42s} {'median ns/call':>16s}")
    for name, r in rows.items():
        print(f"{name:42s} {r['median_ns']:16.1f}")
    print()
    for name, v in ratios.items():
        print(f"{name:52s} {v:10.1f} x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "machine": machine(),
                "problems": args.problems,
                "passes": args.passes,
                "rows": rows,
                "ratios": ratios,
            },
            indent=2,
        )
    )
    log.info("\nwritten %s", args.out)


if __name__ == "__main__":
    main()
