"""Validation: is a trajectory safe to send to the robot?

``validate(trajectory, robot)`` checks joint limits (position, velocity,
acceleration, jerk) at every sample, self-collision on the URDF's collision
geometry, and static balance (centre of mass over the standing feet), and
returns a frozen :class:`Report`. Details and measured costs:
``docs/validation.md``.

>>> from mscript.robots import load_robot
>>> from mscript.validate import validate, standing_trajectory
>>> g1 = load_robot("g1")
>>> validate(standing_trajectory(g1, 1.0), g1).ok
True
"""

from mscript.validate.balance import BalanceCheck, SupportPolygon, check_balance, support_polygon
from mscript.validate.check import full_configurations, validate
from mscript.validate.collision import CollisionCheck, CollisionHit, check_collisions
from mscript.validate.geometry import CollisionModel, collision_model, find_srdf
from mscript.validate.limits import JointMargin, check_limits
from mscript.validate.report import VIOLATION_KINDS, Report, ValidationError, Violation
from mscript.validate.synthetic import sinusoid_trajectory, standing_trajectory

__all__ = [
    "validate", "Report", "Violation", "ValidationError", "JointMargin", "VIOLATION_KINDS",
    "CollisionModel", "collision_model", "find_srdf", "CollisionCheck", "CollisionHit", "check_collisions",
    "SupportPolygon", "BalanceCheck", "support_polygon", "check_balance", "check_limits",
    "full_configurations", "standing_trajectory", "sinusoid_trajectory",
]

