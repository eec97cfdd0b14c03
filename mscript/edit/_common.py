"""What every edit shares: the result type, limb names, rebuilding targets, warning text."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from mscript.errors import Diagnostic, MscriptError, Span, did_you_mean
from mscript.retarget.normalize import LimbTargets

__all__ = ["Edited", "ARM_LIMBS", "EDIT_LIMBS", "check_limbs", "with_arms", "frame_runs",
           "describe_runs", "warning", "readonly"]

#: Limbs an edit can name, in the order of :data:`mscript.robots.LIMBS`.
EDIT_LIMBS: tuple[str, ...] = ("left_arm", "right_arm", "head", "torso")
ARM_LIMBS: tuple[str, ...] = ("left_arm", "right_arm")


class Edited(NamedTuple):
    """What every edit returns: the new targets and the warnings it raised.

    A tuple, so ``targets, warnings = rotate(...)`` works; the fields have
    names too. ``warnings`` holds :class:`~mscript.errors.Diagnostic` with
    ``severity="warning"`` and the span the caller passed in (the transform's
    place in the script), in time order per arm.
    """

    targets: LimbTargets
    warnings: tuple[Diagnostic, ...]


def check_limbs(limbs: Sequence[str] | str, allowed: Sequence[str] = EDIT_LIMBS,
                span: Span | None = None) -> tuple[str, ...]:
    """``limbs`` as a tuple in canonical order; :class:`MscriptError` naming the valid ones otherwise."""
    if isinstance(limbs, str):
        limbs = (limbs,)
    for limb in limbs:
        if limb not in allowed:
            raise MscriptError(f"unknown limb '{limb}' (expected one of: {', '.join(allowed)})",
                               span, hint=did_you_mean(limb, allowed))
    return tuple(l for l in allowed if l in limbs)


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as a fresh C-contiguous float array, write-protected."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def with_arms(targets: LimbTargets, arms: Mapping[str, tuple[np.ndarray, np.ndarray]],
              **fields) -> LimbTargets:
    """A copy of ``targets`` with some arms' (wrist, elbow) replaced and other fields changed.

    Arms not named keep their :class:`ArmTargets` object (arrays are
    read-only, so sharing is safe). Extra fields an :class:`ArmTargets` may
    carry are kept by :func:`dataclasses.replace`.
    """
    new = dict(targets.arms)
    for side, (wrist, elbow) in arms.items():
        new[side] = dataclasses.replace(targets.arms[side], wrist=readonly(wrist), elbow=readonly(elbow))
    return dataclasses.replace(targets, arms=MappingProxyType(new), **fields)


def frame_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(first, last), ...]`` inclusive frame ranges where the ``(n,)`` bool ``mask`` is true."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    d = np.diff(m.astype(np.int8))
    starts = np.where(d == 1)[0]
    ends = np.where(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


def describe_runs(times: np.ndarray, runs: list[tuple[int, int]], shown: int = 3) -> str:
    """``"from 1.20 s to 1.55 s"`` or ``"in 4 intervals: 1.20-1.55 s, 2.10 s, ... "``."""
    def one(a: int, b: int) -> str:
        return f"{times[a]:.2f} s" if a == b else f"{times[a]:.2f}-{times[b]:.2f} s"
    if len(runs) == 1:
        a, b = runs[0]
        return f"at {times[a]:.2f} s" if a == b else f"from {times[a]:.2f} s to {times[b]:.2f} s"
    text = ", ".join(one(a, b) for a, b in runs[:shown])
    if len(runs) > shown:
        text += ", ..."
    return f"in {len(runs)} intervals ({text})"


def warning(message: str, span: Span | None, hint: str | None = None) -> Diagnostic:
    return Diagnostic(message=message, span=span, hint=hint, severity="warning")
