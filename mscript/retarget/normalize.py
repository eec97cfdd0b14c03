"""Normalization (paper section 3.1): a demonstration in the demonstrator's body frame.

Per frame, a body frame (forward, left, up) is estimated from the skeleton:
*left* runs from the right to the left shoulder, *up* from the pelvis to the
mid-shoulder point (made orthogonal to left), *forward* = left x up. It works
for any heading, and it turns with the chest, so a bow tilts it.

The wrist and elbow of each arm, relative to that side's shoulder and
expressed in the body frame, are divided by the demonstrator's arm length
(upper + lower, paper eq. 3). Head and torso orientations are measured
relative to the pelvis. Eq. 4 (times the robot's arm length) is applied later,
when the IK targets are built, so :class:`LimbTargets` stays robot-free and
direction/magnitude edits act on it directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from mscript.demos.types import JOINT_INDEX, Demo
from mscript.errors import DemoError

__all__ = ["ArmTargets", "LimbTargets", "normalize", "demo_arm_lengths", "body_frames"]

_SIDE_PREFIX = {"left": "l", "right": "r"}


@dataclass(frozen=True, eq=False)
class ArmTargets:
    """One arm's normalized targets (paper eq. 3), in the body frame.

    Attributes:
        wrist: ``(n_frames, 3)`` wrist minus shoulder, body-frame coordinates
            (forward, left, up), divided by the demonstrator's arm length
            (dimensionless; a straight arm has norm 1).
        elbow: ``(n_frames, 3)`` elbow minus shoulder, same frame and scale.
    """

    wrist: np.ndarray
    elbow: np.ndarray

    @property
    def elbow_direction(self) -> np.ndarray:
        """``(n_frames, 3)`` unit vectors shoulder -> elbow, body frame."""
        return _unit(self.elbow)


@dataclass(frozen=True, eq=False)
class LimbTargets:
    """A demonstration normalized for retargeting onto any robot.

    Attributes:
        source: where the demonstration came from (for messages).
        times: ``(n_frames,)`` seconds from 0.
        arms: ``"left"``/``"right"`` -> :class:`ArmTargets`.
        torso: ``(n_frames, 3, 3)`` rotation of the chest (body) frame
            relative to the pelvis frame; columns are the chest's forward,
            left, up axes in pelvis-frame coordinates (forward, left, up).
        head: ``(n_frames, 3, 3)`` rotation of the head frame relative to the
            pelvis frame, same convention.
        body: ``(n_frames, 3, 3)`` the body frame in world coordinates;
            columns forward, left, up.
        arm_lengths: ``"left"``/``"right"`` -> (upper, lower) demonstrator
            segment lengths, metres.
    """

    source: str
    times: np.ndarray
    arms: Mapping[str, ArmTargets]
    torso: np.ndarray
    head: np.ndarray
    body: np.ndarray
    arm_lengths: Mapping[str, tuple[float, float]]

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def head_in_torso(self) -> np.ndarray:
        """``(n_frames, 3, 3)`` head rotation relative to the chest frame."""
        return np.einsum("nji,njk->nik", self.torso, self.head)


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def _filled(demo: Demo, name: str) -> np.ndarray:
    """``(n, 3)`` positions of a joint with NaN frames filled from neighbours."""
    x = np.array(demo.joint(name), dtype=float)
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.all():
        raise DemoError(f"{demo.source}: the demonstration has no '{name}' positions")
    if bad.any():
        good = np.where(~bad)[0]
        idx = np.arange(len(x))
        nearest = good[np.clip(np.searchsorted(good, idx), 0, len(good) - 1)]
        prev = good[np.clip(np.searchsorted(good, idx) - 1, 0, len(good) - 1)]
        pick = np.where(np.abs(idx - prev) <= np.abs(nearest - idx), prev, nearest)
        x[bad] = x[pick[bad]]
    return x


def _frames_from(forward_hint: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Right-handed frames (columns forward, left, up) from an up axis and a forward hint."""
    up = _unit(up)
    left = _unit(np.cross(up, forward_hint))
    forward = np.cross(left, up)
    return np.stack([forward, left, up], axis=-1)


def body_frames(demo: Demo) -> np.ndarray:
    """``(n_frames, 3, 3)`` body frames in world coordinates, columns forward, left, up."""
    ls, rs, pelvis = _filled(demo, "l_shoulder"), _filled(demo, "r_shoulder"), _filled(demo, "pelvis")
    left = ls - rs
    up = 0.5 * (ls + rs) - pelvis
    left = _unit(left)
    up = _unit(up - left * np.sum(up * left, axis=1, keepdims=True))
    forward = np.cross(left, up)
    return np.stack([forward, left, up], axis=-1)


def demo_arm_lengths(demo: Demo) -> dict[str, tuple[float, float]]:
    """(upper, lower) per side, metres: ``demo.arm_lengths`` if given, else the median over frames."""
    out = {}
    for side, p in _SIDE_PREFIX.items():
        given = (demo.arm_lengths or {}).get(p) or (demo.arm_lengths or {}).get(side)
        if given is not None:
            upper, lower = float(given[0]), float(given[1])
        else:
            s, e, w = (_filled(demo, f"{p}_{j}") for j in ("shoulder", "elbow", "wrist"))
            upper = float(np.median(np.linalg.norm(e - s, axis=1)))
            lower = float(np.median(np.linalg.norm(w - e, axis=1)))
        if not (upper > 1e-3 and lower > 1e-3):
            raise DemoError(f"{demo.source}: the {side} arm has no length "
                            f"(upper {upper:.4f} m, lower {lower:.4f} m)")
        out[side] = (upper, lower)
    return out


def _segment_axis(rot: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
    """World direction of the segment-local axis that best matches ``reference``.

    ``rot`` is ``(n, 3, 3)`` segment-to-world (may hold NaN); ``reference``
    ``(n, 3)`` unit world vectors. The local axis is fitted once over the clip
    (mean of ``R^T reference``), so it works whatever rest pose the source
    skeleton uses. Returns ``(n, 3)`` or None when the rotations are unusable.
    """
    ok = np.all(np.isfinite(rot), axis=(1, 2))
    if ok.sum() < max(2, len(rot) // 2):
        return None
    local = np.einsum("nji,nj->ni", rot[ok], reference[ok]).mean(axis=0)
    if np.linalg.norm(local) < 0.3:
        return None
    local /= np.linalg.norm(local)
    out = reference.copy()
    out[ok] = np.einsum("nij,j->ni", rot[ok], local)
    return out


def normalize(demo: Demo) -> LimbTargets:
    """Paper eq. 3 per arm, plus torso and head orientation relative to the pelvis.

    >>> import numpy as np
    >>> from mscript.demos.types import Demo, JOINT_INDEX
    >>> P = np.zeros((2, 12, 3))
    >>> for k, v in {"pelvis": (0, 0, 1), "chest": (0, 0, 1.3), "neck": (0, 0, 1.5), "head": (0, 0, 1.6),
    ...              "l_shoulder": (0, .2, 1.4), "l_elbow": (0, .2, 1.1), "l_wrist": (.3, .2, 1.1), "l_hand": (.4, .2, 1.1),
    ...              "r_shoulder": (0, -.2, 1.4), "r_elbow": (0, -.2, 1.1), "r_wrist": (0, -.2, .8), "r_hand": (0, -.2, .7)}.items():
    ...     P[:, JOINT_INDEX[k]] = v
    >>> t = normalize(Demo("doc", np.array([0., .1]), P))
    >>> t.arms["left"].wrist[0].round(2).tolist(), t.arms["right"].wrist[0].round(2).tolist()
    ([0.5, 0.0, -0.5], [0.0, 0.0, -1.0])
    """
    if demo.n_frames < 1:
        raise DemoError(f"{demo.source}: the demonstration has no frames")
    body = body_frames(demo)
    lengths = demo_arm_lengths(demo)
    arms = {}
    for side, p in _SIDE_PREFIX.items():
        s, e, w = (_filled(demo, f"{p}_{j}") for j in ("shoulder", "elbow", "wrist"))
        scale = 1.0 / (lengths[side][0] + lengths[side][1])
        # world -> body coordinates: v_body = B^T v_world
        wrist = np.einsum("nji,nj->ni", body, w - s) * scale
        elbow = np.einsum("nji,nj->ni", body, e - s) * scale
        for a in (wrist, elbow):
            a.setflags(write=False)
        arms[side] = ArmTargets(wrist=wrist, elbow=elbow)

    world_up = np.array([0.0, 0.0, 1.0])
    forward = body[:, :, 0]
    horizontal = forward - np.outer(forward @ world_up, world_up)
    # A chest facing straight down (deep bow): fall back to the previous good heading.
    weak = np.linalg.norm(horizontal, axis=1) < 1e-3
    if weak.all():
        horizontal[:] = body[:, :, 2] * -1.0
    elif weak.any():
        good = np.where(~weak)[0]
        horizontal[weak] = horizontal[good[np.clip(np.searchsorted(good, np.where(weak)[0]) - 1, 0, None)]]
    horizontal = _unit(horizontal)

    rots = demo.orientations
    pelvis_fwd = None
    head_fwd = None
    if rots is not None:
        pelvis_fwd = _segment_axis(rots[:, JOINT_INDEX["pelvis"]], horizontal)
        head_fwd = _segment_axis(rots[:, JOINT_INDEX["head"]], forward)
    if pelvis_fwd is not None:
        pelvis_fwd = pelvis_fwd - np.outer(pelvis_fwd @ world_up, world_up)
        pelvis_fwd = np.where(np.linalg.norm(pelvis_fwd, axis=1, keepdims=True) > 1e-3, pelvis_fwd, horizontal)
    else:
        pelvis_fwd = horizontal
    # The pelvis frame: upright (world up), heading from the pelvis segment where known.
    pelvis = _frames_from(pelvis_fwd, np.broadcast_to(world_up, pelvis_fwd.shape))

    head_up = _filled(demo, "head") - _filled(demo, "neck")
    if np.any(np.linalg.norm(head_up, axis=1) < 1e-6):
        head_up = np.where(np.linalg.norm(head_up, axis=1, keepdims=True) < 1e-6, body[:, :, 2], head_up)
    head = _frames_from(head_fwd if head_fwd is not None else forward, head_up)

    torso_rel = np.einsum("nji,njk->nik", pelvis, body)
    head_rel = np.einsum("nji,njk->nik", pelvis, head)
    times = np.asarray(demo.times, dtype=float) - float(demo.times[0])
    for a in (times, torso_rel, head_rel, body):
        a.setflags(write=False)
    return LimbTargets(
        source=demo.source, times=times, arms=MappingProxyType(arms), torso=torso_rel,
        head=head_rel, body=body, arm_lengths=MappingProxyType(lengths),
    )
