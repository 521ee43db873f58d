"""Workspaces: target cells from meshes, CAD files or point lists, placed beside the robot and
voxelised, with the inside tests of the voxel grid (model)."""

from .formats import Geometry, detect_format, load_mesh, read_file
from .inside import inside_grid
from .limits import (
    DEFAULT_PITCH,
    DEFAULT_UNITS,
    FORMATS,
    GRID_MARGIN,
    MAX_CELLS,
    MAX_COORD,
    MAX_EULER_ANGLE,
    MAX_PITCH,
    MAX_POINTS,
    MAX_SCALE,
    MAX_VOXELS,
    MIN_PITCH,
    MIN_SCALE,
    ROTATION_TOL,
    STEP_UNITS,
    UNITS,
    check_coords,
    column_tests,
    grid_cells,
)
from .model import Workspace, from_file, from_geometry, from_mesh, from_points, from_stl
from .placement import Placement, euler_xyz, units_hint
from .stl import parse_stl

__all__ = [
    "DEFAULT_PITCH",
    "DEFAULT_UNITS",
    "FORMATS",
    "GRID_MARGIN",
    "MAX_CELLS",
    "MAX_COORD",
    "MAX_EULER_ANGLE",
    "MAX_PITCH",
    "MAX_POINTS",
    "MAX_SCALE",
    "MAX_VOXELS",
    "MIN_PITCH",
    "MIN_SCALE",
    "ROTATION_TOL",
    "STEP_UNITS",
    "UNITS",
    "Geometry",
    "Placement",
    "Workspace",
    "check_coords",
    "column_tests",
    "detect_format",
    "euler_xyz",
    "from_file",
    "from_geometry",
    "from_mesh",
    "from_points",
    "from_stl",
    "grid_cells",
    "inside_grid",
    "load_mesh",
    "parse_stl",
    "read_file",
    "units_hint",
]
