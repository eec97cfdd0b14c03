"""Motion editing on :class:`~mscript.retarget.LimbTargets` (paper sections 4.2-4.3), then IK again.

``LimbTargets --rotate / scale / mirror--> LimbTargets --solve--> JointPath``

Every edit is a pure function that returns :class:`Edited`, a
``(targets, warnings)`` tuple: new targets (the input is untouched; arrays
are read-only) and a tuple of ``Diagnostic(severity="warning")`` for
anything that had to be clamped, each carrying the ``span`` passed in. The
caller re-runs :func:`mscript.retarget.solve` on the new targets;
:func:`limit_warnings` then names the joints the edit newly holds at a
limit. :func:`apply_edits` applies a script's edits in order and, given the
robot, holds each ``rotate``/``scale`` back where it would take an arm into
the body (:func:`keep_clear`, :mod:`mscript.edit.clearance`).

>>> import numpy as np
>>> from mscript.edit._doc import example_targets
>>> t = example_targets()
>>> t2, warnings = scale(*rotate(mirror(t).targets, np.radians(30))[:1], 1.2)
>>> warnings
()
"""

from mscript.edit._common import EDIT_LIMBS, Edited
from mscript.edit.clearance import ClearanceOptions, apply_edits, keep_clear
from mscript.edit.direction import MIRROR_S, rotate, rotation_matrix
from mscript.edit.limits import limit_warnings
from mscript.edit.magnitude import MotionPlane, fit_plane, scale, shape_centroid
from mscript.edit.mirror import mirror, mirror_limbs

__all__ = ["Edited", "EDIT_LIMBS", "rotate", "rotation_matrix", "scale", "fit_plane", "MotionPlane",
           "shape_centroid", "mirror", "mirror_limbs", "limit_warnings", "MIRROR_S", "apply_edits", "keep_clear",
           "ClearanceOptions"]
