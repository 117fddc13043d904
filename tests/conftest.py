"""Shared fixtures of the tension distribution (TD) tests.

Nothing here imports ``cspr``, so the reference self-checks run before the core is built.

Problem counts and seeds are adjustable (ruckig-style) through the environment:
    CSPR_TD_PROBLEMS  number of random CoGiRo problems (default 10000)
    CSPR_TD_SEED      seed of the random problem set (default 20130506)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import td_reference as ref

TD_PROBLEMS = int(os.environ.get("CSPR_TD_PROBLEMS", "10000"))
TD_SEED = int(os.environ.get("CSPR_TD_SEED", "20130506"))

# A clone is self-contained: nothing may read a folder beside the checkout (a developer machine may have the
# project's reference folder ``shared`` there; a user's clone has not). Every file the test process opens is
# checked: one in that folder fails the session (tests/test_self_contained.py checks the sources too). Only that
# folder is watched: the checkout's parent may be /tmp or a home directory that tests legitimately use.
REPO_ROOT = Path(__file__).resolve().parents[1]
BESIDE_CHECKOUT = REPO_ROOT.parent / "shared"
_OUTSIDE_READS: list[str] = []


def _audit_open(event: str, args: tuple) -> None:
    if event != "open" or not args or not isinstance(args[0], str | bytes | os.PathLike):
        return
    try:
        path = Path(os.fsdecode(args[0])).resolve()
    except (OSError, ValueError):
        return
    if path.is_relative_to(BESIDE_CHECKOUT):
        _OUTSIDE_READS.append(str(path))


sys.addaudithook(_audit_open)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _OUTSIDE_READS:
        shown = ", ".join(sorted(set(_OUTSIDE_READS))[:10])
        session.config.get_terminal_writer().line(
            f"ERROR: the tests read files outside the checkout ({len(_OUTSIDE_READS)} opens): {shown}", red=True
        )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def cogiro() -> ref.Geometry:
    """CoGiRo geometry (project toml if usable, else the shared JSON); t in [100, 5000] N."""
    return ref.load_cogiro()


@pytest.fixture(scope="session")
def cogiro_json() -> dict:
    """The shared CoGiRo data file, including its reference_static_cases."""
    return ref.load_cogiro_json()


@pytest.fixture(scope="session")
def static_cases(cogiro, cogiro_json) -> list[dict]:
    """The JSON's reference static cases with W and f computed here (keys: case, pose, W, f)."""
    out = []
    for case in cogiro_json["reference_static_cases"]["cases"]:
        pose = np.asarray(case["q_caspr_xyz_eulerXYZ"], dtype=float)
        W = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, pose)
        f = ref.static_wrench(cogiro.mass, cogiro.com, pose)
        out.append({"case": case, "pose": pose, "W": W, "f": f})
    return out


@pytest.fixture(scope="session")
def fig1_problem(cogiro) -> dict:
    """The paper's Fig. 1 problem (keys: W, f, t_min, t_max)."""
    W = ref.wrench_matrix(cogiro.frame_points, cogiro.platform_points, ref.FIG1_POSE)
    f = ref.static_wrench(ref.FIG1_MASS, cogiro.com, ref.FIG1_POSE)
    return {"W": W, "f": f, "t_min": ref.FIG1_T_MIN, "t_max": ref.FIG1_T_MAX}


@pytest.fixture(scope="session")
def td_problems(cogiro) -> ref.ProblemSet:
    """Seeded random CoGiRo problems (feasible and infeasible)."""
    return ref.random_problems(TD_PROBLEMS, TD_SEED, cogiro)


@pytest.fixture(scope="session")
def td_reference_batch(td_problems) -> ref.BatchRef:
    """The vectorised reference (brute-force enumeration) on all of td_problems."""
    return ref.reference_centroid_batch(td_problems.W, td_problems.f, td_problems.t_min, td_problems.t_max)


@pytest.fixture(scope="session")
def td_subsample(td_problems) -> np.ndarray:
    """Indices of a seeded subsample of td_problems for the per-problem (LP + qhull) reference."""
    rng = np.random.default_rng(TD_SEED + 1)
    n = min(len(td_problems), 600)
    return np.sort(rng.choice(len(td_problems), size=n, replace=False))


@pytest.fixture(scope="session")
def td_reference_single(td_problems, td_subsample) -> dict[int, ref.RefResult]:
    """The per-problem reference (HiGHS Chebyshev LP + qhull) on td_subsample."""
    return {
        int(k): ref.reference_centroid(td_problems.W[k], td_problems.f[k], td_problems.t_min, td_problems.t_max)
        for k in td_subsample
    }


@pytest.fixture(scope="session")
def postgres():
    """A throw-away PostgreSQL server on 127.0.0.1 for the whole session (tests/pg_server.py)."""
    from pg_server import PostgresServer

    with PostgresServer() as pg:
        yield pg
