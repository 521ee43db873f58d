"""The limits every workspace and mesh meets (pitch, coordinates, voxels, grid cells, units;
the formats are in filetypes), and the checks that enforce them."""

from __future__ import annotations

import math

import numpy as np

DEFAULT_PITCH = 3.0  # cm
MIN_PITCH = 0.1  # cm
MAX_PITCH = 100.0  # cm
MAX_COORD = 10_000.0  # cm: bound on |x|, |y|, |z| of targets and mesh vertices (100 m)
MAX_VOXELS = 500_000
MAX_POINTS = 100_000
# Cells of a workspace's grid including the GRID_MARGIN cells per side that reachability pads
# it with: its lookup tables and their scans take about 15 bytes per cell (an int32 target
# id, an int64 sample and masks), so one evaluation allocates at most about 300 MB for them.
MAX_CELLS = 20_000_000
GRID_MARGIN = 3  # core.reachability pads the grid by these cells (its MARGIN)
# Column-by-triangle tests the voxeliser may do (the sum over triangles of the grid columns
# their xy bounding boxes cover): about half a second of work on one core.
MAX_COLUMN_TESTS = 50_000_000

MIN_SCALE, MAX_SCALE = 1e-6, 1e6  # the extra factor after the units
MAX_EULER_ANGLE = 360.0  # degrees, |Euler angle|
ROTATION_TOL = 1e-6  # max |R^T R - I| of a rotation matrix (6 printed digits pass)
# A part over 10 m or under 1 cm is most likely read in the wrong units: a hint says so.
MAX_EXTENT, MIN_EXTENT = 1000.0, 1.0  # cm

# A STEP file states its own length unit: its reader (OpenCASCADE through cascadio, by way
# of a glTF, whose unit is the metre) converts the part to metres.
STEP_UNITS = "m"
IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

# Binary STL record: normal, three vertices (float32 little-endian) and a uint16 attribute.
STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])

# Vertex and column xy are snapped to a lattice of 2**-20 cm at most (finer than any float
# noise we care about, coarse enough that float noise of a few ulps snaps to the same point).
# The lattice is coarsened for huge meshes so that |coordinates| stay below 2**29 and the edge
# functions (products of two differences) below 2**61: no int64 overflow.
MAX_SNAP_EXP = 20
MAX_SNAPPED = float(2**29)


# ----------------------------------------------------------------------------- helpers


def check_pitch(pitch: float) -> None:
    try:
        ok = MIN_PITCH <= float(pitch) <= MAX_PITCH  # False for NaN
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"pitch must lie in [{MIN_PITCH:g}, {MAX_PITCH:g}] cm (got {pitch!r})")


def check_coords(xyz: np.ndarray, what: str) -> None:
    """Every coordinate within +-MAX_COORD cm (the caller has checked they are finite)."""
    if xyz.size and not float(np.abs(xyz).max()) <= MAX_COORD:
        raise ValueError(
            f"{what} coordinates must lie within +-{MAX_COORD:g} cm "
            f"(got {float(np.abs(xyz).max()):.4g}; units are cm)"
        )


def grid_cells(shape: list[float] | tuple[int, ...]) -> float:
    """Cells of a grid of this shape with GRID_MARGIN cells of padding on every side, as a
    float (no overflow for absurd shapes)."""
    return math.prod(float(n) + 2 * GRID_MARGIN for n in shape)


def check_cells(n: list[float], pitch: float, max_cells: int, what: str) -> None:
    cells = grid_cells(n)
    if not cells <= max_cells:
        raise ValueError(
            f"grid too large: {what} at pitch {pitch:g} cm has "
            f"{n[0]:.4g} x {n[1]:.4g} x {n[2]:.4g} cells ({cells:.3g} with its margin of "
            f"{GRID_MARGIN} per side), more than the limit of {max_cells}; use a coarser "
            "pitch or a smaller workspace (units are cm)"
        )


def grid_shape(extent: np.ndarray, pitch: float, max_cells: int) -> tuple[int, int, int]:
    """ceil(extent / pitch) per axis (at least 1); raises before anything is allocated."""
    # The small slack keeps 30 / 3 = 10.000000000000002 from adding an empty layer.
    n = [max(1.0, math.ceil(float(e) / pitch - 1e-9)) for e in extent]
    check_cells(n, pitch, max_cells, "the grid")
    return int(n[0]), int(n[1]), int(n[2])


def column_tests(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    pitch: float,
    shape: tuple[int, int, int],
) -> float:
    """How many (triangle, grid column) pairs :func:`inside_grid` will test: the grid
    columns inside each triangle's xy bounding box, summed. Its cost is proportional."""
    xy = vertices[:, :2] - np.asarray(origin, dtype=np.float64)[:2]
    tri = xy[faces]  # (F, 3, 2)
    n = np.asarray(shape[:2], dtype=np.float64)
    # column centres (i + 0.5) * pitch, i in [0, n)
    first = np.clip(np.ceil(tri.min(axis=1) / pitch - 0.5), 0, n)
    last = np.clip(np.floor(tri.max(axis=1) / pitch - 0.5) + 1, 0, n)
    return float(np.prod(np.maximum(last - first, 0.0), axis=1).sum())
