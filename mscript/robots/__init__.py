"""Robots: profiles (``library/robots/*.toml``) and the :class:`Robot` value.

>>> from mscript.robots import load_robot
>>> g1 = load_robot("g1")
>>> g1.n_joints, round(g1.arm_length("left"), 2)
(29, 0.32)
"""

from mscript.robots.model import Keepout, Robot, clearances, known_robots, load_robot, profile_path, robot_data_dir
from mscript.robots.profile import LIMBS, SIDES, Profile, parse_profile

__all__ = ["Robot", "Keepout", "clearances", "Profile", "LIMBS", "SIDES", "load_robot", "known_robots", "parse_profile",
           "profile_path", "robot_data_dir"]
