"""Workspaces: target points from a voxelised watertight mesh or from a point list, and the
reading and placing of the files they come from (limits, placement, formats with its own STL
reader in stl, the closed-mesh checks and inside-test kernels in inside, the Workspace and its
constructors in model).

Two units that every part read from a file uses alike (a workspace, an obstacle):

- :class:`Placement`: where a file's geometry sits in the robot frame. Its numbers are in
  the file's ``units`` (mm, cm, m or in; default cm), times an extra ``scale``; the pose is
  a ``rotation`` (a 3x3 matrix, or intrinsic XYZ Euler angles in degrees through
  :meth:`Placement.from_euler`) and a ``translation`` in cm. Applied in this order: scale
  about the file's origin (units, then scale), rotate, translate (docs/METHOD.md,
  Workspaces and voxelisation).
- :func:`read_file`: a file given as a path or as its bytes, in any of :data:`FORMATS` (STL
  binary or ASCII, OBJ, PLY, OFF, GLB, STEP, CSV points), detected from the content where it
  can be and else from the file name (:func:`detect_format`), placed in the robot frame, cm.
  :func:`load_mesh` adds the checks a closed mesh must pass; :func:`from_file` voxelises it
  (or takes a point file's points) into a :class:`Workspace`.

Every bad input raises ValueError with a message that names the problem and what to change.
"""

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
    STL_RECORD,
    SUFFIXES,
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
    "STL_RECORD",
    "SUFFIXES",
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
