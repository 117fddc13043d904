"""Benchmarks of the tension distribution (``make bench``).

Times, on CoGiRo problems, every stage in C (wrench matrix, nullspace, centroid walk cold and warm-started, the
core's enumeration, a textbook Mikelsons-style enumeration, the closed form) through ``cspr._core.bench``: loops in
C with the clock read around every call, the clock pair's own cost (its minimum) subtracted. Then the Python entry
points as minimum-of-chunks (the mean of a chunk of calls short enough to fit in one scheduler slice; the minimum
chunk is the unpreempted cost), then scipy's HiGHS LP (minimum 1-norm) and OSQP (minimum 2-norm) per call.
Every figure: min, p50, p99, and the spread of the per-pass p50 (min-max over passes). Ratios from this same run,
each labelled. Writes ``out/bench_td.json``.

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
    "textbook_enumeration": 6,
    "clock_pair": 7,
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
    """Per-call times of a C stage [ns]: min, p50, p99 over all calls, the per-pass p50 spread (clock cost removed)."""
    lo = np.full(robot.m, float(robot.t_min[0]))
    hi = np.full(robot.m, float(robot.t_max[0]))
    K = len(poses)
    a = np.ascontiguousarray(robot.frame_points)
    b = np.ascontiguousarray(robot.platform_points)

    def run(code: int) -> np.ndarray:
        out = np.zeros(passes * K)
        _core.bench(code, W, f, lo, hi, a, b, np.ascontiguousarray(poses), robot.m, K, passes, out)
        return out.reshape(passes, K)

    clock = float(run(STAGES["clock_pair"]).min())
    t = run(STAGES[stage]) - clock
    per_pass = np.median(t, axis=1)
    return {
        "min_ns": float(t.min()),
        "p50_ns": float(np.median(t)),
        "p99_ns": float(np.percentile(t, 99)),
        "p50_pass_min_ns": float(per_pass.min()),
        "p50_pass_max_ns": float(per_pass.max()),
        "clock_pair_ns": clock,
        "calls": int(t.size),
    }


def chunked_ns(fn, n: int, chunk: int, repeats: int) -> dict:
    """Minimum-of-chunks timing of fn(i) for i in range(n) [ns per call]: the mean over `chunk` consecutive calls,
    for every chunk of every repeat; min (unpreempted), p50, p99 over chunks, and the per-repeat p50 spread."""
    means = np.zeros((repeats, max(1, n // chunk)))
    for r in range(repeats):
        for c in range(means.shape[1]):
            t0 = time.perf_counter_ns()
            for i in range(c * chunk, (c + 1) * chunk):
                fn(i)
            means[r, c] = (time.perf_counter_ns() - t0) / chunk
    per_rep = np.median(means, axis=1)
    return {
        "min_ns": float(means.min()),
        "p50_ns": float(np.median(means)),
        "p99_ns": float(np.percentile(means, 99)),
        "p50_pass_min_ns": float(per_rep.min()),
        "p50_pass_max_ns": float(per_rep.max()),
        "chunk": chunk,
    }


def per_call_ns(fn, items: list, repeats: int = 1) -> dict:
    """Per-call wall times of fn(item) (slow baselines, each call timed alone) [ns]."""
    times = []
    for _ in range(repeats):
        for it in items:
            t0 = time.perf_counter_ns()
            fn(it)
            times.append(time.perf_counter_ns() - t0)
    t = np.asarray(times, dtype=float)
    return {"min_ns": float(t.min()), "p50_ns": float(np.median(t)), "p99_ns": float(np.percentile(t, 99))}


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
    ap.add_argument("--passes", type=int, default=10)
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
    load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else []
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
    rows["textbook_enumeration"] = c_stage_ns("textbook_enumeration", robot, traj, W_traj, f_traj, args.passes)
    rows["closed_form"] = c_stage_ns("closed_form", robot, traj, W_traj, f_traj, args.passes)

    # Python entry points on ready float64 arrays (one C-contiguous array per problem, as a caller holds them)
    Ws = [np.ascontiguousarray(W_traj[i]) for i in range(args.problems)]
    fs = [np.ascontiguousarray(f_traj[i]) for i in range(args.problems)]
    chunk, reps = 100, max(3, args.passes // 3)
    rows["distribute_python_per_call"] = chunked_ns(
        lambda i: cspr.distribute(Ws[i], fs[i], t_lo, t_hi), args.problems, chunk, reps
    )
    rows["distribute_python_tensions_per_call"] = chunked_ns(
        lambda i: cspr.distribute(Ws[i], fs[i], t_lo, t_hi).tensions, args.problems, chunk, reps
    )
    td = cspr.TensionDistributor(t_lo, t_hi)
    rows["distributor_solve_per_call"] = chunked_ns(lambda i: td.solve(Ws[i], fs[i]), args.problems, chunk, reps)
    bchunk = min(500, args.problems)
    nb = args.problems // bchunk
    rows["distribute_batch_per_problem"] = chunked_ns(
        lambda c: cspr.distribute_batch(
            W_traj[c * bchunk : (c + 1) * bchunk], f_traj[c * bchunk : (c + 1) * bchunk], t_lo, t_hi
        ),
        nb,
        1,
        reps,
    )
    for key in ("min_ns", "p50_ns", "p99_ns", "p50_pass_min_ns", "p50_pass_max_ns"):
        rows["distribute_batch_per_problem"][key] /= bchunk
    rows["distribute_batch_per_problem"]["chunk"] = bchunk

    lp_idx = list(range(0, args.problems, max(1, args.problems // args.lp_problems)))[: args.lp_problems]
    rows["scipy_highs_lp_per_call"] = per_call_ns(lambda i: lp_highs(W_traj[i], f_traj[i], t_lo, t_hi), lp_idx)
    rows["scipy_highs_lp_per_call"]["scipy"] = scipy.__version__
    qp = OsqpQP(W_traj[0], t_lo, t_hi)
    rows["osqp_qp_per_call"] = per_call_ns(lambda i: qp.solve(W_traj[i], f_traj[i]), lp_idx)

    warm = rows["centroid_warm"]["p50_ns"]
    ratios = {
        "textbook enumeration (Mikelsons) / centroid warm, C p50": rows["textbook_enumeration"]["p50_ns"] / warm,
        "core enumeration (early exit) / centroid warm, C p50": rows["enumeration"]["p50_ns"] / warm,
        "closed form / centroid warm, C p50": rows["closed_form"]["p50_ns"] / warm,
        "centroid cold / warm (same trajectory), C p50": rows["centroid_cold_traj"]["p50_ns"] / warm,
        "scipy HiGHS LP (per call, Python) / centroid warm (C)": rows["scipy_highs_lp_per_call"]["p50_ns"] / warm,
        "OSQP QP (per call, Python) / centroid warm (C)": rows["osqp_qp_per_call"]["p50_ns"] / warm,
        "scipy HiGHS LP / cspr.distribute, both from Python, p50": rows["scipy_highs_lp_per_call"]["p50_ns"]
        / rows["distribute_python_per_call"]["p50_ns"],
        "OSQP QP / cspr.distribute, both from Python, p50": rows["osqp_qp_per_call"]["p50_ns"]
        / rows["distribute_python_per_call"]["p50_ns"],
    }
    print()
    print(f"{'stage [ns per call]':38s} {'min':>10s} {'p50':>10s} {'p99':>10s}   {'p50 spread over passes':>24s}")
    for name, r in rows.items():
        spread = f"{r['p50_pass_min_ns']:.0f}-{r['p50_pass_max_ns']:.0f}" if "p50_pass_min_ns" in r else "(one pass)"
        print(f"{name:38s} {r['min_ns']:10.1f} {r['p50_ns']:10.1f} {r['p99_ns']:10.1f}   {spread:>24s}")
    print(f"(C rows: per-call clocks minus the clock pair's {rows['centroid_warm']['clock_pair_ns']:.0f} ns)")
    print()
    for name, v in ratios.items():
        print(f"{name:60s} {v:10.1f} x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "machine": machine(),
                "load_average_at_start": load,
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
