"""Tests of the robot model (cspr.robot) and its TOML loader, against the CoGiRo data.

The kinematics tests call the C core (``cspr._core``) through ``Robot.cable_lengths`` and
``Robot.wrench_matrix`` and compare it with an independent numpy construction written here. The published
data file ``shared/data/cogiro.json`` (in the repository, with its sources) is read by the tests; the reference
cases are also embedded below, so a change to either is caught.
"""

from __future__ import annotations

import copy
import json
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cspr.robot import CableParams, Robot, RobotConfigError, WinchParams, list_robots
from cspr.settings import DEFAULT_ROBOTS_DIR, Settings, get_settings

REPO = Path(__file__).resolve().parents[1]
COGIRO_TOML = REPO / "shared" / "robots" / "cogiro.toml"
COGIRO_JSON = REPO / "shared" / "data" / "cogiro.json"

G = 9.81  # [m/s^2]

# reference_static_cases of cogiro.json (pose [m, rad] -> cable lengths [m], R, centroid tensions [N]).
REF_CASES: list[dict[str, Any]] = [
    {
        "pose": [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        "lengths": [9.743148, 9.183277, 9.425611, 9.473757, 9.768421, 9.19735, 9.5009, 9.561887],
        "R": np.eye(3).tolist(),
        "tensions": [370.261, 356.27, 377.374, 362.282, 346.717, 381.357, 357.843, 374.679],
    },
    {
        "pose": [-3.0, -1.0, 2.0, -0.5, 0.2, 0.3],
        "lengths": [7.135216, 6.813476, 8.259195, 7.833099, 12.889531, 11.651628, 11.636914, 11.53957],
        "R": [
            [0.936293364, -0.289629478, 0.198669331],
            [0.168350301, 0.866534101, 0.469868947],
            [-0.308241648, -0.406489135, 0.860089338],
        ],
        "tensions": [598.415, 311.426, 234.204, 404.405, 183.467, 408.981, 197.905, 306.412],
    },
    {
        "pose": [6.5, 4.5, 0.5, 0.0, 0.0, 0.0],
        "lengths": [17.725434, 17.208904, 14.288165, 14.643786, 5.078685, 4.062197, 11.165549, 10.508139],
        "R": np.eye(3).tolist(),
        "tensions": None,  # statically infeasible in [100, 5000] N
    },
]


# ---- independent numpy reference ---------------------------------------------------------------------------


def ref_rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rx(phi) @ Ry(theta) @ Rz(psi), from the elementary rotations."""
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rx @ ry @ rz


def ref_cables(a: np.ndarray, b: np.ndarray, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, ...]:
    """Lengths L (m,), unit vectors u (m, 3) platform -> frame, and R b_i (m, 3), for position p and R."""
    rb = np.einsum("jk,ik->ij", R, b)
    vec = a - (p + rb)
    lengths = np.sqrt(np.sum(vec * vec, axis=1))
    return lengths, vec / lengths[:, None], rb


def ref_wrench_matrix(a: np.ndarray, b: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """W (6, m): column i = [u_i ; (R b_i) x u_i]."""
    _, u, rb = ref_cables(a, b, np.asarray(pose[:3]), ref_rotation(*pose[3:]))
    moments = np.stack([np.cross(rb[i], u[i]) for i in range(len(u))])
    return np.vstack([u.T, moments.T])


def rodrigues(v: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([v]x) of a rotation vector v [rad]."""
    angle = float(np.linalg.norm(v))
    if angle == 0.0:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """[phi, theta, psi] with R = Rx(phi) Ry(theta) Rz(psi), for |theta| < pi/2."""
    return np.array(
        [
            math.atan2(-R[1, 2], R[2, 2]),
            math.asin(max(-1.0, min(1.0, R[0, 2]))),
            math.atan2(-R[0, 1], R[0, 0]),
        ]
    )


def random_poses(n: int, seed: int = 7) -> np.ndarray:
    """n poses inside CoGiRo's frame, moderate angles (|angle| <= 0.6 rad) [m, rad]."""
    rng = np.random.default_rng(seed)
    lo = np.array([-5.0, -3.5, 0.5, -0.6, -0.6, -0.6])
    hi = np.array([5.0, 3.5, 4.0, 0.6, 0.6, 0.6])
    return lo + (hi - lo) * rng.random((n, 6))


N_RANDOM = int(os.environ.get("CSPR_TEST_POSES", "25"))


# ---- fixtures ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.load("cogiro", robots_dir=COGIRO_TOML.parent)


@pytest.fixture(scope="module")
def data() -> dict[str, Any]:
    return json.loads(COGIRO_JSON.read_text())


# ---- loading -----------------------------------------------------------------------------------------------


def test_load_cogiro(robot: Robot):
    assert robot.name == "cogiro"
    assert robot.m == 8
    assert robot.frame_points.shape == (8, 3) and robot.frame_points.dtype == np.float64
    assert robot.platform_points.shape == (8, 3)
    assert robot.mass == pytest.approx(91.058)
    assert robot.com.shape == (3,) and robot.inertia.shape == (3, 3)
    np.testing.assert_array_equal(robot.t_min, np.full(8, 100.0))
    np.testing.assert_array_equal(robot.t_max, np.full(8, 5000.0))
    assert robot.pose_min.shape == robot.pose_max.shape == (6,)
    assert robot.cable_length_min == 0.5 and robot.cable_length_max == 20.0
    assert isinstance(robot.winch, WinchParams) and isinstance(robot.cable, CableParams)
    assert robot.winch.gear_ratio == 3.0 and robot.winch.drum_radius_m == 0.0675
    # eq. (17) of the 2013 paper: 0.0225 m per motor radian
    assert robot.winch.cable_per_motor_radian == pytest.approx(0.0225, abs=1e-5)
    assert robot.cable.youngs_modulus_Pa == 100e9
    assert robot.source_path == COGIRO_TOML
    assert "cogiro" in repr(robot)
    with pytest.raises(ValueError):
        robot.frame_points[0, 0] = 1.0  # read-only


def test_load_by_path_and_default_dir(robot: Robot):
    by_path = Robot.load(COGIRO_TOML)
    by_str = Robot.load(str(COGIRO_TOML))
    np.testing.assert_array_equal(by_path.frame_points, robot.frame_points)
    np.testing.assert_array_equal(by_str.platform_points, robot.platform_points)
    assert "cogiro" in list_robots(COGIRO_TOML.parent)
    assert DEFAULT_ROBOTS_DIR == COGIRO_TOML.parent


def test_toml_matches_json(robot: Robot, data: dict[str, Any]):
    np.testing.assert_array_equal(robot.frame_points, data["frame_points_m"])
    np.testing.assert_array_equal(robot.platform_points, data["platform_points_m"])
    assert robot.mass == data["mass_kg"]
    np.testing.assert_array_equal(robot.com, data["com_m"])
    np.testing.assert_array_equal(robot.inertia, data["inertia_kgm2"])
    assert np.all(robot.t_min == data["t_min_N"]) and np.all(robot.t_max == data["t_max_N"])
    w = data["winch"]
    assert robot.winch.drum_radius_m == w["drum_radius_m"]
    assert robot.winch.inertia_motor_side_kgm2 == w["inertia_motor_side_kgm2"]
    assert robot.winch.inertia_drum_side_kgm2 == w["inertia_drum_side_kgm2"]
    c = data["cable"]
    assert robot.cable.diameter_m == c["diameter_m"]
    assert robot.cable.linear_density_kg_per_m == c["linear_density_kg_per_m"]
    assert robot.cable.cross_section_m2 == c["cross_section_m2"]
    assert robot.cable.breaking_force_N == c["breaking_force_N"]
    e_lo, e_hi = c["youngs_modulus_Pa_range"]
    assert e_lo <= robot.cable.youngs_modulus_Pa <= e_hi
    extras = data["caspr_model_extras"]
    np.testing.assert_array_equal(robot.pose_min, extras["q_min"])
    np.testing.assert_array_equal(robot.pose_max, extras["q_max"])


def test_embedded_reference_cases_match_json(data: dict[str, Any]):
    cases = data["reference_static_cases"]["cases"]
    assert len(cases) == len(REF_CASES)
    for ref, case in zip(REF_CASES, cases, strict=True):
        assert ref["pose"] == case["q_caspr_xyz_eulerXYZ"]
        assert ref["lengths"] == case["cable_lengths_m"]
        assert ref["R"] == case["R"]
        assert ref["tensions"] == case["centroid_tensions_N"]


# ---- rotation ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", REF_CASES, ids=["level", "rotated", "corner"])
def test_rotation_matches_reference(case: dict[str, Any]):
    R = Robot.rotation(case["pose"])
    np.testing.assert_allclose(R, case["R"], atol=1e-9)
    np.testing.assert_allclose(R, ref_rotation(*case["pose"][3:]), atol=1e-15)


def test_rotation_is_xyz_euler():
    for pose in random_poses(N_RANDOM, seed=3):
        R = Robot.rotation(pose)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R, ref_rotation(*pose[3:]), atol=1e-15)
        np.testing.assert_allclose(euler_xyz(R), pose[3:], atol=1e-12)
    np.testing.assert_allclose(Robot.rotation([0.1, 0.2, 0.3]), ref_rotation(0.1, 0.2, 0.3), atol=1e-15)


def test_reference_lengths_numpy(robot: Robot):
    """The numpy reference of this file reproduces the published regression lengths (checks the test)."""
    for case in REF_CASES:
        q = np.array(case["pose"])
        lengths, _, _ = ref_cables(robot.frame_points, robot.platform_points, q[:3], ref_rotation(*q[3:]))
        np.testing.assert_allclose(lengths, case["lengths"], atol=1e-5)


# ---- C core kinematics -------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", REF_CASES, ids=["level", "rotated", "corner"])
def test_reference_cable_lengths(robot: Robot, case: dict[str, Any]):
    lengths = robot.cable_lengths(case["pose"])
    assert lengths.shape == (8,) and lengths.dtype == np.float64
    np.testing.assert_allclose(lengths, case["lengths"], atol=1e-5, rtol=0)


def test_wrench_matrix_matches_numpy(robot: Robot):
    a, b = robot.frame_points, robot.platform_points
    poses = np.vstack([[c["pose"] for c in REF_CASES], random_poses(N_RANDOM)])
    for pose in poses:
        W, L = robot.wrench_and_lengths(pose)
        assert W.shape == (6, 8) and W.dtype == np.float64
        np.testing.assert_allclose(W, ref_wrench_matrix(a, b, pose), atol=1e-12, rtol=0)
        np.testing.assert_array_equal(robot.wrench_matrix(pose), W)
        np.testing.assert_array_equal(robot.cable_lengths(pose), L)
        # force part of each column is the unit vector u_i toward the frame point
        np.testing.assert_allclose(np.linalg.norm(W[:3], axis=0), 1.0, atol=1e-14)
        R = Robot.rotation(pose)
        rb = b @ R.T
        u = a - (pose[:3] + rb)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        np.testing.assert_allclose(W[:3].T, u, atol=1e-12)
        # moment part = (R b_i) x u_i, moments about the platform origin
        for i in range(robot.m):
            np.testing.assert_allclose(W[3:, i], np.cross(rb[i], W[:3, i]), atol=1e-12)


def test_jacobian_translation_finite_difference(robot: Robot):
    """dL/dp = -u_i^T: the translational part of J = -W^T."""
    h = 1e-6
    for pose in random_poses(max(5, N_RANDOM // 5), seed=11):
        W = robot.wrench_matrix(pose)
        for k in range(3):
            dp = np.zeros(6)
            dp[k] = h
            dL = (robot.cable_lengths(pose + dp) - robot.cable_lengths(pose - dp)) / (2 * h)
            np.testing.assert_allclose(dL, -W[k], atol=1e-7)


def test_jacobian_rotation_finite_difference(robot: Robot):
    """A small rotation omega*dt about the platform origin, R' = Rot(omega dt) R (base-frame axes), changes
    the lengths by dL = -((R b_i) x u_i) . omega dt: the rotational part of J = -W^T (angular velocity)."""
    h = 1e-6
    rng = np.random.default_rng(5)
    for pose in random_poses(max(5, N_RANDOM // 5), seed=13):
        W = robot.wrench_matrix(pose)
        R = Robot.rotation(pose)
        for omega in [*np.eye(3), rng.normal(size=3)]:
            lengths = []
            for sign in (1.0, -1.0):
                angles = euler_xyz(rodrigues(sign * h * omega) @ R)
                lengths.append(robot.cable_lengths(np.concatenate([pose[:3], angles])))
            dL = (lengths[0] - lengths[1]) / (2 * h)
            np.testing.assert_allclose(dL, -W[3:].T @ omega, atol=1e-7)


def test_kinematics_rejects_bad_pose(robot: Robot):
    for bad in ([0.0, 0.0, 2.0], np.zeros((6, 1)), [0, 0, 2, 0, 0, math.nan], [0, 0, math.inf, 0, 0, 0]):
        with pytest.raises(ValueError, match="pose"):
            robot.cable_lengths(bad)
        with pytest.raises(ValueError, match="pose"):
            robot.wrench_matrix(bad)
        with pytest.raises(ValueError, match="pose"):
            robot.static_wrench(bad)


def test_degenerate_geometry_raises(robot: Robot):
    """Attachment point 0 on its frame point: zero cable length, the core refuses (status 8)."""
    pose = np.concatenate([robot.frame_points[0] - robot.platform_points[0], np.zeros(3)])
    with pytest.raises(ValueError):
        robot.wrench_matrix(pose)


# ---- static wrench -----------------------------------------------------------------------------------------


def test_static_wrench_level(robot: Robot):
    f = robot.static_wrench([0, 0, 2, 0, 0, 0])
    assert f.shape == (6,)
    assert f[2] == pytest.approx(91.058 * G, rel=1e-12)
    np.testing.assert_allclose(f[:3] + robot.mass * np.array([0, 0, -G]), 0.0, atol=1e-12)
    # moment about P of the weight acting at the COM, balanced
    np.testing.assert_allclose(f[3:], -np.cross(robot.com, [0, 0, -robot.mass * G]), atol=1e-12)


def test_static_wrench_rotated_and_payload(robot: Robot):
    pose = np.array(REF_CASES[1]["pose"])
    R = ref_rotation(*pose[3:])
    weight = np.array([0.0, 0.0, -robot.mass * G])
    f = robot.static_wrench(pose)
    np.testing.assert_allclose(f, -np.concatenate([weight, np.cross(R @ robot.com, weight)]), atol=1e-12)
    # payload at the platform COM: only the mass grows
    f2 = robot.static_wrench(pose, payload_mass=100.0)
    np.testing.assert_allclose(f2, f * (robot.mass + 100.0) / robot.mass, rtol=1e-12)
    # payload elsewhere: combined COM
    pc = np.array([0.1, -0.2, -0.5])
    f3 = robot.static_wrench(pose, payload_mass=50.0, payload_com=pc)
    w_p = np.array([0.0, 0.0, -50.0 * G])
    expected = f - np.concatenate([w_p, np.cross(R @ pc, w_p)])
    np.testing.assert_allclose(f3, expected, atol=1e-10)
    # custom gravity
    f4 = robot.static_wrench(pose, gravity=(0.0, 0.0, -1.0))
    np.testing.assert_allclose(f4, f / G, rtol=1e-12)
    with pytest.raises(ValueError):
        robot.static_wrench(pose, payload_mass=-1.0)


def test_static_wrench_matches_core(robot: Robot):
    """The numpy static wrench equals the C core's cspr_static_wrench (same conventions on both sides)."""
    from cspr import _core

    for pose in random_poses(N_RANDOM, seed=17):
        f = np.empty(6)
        status = _core.static_wrench(robot.mass, robot.com, pose, np.array([0.0, 0.0, -G]), f)
        assert status == 0, _core.status_message(status)
        np.testing.assert_allclose(robot.static_wrench(pose), f, atol=1e-10)


@pytest.mark.parametrize("case", REF_CASES[:2], ids=["level", "rotated"])
def test_reference_tensions_balance_static_wrench(robot: Robot, case: dict[str, Any]):
    """The published centroid tensions (rounded to 1e-3 N) satisfy W t = f: checks all signs together."""
    t = np.array(case["tensions"])
    assert np.all((t >= robot.t_min) & (t <= robot.t_max))
    residual = robot.wrench_matrix(case["pose"]) @ t - robot.static_wrench(case["pose"])
    np.testing.assert_allclose(residual, 0.0, atol=2e-2)


# ---- with_mass ---------------------------------------------------------------------------------------------


def test_with_mass(robot: Robot):
    light = robot.with_mass(40.9, t_min=10.0, t_max=1000.0)
    assert light.mass == 40.9 and robot.mass == 91.058
    np.testing.assert_array_equal(light.t_min, np.full(8, 10.0))
    np.testing.assert_array_equal(light.t_max, np.full(8, 1000.0))
    np.testing.assert_array_equal(light.inertia, robot.inertia)
    np.testing.assert_array_equal(light.frame_points, robot.frame_points)
    assert light.static_wrench([0, 0, 2, 0, 0, 0])[2] == pytest.approx(40.9 * G)
    moved = robot.with_mass(com=[0.0, 0.0, 0.5], t_max=np.linspace(4000, 5000, 8))
    assert moved.mass == robot.mass
    np.testing.assert_array_equal(moved.com, [0.0, 0.0, 0.5])
    assert moved.t_max[0] == 4000.0
    for bad in (
        {"mass": -1.0},
        {"mass": math.nan},
        {"com": [0, 0]},
        {"t_min": 6000.0},
        {"t_max": [1000.0] * 7},
        {"inertia": -np.eye(3)},
    ):
        with pytest.raises(ValueError):
            robot.with_mass(**bad)


# ---- bad configuration files -------------------------------------------------------------------------------


def test_rated_tension_limit(robot: Robot, base_doc: dict[str, Any], tmp_path: Path):
    assert np.all(robot.t_max_rated == 2500.0) and np.all(robot.t_max == 5000.0)
    rated = robot.rated()
    assert np.all(rated.t_max == 2500.0) and np.all(rated.t_min == robot.t_min) and rated.rated() is rated
    # without the key the rated limit is t_max
    doc = copy.deepcopy(base_doc)
    _del(doc, "tension.rated_t_max_N")
    path = tmp_path / "unrated.toml"
    path.write_text(dump_toml(doc))
    plain = Robot.load(path)
    assert np.all(plain.t_max_rated == plain.t_max) and plain.rated() is plain
    # a lower t_max lowers the rated limit with it
    assert np.all(robot.with_mass(t_max=1000.0).t_max_rated == 1000.0)
    assert np.all(robot.with_mass(t_max=4000.0).t_max_rated == 2500.0)
    # a t_min at or above the rated limit leaves no derating (it was valid before the rated limit existed)
    assert np.all(robot.with_mass(t_min=3000.0).t_max_rated == 5000.0)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # inline table (the [drives] table's sub-tables and its array of buses)
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as TOML")


def dump_toml(doc: dict[str, Any]) -> str:
    """Minimal TOML writer for the robot file layout (top-level values, then one level of tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for table, body in doc.items():
        if isinstance(body, dict):
            lines.append(f"\n[{table}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def base_doc() -> dict[str, Any]:
    return tomllib.loads(COGIRO_TOML.read_text())


def test_dump_toml_round_trip(base_doc: dict[str, Any], tmp_path: Path):
    path = tmp_path / "copy.toml"
    path.write_text(dump_toml(base_doc))
    assert tomllib.loads(path.read_text()) == base_doc
    copy_robot = Robot.load(path)
    assert copy_robot.m == 8 and copy_robot.source_path == path


def _set(doc: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    for key in parents:
        doc = doc[key]
    doc[last] = value


def _del(doc: dict[str, Any], dotted: str) -> None:
    *parents, last = dotted.split(".")
    for key in parents:
        doc = doc[key]
    del doc[last]


def _frame_nan(d: dict[str, Any]) -> None:
    d["frame_points_m"][3][1] = math.nan


def _platform_inf(d: dict[str, Any]) -> None:
    d["platform_points_m"][0][2] = math.inf


def _two_coordinates(d: dict[str, Any]) -> None:
    d["platform_points_m"][2] = [0.1, 0.2]


def _seven_frame_points(d: dict[str, Any]) -> None:
    d["frame_points_m"].pop()


def _five_cables(d: dict[str, Any]) -> None:
    d["frame_points_m"] = d["frame_points_m"][:5]
    d["platform_points_m"] = d["platform_points_m"][:5]


def _seventeen_cables(d: dict[str, Any]) -> None:
    d["frame_points_m"] = [[x + 0.01 * k, y, z] for k in range(3) for x, y, z in d["frame_points_m"]][:17]
    d["platform_points_m"] = [[x, y, z + 0.01 * k] for k in range(3) for x, y, z in d["platform_points_m"]][:17]


def _t_min_above_t_max_cable_5(d: dict[str, Any]) -> None:
    d["tension"]["t_min_N"] = [100.0] * 5 + [6000.0] + [100.0] * 2


def _asymmetric_inertia(d: dict[str, Any]) -> None:
    d["platform"]["inertia_kgm2"][0][1] = 1.0


def _indefinite_inertia(d: dict[str, Any]) -> None:
    d["platform"]["inertia_kgm2"] = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]


def _inverted_z_limits(d: dict[str, Any]) -> None:
    d["workspace"]["q_min"][2] = 6.0


BAD_CASES: list[tuple[str, Any, list[str]]] = [
    ("missing mass", lambda d: _del(d, "platform.mass_kg"), ["missing key 'platform.mass_kg'"]),
    ("missing table", lambda d: _del(d, "winch"), ["missing key 'winch'"]),
    ("missing points", lambda d: _del(d, "frame_points_m"), ["missing key 'frame_points_m'"]),
    ("missing name", lambda d: _del(d, "name"), ["missing key 'name'"]),
    ("nan frame point", _frame_nan, ["frame_points_m[3][1] is not finite"]),
    ("inf platform point", _platform_inf, ["platform_points_m[0][2] is not finite"]),
    ("2 coordinates", _two_coordinates, ["platform_points_m[2] has 2 coordinates"]),
    ("count mismatch", _seven_frame_points, ["frame_points_m has 7 points but platform_points_m has 8"]),
    ("m = 5", _five_cables, ["frame_points_m has 5 points", "6 to 16"]),
    ("m = 17", _seventeen_cables, ["frame_points_m has 17 points", "6 to 16"]),
    ("points not a list", lambda d: _set(d, "frame_points_m", 3.0), ["frame_points_m must be a list"]),
    (
        "t_min >= t_max",
        lambda d: _set(d, "tension.t_min_N", 5000),
        ["tension.t_min_N >= tension.t_max_N for cables 0, 1, 2, 3, 4, 5, 6, 7: 5000.0 / 5000.0"],
    ),
    (
        "t_min >= t_max cable 5",
        _t_min_above_t_max_cable_5,
        ["tension.t_min_N >= tension.t_max_N for cable 5: 6000.0 / 5000.0"],
    ),
    ("t_max length", lambda d: _set(d, "tension.t_max_N", [5000.0] * 7), ["tension.t_max_N has 7 values"]),
    (
        "rated above t_max",
        lambda d: _set(d, "tension.rated_t_max_N", 6000.0),
        ["tension.rated_t_max_N > tension.t_max_N for cables 0, 1, 2, 3, 4, 5, 6, 7: 6000.0 / 5000.0"],
    ),
    (
        "rated below t_min",
        lambda d: _set(d, "tension.rated_t_max_N", 50.0),
        ["tension.t_min_N >= tension.rated_t_max_N for cables 0, 1, 2, 3, 4, 5, 6, 7: 100.0 / 50.0"],
    ),
    ("rated length", lambda d: _set(d, "tension.rated_t_max_N", [2500.0] * 3), ["tension.rated_t_max_N has 3 values"]),
    ("t_min negative", lambda d: _set(d, "tension.t_min_N", -1.0), ["tension.t_min_N is negative"]),
    ("t_max nan", lambda d: _set(d, "tension.t_max_N", math.nan), ["tension.t_max_N is not finite"]),
    (
        "t_max list inf",
        lambda d: _set(d, "tension.t_max_N", [5000.0] * 3 + [math.inf] + [5000.0] * 4),
        ["tension.t_max_N[3] is not finite"],
    ),
    ("negative mass", lambda d: _set(d, "platform.mass_kg", -91.0), ["platform.mass_kg must be > 0"]),
    ("mass string", lambda d: _set(d, "platform.mass_kg", "91"), ["platform.mass_kg must be a number"]),
    ("mass bool", lambda d: _set(d, "platform.mass_kg", True), ["platform.mass_kg must be a number"]),
    ("com length", lambda d: _set(d, "platform.com_m", [0.0, 0.0]), ["platform.com_m has 2 values"]),
    (
        "inertia shape",
        lambda d: _set(d, "platform.inertia_kgm2", [[1.0, 0.0], [0.0, 1.0]]),
        ["platform.inertia_kgm2 must be a 3 x 3 matrix"],
    ),
    ("inertia asymmetric", _asymmetric_inertia, ["platform.inertia_kgm2 is not symmetric"]),
    ("inertia indefinite", _indefinite_inertia, ["platform.inertia_kgm2 is not positive definite"]),
    ("unknown key", lambda d: _set(d, "platform.mas_kg", 1.0), ["unknown key 'platform.mas_kg'"]),
    ("unknown table", lambda d: _set(d, "winches", {"gear_ratio": 3.0}), ["unknown key 'winches'"]),
    ("table as value", lambda d: _set(d, "cable", 4.0), ["cable must be a table"]),
    ("gear ratio zero", lambda d: _set(d, "winch.gear_ratio", 0.0), ["winch.gear_ratio must be > 0"]),
    (
        "friction negative",
        lambda d: _set(d, "winch.dry_friction_Nm", -1.0),
        ["winch.dry_friction_Nm must be >= 0"],
    ),
    ("E missing", lambda d: _del(d, "cable.youngs_modulus_Pa"), ["missing key 'cable.youngs_modulus_Pa'"]),
    ("q_min >= q_max", _inverted_z_limits, ["workspace.q_min[2] >= workspace.q_max[2]"]),
    ("q_max length", lambda d: _set(d, "workspace.q_max", [1.0] * 5), ["workspace.q_max has 5 values"]),
    (
        "length limits",
        lambda d: _set(d, "workspace.min_cable_length_m", 30.0),
        ["workspace.min_cable_length_m >= workspace.max_cable_length_m"],
    ),
]


@pytest.mark.parametrize(("mutate", "expected"), [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES])
def test_bad_config(base_doc: dict[str, Any], tmp_path: Path, mutate: Any, expected: list[str]):
    doc = copy.deepcopy(base_doc)
    mutate(doc)
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(doc))
    with pytest.raises(RobotConfigError) as info:
        Robot.load(path)
    message = str(info.value)
    assert message.startswith("bad.toml: "), message
    for text in expected:
        assert text in message, message
    assert info.value.path == path
    assert isinstance(info.value, ValueError)


def test_bad_config_reports_every_problem(base_doc: dict[str, Any], tmp_path: Path):
    doc = copy.deepcopy(base_doc)
    _del(doc, "platform.mass_kg")
    doc["frame_points_m"][0][0] = math.nan
    path = tmp_path / "two.toml"
    path.write_text(dump_toml(doc))
    with pytest.raises(RobotConfigError) as info:
        Robot.load(path)
    assert len(info.value.problems) == 2
    assert "missing key 'platform.mass_kg'" in str(info.value)
    assert "frame_points_m[0][0] is not finite" in str(info.value)


def test_per_cable_tension_lists(base_doc: dict[str, Any], tmp_path: Path):
    doc = copy.deepcopy(base_doc)
    doc["tension"]["t_min_N"] = [float(10 * i) for i in range(8)]
    doc["tension"]["t_max_N"] = [4000 + i for i in range(8)]  # integers are accepted
    path = tmp_path / "lists.toml"
    path.write_text(dump_toml(doc))
    r = Robot.load(path)
    np.testing.assert_array_equal(r.t_min, 10.0 * np.arange(8))
    np.testing.assert_array_equal(r.t_max, 4000.0 + np.arange(8))
    assert r.t_max.dtype == np.float64


def test_invalid_toml_and_missing_files(tmp_path: Path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(RobotConfigError, match=r"broken\.toml: invalid TOML"):
        Robot.load(path)
    with pytest.raises(RobotConfigError, match="no such robot model file"):
        Robot.load(tmp_path / "absent.toml")


def test_unknown_robot_lists_available(tmp_path: Path):
    with pytest.raises(RobotConfigError) as info:
        Robot.load("no_such_robot", robots_dir=COGIRO_TOML.parent)
    assert "no_such_robot" in str(info.value) and "cogiro" in str(info.value)
    with pytest.raises(RobotConfigError, match="none"):
        Robot.load("cogiro", robots_dir=tmp_path)
    assert list_robots(tmp_path) == []
    assert list_robots(tmp_path / "absent") == []


# ---- settings ----------------------------------------------------------------------------------------------


def test_settings_from_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    (tmp_path / "mini.toml").write_text(COGIRO_TOML.read_text())
    monkeypatch.setenv("CSPR_ROBOTS_DIR", str(tmp_path))
    monkeypatch.setenv("CSPR_LOG_LEVEL", "debug")
    get_settings.cache_clear()
    try:
        settings = get_settings()
        assert settings.robots_dir == tmp_path
        assert settings.log_level == "DEBUG" and settings.log_level_number == 10
        assert get_settings() is settings
        assert list_robots() == ["mini"]
        assert Robot.load("mini").source_path == tmp_path / "mini.toml"
    finally:
        get_settings.cache_clear()
    monkeypatch.delenv("CSPR_ROBOTS_DIR")
    monkeypatch.delenv("CSPR_LOG_LEVEL")
    assert Settings().robots_dir == DEFAULT_ROBOTS_DIR
    with pytest.raises(ValueError, match="log level"):
        Settings(log_level="chatty")
