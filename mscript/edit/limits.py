"""Joint limits an edit runs into, found by comparing IK results before and after it.

IK (:func:`mscript.retarget.solve`) never leaves the joint limits: it clips,
and marks each frame and joint it held in :attr:`JointPath.bound`
(1 = at a position limit, 2 = at the per-frame step bound, i.e. the
velocity limit). An edit that asks for more than the robot can do shows up
as joints bound where the unedited motion had them free.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mscript.errors import Diagnostic, Span
from mscript.edit._common import describe_runs, frame_runs, warning
from mscript.retarget.ik import BOUND_POSITION, BOUND_VELOCITY, JointPath

__all__ = ["limit_warnings"]


def _side_of(joint: str, path: JointPath, robot) -> str | None:
    if robot is not None:
        for side in ("left", "right"):
            if robot.joint_index(joint) in robot.limbs.get(f"{side}_arm", ()):
                return side
        return None
    for side in path.wrist_error:
        if joint.lower().startswith(side):
            return side
    return None


def limit_warnings(path_before: JointPath, path_after: JointPath, span: Span | None = None, *,
                   what: str = "the edit", robot=None,
                   kinds: Sequence[str] = ("position", "velocity")) -> list[Diagnostic]:
    """Warnings for joints the edited motion holds at a limit where the original did not.

    Args:
        path_before: IK of the unedited targets.
        path_after: IK of the edited targets (same robot; normally the same
            frames, otherwise every bound frame of ``path_after`` counts as new).
        span: the transform's place in the script; every warning carries it.
        what: how to name the edit in messages (``"rotate 60deg"``).
        robot: the :class:`~mscript.robots.Robot`, optional: with it the
            messages say which limit (lower/upper) and which arm.
        kinds: ``"position"`` (joint range) and/or ``"velocity"`` (the
            per-frame step bound: the joint lags behind the target).

    Returns:
        One warning per joint and kind, in joint order: the joint, the times
        (intervals of frames newly bound), the angle it is held at, and how
        much the wrist then misses its target (fraction of the arm length,
        from ``path_after.wrist_error``).
    """
    after = np.asarray(path_after.bound)
    before = np.asarray(path_before.bound)
    if before.shape != after.shape or path_before.joint_names != path_after.joint_names:
        before = np.zeros_like(after)
    times = np.asarray(path_after.times, dtype=float)
    out: list[Diagnostic] = []
    codes = {"position": BOUND_POSITION, "velocity": BOUND_VELOCITY}
    for j, joint in enumerate(path_after.joint_names):
        for kind in kinds:
            code = codes[kind]
            new = (after[:, j] == code) & (before[:, j] != code)
            runs = frame_runs(new)
            if not runs:
                continue
            frames = np.where(new)[0]
            q = path_after.q[frames, j]
            side = _side_of(joint, path_after, robot)
            miss = ""
            if side is not None and side in path_after.wrist_error:
                err = np.asarray(path_after.wrist_error[side])[frames]
                k = int(np.argmax(err))
                miss = (f"; the {side} wrist misses its target by up to {err[k]:.0%} of the arm length "
                        f"(at {times[frames[k]]:.2f} s)")
            if kind == "position":
                held = f"{np.degrees(q[0]):.1f} deg"
                if robot is not None:
                    i = robot.joint_index(joint)
                    lo, hi = float(robot.lower[i]), float(robot.upper[i])
                    which = "upper" if abs(q[0] - hi) <= abs(q[0] - lo) else "lower"
                    held = f"its {which} limit, {np.degrees(hi if which == 'upper' else lo):.1f} deg"
                elif np.ptp(q) > 1e-6:
                    held = f"its limits ({np.degrees(q.min()):.1f} / {np.degrees(q.max()):.1f} deg)"
                else:
                    held = f"its limit, {held}"
                msg = f"{what}: {joint} is held at {held} {describe_runs(times, runs)}{miss}"
                hint = "a smaller angle or scale keeps the motion inside the joint's range"
            else:
                msg = (f"{what}: {joint} is held at its speed limit {describe_runs(times, runs)} "
                       f"(it lags behind the motion){miss}")
                hint = "slow the motion down (speed) or use a smaller edit"
            out.append(warning(msg, span, hint))
    return out
