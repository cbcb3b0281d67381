from __future__ import annotations

import math
import re

import numpy as np
import pytest
import ur_analytic_ik
from scipy.spatial.transform import Rotation

from chitrakar.errors import ParameterError, ReachabilityError
from chitrakar.machine import reach

PEN_DOWN = np.array([0.0, math.pi, 0.0])
PEN = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])  # 15 cm pen along the flange axis
D1, A2, A3, D4, D5, D6 = reach.DH_PARAMETERS["ur5"]
TURN_Q6 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2 * math.pi])  # one more turn of wrist 3
SHOULDER_MARGIN = reach.DEFAULT_SINGULARITY_MARGIN * (abs(A2) + abs(A3) + D5)


def frames(q: np.ndarray) -> list[np.ndarray]:
    """World poses of DH frames 0..6 of a UR5, straight from the DH table (a test oracle)."""
    rows = [(D1, 0.0, math.pi / 2), (0, A2, 0), (0, A3, 0), (D4, 0, math.pi / 2)]
    rows += [(D5, 0, -math.pi / 2), (D6, 0, 0)]
    out = [np.eye(4)]
    for theta, (d, a, alpha) in zip(q, rows, strict=True):
        c, s, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        step = np.array(
            [[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0, sa, ca, d], [0, 0, 0, 1]]
        )
        out.append(out[-1] @ step)
    return out


def line(a: list[float], b: list[float], n: int) -> np.ndarray:
    return np.linspace(a, b, n)


def lawnmower(x0: float, y0: float, z: float, size: float = 0.15) -> np.ndarray:
    """Rows 1 cm apart over a square, 1 mm between points: every point of the drawing area."""
    xs = np.linspace(x0, x0 + size, 151)
    rows = [
        np.c_[xs if i % 2 == 0 else xs[::-1], np.full(151, y)]
        for i, y in enumerate(np.linspace(y0, y0 + size, 16))
    ]
    xy = np.vstack(rows)
    return np.c_[xy, np.full(len(xy), z)]


def fails_at(path: np.ndarray, pattern: str, **kwargs: object) -> int:
    """The index the error names; the path up to it must pass (the first offending point)."""
    with pytest.raises(ReachabilityError, match=pattern) as info:
        rotvec = kwargs.pop("rotvec", PEN_DOWN)
        reach.check_reachability(path, rotvec, tcp=PEN, **kwargs)  # type: ignore[arg-type]
    found = re.match(r"point (\d+) at \(", str(info.value))
    assert found, str(info.value)
    index = int(found.group(1))
    x, y, z = path[index]
    assert f"at ({x:.3f}, {y:.3f}, {z:.3f}) m" in str(info.value)
    return index


# --- kinematics and conventions ------------------------------------------------------------


@pytest.mark.parametrize("model", sorted(reach.DH_PARAMETERS))
def test_dh_table_matches_the_ik_package(model: str) -> None:
    q = np.random.default_rng(1).uniform(-2 * math.pi, 2 * math.pi, (20, 6))
    mine = reach.forward_kinematics(q, model)
    theirs = np.array([getattr(ur_analytic_ik, model).forward_kinematics(*row) for row in q])
    np.testing.assert_allclose(mine, theirs, atol=1e-12)
    assert reach.forward_kinematics(q[0], model).shape == (4, 4)


def test_controller_base_frame() -> None:
    # All joints at 0: the UR5 flange is at (-817.25, -191.45, -5.49) mm on the teach pendant.
    np.testing.assert_allclose(
        reach.forward_kinematics(np.zeros(6))[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-6
    )


def test_jacobian_determinant_factorises() -> None:
    for q in np.random.default_rng(2).uniform(-math.pi, math.pi, (20, 6)):
        f = frames(q)
        tip = f[6][:3, 3]
        jac = np.zeros((6, 6))
        for i in range(6):
            axis = f[i][:3, 2]
            jac[:3, i] = np.cross(axis, tip - f[i][:3, 3])
            jac[3:, i] = axis
        sin5, sin3, s = reach.singularity_factors(q)
        assert np.linalg.det(jac) == pytest.approx(A2 * A3 * sin3 * sin5 * s, abs=1e-12)
        # s is the wrist centre's distance from the plane of the base and shoulder axes
        assert np.dot(f[5][:3, 3], f[1][:3, 2]) == pytest.approx(D4)
        assert np.hypot(*f[5][:2, 3]) == pytest.approx(math.hypot(D4, s))


def test_rotation_vectors_and_pen_down() -> None:
    for rv in np.random.default_rng(3).normal(size=(20, 3)):
        np.testing.assert_allclose(
            reach.rotvec_to_matrix(rv), Rotation.from_rotvec(rv).as_matrix(), atol=1e-12
        )
    np.testing.assert_array_equal(reach.rotvec_to_matrix([0, 0, 0]), np.eye(3))
    for down in (PEN_DOWN, [math.pi, 0, 0]):
        np.testing.assert_allclose(reach.rotvec_to_matrix(down)[:, 2], [0, 0, -1], atol=1e-15)


def test_poses_to_matrices_removes_the_tcp() -> None:
    p = np.array([[0.4, 0.1, 0.0], [0.3, -0.2, 0.05]])
    tcp = np.array([0.01, -0.02, 0.15, 0.1, -0.2, 0.3])
    flange = reach.poses_to_matrices(p, [0.2, 3.0, -0.1], tcp)
    assert flange.shape == (2, 4, 4) and flange.flags.c_contiguous
    tip = flange @ reach.pose_to_matrix(tcp)
    np.testing.assert_allclose(tip[:, :3, 3], p, atol=1e-15)
    np.testing.assert_allclose(tip[0, :3, :3], reach.rotvec_to_matrix([0.2, 3.0, -0.1]), atol=1e-15)
    # pen down, pen along the flange axis: the flange is 15 cm straight above the tip
    flange = reach.poses_to_matrices(p, PEN_DOWN, PEN)
    np.testing.assert_allclose(flange[:, :3, 3], p + np.array([0.0, 0.0, 0.15]), atol=1e-15)
    np.testing.assert_allclose(reach.poses_to_matrices(p, PEN_DOWN)[:, :3, 3], p)


def test_ik_round_trip() -> None:
    rng = np.random.default_rng(4)
    for q in rng.uniform(-math.pi, math.pi, (300, 6)):
        pose = ur_analytic_ik.ur5.forward_kinematics(*q)
        solutions = np.array(ur_analytic_ik.ur5.inverse_kinematics(pose))
        assert 1 <= len(solutions) <= 8
        for sol in solutions:
            np.testing.assert_allclose(ur_analytic_ik.ur5.forward_kinematics(*sol), pose, atol=1e-9)
        # q itself is among them (modulo 2 pi), and every solution has its own branch
        assert np.abs(reach._wrap(solutions - q)).max(axis=1).min() < 1e-7
        assert len(set(reach.branch_code(solutions).tolist())) == len(solutions)


def test_branch_names_describe_the_arm() -> None:
    # The teach pendant's pen-down pose (q1, -90, 90, -90, -90, q6) is the preferred branch.
    assert reach.branch_code(np.radians([30, -90, 90, -90, -90, 0])) == 0
    pose = reach.poses_to_matrices(np.array([[0.45, 0.05, 0.0]]), PEN_DOWN, PEN)[0]
    for q in ur_analytic_ik.ur5.inverse_kinematics(pose):
        code = int(reach.branch_code(q))
        f = frames(q)
        shoulder, elbow, wrist = (f[i][:3, 3] for i in (1, 2, 3))
        t = np.dot(elbow - shoulder, wrist - shoulder) / np.dot(wrist - shoulder, wrist - shoulder)
        elbow_up = elbow[2] > (shoulder + t * (wrist - shoulder))[2]
        assert elbow_up == (not code & 4)
        # not flipped: wrist 1 nearer the base axis than the pen
        inner = np.hypot(*f[4][:2, 3]) < np.hypot(*f[5][:2, 3])
        assert inner == (not code & 2)
        # shoulder left: seen from above, the shoulder offset (frame 1's z) is to the left
        left = np.cross(f[5][:3, 3] * [1, 1, 0], f[1][:3, 2])[2] > 0
        assert left == (not code & 1)


# --- drawing on a table ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "x0, y0, z", [(0.30, -0.20, 0.0), (0.35, -0.075, 0.02), (0.45, 0.05, 0.05)]
)
def test_a_square_on_the_table_is_reachable_on_one_branch(x0: float, y0: float, z: float) -> None:
    path = lawnmower(x0, y0, z)
    report = reach.check_reachability(path, PEN_DOWN, tcp=PEN)
    assert report.branch == "shoulder left, elbow up, wrist not flipped"
    assert report.joints.shape == (len(path), 6)
    # continuous: no joint turns more than 5 rad per metre of pen travel (1 mm, 1 cm steps)
    turn = np.abs(np.diff(report.joints, axis=0)).max(axis=1)
    assert (turn / np.linalg.norm(np.diff(path, axis=0), axis=1)).max() < 5.0
    tip = reach.forward_kinematics(report.joints) @ reach.pose_to_matrix(PEN)
    np.testing.assert_allclose(tip[:, :3, 3], path, atol=1e-9)
    np.testing.assert_allclose(tip[:, :3, 2], np.tile([0, 0, -1], (len(path), 1)), atol=1e-9)
    # a pen pointing down keeps the wrist as far from singular as it gets
    assert report.min_sin_q5 == pytest.approx(1.0)
    assert report.min_sin_q3 >= 0.1 and report.min_shoulder_distance >= SHOULDER_MARGIN
    assert report.min_manipulability > 0 and report.max_joint_speed is None


def test_joints_are_unwrapped_across_pi() -> None:
    # On the preferred branch the base joint points away from the sheet (q1 near pi): a line
    # across y = 0 crosses the +-pi fold of the IK solutions.
    report = reach.check_reachability(
        line([0.4, -0.2, 0.0], [0.4, 0.2, 0.0], 401), PEN_DOWN, tcp=PEN
    )
    q1 = report.joints[:, 0]
    assert q1.min() < math.pi < q1.max()
    assert np.abs(np.diff(report.joints, axis=0)).max() < 0.01


def test_q_start_chooses_the_branch_and_the_turn() -> None:
    path = line([0.4, 0.1, 0.0], [0.45, 0.1, 0.0], 51)
    pose = reach.poses_to_matrices(path[:1], PEN_DOWN, PEN)[0]
    solutions = np.array(ur_analytic_ik.ur5.inverse_kinematics(pose))
    flipped = solutions[reach.branch_code(solutions) == 3][0]  # shoulder right, wrist flipped
    start = flipped + TURN_Q6 + 0.05
    report = reach.check_reachability(path, PEN_DOWN, tcp=PEN, q_start=start)
    assert report.branch == "shoulder right, elbow up, wrist flipped"
    np.testing.assert_allclose(report.joints[0], flipped + TURN_Q6, atol=1e-9)


# --- refusals -------------------------------------------------------------------------------


def test_a_far_point_is_out_of_reach() -> None:
    path = line([0.4, -0.1, 0.0], [0.4, 0.1, 0.0], 50)
    path[37] = [2.0, 0.0, 0.0]
    assert fails_at(path, r"^point 37 at \(2\.000, 0\.000, 0\.000\) m is out of reach") == 37
    # the first point too
    assert fails_at(path[::-1][12:], "out of reach") == 0


@pytest.mark.parametrize("z", [0.0, 0.4])
def test_passing_over_the_base_is_a_shoulder_singularity(z: float) -> None:
    path = line([0.4, 0.0, z], [-0.4, 0.0, z], 201)
    i = fails_at(path, "near a shoulder singularity")
    assert reach.check_reachability(path[:i], PEN_DOWN, tcp=PEN).min_shoulder_distance >= (
        SHOULDER_MARGIN
    )
    # the wrist centre is straight above the pen: the first point closer than the margin
    radius2 = path[:, 0] ** 2 + path[:, 1] ** 2
    assert i == np.flatnonzero(radius2 - D4**2 < SHOULDER_MARGIN**2)[0]
    # without the margin the same path runs into the hole around the base axis
    fails_at(path, "out of reach .* from the base axis", singularity_margin=0.0)


def test_stretching_out_is_an_elbow_singularity() -> None:
    path = line([0.6, 0.1, 0.0], [0.9, 0.1, 0.0], 301)
    i = fails_at(path, "near an elbow singularity")
    assert reach.check_reachability(path[:i], PEN_DOWN, tcp=PEN).min_sin_q3 >= 0.1


def test_a_horizontal_pen_meets_the_wrist_singularity() -> None:
    # Tool z along +y: wrist 1 and wrist 3 axes line up where the arm's plane is the x-z plane.
    sideways = np.array([-math.pi / 2, 0.0, 0.0])
    path = line([0.4, 0.0, 0.1], [0.4, 0.6, 0.1], 301)
    i = fails_at(path, "near a wrist singularity", rotvec=sideways)
    assert reach.check_reachability(path[:i], sideways, tcp=PEN).min_sin_q5 >= 0.1
    # this path passes straight through the singularity, so without the margin the joints stay
    # continuous and only the branch's name changes
    report = reach.check_reachability(path, sideways, tcp=PEN, singularity_margin=0.0)
    switch = r"[^;]*wrist not flipped; from point \d+: [^;]*wrist flipped"
    assert re.fullmatch(switch, report.branch)
    assert np.abs(np.diff(report.joints, axis=0)).max() < 0.02


def test_leaving_a_branch_needs_a_jump() -> None:
    # The flipped wrist reaches less far than the other: stretching out on it ends the branch
    # while the arm could still reach the pose with the wrist the other way round.
    path = line([0.6, 0.1, 0.0], [0.8, 0.1, 0.0], 201)
    pose = reach.poses_to_matrices(path[:1], PEN_DOWN, PEN)[0]
    solutions = np.array(ur_analytic_ik.ur5.inverse_kinematics(pose))
    flipped = solutions[reach.branch_code(solutions) == 2][0]
    i = fails_at(path, "needs a jump between IK branches", q_start=flipped, singularity_margin=0.0)
    reach.check_reachability(path[i:], PEN_DOWN, tcp=PEN)  # reachable on the default branch
    # with the margin the approach to the end of the branch is refused first
    assert fails_at(path, "elbow singularity", q_start=flipped) < i


def test_points_too_far_apart_need_a_jump() -> None:
    path = np.array([[0.35, -0.1, 0.0], [0.36, -0.1, 0.0], [0.5, 0.1, 0.0]])
    assert fails_at(path, r"needs a jump of 0\.\d\d rad on joint 1 \(base\) from point 1") == 2
    reach.check_reachability(path, PEN_DOWN, tcp=PEN, max_joint_step=1.0)


def test_joint_limits() -> None:
    # shoulder right, q1 crosses 0 at y = -d4; starting one turn up, it would pass +360 degrees
    path = line([0.4, -0.3, 0.0], [0.4, 0.1, 0.0], 201)
    pose = reach.poses_to_matrices(path[:1], PEN_DOWN, PEN)[0]
    solutions = np.array(ur_analytic_ik.ur5.inverse_kinematics(pose))
    right = solutions[reach.branch_code(solutions) == 1][0]
    start = right + np.roll(TURN_Q6, 1)
    assert -math.pi / 2 < right[0] < 0
    i = fails_at(path, r"joint 1 \(base\) to 36\d degrees, beyond its \+-360 degree", q_start=start)
    assert i > 0
    assert reach.check_reachability(path, PEN_DOWN, tcp=PEN, q_start=right).joints[-1, 0] > 0


def test_joint_speed_limit() -> None:
    path = line([0.4, -0.05, 0.0], [0.45, 0.05, 0.0], 51)
    joints = reach.check_reachability(path, PEN_DOWN, tcp=PEN).joints
    dq = np.abs(np.diff(joints, axis=0))
    fastest = int(np.argmax(dq[0]))
    times = np.full(len(path) - 1, 1e-4)
    pattern = rf"^point 1 at .* m: joint {fastest + 1} would move at [\d.]+ rad/s > 3\.14"
    fails_at(path, pattern, segment_times=times)
    # 0.1 m/s along the line: well within the limit, and reported
    times = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.1
    report = reach.check_reachability(path, PEN_DOWN, tcp=PEN, segment_times=times)
    assert report.max_joint_speed == pytest.approx((dq / times[:, None]).max())
    assert 0 < report.max_joint_speed < reach.UR5_JOINT_SPEED_LIMIT
    slower = 0.5 * report.max_joint_speed
    fails_at(path, "would move at", segment_times=times, joint_speed_limit=slower)


def test_the_earliest_problem_is_reported() -> None:
    path = line([0.4, -0.05, 0.0], [0.45, 0.05, 0.0], 51)
    path[30] = [2.0, 0.0, 0.0]
    times = np.full(len(path) - 1, 1.0)
    times[3] = 1e-5
    assert fails_at(path, "would move at", segment_times=times) == 4
    times[3] = 1.0
    assert fails_at(path, "out of reach", segment_times=times) == 30


def test_a_single_pose() -> None:
    report = reach.check_reachability([[0.4, 0.0, 0.0]], PEN_DOWN, tcp=PEN, segment_times=[])
    assert report.joints.shape == (1, 6) and report.max_joint_speed == 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"positions": np.zeros((3, 2))},
        {"positions": [[np.nan, 0, 0]]},
        {"rotvec": [0, 1]},
        {"tcp": [0, 0, 0.1]},
        {"model": "ur99"},
        {"q_start": np.zeros(5)},
        {"segment_times": [1.0]},
        {"segment_times": [1.0, 0.0]},
        {"max_joint_step": 0.0},
        {"singularity_margin": -0.1},
    ],
)
def test_malformed_arguments(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {"positions": line([0.4, 0, 0], [0.41, 0, 0], 3), "rotvec": PEN_DOWN}
    args.update(kwargs)
    with pytest.raises(ParameterError):
        reach.check_reachability(**args)  # type: ignore[arg-type]
