"""The one feasibility check (cspr.feasibility) against the independent numpy/scipy twin (tests/td_reference.py),
its sampler's rule, the exception family, and the static rules: jobs/ imports no core, no regex parses core text.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import td_reference as ref
from cspr import _core
from cspr.errors import CoreStatusError, CsprError
from cspr.feasibility import (
    DEFAULT_STEP_M,
    _static_wrenches,
    check_path,
    check_pose,
    check_poses,
    check_segments_dynamic,
    payload_limit,
    sample_path,
)
from cspr.jobs.capability import planning_robot
from cspr.jobs.planning import JobRejectedError
from cspr.robot import KinematicsError, Robot, RobotConfigError
from cspr.simulation import SimulationInputError
from cspr.tension_distribution import CoreError, TDStatus

BACKEND = Path(__file__).resolve().parents[1] / "backend" / "cspr"
SEED = 20261217


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load("cogiro")


@pytest.fixture(scope="module")
def rated() -> Robot:
    return planning_robot("cogiro")


def reference_verdict(robot: Robot, pose: np.ndarray, payload_kg: float) -> tuple[str, ref.RefResult | None]:
    """The verdict computed without cspr's kinematics or TD: the twin's wrench matrix, lengths and static wrench,
    and its LP + qhull centroid."""
    if not np.all(np.isfinite(pose)):
        return "non_finite", None
    if np.any((pose < robot.pose_min) | (pose > robot.pose_max)):
        return "pose_limit", None
    R = ref.rotation_xyz(*pose[3:])
    lengths = np.linalg.norm(robot.frame_points - (pose[:3] + robot.platform_points @ R.T), axis=1)
    if np.any((lengths < robot.cable_length_min) | (lengths > robot.cable_length_max)):
        return "cable_length", None
    W = ref.wrench_matrix(robot.frame_points, robot.platform_points, pose)
    f = ref.static_wrench(robot.mass + payload_kg, robot.com, pose)
    res = ref.reference_centroid(W, f, robot.t_min, robot.t_max)
    return ("ok" if res.feasible else "infeasible_tensions"), res


def test_verdicts_agree_with_the_independent_reference(rated: Robot) -> None:
    rng = np.random.default_rng(SEED)
    n = 400
    poses = ref.random_poses(n, rng)
    poses[:40, 0] = rng.uniform(7.01, 8.0, 40)  # a tenth out of the pose limits (x > 7 m)
    payloads = rng.uniform(0.0, 800.0, n)
    kinds: dict[str, int] = {}
    for pose, kg in zip(poses, payloads, strict=True):
        v = check_pose(rated, pose, float(kg))
        expected, res = reference_verdict(rated, pose, float(kg))
        if expected in ("ok", "infeasible_tensions") and res is not None and abs(res.chebyshev_radius) < 1e-3:
            continue  # on the polygon's boundary to 1 mN: either verdict is right
        assert v.kind == expected, (pose, kg)
        assert v.ok == (expected == "ok")
        kinds[v.kind] = kinds.get(v.kind, 0) + 1
        if v.ok:
            assert res is not None and res.tensions is not None
            np.testing.assert_allclose(v.tensions, res.tensions, atol=1e-6 * float(rated.t_max.max()))
            margins = np.minimum(v.tensions - rated.t_min, rated.t_max - v.tensions)
            assert v.margin_N == pytest.approx(res.margin, abs=1e-5)
            assert v.weakest_cable == int(np.argmin(margins)) and v.margin_N == margins.min() >= 0.0
            assert v.td_status in (TDStatus.OK, TDStatus.DEGENERATE)
        elif v.kind == "infeasible_tensions":
            assert v.td_status == TDStatus.INFEASIBLE and v.tensions is None and v.margin_N is None
    print(f"\nverdicts on {n} seeded poses: {kinds}")
    assert kinds.get("ok", 0) > 50 and kinds.get("infeasible_tensions", 0) > 50 and kinds.get("pose_limit", 0) >= 30


def test_batched_static_wrenches_are_the_robots(robot: Robot) -> None:
    rng = np.random.default_rng(SEED)
    poses = ref.random_poses(50, rng)
    R = np.stack([robot.rotation(p) for p in poses])
    batch = _static_wrenches(R, robot.com, robot.mass + 42.0)
    for p, f in zip(poses, batch, strict=True):
        np.testing.assert_allclose(f, robot.static_wrench(p, payload_mass=42.0), rtol=0, atol=1e-9)


def test_the_failing_test_is_named_with_its_value_and_limit(robot: Robot) -> None:
    v = check_pose(robot, [0, 0, 5.5, 0, 0, 0])  # z = 5.5 m, above the 5 m limit
    assert (v.ok, v.kind, v.axis, v.axis_name) == (False, "pose_limit", 2, "z")
    assert v.value == 5.5 and v.bounds == (float(robot.pose_min[2]), float(robot.pose_max[2]))
    assert v.td_status is None
    # an angle is limited only when its limits span less than a full turn (CoGiRo's +-pi bound nothing)
    assert check_pose(robot, [0, 0, 2, 0, 0, 3.5]).kind != "pose_limit"
    tight = dataclasses.replace(
        robot, pose_min=np.r_[robot.pose_min[:3], -0.5, -0.5, -0.5], pose_max=np.r_[robot.pose_max[:3], 0.5, 0.5, 0.5]
    )
    v = check_pose(tight, [0, 0, 2, 0, 0.6, 0])
    assert (v.kind, v.axis_name, v.value, v.bounds) == ("pose_limit", "ry", 0.6, (-0.5, 0.5))
    v = check_pose(robot, [0, math.nan, 2, 0, 0, 0])
    assert (v.kind, v.axis) == ("non_finite", 1)
    short = dataclasses.replace(robot, cable_length_max=12.0)
    pose = np.array([-3.0, -3.0, 0.5, 0, 0, 0])
    v = check_pose(short, pose)
    lengths = robot.cable_lengths(pose)
    k = int(np.flatnonzero(lengths > 12.0)[0])
    assert (v.kind, v.cable, v.cable_1) == ("cable_length", k, k + 1)
    assert v.value == pytest.approx(lengths[k]) and v.bounds == (0.5, 12.0)
    v = check_pose(robot, [0, 0, 2, 0, 0, 0], payload_kg=5000.0)
    assert v.kind == "infeasible_tensions" and v.td_status == TDStatus.INFEASIBLE
    assert v.mass_kg == pytest.approx(robot.mass + 5000.0)
    assert "no admissible tensions with 5091.06 kg (infeasible)" == v.reason()


def test_kinematics_failure_carries_the_core_status(robot: Robot) -> None:
    # the platform's attachment point on an exit point: a cable of zero length, which the core refuses
    wide = dataclasses.replace(
        robot, pose_min=np.full(6, -20.0), pose_max=np.full(6, 20.0), cable_length_min=0.0, cable_length_max=50.0
    )
    pose = np.array([*(robot.frame_points[0] - robot.platform_points[0]), 0, 0, 0])
    with pytest.raises(KinematicsError) as err:
        robot.wrench_and_lengths(pose)
    v = check_pose(wide, pose)
    assert (v.ok, v.kind, v.core_status) == (False, "kinematics", err.value.code)
    assert v.core_message == _core.status_message(err.value.code)


def test_sampler_rule() -> None:
    a = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    b = np.array([0.3, 0.4, 1.0, 0.0, 0.0, math.radians(10.0)])  # 0.5 m and 10 deg
    s, poses = sample_path(a, b, step_m=0.05, step_rad=math.radians(3.0))
    assert len(s) == 11  # 0.5 m / 5 cm = 10 spans (10 deg / 3 deg = 3.3 spans only)
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) > 0)
    np.testing.assert_array_equal(poses[0], a)
    np.testing.assert_allclose(poses[-1], b, atol=1e-15)
    s, poses = sample_path(a, b, step_m=1.0, step_rad=math.radians(3.0))  # the angle decides: ceil(3.33) = 4
    assert len(s) == 5
    steps = np.diff(poses, axis=0)
    assert np.abs(steps[:, 3:]).max() <= math.radians(3.0) + 1e-12
    # minimal: one sample fewer would break a step
    assert np.abs(b[5] - a[5]) / (len(s) - 2) > math.radians(3.0)
    s, poses = sample_path(a, a)
    assert s.tolist() == [0.0] and poses.shape == (1, 6)
    with pytest.raises(ValueError, match="finite"):
        sample_path(a, np.full(6, math.nan))


def test_check_path_is_the_verdict_of_each_sample(rated: Robot) -> None:
    # y = 4 m between x = -4.5 and 4.5 m at z = 2, empty: feasible ends, an infeasible middle (too light to keep
    # every cable above t_min; 100 kg more would hold it)
    a = np.array([-4.5, 4.0, 2.0, 0, 0, 0])
    b = np.array([4.5, 4.0, 2.0, 0, 0, 0.2])
    path = check_path(rated, a, b, 0.0, step_m=0.1)
    assert len(path.s) == 91
    one_by_one = [check_pose(rated, p, 0.0) for p in path.poses]  # each a cold start
    assert [v.kind for v in path.verdicts] == [v.kind for v in one_by_one]
    for v, w in zip(path.verdicts, one_by_one, strict=True):
        if v.ok:
            np.testing.assert_allclose(v.tensions, w.tensions, atol=1e-6)
    k = path.first_failure
    assert k is not None and not path.ok and all(v.ok for v in path.verdicts[:k])
    w = path.weakest()
    assert w is not None and path.margins_N[w] == np.nanmin(path.margins_N)
    print(f"\nfirst failure at s = {path.s[k]:.3f}, weakest margin {np.nanmin(path.margins_N):.1f} N")


def test_payload_limit_agrees_with_an_independent_lp(rated: Robot) -> None:
    for pose in ([0, 0, 2.0, 0, 0, 0], [3, -2, 1.0, 0, 0, 0.5]):
        p = np.array(pose, dtype=float)
        kg = payload_limit(rated, p, 1000.0, tol_kg=0.5)
        W = ref.wrench_matrix(rated.frame_points, rated.platform_points, p)
        lp = [
            ref.lp_min_1norm(W, ref.static_wrench(rated.mass + m, rated.com, p), rated.t_min, rated.t_max)
            for m in (kg, kg + 2.0)
        ]
        assert 0 < kg < 1000 and lp[0].ok and not lp[1].ok
    assert payload_limit(rated, np.array([0, 0, 5.5, 0, 0, 0]), 1000.0) == -1.0  # outside the pose limits


def test_poses_refuse_a_bad_shape_or_payload(robot: Robot) -> None:
    with pytest.raises(ValueError, match="shape"):
        check_poses(robot, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="payload"):
        check_pose(robot, [0, 0, 2, 0, 0, 0], payload_kg=-1.0)


# --- one exception family --------------------------------------------------------------------------------------
def test_one_exception_family_carries_code_name_and_message(robot: Robot) -> None:
    for cls in (CoreStatusError, CoreError, KinematicsError, RobotConfigError, SimulationInputError, JobRejectedError):
        assert issubclass(cls, CsprError)
    assert issubclass(KinematicsError, ValueError) and issubclass(CoreError, RuntimeError)
    err = CoreError(2, "tension distribution")
    assert (err.code, err.name, err.message, err.status) == (2, "infeasible", _core.status_message(2), TDStatus(2))
    assert str(err) == f"tension distribution: infeasible: {_core.status_message(2)}"
    with pytest.raises(CoreStatusError) as caught:
        cspr_td_infeasible(robot)
    assert caught.value.code == TDStatus.INFEASIBLE

    # the binding's own exception is one of the family too, with code, name and message as attributes
    assert issubclass(_core.CoreError, CsprError) and issubclass(_core.CoreError, ValueError)
    with pytest.raises(CsprError) as raised:
        _core.check_status(8, "kinematics")
    assert isinstance(raised.value, _core.CoreError)
    mapped = CoreStatusError.from_core(raised.value, "kinematics")
    assert (mapped.code, mapped.name, mapped.message) == (8, _core.status_name(8), _core.status_message(8))


def cspr_td_infeasible(robot: Robot) -> None:
    from cspr.tension_distribution import distribute

    p = np.array([0, 0, 2.0, 0, 0, 0])
    distribute(robot.wrench_matrix(p), robot.static_wrench(p, 5000.0), robot.t_min, robot.t_max).raise_for_status()


# --- static rules ----------------------------------------------------------------------------------------------
def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def test_jobs_import_no_core_and_no_control_service() -> None:
    files = sorted((BACKEND / "jobs").rglob("*.py"))
    assert len(files) > 5
    for path in files:
        bad = {n for n in _imports(path) if n in ("cspr._core", "cspr.core_service") or n.startswith("cspr.bus.server")}
        assert not bad, f"{path.relative_to(BACKEND)} imports {sorted(bad)}"


#: Words of the core's and the checks' messages: a pattern that contains one is reading error text.
_ERROR_WORDS = ("cable", "length", "outside", "coordinate", "tension", "admissible", "status", "infeasible", "limit")


def _regex_patterns(path: Path) -> list[str]:
    """The patterns given to re.compile/search/match/... in a module: the text of every string literal and of every
    module-level string constant named in the pattern argument (e.g. ``re.compile(PATTERN.removeprefix("^"))``),
    joined; "<non-literal>" when the argument holds neither (a pattern built from run-time text)."""
    tree = ast.parse(path.read_text())
    constants = {
        t.id: node.value.value
        for node in tree.body
        if isinstance(node, (ast.Assign, ast.AnnAssign))
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
        for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
        if isinstance(t, ast.Name)
    }
    out = []
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "re"
            and node.args
        ):
            parts = []
            for sub in ast.walk(node.args[0]):
                if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                    parts.append(sub.value)
                elif isinstance(sub, ast.Name) and sub.id in constants:
                    parts.append(constants[sub.id])
            out.append(" ".join(parts) if parts else "<non-literal>")
    return out


def test_no_regex_parses_core_error_text() -> None:
    seen = 0
    for path in sorted(BACKEND.rglob("*.py")):
        for pattern in _regex_patterns(path):
            seen += 1
            where = path.relative_to(BACKEND)
            assert pattern != "<non-literal>", f"{where}: a regular expression built at run time"
            assert not any(w in pattern.lower() for w in _ERROR_WORDS), f"{where}: {pattern!r} reads error text"
    assert seen >= 1  # the scan sees the patterns that exist (robot ids, endpoints, token redaction)
    assert "import re" not in (BACKEND / "jobs" / "planning.py").read_text()


# --- the path check with dynamics (cspr/path_check.h) ----------------------------------------------------------


def _rot(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rx(phi) Ry(theta) Rz(psi), written out here (independent of the core)."""
    cx, sx, cy, sy, cz, sz = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _quintic(tau: float) -> tuple[float, float, float]:
    return (
        10 * tau**3 - 15 * tau**4 + 6 * tau**5,
        30 * tau**2 - 60 * tau**3 + 30 * tau**4,
        60 * tau - 180 * tau**2 + 120 * tau**3,
    )


LIMITS = {"v_max_lin": 0.5, "a_max_lin": 1.0, "v_max_ang": 0.3, "a_max_ang": 0.3, "dwell_s": 0.0}


def test_dynamic_check_follows_the_trajectory_and_agrees_with_newton_euler(rated: Robot) -> None:
    """The samples are the quintic time law of trajectory.h (computed here), and each wrench is Newton-Euler about
    the centre of mass (computed here with the angular velocity and acceleration differentiated numerically from
    the rotation matrices): the C path check's inverse dynamics agrees."""
    a = np.array([0.5, 0.2, 1.5, 0.0, 0.0, 0.0])
    b = np.array([-0.5, -0.3, 1.6, 0.05, -0.05, 0.3])
    kg = 50.0
    check = check_segments_dynamic(rated, [a], [b], [kg], LIMITS)
    d = b - a
    dp, da = float(np.linalg.norm(d[:3])), float(np.abs(d[3:]).max())
    T = max(1.875 * dp / 0.5, math.sqrt(5.773502691896258 * dp / 1.0), 1.875 * da / 0.3, math.sqrt(5.7735 * da / 0.3))
    assert check.durations_s[0] == pytest.approx(T, rel=1e-9)
    M, c, inertia = rated.mass + kg, rated.com, rated.inertia
    g = np.array([0.0, 0.0, -9.81])

    def pose(t: float) -> np.ndarray:
        return a + _quintic(t / T)[0] * d

    def omega(t: float, h: float = 1e-5) -> np.ndarray:
        R = _rot(*pose(t)[3:])
        dR = (_rot(*pose(t + h)[3:]) - _rot(*pose(t - h)[3:])) / (2 * h)
        S = dR @ R.T  # skew(omega)
        return np.array([S[2, 1], S[0, 2], S[1, 0]])

    assert len(check.t) > 20
    for j in range(len(check.t)):
        t = float(check.t[j])
        s, sd, sdd = _quintic(t / T)
        np.testing.assert_allclose(check.x[j], a + s * d, atol=1e-12)
        np.testing.assert_allclose(check.xd[j], sd / T * d, atol=1e-12)
        np.testing.assert_allclose(check.xdd[j], sdd / T**2 * d, atol=1e-12)
        if 1e-3 < t < T - 1e-3:
            h = 1e-4
            w = omega(t)
            alpha = (omega(t + h) - omega(t - h)) / (2 * h)
            R = _rot(*check.x[j, 3:])
            rc = R @ c
            acc = check.xdd[j, :3] + np.cross(alpha, rc) + np.cross(w, np.cross(w, rc))
            F = M * (acc - g)
            Ic = R @ inertia @ R.T
            tau = Ic @ alpha + np.cross(w, Ic @ w) + np.cross(rc, F)
            np.testing.assert_allclose(check.wrench[j], np.concatenate([F, tau]), atol=2e-4, rtol=1e-6)
        assert check.kind(j) == "ok"
        # the tensions balance their wrenches, within the bounds
        W = rated.wrench_matrix(check.x[j])
        np.testing.assert_allclose(W @ check.t_dyn[j], check.wrench[j], atol=1e-6)
        np.testing.assert_allclose(W @ check.t_static[j], rated.static_wrench(check.x[j], M - rated.mass), atol=1e-6)
        assert (check.t_dyn[j] >= rated.t_min - 1e-9).all() and (check.t_dyn[j] <= rated.t_max + 1e-9).all()
        assert check.dyn_margin_N[j] == pytest.approx(
            np.minimum(check.t_dyn[j] - rated.t_min, rated.t_max - check.t_dyn[j]).min()
        )
    # consecutive samples within the steps, and the acceleration peak of the time law is one of the samples
    steps = np.diff(check.x, axis=0)
    assert np.linalg.norm(steps[:, :3], axis=1).max() <= DEFAULT_STEP_M + 1e-12
    assert np.abs(steps[:, 3:]).max() <= math.radians(3.0) + 1e-12
    assert np.abs(check.xdd[:, 0]).max() == pytest.approx(5.773502691896258 / T**2 * abs(d[0]), rel=1e-12)
    assert check.s[0] == 0.0 and check.s[-1] == 1.0


def test_dynamic_check_tells_rest_from_motion_and_names_what_failed(rated: Robot) -> None:
    # a 1.5 m lift of 400 kg: holdable at rest, not at 6 m/s^2 of vertical acceleration
    a, b = np.array([0.0, 0.0, 1.0, 0, 0, 0]), np.array([0.0, 0.0, 2.5, 0, 0, 0])
    slow = check_segments_dynamic(rated, [a], [b], [400.0], {**LIMITS, "v_max_lin": 0.05, "a_max_lin": 0.05})
    fast = check_segments_dynamic(rated, [a], [b], [400.0], {**LIMITS, "v_max_lin": 5.0, "a_max_lin": 6.0})
    assert slow.ok and not fast.ok
    np.testing.assert_allclose(slow.x, fast.x, atol=1e-12)  # the same poses: fractions of the segment's time
    bad = np.flatnonzero(fast.kind_code != 0)
    assert {fast.kind(int(j)) for j in bad} == {"infeasible_dynamics"}
    assert np.isnan(fast.dyn_margin_N[bad]).all() and (fast.static_margin_N[bad] > 0).all()
    v = fast.verdict(rated, int(bad[0]))
    assert not v.ok and v.kind == "infeasible_dynamics" and v.td_status == TDStatus.INFEASIBLE
    # at rest, the verdicts are the static check's
    static = check_poses(rated, fast.x, 400.0)
    assert all(sv.ok for sv in static)
    np.testing.assert_allclose(fast.static_margin_N, [sv.margin_N for sv in static], atol=1e-6)
    # a pose limit and a cable length are named with their axis or cable and value
    low = np.array([0.0, 0.0, 0.5, 0, 0, 0])
    out = check_segments_dynamic(rated, [low], [np.array([0, 0, -0.5, 0, 0, 0])], [0.0], LIMITS)
    j = out.first_failure(0)
    assert j is not None and out.kind(j) == "pose_limit"
    pv = out.verdict(rated, j)
    assert pv.axis == 2 and pv.value is not None and pv.value < rated.pose_min[2] and pv.bounds == (0.0, 5.0)
    with pytest.raises(CoreError) as err:
        check_segments_dynamic(rated, [a], [b], [-1.0], LIMITS)
    assert err.value.name == "invalid_input" and "path check" in str(err.value)


def test_dynamic_check_leaves_a_full_turn_angle_free(rated: Robot) -> None:
    # CoGiRo's rz limits span a full turn: rz 3.0 -> 3.3 rad (past pi) is a 0.3 rad yaw, not a pose-limit failure
    a = np.array([0.0, 0.0, 1.5, 0.0, 0.0, 3.0])
    b = np.array([0.0, 0.0, 1.5, 0.0, 0.0, 3.3])
    assert b[5] > rated.pose_max[5]
    check = check_segments_dynamic(rated, [a], [b], [0.0], LIMITS)
    assert check.ok, {check.kind(j) for j in range(len(check.t))}
    assert [v.ok for v in check_poses(rated, check.x)] == [True] * len(check.t)
