"""The one canonical human demonstration that every reader produces."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The canonical skeleton, in this order along axis 1 of ``Demo.positions``.
JOINTS: tuple[str, ...] = (
    "pelvis", "chest", "neck", "head",
    "l_shoulder", "l_elbow", "l_wrist", "l_hand",
    "r_shoulder", "r_elbow", "r_wrist", "r_hand",
)
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}


@dataclass(frozen=True, eq=False)
class Demo:
    """A human demonstration on the canonical skeleton.

    Coordinates are world coordinates, **metres, Z up**, right-handed; the
    demonstrator may face any heading (normalization estimates it per frame).

    Attributes:
        source: the file it was read from (for messages and cache keys).
        times: ``(n_frames,)`` seconds, starting at 0, strictly increasing.
        positions: ``(n_frames, len(JOINTS), 3)`` metres, joints in
            :data:`JOINTS` order.
        orientations: ``(n_frames, len(JOINTS), 3, 3)`` rotation matrices
            (segment frame to world) or None where the source has none;
            rows for joints the source lacks are NaN.
        arm_lengths: ``{"l": (upper, lower), "r": (upper, lower)}`` metres
            where they were given by hand (the wearable interface); None means
            measure them from ``positions``.
        hand_flex: ``(n_frames, 2)`` left/right hand closure in [0, 1], or None.
        skeleton: what the reader recognised ("bandai", "cmu", "xsens", ...).
    """

    source: str
    times: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray | None = None
    arm_lengths: dict | None = None
    hand_flex: np.ndarray | None = None
    skeleton: str = "unknown"
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def frame_rate(self) -> float:
        if self.n_frames < 2:
            return 0.0
        return float((self.n_frames - 1) / self.duration)

    def joint(self, name: str) -> np.ndarray:
        """``(n_frames, 3)`` positions of one canonical joint, metres."""
        return self.positions[:, JOINT_INDEX[name]]
