"""Job validation: types and units (pydantic), then the physics of the whole pick-and-place path."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest
from cspr.feasibility import check_path, check_pose
from cspr.jobs.capability import CONTRACT_PAYLOAD_MAX_KG, compute_capability, payload_limit, planning_robot
from cspr.jobs.planning import JobRejectedError, Segment, error_item, job_segments, plan_job, profile_job
from cspr.jobs.schemas import JobCreate
from cspr.robot import Robot
from cspr.settings import Settings
from cspr.simulation import MotionLimits
from pydantic import ValidationError
from td_reference import lp_min_1norm


def job(**kw) -> JobCreate:
    base = {
        "client_ref": "t-1",
        "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
        "place": {"x": -0.5, "y": -0.3, "z": 1.6, "rz": 10},
        "payload_kg": 50,
    }
    base.update(kw)
    return JobCreate.model_validate(base)


@pytest.fixture(scope="module")
def robot():
    return planning_robot("cogiro")


def refs(item) -> dict[str, str]:
    return {r.reference_key: r.reference_value for r in item.error_references}


def test_feasible_job_plans_three_legs_with_payload_only_when_carried(robot):
    t0 = time.perf_counter()
    plan = plan_job(robot, job())
    elapsed = time.perf_counter() - t0
    assert [s.name for s in plan.segments] == ["approach", "lift", "transfer", "place", "retreat"]
    assert [s.payload_kg for s in plan.segments] == [0, 50, 50, 50, 0]
    assert [leg.name for leg in plan.legs] == ["to_pick", "carry", "retreat"]
    assert [leg.payload_kg for leg in plan.legs] == [0, 50, 0]
    assert plan.legs[0].waypoints_deg == [[0.5, 0.2, 1.8, 0, 0, 0], [0.5, 0.2, 1.5, 0, 0, 0]]
    assert plan.legs[1].waypoints_deg[-1] == pytest.approx([-0.5, -0.3, 1.6, 0, 0, 10])
    assert plan.legs[1].limits["v_max_lin"] == 0.3
    assert plan.samples > 20
    assert elapsed < 1.0
    print(f"validation of one job: {elapsed * 1e3:.1f} ms, {plan.samples} samples")


def test_zero_heights_skip_empty_legs(robot):
    plan = plan_job(robot, job(lift_height_m=0, approach_height_m=0, retreat_height_m=0))
    assert [leg.name for leg in plan.legs] == ["to_pick", "carry"]
    assert plan.legs[0].waypoints_deg == [[0.5, 0.2, 1.5, 0, 0, 0]]


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"payload_kg": -1}, "payload_kg"),
        ({"payload_kg": 2000}, "payload_kg"),
        ({"pick": {"x": 0, "y": 0}}, "pick.z"),
        ({"pick": {"x": 0, "y": 0, "z": 1, "rx": 400}}, "pick.rx"),
        ({"speed_m_s": 0}, "speed_m_s"),
        ({"client_ref": ""}, "client_ref"),
        ({"client_ref": "a b"}, "client_ref"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_types_and_ranges_by_pydantic(body, loc):
    with pytest.raises(ValidationError) as err:
        job(**body)
    assert any(".".join(str(p) for p in e["loc"]) == loc for e in err.value.errors())


def test_too_heavy_payload_names_segment_pose_and_hint(robot):
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(pick={"x": 3.5, "y": 2.5, "z": 3.5}, payload_kg=700))
    item = err.value.errors[0]
    assert item.error_type == "infeasible_tensions"
    assert item.error_level == "FATAL"
    r = refs(item)
    assert r["segment"] == "lift"
    assert r["payload_kg"] == "700.0"
    assert "no admissible tensions" in item.error_description
    assert "x=3.500 y=2.500" in item.error_description
    assert "700 kg payload" in item.error_description
    assert "at most about" in item.hint


def test_empty_platform_infeasible_on_approach(robot):
    # near the floor at the frame's edge: even the empty platform has no admissible tensions
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(pick={"x": 6.0, "y": 4.0, "z": 0.5}, payload_kg=10))
    item = err.value.errors[0]
    assert refs(item)["segment"] == "approach"
    assert item.error_type in ("infeasible_tensions", "cable_length")


def test_pose_outside_workspace_names_the_field(robot):
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(place={"x": 9.0, "y": 0, "z": 1.0}))
    item = err.value.errors[0]
    assert item.error_type == "pose_limit"
    assert refs(item)["field"] == "place.x"
    assert "[-7, 7]" in item.hint


def test_derived_pose_outside_limits_names_the_segment(robot):
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(place={"x": 0, "y": 0, "z": 4.0}, approach_height_m=0, retreat_height_m=1.5, payload_kg=0))
    assert [refs(e)["segment"] for e in err.value.errors] == ["retreat"]
    item = err.value.errors[0]
    assert item.error_type == "infeasible_tensions"
    # the first infeasible sample, not the segment's end: infeasible there, feasible one step (5 cm) below, by an
    # independent LP (HiGHS) on the rated tension limits
    z = float(item.error_description.split(" z=")[1].split(" ")[0])
    assert 4.0 < z < 5.5
    assert not lp_feasible(robot, [0, 0, z, 0, 0, 0], 0.0)
    assert lp_feasible(robot, [0, 0, z - 0.05, 0, 0, 0], 0.0)


def test_tilt_limit(robot):
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(pick={"x": 0, "y": 0, "z": 1.5, "ry": 20}))
    item = err.value.errors[0]
    assert item.error_type == "orientation_limit"
    assert refs(item)["field"] == "pick.ry"


def test_cable_length_limit_names_the_cable(robot):
    # close to the top corner: a cable shorter than the 0.5 m minimum
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, job(pick={"x": -6.9, "y": -4.9, "z": 4.6}, approach_height_m=0.3))
    kinds = {e.error_type for e in err.value.errors}
    assert kinds & {"cable_length", "infeasible_tensions"}


def lp_feasible(robot, pose, payload_kg: float) -> bool:
    """Independent check: an LP (HiGHS) finds t in [t_min, t_max] with W t = f, cable lengths in the winch limits."""
    pose = np.asarray(pose, dtype=float)
    W, lengths = robot.wrench_and_lengths(pose)
    if np.any((lengths < robot.cable_length_min) | (lengths > robot.cable_length_max)):
        return False
    return lp_min_1norm(W, robot.static_wrench(pose, payload_mass=payload_kg), robot.t_min, robot.t_max).ok


def test_planning_model_is_the_rated_one(robot):
    full = Robot.load("cogiro")
    assert np.all(robot.t_max == full.t_max_rated) and np.all(robot.t_max < full.t_max)
    assert np.all(robot.t_min == full.t_min)


@pytest.mark.parametrize(
    "pose", [[0, 0, 1.25, 0, 0, 0], [4, 3, 2, 0, 0, 0], [-4, 0, 0.5, 0, 0, 0], [1, -2, 3.5, 0.1, 0, 0.3]]
)
def test_payload_limit_agrees_with_an_independent_lp(robot, pose):
    kg = payload_limit(robot, np.array(pose, dtype=float), tol_kg=0.5)
    assert kg > 0
    assert lp_feasible(robot, pose, kg)  # what it reports holds
    assert not lp_feasible(robot, pose, kg + 2.0)  # and it is the limit, to the bisection tolerance


def test_capability_finds_the_published_payloads(robot):
    # LIRMM: "more than 300 kg over the whole workspace and 500 kg near its centre". Found by feasibility on the
    # rated model over the default operating box, never configured.
    low = payload_limit(robot, np.array([0, 0, 4.0, 0, 0, 0.0]))
    high = payload_limit(robot, np.array([0, 0, 3.0, 0, 0, 0.0]))
    assert 0 < low < high
    cap = compute_capability(robot, "cogiro-1", "cogiro", Settings())
    assert 500 <= cap.payload_max_centre_kg < CONTRACT_PAYLOAD_MAX_KG
    assert 300 <= cap.payload_max_workspace_kg < 500
    assert cap.payload_max_workspace_kg == min(p.payload_max_kg for p in cap.payload_grid)
    assert cap.tension_limits_newton == [100.0, 2500.0]
    assert cap.speed_limits["default_speed_m_s"] == JobCreate.model_fields["speed_m_s"].default
    assert cap.cables == 8 and cap.supported_actions == ["pick_and_place"]
    # the weakest grid point is a real limit: an independent LP rejects 5 kg more there
    weakest = min(cap.payload_grid, key=lambda p: p.payload_max_kg)
    assert lp_feasible(robot, weakest.pose, weakest.payload_max_kg)
    assert not lp_feasible(robot, weakest.pose, weakest.payload_max_kg + 5.0)
    print(f"capability: centre {cap.payload_max_centre_kg} kg, operating box {cap.payload_max_workspace_kg} kg")


def test_sampled_pose_limit_names_the_axis_the_limit_and_the_value(robot):
    # a model whose z limit is 2 m: the lift from z = 1.9 m leaves it on a sampled pose, not a named one
    low = dataclasses.replace(robot, pose_max=np.array([7.0, 5.0, 2.0, np.pi, np.pi, np.pi]))
    with pytest.raises(JobRejectedError) as err:
        plan_job(low, job(pick={"x": 0.5, "y": 0.2, "z": 1.9}, place={"x": 0, "y": 0, "z": 1.0}, lift_height_m=0.3))
    item = next(e for e in err.value.errors if refs(e)["segment"] == "lift")
    r = refs(item)
    assert item.error_type == "pose_limit"
    assert r["axis"] == "z" and r["limit"] == "[0, 2] m"
    assert 2.0 < float(r["value"]) <= 2.05 + 1e-9
    assert f"z = {float(r['value']):g} m is outside the robot's pose limits [0, 2] m" in item.error_description


def test_empty_platform_infeasible_is_worded_as_such_on_a_loaded_segment(robot):
    # x = y = 0, z = 4.6 m: above what even the empty platform holds (4.4 m), here on a segment carrying 10 kg
    pose = np.array([0, 0, 4.6, 0, 0, 0.0])
    seg = Segment("lift", np.array([0, 0, 4.4, 0, 0, 0.0]), pose, 10.0)
    item = error_item(robot, seg, pose, 1.0, check_pose(robot, pose, 10.0))
    assert item.error_type == "infeasible_tensions"
    assert "even the empty platform" in item.hint
    assert "even for the empty platform (91.058 kg); this segment carries 10 kg" in item.error_description
    assert "with 10 kg payload" not in item.error_description
    assert refs(item)["td_status"] == "infeasible" and refs(item)["payload_kg"] == "10.0"
    assert not lp_feasible(robot, pose, 0.0)  # the empty platform indeed fails there (independent LP)
    # where the empty platform holds, the payload is named and the hint gives the payload limit
    pose = np.array([0, 0, 4.45, 0, 0, 0.0])
    item = error_item(robot, Segment("lift", seg.start, pose, 10.0), pose, 1.0, check_pose(robot, pose, 10.0))
    assert "with 10 kg payload (101.058 kg with the platform)" in item.error_description
    assert item.hint.startswith("at most about ") and lp_feasible(robot, pose, 0.0)


def _deg_to_rad(text: str) -> np.ndarray:
    vals = np.array(json.loads(text), dtype=float)
    vals[3:] = np.radians(vals[3:])
    return vals


def test_profile_of_a_feasible_job_matches_its_plan(robot):
    body = job()
    prof = profile_job(robot, body)
    plan = plan_job(robot, body)
    assert prof.feasible and prof.errors == []
    assert [s.name for s in prof.segments] == [s.name for s in plan.segments]
    assert [s.payload_kg for s in prof.segments] == [0, 50, 50, 50, 0]
    assert sum(len(s.samples) for s in prof.segments) == plan.samples
    assert (prof.t_min_N, prof.t_max_N) == (100.0, 2500.0)
    for seg in prof.segments:
        assert seg.samples[0].s == 0.0 and seg.samples[-1].s == 1.0
        assert all(p.kind == "ok" and p.td_status == "ok" and 0 < p.margin_N and 1 <= p.cable <= 8 for p in seg.samples)
    lift = prof.segments[1].samples
    assert lift[0].pose == [0.5, 0.2, 1.5, 0, 0, 0] and lift[-1].pose == pytest.approx([0.5, 0.2, 1.8, 0, 0, 0])
    # the weakest point is the smallest margin of all, and its margin is that of an independent check there
    w = prof.weakest
    assert w is not None
    assert w.margin_N == min(p.margin_N for s in prof.segments for p in s.samples)
    v = check_pose(
        robot, _deg_to_rad(json.dumps(w.pose)), next(s.payload_kg for s in prof.segments if s.name == w.segment)
    )
    assert v.ok and v.margin_N == pytest.approx(w.margin_N, abs=1e-3) and v.weakest_cable + 1 == w.cable
    # the place pose is rotated by rz = 10 deg
    assert prof.segments[3].samples[-1].pose[5] == pytest.approx(10.0)


def test_profile_of_an_infeasible_job_gives_the_submission_errors_and_the_margins(robot):
    body = job(pick={"x": 3.5, "y": 2.5, "z": 3.5}, payload_kg=700)
    prof = profile_job(robot, body)
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, body)
    assert not prof.feasible
    assert [e.model_dump() for e in prof.errors] == [e.model_dump() for e in err.value.errors]
    lift = prof.segments[1]
    assert lift.samples[0].kind == "infeasible_tensions" and lift.samples[0].margin_N is None
    assert lift.samples[0].td_status == "infeasible" and lift.samples[0].cable is None
    assert prof.weakest is not None and prof.weakest.segment in ("approach", "retreat")  # the empty legs hold
    named = profile_job(robot, job(place={"x": 9.0, "y": 0, "z": 1.0}))
    assert not named.feasible and named.segments == [] and named.weakest is None
    assert named.errors[0].error_type == "pose_limit"


#: A control service configured for quick moves (2 m/s^2): the job's legs send these limits with its speed.
QUICK = MotionLimits(a_max_lin=2.0)


def test_job_feasible_at_rest_but_not_at_its_speed_is_refused_with_a_slower_speed_that_passes(robot):
    # 500 kg carried at 1 m/s: every sample holds at rest (the static check), the acceleration of the lift and of
    # the place cannot be produced within [100, 2500] N
    body = job(payload_kg=500, speed_m_s=1.0)
    for seg in job_segments(body):
        assert check_path(robot, seg.start, seg.end, seg.payload_kg, 0.05).ok, seg.name
    assert plan_job(robot, body).legs[1].limits["a_max_lin"] == 0.5  # the default 0.5 m/s^2 holds it
    with pytest.raises(JobRejectedError) as err:
        plan_job(robot, body, limits=QUICK)
    errors = err.value.errors
    assert errors and {e.error_type for e in errors} == {"infeasible_dynamics"}
    assert {refs(e)["segment"] for e in errors} >= {"lift", "place"}
    first = refs(errors[0])
    assert first["speed_m_s"] == "1.0" and first["td_status"] == "infeasible" and first["payload_kg"] == "500.0"
    v_ok = float(first["speed_ok_m_s"])
    assert 0.01 <= v_ok < 1.0 and f"{v_ok:g} m/s" in errors[0].hint
    assert "feasible at rest" in errors[0].error_description
    # the hint passes, and it is the highest speed that does (0.01 m/s resolution)
    plan = plan_job(robot, job(payload_kg=500, speed_m_s=v_ok), limits=QUICK)
    assert all(leg.limits["v_max_lin"] == v_ok and leg.limits["a_max_lin"] == 2.0 for leg in plan.legs)
    with pytest.raises(JobRejectedError):
        plan_job(robot, job(payload_kg=500, speed_m_s=round(v_ok + 0.02, 2)), limits=QUICK)
    # the profile: feasible at rest everywhere, the dynamic margins missing where the motion fails
    prof = profile_job(robot, body, limits=QUICK)
    assert not prof.feasible and [e.model_dump() for e in prof.errors] == [e.model_dump() for e in errors]
    samples = [p for s in prof.segments for p in s.samples]
    assert all(p.margin_N is not None and p.margin_N > 0 for p in samples)
    failed = [p for p in samples if p.kind == "infeasible_dynamics"]
    assert failed and all(p.dynamic_margin_N is None and p.dynamic_cable is None for p in failed)
    assert prof.weakest_dynamic is not None and prof.weakest_dynamic.margin_N >= 0
    assert prof.duration_s is not None and prof.duration_s > 0


def test_profile_reports_the_margins_in_motion_at_the_planned_times(robot):
    prof = profile_job(robot, job(speed_m_s=0.5), limits=QUICK)
    assert prof.feasible
    for seg in prof.segments:
        times = [p.t_s for p in seg.samples]
        assert times[0] == 0.0 and (np.diff(times) > 0).all()
        assert all(p.dynamic_margin_N is not None and 1 <= p.dynamic_cable <= 8 for p in seg.samples)
        # at rest (both ends) the margins at rest and in motion are the same tensions
        for p in (seg.samples[0], seg.samples[-1]):
            assert p.dynamic_margin_N == pytest.approx(p.margin_N, abs=1e-3)
    # in motion the margins differ somewhere (the inertia of 141 kg at up to 2 m/s^2)
    assert any(abs(p.dynamic_margin_N - p.margin_N) > 1.0 for s in prof.segments for p in s.samples)
    assert prof.weakest_dynamic is not None
    assert prof.weakest_dynamic.margin_N == min(p.dynamic_margin_N for s in prof.segments for p in s.samples)


def test_values_the_core_cannot_time_are_a_refusal_not_a_server_error():
    # below the API's own bounds (speed >= 0.001 m/s): a subnormal speed overflows the path's duration in C
    job = JobCreate.model_validate(
        {
            "client_ref": "tiny",
            "pick": {"x": 0.5, "y": 0.2, "z": 1.5},
            "place": {"x": -0.5, "y": 0, "z": 1.5},
            "payload_kg": 0,
        }
    ).model_copy(update={"speed_m_s": 5e-324})
    with pytest.raises(JobRejectedError) as err:
        plan_job(planning_robot("cogiro"), job)
    (item,) = err.value.errors
    assert item.error_type == "kinematics" and "invalid_input" in item.error_description
