"""Tiny hand-made targets for docstring examples (not a demo: two frames, arms straight)."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from mscript.retarget.normalize import ArmTargets, LimbTargets


def example_targets() -> LimbTargets:
    """Two frames: the left arm straight forward, the right arm hanging straight down.

    Wrist at 1 arm length, elbow halfway (upper arm = forearm = 0.5).
    """
    eye = np.tile(np.eye(3), (2, 1, 1))
    left = ArmTargets(wrist=np.array([[1.0, 0, 0]] * 2), elbow=np.array([[0.5, 0, 0]] * 2))
    right = ArmTargets(wrist=np.array([[0, 0, -1.0]] * 2), elbow=np.array([[0, 0, -0.5]] * 2))
    return LimbTargets(source="example", times=np.array([0.0, 0.1]),
                       arms=MappingProxyType({"left": left, "right": right}), torso=eye, head=eye,
                       body=eye, arm_lengths=MappingProxyType({"left": (0.3, 0.3), "right": (0.3, 0.3)}))
