"""Time-parameterization: untimed joint paths into trajectories.

The only stage that imports toppra and ruckig (lazily, in its own modules).
"""

from mscript.timing.trajectory import SourceInterval, Trajectory

__all__ = ["SourceInterval", "Trajectory"]
