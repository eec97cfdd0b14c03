"""Time-parameterization: untimed joint paths into trajectories.

The only stage that imports toppra and ruckig, lazily: importing this package
imports neither (nor scipy.interpolate).

>>> from mscript.timing import Limits, time_segment, transition, sample, check_limits
"""

from mscript.timing.limits import Limits
from mscript.timing.parameterize import Segment, SlowDown, time_segment, transition
from mscript.timing.sample import Violation, check_limits, path_deviation, sample, worst_ratios
from mscript.timing.trajectory import SourceInterval, Trajectory

__all__ = ["SourceInterval", "Trajectory", "Limits", "Segment", "SlowDown", "time_segment",
           "transition", "sample", "check_limits", "worst_ratios", "path_deviation", "Violation"]
