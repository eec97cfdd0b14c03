"""mscript: human demonstrations into safe motions for humanoid robots."""

__version__ = "0.1.0"
