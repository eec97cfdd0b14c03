"""Key frames (paper section 4.1): Lowe's curve simplification per joint, Fuzzy ART over the candidates.

``JointPath --extract_keyframes--> KeyframeMotion --reconstruct(times)--> (m, n_joints)``

A key frame is the demonstrated posture at a frame with its velocity and acceleration
(``interpolation="quintic"``, the default: :mod:`mscript.keyframes.tangent`); ``"spline"`` keys are
postures alone (the stochastic model's sources).

Pass ``position_limits=(robot.lower, robot.upper)`` so that the playback the
error is measured on is the timing stage's path (flattened at the limits).

>>> import numpy as np
>>> from types import SimpleNamespace
>>> t = np.linspace(0, 2, 61)
>>> path = SimpleNamespace(times=t, q=np.c_[np.sin(np.pi * t), 0 * t], joint_names=("a", "b"),
...                        limbs=("left_arm",), robot="demo", n_frames=61, duration=2.0)
>>> motion = extract_keyframes(path)
>>> motion.n_keyframes < 10, motion.error(path).worst_max_deg <= 8.0
(True, True)
"""

from mscript.keyframes.art import FuzzyART, fuzzy_art
from mscript.keyframes.motion import (INTERPOLATIONS, KeyframeMotion, KeyframeOptions, ReconstructionError,
                                      candidates, extract_keyframes, frame_tangents, interpolate, refine_keys,
                                      select_keyframes, timing_path)
from mscript.keyframes.simplify import as_curve, douglas_peucker, lowe, lowe_columns, max_deviation

__all__ = ["KeyframeMotion", "KeyframeOptions", "ReconstructionError", "extract_keyframes", "candidates",
           "select_keyframes", "refine_keys", "interpolate", "timing_path", "frame_tangents", "INTERPOLATIONS",
           "lowe", "lowe_columns",
           "douglas_peucker", "as_curve", "max_deviation", "fuzzy_art", "FuzzyART"]
