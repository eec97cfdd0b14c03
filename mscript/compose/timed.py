"""Pieces to a trajectory: each piece timed, transitions between them.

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
            seg = time_segment(piece.q, piece.times, limits, fastest=fastest, label=piece.label,
                               span=piece.span)
            warnings.extend(seg.warnings)
            segments.append(seg)
        state = piece.q[-1]
        prev_label = piece.label
    if not segments:
        segments.append(hold_segment(state, 0.5, names, "standing", None))
    traj = sample(segments, limits, rate=rate, robot_name=robot.name)
    return traj, warnings
