"""What the export writes: its file formats, the unit of its numbers and the name of the
straight pose.

Light by rule: it imports no numerical library (the command line reads it before the engine
loads)."""

from __future__ import annotations

FORMATS = ("step", "stl", "glb", "obj")
DEFAULT_FORMAT = "step"
DEFAULT_UNITS = "mm"  # what CAD programs assume for a unitless mesh
HOME = "home"  # the straight pose: every kappa 0
