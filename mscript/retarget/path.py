"""The result of retargeting: :class:`JointPath`, a value type (numpy only).

It lives apart from the solver (:mod:`mscript.retarget.ik`, which imports
Pinocchio and scipy) so that reading a cached path
(:mod:`mscript.retarget.cache`) imports nothing heavy.
``mscript.retarget.ik.JointPath`` and ``mscript.retarget.JointPath`` are this
class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from mscript.errors import RobotError, did_you_mean

__all__ = ["JointPath", "BOUND_FREE", "BOUND_POSITION", "BOUND_VELOCITY"]

#: Codes in :attr:`JointPath.bound` (the same values as ``mscript.retarget.ik``'s).
BOUND_FREE, BOUND_POSITION, BOUND_VELOCITY = 0, 1, 2


@dataclass(frozen=True, eq=False)
class JointPath:
    """Dense robot joint angles for a retargeted demonstration.

    Attributes:
        robot: the robot's name.
        times: ``(n_frames,)`` seconds from 0 (the demo's frame times).
        joint_names: ``(n_joints,)`` every actuated URDF joint, in the robot's order.
        q: ``(n_frames, n_joints)`` rad; joints no limb drives stay at standing.
        limbs: the limbs that were driven.
        wrist_error: side -> ``(n_frames,)`` distance between the robot's wrist
            (forward kinematics of ``q``) and its target, as a fraction of the
            robot's arm length; only for driven arms.
        elbow_error: side -> ``(n_frames,)`` angle between the robot's and the
            target's shoulder -> elbow directions, degrees.
        bound: ``(n_frames, n_joints)`` int8: 0 free, 1 at a position limit,
            2 at the per-frame step bound (velocity limit x frame time), for
            driven joints.
    """

    robot: str
    times: np.ndarray
    joint_names: tuple[str, ...]
    q: np.ndarray
    limbs: tuple[str, ...]
    wrist_error: Mapping[str, np.ndarray]
    elbow_error: Mapping[str, np.ndarray]
    bound: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def frame_rate(self) -> float:
        return (self.n_frames - 1) / self.duration if self.n_frames > 1 and self.duration > 0 else 0.0

    @property
    def bound_frames(self) -> tuple[int, ...]:
        """Frames where a position limit or the step bound held some joint."""
        return tuple(int(i) for i in np.where(np.any(self.bound != BOUND_FREE, axis=1))[0])

    def column(self, joint: str) -> np.ndarray:
        """``(n_frames,)`` angles of one joint, rad."""
        try:
            return self.q[:, self.joint_names.index(joint)]
        except ValueError:
            raise RobotError(f"no joint '{joint}' in this path", hint=did_you_mean(joint, self.joint_names)) from None
