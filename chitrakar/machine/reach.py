"""Can a UR arm draw this path? Closed-form IK on one continuous branch, away from singularities.

Every pose of the drawing (pen tip position, fixed pen orientation) is solved with the closed-form
inverse kinematics of ``ur_analytic_ik`` (up to 8 solutions per pose, each verified by forward
kinematics to 1e-9 inside the package). One IK branch is chosen at the first pose and followed
continuously; the path is refused, with the index of the first offending point, if a pose is out
of reach, lies near a singularity, needs a jump between branches or too fast a joint motion.

Frames and conventions (those of the UR controller and of ``ur_analytic_ik``):

* Positions are in the robot's *Base* frame as the teach pendant shows it (metres). With all
  joints at 0 the flange of a UR5 is at ``(-0.817, -0.191, -0.005)``; this is UR's DH base frame,
  not ROS' ``base_link``, which is turned 180 degrees about z.
* Orientations are UR rotation vectors (axis times angle, radians), as in ``p[x, y, z, rx, ry,
  rz]``. The pen points down when the tool z axis is the base's -z: ``[0, pi, 0]`` (which also
  turns the tool x axis to -x) or ``[pi, 0, 0]``.
* The TCP is UR's TCP offset ``[x, y, z, rx, ry, rz]`` of the pen tip in the flange (tool0)
  frame, e.g. ``[0, 0, 0.15, 0, 0, 0]`` for a pen 15 cm long along the flange axis. The flange
  pose that the IK solves for is ``pose @ inv(tcp)``.
* Joints are radians, in the order base, shoulder, elbow, wrist 1, wrist 2, wrist 3 (``q1..q6``,
  "joint 3" in messages is the elbow).

Singularities. The Jacobian of a UR arm factorises (checked numerically in the tests)::

    det J = a2 a3 sin(q3) sin(q5) s,   s = a2 cos(q2) + a3 cos(q2 + q3) + d5 sin(q2 + q3 + q4)

so it is singular exactly when one of three factors vanishes:

* **wrist**: ``sin q5 = 0``, the wrist 1 and wrist 3 axes are parallel;
* **elbow**: ``sin q3 = 0``, the arm is fully stretched (or folded);
* **shoulder**: ``s = 0``. ``|s|`` is the distance of the wrist centre (where the wrist 2 and
  wrist 3 axes meet) from the vertical plane through the base axis that contains the shoulder
  axis; because of the shoulder offset ``d4`` the wrist centre can never come closer than ``d4``
  to the base axis itself, and ``s = 0`` is reached at exactly that distance.

Each factor, divided by its largest possible value (1, 1 and ``|a2| + |a3| + d5``), must stay at
or above ``singularity_margin`` (default :data:`DEFAULT_SINGULARITY_MARGIN` = 0.1). Near a
singularity the joint rates needed for a given pen motion grow as 1 / factor: at 0.1 they are at
most about 10 times those of a well-conditioned pose (for the elbow and wrist, 5.7 degrees from
singular, which for a UR5's elbow is the last millimetre of its reach; for a UR5's shoulder, a
wrist centre 9.1 cm from that plane). The actual joint speeds are checked exactly when segment
times are given. The margin also keeps the IK branches apart, as they meet only at singularities:
at the margin the two wrist (or elbow) branches still differ by 2 asin(0.1) = 0.2 rad in q5 (q3),
the default ``max_joint_step``, and a UR5's two shoulder branches by 1.4 rad in q1.

Branches. The 8 solutions differ in the signs of the three factors, and are named after them:

* ``shoulder left`` (``s < 0``) or ``right`` (``s > 0``): seen from above, looking from the base
  towards the wrist centre, the shoulder offset (the arm's step sideways at wrist 1) goes to the
  left or to the right. Both are mirror images of each other; the usual pen-down poses
  ``(q1, -90, 90, -90, -90, q6)`` degrees are ``shoulder left``.
* ``elbow up`` or ``down``: the elbow above or below the line from the shoulder to the wrist
  (``sin(q3) * s < 0`` is up).
* ``wrist not flipped`` (``sin(q5) * s > 0``) or ``flipped``: for a pen pointing down, not
  flipped puts wrist 1 nearer the base axis than the pen, as in those usual poses; this is
  also the wrist that reaches farther.

Without a start configuration the default branch is, among those that exist at the first pose,
the first of: elbow up (elbow down would bring the elbow down towards the table), wrist not
flipped, shoulder left. In practice pass the robot's current joints as ``q_start``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import ur_analytic_ik

from ..errors import ParameterError, ReachabilityError
from . import config

#: rad/s, UR5 datasheet: 180 degrees/s on all joints (one value for the config, the checker
#: and this module).
UR5_JOINT_SPEED_LIMIT = config.UR5_JOINT_SPEED_LIMIT

#: Every joint of a UR5 (and of most UR arms) turns +-360 degrees.
JOINT_LIMIT = 2.0 * math.pi

#: Smallest allowed singularity factor, each normalised to [0, 1] (see the module docstring).
DEFAULT_SINGULARITY_MARGIN = 0.1

JOINT_NAMES = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")

#: UR's published DH parameters ``(d1, a2, a3, d4, d5, d6)`` in metres, for the models that
#: ``ur_analytic_ik`` solves (the tests check them against its forward kinematics); alpha is
#: ``(pi/2, 0, 0, pi/2, -pi/2, 0)`` and the other a and d are 0 for all of them.
DH_PARAMETERS: dict[str, tuple[float, float, float, float, float, float]] = {
    "ur3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur7e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur8long": (0.2186, -0.8989, -0.7149, 0.1824, 0.1361, 0.1434),
    "ur10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur12e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur15": (0.2186, -0.6475, -0.5164, 0.1824, 0.1361, 0.1434),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
    "ur18": (0.2186, -0.475, -0.3389, 0.1824, 0.1361, 0.1434),
    "ur20": (0.2363, -0.8620, -0.7287, 0.2010, 0.1593, 0.1543),
    "ur30": (0.2363, -0.6370, -0.5037, 0.2010, 0.1593, 0.1543),
}

_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class ReachReport:
    """How the arm draws a path that passed :func:`check_reachability`.

    Attributes
    ----------
    joints : (N, 6) float64 ndarray
        Joint angles (radians) at every pose, on one continuous branch: consecutive rows differ
        by less than ``max_joint_step`` and are unwrapped (not folded into [-pi, pi]).
    branch : str
        The branch, e.g. ``"shoulder left, elbow up, wrist not flipped"``.
    min_manipulability : float
        Smallest Yoshikawa manipulability ``|det J|`` along the path (m^3; independent of the
        TCP and of the base frame's orientation). 0 at a singularity.
    max_joint_speed : float or None
        Largest mean joint speed over a segment (rad/s) if segment times were given.
    min_sin_q5, min_sin_q3 : float
        Smallest ``|sin q5|`` (wrist) and ``|sin q3|`` (elbow) factors along the path.
    min_shoulder_distance : float
        Smallest ``|s|`` (m): the wrist centre's distance from the plane of the base and shoulder
        axes.
    """

    joints: np.ndarray
    branch: str
    min_manipulability: float
    max_joint_speed: float | None
    min_sin_q5: float
    min_sin_q3: float
    min_shoulder_distance: float


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """The (3, 3) rotation matrix of a UR rotation vector (axis times angle, Rodrigues)."""
    r = np.asarray(rotvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    kx, ky, kz = r / theta
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + math.sin(theta) * k + (1.0 - math.cos(theta)) * (k @ k)


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """The (4, 4) homogeneous matrix of a UR pose ``[x, y, z, rx, ry, rz]``."""
    pose = np.asarray(pose, dtype=np.float64).reshape(6)
    out = np.eye(4)
    out[:3, :3] = rotvec_to_matrix(pose[3:])
    out[:3, 3] = pose[:3]
    return out


def poses_to_matrices(
    positions: np.ndarray, rotvec: np.ndarray, tcp: np.ndarray | None = None
) -> np.ndarray:
    """Flange (tool0) poses for TCP positions with one fixed orientation.

    Parameters
    ----------
    positions : (N, 3) array_like
        Pen tip (TCP) positions in the robot base frame, metres.
    rotvec : (3,) array_like
        The fixed TCP orientation as a UR rotation vector; ``[0, pi, 0]`` points the pen down.
    tcp : (6,) array_like, optional
        UR TCP offset ``[x, y, z, rx, ry, rz]`` of the pen tip in the flange frame; by default
        none (the TCP is the flange).

    Returns
    -------
    (N, 4, 4) float64 ndarray
        C-contiguous flange poses ``pose @ inv(tcp)``, ready for the IK.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rot = rotvec_to_matrix(rotvec)
    offset = np.eye(4) if tcp is None else pose_to_matrix(np.asarray(tcp))
    flange_rot = rot @ offset[:3, :3].T
    out = np.zeros((len(p), 4, 4))
    out[:, :3, :3] = flange_rot
    out[:, :3, 3] = p - flange_rot @ offset[:3, 3]
    out[:, 3, 3] = 1.0
    return out


def forward_kinematics(joints: np.ndarray, model: str = "ur5") -> np.ndarray:
    """Flange poses of joint configurations, vectorised: (N, 6) -> (N, 4, 4), (6,) -> (4, 4)."""
    q = np.asarray(joints, dtype=np.float64)
    d1, a2, a3, d4, d5, d6 = _dh(model)
    flat = q.reshape(-1, 6)
    out = np.broadcast_to(np.eye(4), (len(flat), 4, 4)).copy()
    for i, (a, d) in enumerate(((0.0, d1), (a2, 0.0), (a3, 0.0), (0.0, d4), (0.0, d5), (0.0, d6))):
        c, s = np.cos(flat[:, i]), np.sin(flat[:, i])
        ca, sa = math.cos(_ALPHA[i]), math.sin(_ALPHA[i])
        step = np.zeros_like(out)
        step[:, 0, 0], step[:, 0, 1], step[:, 0, 2], step[:, 0, 3] = c, -s * ca, s * sa, a * c
        step[:, 1, 0], step[:, 1, 1], step[:, 1, 2], step[:, 1, 3] = s, c * ca, -c * sa, a * s
        step[:, 2, 1], step[:, 2, 2], step[:, 2, 3], step[:, 3, 3] = sa, ca, d, 1.0
        out = out @ step
    return out.reshape(*q.shape[:-1], 4, 4)


def singularity_factors(joints: np.ndarray, model: str = "ur5") -> np.ndarray:
    """The three factors of ``det J``: ``(sin q5, sin q3, s)`` per configuration, shape (..., 3).

    ``det J = a2 * a3 * sin(q3) * sin(q5) * s``; ``s`` (metres) is the wrist centre's signed
    distance from the plane of the base and shoulder axes.
    """
    q = np.asarray(joints, dtype=np.float64)
    _, a2, a3, _, d5, _ = _dh(model)
    q2, q23, q234 = q[..., 1], q[..., 1] + q[..., 2], q[..., 1] + q[..., 2] + q[..., 3]
    s = a2 * np.cos(q2) + a3 * np.cos(q23) + d5 * np.sin(q234)
    return np.stack([np.sin(q[..., 4]), np.sin(q[..., 2]), s], axis=-1)


def branch_code(joints: np.ndarray, model: str = "ur5") -> np.ndarray:
    """Branch of each configuration as an int 0..7, in order of preference (0 is the default).

    Bit 2: elbow down, bit 1: wrist flipped, bit 0: shoulder right (see :func:`branch_name`).
    """
    f = singularity_factors(joints, model)
    right = f[..., 2] >= 0
    elbow_down = (f[..., 1] >= 0) == right
    flipped = (f[..., 0] >= 0) != right
    return 4 * elbow_down.astype(np.intp) + 2 * flipped + right


def branch_name(code: int) -> str:
    """Human-readable name of a :func:`branch_code`."""
    return (
        f"shoulder {'right' if code & 1 else 'left'}, elbow {'down' if code & 4 else 'up'}, "
        f"wrist {'flipped' if code & 2 else 'not flipped'}"
    )


def check_reachability(
    positions: np.ndarray,
    rotvec: np.ndarray,
    *,
    tcp: np.ndarray | None = None,
    model: str = "ur5",
    q_start: np.ndarray | None = None,
    segment_times: np.ndarray | None = None,
    joint_speed_limit: float = UR5_JOINT_SPEED_LIMIT,
    max_joint_step: float = 0.2,
    singularity_margin: float = DEFAULT_SINGULARITY_MARGIN,
) -> ReachReport:
    """Check that the arm can draw a path on one IK branch, and return its joints.

    Parameters
    ----------
    positions : (N, 3) array_like
        Pen tip positions in the base frame (metres), in drawing order.
    rotvec : (3,) array_like
        Fixed tool orientation (UR rotation vector); ``[0, pi, 0]``: pen pointing down.
    tcp : (6,) array_like, optional
        UR TCP offset of the pen tip in the flange frame, ``[x, y, z, rx, ry, rz]``.
    model : str
        A model of :data:`DH_PARAMETERS` (``"ur5"``).
    q_start : (6,) array_like, optional
        The robot's joints before drawing: the branch (and the multiple of 2 pi of every joint)
        closest to them is used. By default the preferred branch at the first pose (module
        docstring) with joints in [-pi, pi].
    segment_times : (N-1,) array_like, optional
        Duration (s, > 0) of each segment; then the mean joint speed over every segment must not
        exceed ``joint_speed_limit`` (rad/s).
    max_joint_step : float
        Largest change of any joint between consecutive poses (rad); a larger one means the
        path jumps between IK branches or is sampled too coarsely for one.
    singularity_margin : float
        Smallest allowed normalised singularity factor (module docstring); 0 disables the check.

    Returns
    -------
    ReachReport

    Raises
    ------
    ReachabilityError
        For the first point (in path order) that is out of reach, near a singularity, needs a
        jump between branches, turns a joint beyond +-360 degrees or needs a joint to move too
        fast; the message names its index, position and the reason.
    ParameterError
        For malformed arguments.
    """
    p = _points(positions)
    n = len(p)
    d1, a2, a3, d4, d5, d6 = _dh(model)
    if not (math.isfinite(max_joint_step) and max_joint_step > 0):
        raise ParameterError(f"max_joint_step must be positive, got {max_joint_step}")
    if not (math.isfinite(singularity_margin) and 0 <= singularity_margin < 1):
        raise ParameterError(f"singularity_margin must be in [0, 1), got {singularity_margin}")
    if not joint_speed_limit > 0:
        raise ParameterError(f"joint_speed_limit must be positive, got {joint_speed_limit}")
    times = None if segment_times is None else _times(segment_times, n)
    start = None if q_start is None else _vector(q_start, 6, "q_start")
    offset = None if tcp is None else _vector(tcp, 6, "tcp")
    mats = poses_to_matrices(p, _vector(rotvec, 3, "rotvec"), offset)

    sols = _all_solutions(mats, model)
    if not np.isfinite(sols[0]).any():
        _fail(p, 0, _out_of_reach(mats[0], d1, d4, d6))
    if start is None:
        first = int(np.flatnonzero(np.isfinite(sols[0, :, 0]))[0])
    else:
        first = int(np.nanargmin(_distance(sols[0], start)))

    codes, stop, failure = _track(sols, first, max_joint_step)
    raw = sols[np.arange(stop), codes[:stop]]
    q = np.empty_like(raw)
    q[0] = raw[0] if start is None else start + _wrap(raw[0] - start)
    q[1:] = q[0] + np.cumsum(_wrap(np.diff(raw, axis=0)), axis=0)

    # Every rule is checked on the poses before the first tracking failure; the earliest
    # offending point wins, so a user fixes problems in path order.
    problems: list[tuple[int, int, str]] = []
    if failure is not None:
        problems.append((stop, 0, failure if failure else _out_of_reach(mats[stop], d1, d4, d6)))
    factors = np.abs(singularity_factors(q, model))
    shoulder_scale = abs(a2) + abs(a3) + d5
    limits = np.array([1.0, 1.0, shoulder_scale]) * singularity_margin
    low = factors < limits
    if low.any():
        i = int(np.flatnonzero(low.any(axis=1))[0])
        kind = int(np.argmax(low[i] * (1.0 - factors[i] / np.maximum(limits, 1e-300))))
        problems.append((i, 1, _singular_message(kind, factors[i], limits)))
    beyond = np.abs(q) > JOINT_LIMIT
    if beyond.any():
        i, j = (int(v) for v in np.argwhere(beyond)[0])
        problems.append(
            (
                i,
                2,
                f"would turn joint {j + 1} ({JOINT_NAMES[j]}) to {math.degrees(q[i, j]):.0f} "
                f"degrees, beyond its +-{math.degrees(JOINT_LIMIT):.0f} degree limit",
            )
        )
    max_speed = None
    if times is not None:
        speeds = np.abs(np.diff(q, axis=0)) / times[: stop - 1, None]
        max_speed = float(speeds.max()) if speeds.size else 0.0
        fast = speeds > joint_speed_limit
        if fast.any():
            seg = int(np.flatnonzero(fast.any(axis=1))[0])
            j = int(np.argmax(speeds[seg]))
            problems.append(
                (
                    seg + 1,
                    3,
                    f": joint {j + 1} would move at {speeds[seg, j]:.1f} rad/s > "
                    f"{joint_speed_limit:.2f} ({JOINT_NAMES[j]}, over the {times[seg]:.3g} s "
                    f"from point {seg})",
                )
            )
    if problems:
        i, _, reason = min(problems)
        _fail(p, i, reason)

    sin5, sin3, shoulder = factors.min(axis=0)
    manipulability = abs(a2 * a3) * float(np.min(np.prod(factors, axis=1)))
    changes = np.flatnonzero(np.diff(codes) != 0) + 1
    branch = "; ".join(
        [branch_name(int(codes[0]))]
        + [f"from point {i}: {branch_name(int(codes[i]))}" for i in changes]
    )
    return ReachReport(
        joints=q,
        branch=branch,
        min_manipulability=manipulability,
        max_joint_speed=max_speed,
        min_sin_q5=float(sin5),
        min_sin_q3=float(sin3),
        min_shoulder_distance=float(shoulder),
    )


def _dh(model: str) -> tuple[float, float, float, float, float, float]:
    try:
        return DH_PARAMETERS[model]
    except KeyError:
        known = ", ".join(DH_PARAMETERS)
        raise ParameterError(f"unknown robot model {model!r} (known: {known})") from None


def _points(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ParameterError(f"positions must have shape (N, 3) with N >= 1, got {p.shape}")
    if not np.isfinite(p).all():
        raise ParameterError("positions contain NaN or infinite coordinates")
    return p


def _vector(value: np.ndarray, size: int, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (size,) or not np.isfinite(v).all():
        raise ParameterError(f"{name} must be {size} finite numbers, got {value!r}")
    return v


def _times(segment_times: np.ndarray, n: int) -> np.ndarray:
    t = np.asarray(segment_times, dtype=np.float64)
    if t.shape != (n - 1,):
        raise ParameterError(f"segment_times must have shape ({n - 1},), got {t.shape}")
    if not (np.isfinite(t).all() and (t > 0).all()):
        raise ParameterError("segment_times must be positive and finite")
    return t


def _wrap(angles: np.ndarray) -> np.ndarray:
    """Angles folded into [-pi, pi): the shortest signed turn."""
    return (angles + math.pi) % (2.0 * math.pi) - math.pi


def _distance(candidates: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Largest joint turn from ``q`` to each candidate (..., 6) -> (...), modulo 2 pi."""
    return np.abs(_wrap(candidates - q)).max(axis=-1)


def _all_solutions(mats: np.ndarray, model: str) -> np.ndarray:
    """All IK solutions, (N, 8, 6), slot = branch code, NaN where a branch has no solution.

    ``ur_analytic_ik`` solves one pose per call (about 15 us, most of it building the returned
    arrays); everything around it is vectorised.
    """
    solve = getattr(ur_analytic_ik, model).inverse_kinematics
    found = list(map(solve, mats))
    counts = np.fromiter(map(len, found), dtype=np.intp, count=len(found))
    out = np.full((len(mats), 8, 6), np.nan)
    if counts.sum():
        flat = np.array(list(itertools.chain.from_iterable(found)), dtype=np.float64)
        # Two solutions share a code only exactly at a singularity, where they coincide.
        out[np.repeat(np.arange(len(mats)), counts), branch_code(flat, model)] = flat
    return out


def _track(sols: np.ndarray, first: int, max_step: float) -> tuple[np.ndarray, int, str | None]:
    """Follow the closest solution from pose to pose, starting on branch ``first``.

    Returns the branch code per pose, the number of poses tracked and, if tracking stopped
    early, why: ``""`` when no solution exists at all (the caller words it), else a message.
    """
    n = len(sols)
    codes = np.full(n, first, dtype=np.intp)
    start, code = 0, first
    while start < n - 1:
        # Staying on one branch is the rule, so test every remaining pose against it at once
        # and only look closer where the closest solution is another branch or too far away.
        step = _distance(sols[start + 1 :], sols[start:-1, code][:, None, :])
        step = np.where(np.isnan(step), np.inf, step)
        best = step.argmin(axis=1)
        best_step = step[np.arange(len(step)), best]
        leave = (best != code) | (best_step >= max_step)
        if not leave.any():
            codes[start + 1 :] = code
            break
        k = int(np.argmax(leave))
        j = start + 1 + k
        codes[start + 1 : j] = code
        if best_step[k] < max_step:  # a small move onto another branch: through a singularity
            code = int(best[k])
            codes[j] = code
            start = j
            continue
        if not np.isfinite(best_step[k]):
            return codes, j, ""
        own, other = step[k, code], int(best[k])
        turn = np.abs(_wrap(sols[j, other] - sols[j - 1, code]))
        joint = int(np.argmax(turn))
        if other == code:
            reason = (
                f"needs a jump of {turn[joint]:.2f} rad on joint {joint + 1} "
                f"({JOINT_NAMES[joint]}) from point {j - 1} (> max_joint_step {max_step:g}): "
                "the poses are too far apart for one continuous branch"
            )
        else:
            lost = "cannot reach it" if not np.isfinite(own) else f"would need {own:.2f} rad"
            reason = (
                f"needs a jump between IK branches: the {branch_name(code)} branch {lost}, "
                f"the nearest solution ({branch_name(other)}) turns joint {joint + 1} "
                f"({JOINT_NAMES[joint]}) by {turn[joint]:.2f} rad > {max_step:g}"
            )
        return codes, j, reason
    return codes, n, None


def _out_of_reach(flange: np.ndarray, d1: float, d4: float, d6: float) -> str:
    """Why a pose has no IK solution: the wrist centre inside the shoulder offset, or too far."""
    centre = flange[:3, 3] - d6 * flange[:3, 2]
    radius = math.hypot(centre[0], centre[1])
    if radius < d4:
        return (
            f"is out of reach (its wrist centre would be {radius:.3f} m from the base axis, "
            f"closer than the shoulder offset {d4:.3f} m)"
        )
    return (
        f"is out of reach (its wrist centre would be "
        f"{math.hypot(radius, centre[2] - d1):.3f} m from the shoulder)"
    )


def _singular_message(kind: int, factors: np.ndarray, limits: np.ndarray) -> str:
    if kind == 0:
        return (
            f"is near a wrist singularity (|sin q5| = {factors[0]:.3f} < {limits[0]:.3f}: the "
            "wrist 1 and wrist 3 axes are almost parallel)"
        )
    if kind == 1:
        return (
            f"is near an elbow singularity (|sin q3| = {factors[1]:.3f} < {limits[1]:.3f}: the "
            "arm is almost fully stretched)"
        )
    return (
        f"is near a shoulder singularity (the wrist centre is {factors[2]:.3f} m from the plane "
        f"of the base and shoulder axes < {limits[2]:.3f} m: the path passes close to the base "
        "axis)"
    )


def _fail(points: np.ndarray, index: int, reason: str) -> NoReturn:
    x, y, z = points[index]
    gap = "" if reason.startswith(":") else " "
    error = ReachabilityError(f"point {index} at ({x:.3f}, {y:.3f}, {z:.3f}) m{gap}{reason}")
    error.point = index
    raise error
