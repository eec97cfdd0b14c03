"""Pictures of motions: joint angles with key frames, wrist paths with edited variants.

``mscript plot`` (see :mod:`mscript.plot.command` and ``docs/plotting.md``):

* joint-angle trajectories of the driven joints, key frames marked (paper
  figures 5-7): :func:`demo_motion` / :func:`script_motion` give the data,
  :func:`joint_figure` draws it;
* the 3-D wrist path of a motion and of its ``rotate`` / ``scale`` /
  ``mirror`` variants (figures 14, 16-18): :func:`wrist_paths` gives the
  data, :func:`wrist_figure` draws it.

The data functions need no matplotlib; the drawing functions import it
lazily (Agg backend) and raise a clear :class:`~mscript.errors.MscriptError`
when it is missing (it is the optional extra ``mscript[plot]``).
"""

from mscript.plot.data import (DEMO_EXTENSIONS, FRAME, MotionData, Segment, WristPath, demo_motion, driven_sides,
                               parse_variant, script_motion, shoulder_position, wrist_paths, wrist_positions)
from mscript.plot.draw import check_output, joint_figure, save, wrist_figure

__all__ = ["MotionData", "WristPath", "Segment", "FRAME", "DEMO_EXTENSIONS", "demo_motion", "script_motion",
           "wrist_paths", "wrist_positions", "shoulder_position", "driven_sides", "parse_variant",
           "joint_figure", "wrist_figure", "check_output", "save"]
