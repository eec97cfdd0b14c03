"""Pieces to a trajectory: each piece timed, transitions between them.

As the paper's pipeline has it, a motion is timed through its key frames
(paper 4.1; ``mscript.keyframes``), not through every demonstrated frame:
the key frames (demonstrated postures with their velocities and
accelerations, :mod:`mscript.keyframes.tangent`) reproduce the dense motion
within the key-frame tolerances (3 degrees RMS, 8 degrees worst case on
every joint) and the quintic curve through them is far smoother, so the
robot keeps the demonstrated tempo where a path through noisy 30 Hz frames
would need more jerk than its limits allow.

Between consecutive pieces, and from the standing posture to the first,
the robot moves from where one ends to where the next starts with a
jerk-limited transition (ruckig), as short as the limits allow. A ``hold``
keeps the posture for its duration.
"""

from __future__ import annotations

import numpy as np

from mscript.compose import Piece
from mscript.errors import Diagnostic

__all__ = ["time_pieces", "hold_segment"]

#: Postures closer than this (rad, every joint) need no transition.
JOIN_TOLERANCE = 1e-6


def hold_segment(q: np.ndarray, seconds: float, joint_names, label: str, span):
    """A segment that keeps posture ``q`` ``(n_joints,)`` for ``seconds``."""
    from mscript.timing import Segment

    q = np.asarray(q, float)
    zero = np.zeros_like(q)

    def evaluate(t):
        n = len(np.atleast_1d(t))
        return np.tile(q, (n, 1)), np.zeros((n, q.size)), np.zeros((n, q.size))

    return Segment(kind="transition", label=label, span=span, joint_names=tuple(joint_names),
                   duration=float(seconds), evaluate=evaluate, q_start=q, q_end=q,
                   v_start=zero, a_start=zero, demonstrated=float(seconds))


def _keyframes(piece: Piece, robot):
    """The key times, postures, velocities and accelerations a piece is timed through: ``(times (k,),
    q (k, n), dq, ddq)``, with ``dq``/``ddq`` ``(k, n)`` (rad/s, rad/s^2 of demonstrated time) for key
    frames that carry their tangents (a demonstrated piece), None for postures alone (a generated
    one, or a piece of fewer than 4 frames: the spline through them)."""
    if piece.keyframes or len(piece.times) < 4:
        return piece.times, piece.q, None, None
    from mscript.compose import _PathView
    from mscript.keyframes.motion import extract_keyframes

    view = _PathView(robot.name, piece.times - piece.times[0], piece.q, tuple(robot.joint_names), ())
    kf = extract_keyframes(view, source=piece.label, position_limits=(robot.lower, robot.upper))
    return (np.asarray(kf.times, float) + float(piece.times[0]), np.asarray(kf.q, float),
            None if kf.velocities is None else np.asarray(kf.velocities, float),
            None if kf.accelerations is None else np.asarray(kf.accelerations, float))


#: Rate (Hz) at which a planned transition is checked for self-collision.
TRANSITION_CHECK_RATE = 50.0


def _transition_collides(seg, robot) -> bool:
    """Whether a transition segment brings two bodies of ``robot`` together."""
    from mscript.validate import check_collisions, collision_model

    n = max(2, int(np.ceil(seg.duration * TRANSITION_CHECK_RATE)) + 1)
    q, _, _ = seg.evaluate(np.linspace(0.0, seg.duration, n))
    check = check_collisions(collision_model(robot), robot.model, np.asarray(q, float),
                             TRANSITION_CHECK_RATE, margin=0.0, check_rate=TRANSITION_CHECK_RATE)
    return bool(check.hits)


def _waypoints(q0: np.ndarray, q1: np.ndarray, robot, limits) -> list[np.ndarray]:
    """Candidate postures to go through when the direct move collides: the
    standing posture, then the midpoint of the move with one moving arm
    joint pushed 0.35 rad either way (in joint order), inside the limits."""
    home = np.asarray(robot.standing_q, float)
    mid = 0.5 * (q0 + q1)
    lo, hi = np.asarray(limits.q_min, float), np.asarray(limits.q_max, float)
    arm = sorted({i for limb in ("left_arm", "right_arm") for i in robot.limbs.get(limb, ())})
    moving = [i for i in arm if abs(q1[i] - q0[i]) > 1e-3] or arm
    out = [home]
    for i in moving:
        for sign in (1.0, -1.0):
            w = mid.copy()
            w[i] = np.clip(w[i] + sign * 0.35, lo[i], hi[i])
            out.append(w)
    return out


def _safe_transition(q0, q1, limits, robot, label: str, check: bool) -> list:
    """The shortest jerk-limited move from ``q0`` to ``q1`` — or, when that
    straight move in joint space would make the robot hit itself, two moves
    through the first candidate posture (:func:`_waypoints`) that keeps both
    clear, so that no inserted move is what makes a motion unsafe. When none
    does, the direct move is kept and validation reports it.
    """
    from mscript.timing import transition

    direct = transition(q0, q1, limits, label=label, span=None)
    if not check or not _transition_collides(direct, robot):
        return [direct]
    for w in _waypoints(np.asarray(q0, float), np.asarray(q1, float), robot, limits):
        legs = []
        for a, b in ((q0, w), (w, q1)):
            if np.max(np.abs(np.asarray(b) - np.asarray(a))) > JOIN_TOLERANCE:
                legs.append(transition(a, b, limits, label=f"{label} (around the body)", span=None))
        if legs and not any(_transition_collides(leg, robot) for leg in legs):
            return legs
    return [direct]


def _to_length(seg, times, q, piece: Piece, limits, fastest: bool, time_segment):
    """A generated motion timed to last its requested length: where the
    limits slow the walk down, it ends at the key frame that reaches the
    length (within 2%); a walk already short enough is kept.

    The slow-down is not uniform along a walk, so the cut is found by a
    secant search on the kept span of key time against the timed duration,
    from the full walk's average slow-down, in at most four re-timings; the
    attempt nearest the length is kept."""
    target = float(piece.target)
    n_full = len(times)
    rel = times - times[0]
    seen = [(float(rel[-1]), seg.duration, n_full, seg)]   # (key span, timed duration, keep, segment)
    for _ in range(4):
        span, dur, keep, _s = seen[-1]
        if abs(dur - target) <= 0.02 * target or (dur < target and keep == n_full) or (dur > target and keep <= 3):
            break
        if len(seen) == 1:
            guess = target * span / max(dur, 1e-9)
        else:
            s0, d0 = seen[-2][:2]
            slope = (dur - d0) / (span - s0) if span != s0 else 0.0
            guess = span + (target - dur) / slope if slope > 0 else target * span / max(dur, 1e-9)
        new_keep = min(max(int(np.searchsorted(rel, guess, side="right")) + 1, 3), n_full)
        if any(k == new_keep for _a, _b, k, _c in seen):
            break
        cut = time_segment(q[:new_keep], times[:new_keep], limits, fastest=fastest, label=piece.label,
                           span=piece.span)
        seen.append((float(rel[new_keep - 1]), cut.duration, new_keep, cut))
    _span, _dur, keep, best = min(seen, key=lambda o: abs(o[1] - target))
    return best, q[:keep]


def time_pieces(pieces: list[Piece], robot, *, rate: float = 100.0, velocity_scale: float = 1.0,
                fastest: bool = False, check_collisions: bool = True):
    """Time filled pieces on ``robot``; returns ``(Trajectory, warnings)``.

    ``check_collisions``: plan around self-collisions in the inserted
    transitions (see :func:`_safe_transition`).
    """
    from mscript.timing import Limits, sample, time_segment

    limits = Limits.from_robot(robot, velocity_scale)
    names = tuple(robot.joint_names)
    segments = []
    warnings: list[Diagnostic] = []
    state = np.asarray(robot.standing_q, float)
    prev_label = "the standing posture"
    for piece in pieces:
        start = piece.q[0]
        if np.max(np.abs(start - state)) > JOIN_TOLERANCE:
            last = lambda text: text.rsplit(" > ", 1)[-1]  # noqa: E731
            label = f"the move from {last(prev_label)} to {last(piece.label)}"
            segments.extend(_safe_transition(state, start, limits, robot, label, check_collisions))
        if piece.hold:
            segments.append(hold_segment(start, piece.duration, names, piece.label, piece.span))
        else:
            times, q, dq, ddq = _keyframes(piece, robot)
            seg = time_segment(q, times, limits, fastest=fastest, label=piece.label, span=piece.span,
                               dq=dq, ddq=ddq)
            if piece.target is not None:
                seg, q = _to_length(seg, times, q, piece, limits, fastest, time_segment)
            warnings.extend(seg.warnings)
            segments.append(seg)
        state = np.asarray(segments[-1].q_end, float)
        prev_label = piece.label
    if not segments:
        segments.append(hold_segment(state, 0.5, names, "standing", None))
    traj = sample(segments, limits, rate=rate, robot_name=robot.name)
    return traj, warnings
