"""Pieces to a trajectory: each piece timed, transitions between them.

As the paper's pipeline has it, a motion is timed through its key frames
(paper 4.1; ``mscript.keyframes``), not through every demonstrated frame:
the key postures reproduce the dense motion within the key-frame
tolerances (3 degrees RMS, 8 degrees worst case on every joint) and the
spline through them is far smoother, so the robot keeps the demonstrated
tempo where a path through noisy 30 Hz frames would need more jerk than
its limits allow.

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


def _keyframes(piece: Piece, robot) -> tuple[np.ndarray, np.ndarray]:
    """The key times and postures a piece is timed through."""
    if piece.keyframes or len(piece.times) < 4:
        return piece.times, piece.q
    from mscript.compose import _PathView
    from mscript.keyframes.motion import extract_keyframes

    view = _PathView(robot.name, piece.times - piece.times[0], piece.q, tuple(robot.joint_names), ())
    kf = extract_keyframes(view, source=piece.label)
    return np.asarray(kf.times, float) + float(piece.times[0]), np.asarray(kf.q, float)


def time_pieces(pieces: list[Piece], robot, *, rate: float = 100.0, velocity_scale: float = 1.0,
                fastest: bool = False):
    """Time filled pieces on ``robot``; returns ``(Trajectory, warnings)``."""
    from mscript.timing import Limits, sample, time_segment, transition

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
            segments.append(transition(state, start, limits,
                                       label=f"the move from {last(prev_label)} to {last(piece.label)}",
                                       span=None))
        if piece.hold:
            segments.append(hold_segment(start, piece.duration, names, piece.label, piece.span))
        else:
            times, q = _keyframes(piece, robot)
            seg = time_segment(q, times, limits, fastest=fastest, label=piece.label, span=piece.span)
            warnings.extend(seg.warnings)
            segments.append(seg)
        state = piece.q[-1]
        prev_label = piece.label
    if not segments:
        segments.append(hold_segment(state, 0.5, names, "standing", None))
    traj = sample(segments, limits, rate=rate, robot_name=robot.name)
    return traj, warnings
