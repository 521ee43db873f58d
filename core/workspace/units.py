"""The length units a file's numbers may be in, as cm per unit: the one list that placement,
the problem schema, the export and the command line read.

Light by rule: it imports no numerical library (the command line reads it before the engine
loads)."""

from __future__ import annotations

from typing import Literal, get_args

Units = Literal["mm", "cm", "m", "in"]
# Placement (docs/METHOD.md, Workspaces and voxelisation): cm per unit of a file's numbers.
UNITS: dict[str, float] = {"mm": 0.1, "cm": 1.0, "m": 100.0, "in": 2.54}
DEFAULT_UNITS: Units = "cm"
assert tuple(UNITS) == get_args(Units)
