"""Workspaces: target points from a voxelised watertight mesh or from a point list, and the
reading and placing of the files they come from.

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

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any

import numpy as np
import trimesh
from numba import njit
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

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
GRID_MARGIN = 3  # must be >= core.reachability.MARGIN (a test checks it)
# Column-by-triangle tests the voxeliser may do (the sum over triangles of the grid columns
# their xy bounding boxes cover): about half a second of work on one core.
MAX_COLUMN_TESTS = 50_000_000

# Placement (docs/METHOD.md, Workspaces and voxelisation): cm per unit of a file's numbers.
UNITS = {"mm": 0.1, "cm": 1.0, "m": 100.0, "in": 2.54}
DEFAULT_UNITS = "cm"
MIN_SCALE, MAX_SCALE = 1e-6, 1e6  # the extra factor after the units
MAX_ANGLE = 360.0  # degrees, |Euler angle|
ROTATION_TOL = 1e-6  # max |R^T R - I| of a rotation matrix (6 printed digits pass)
# A part over 10 m or under 1 cm is most likely read in the wrong units: a hint says so.
MAX_EXTENT, MIN_EXTENT = 1000.0, 1.0  # cm

# The formats read_file understands, with the names its messages use.
FORMATS = {"stl": "STL", "obj": "OBJ", "ply": "PLY", "off": "OFF", "glb": "GLB",
           "step": "STEP", "csv": "CSV point"}  # fmt: skip
SUFFIXES = {".stl": "stl", ".obj": "obj", ".ply": "ply", ".off": "off", ".glb": "glb",
            ".step": "step", ".stp": "step", ".csv": "csv"}  # fmt: skip
# A STEP file states its own length unit: its reader (OpenCASCADE through cascadio, by way
# of a glTF, whose unit is the metre) converts the part to metres.
STEP_UNITS = "m"
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

# Binary STL record: normal, three vertices (float32 little-endian) and a uint16 attribute.
_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])

# Vertex and column xy are snapped to a lattice of 2**-20 cm at most (finer than any float
# noise we care about, coarse enough that float noise of a few ulps snaps to the same point).
# The lattice is coarsened for huge meshes so that |coordinates| stay below 2**29 and the edge
# functions (products of two differences) below 2**61: no int64 overflow.
_MAX_SNAP_EXP = 20
_MAX_SNAPPED = float(2**29)


@dataclass(frozen=True, eq=False)
class Workspace:
    """The targets a robot must reach, with the grid they live on.

    points : (K, 3) float64 target points, cm. For an STL: centres of the grid cubes whose
        centre lies inside the mesh, in C order of (ix, iy, iz).
    pitch : voxel edge, cm (for point lists only used for seeding).
    origin : (3,) float64 grid anchor, cm: the mesh bounding box's minimum corner; for point
        lists points.min(axis=0) - pitch / 2.
    index : (K, 3) int64 grid cell of each target (centre = origin + (index + 0.5) * pitch)
        for STL workspaces; None for point lists.
    shape : (nx, ny, nz) grid dimensions.
    kind : "mesh" or "points".
    source : where the workspace came from (file path, "bytes", "points", a built-in name).
    bodies : number of disjoint closed bodies (0 for point lists).
    volume : mesh volume, cm^3 (0 for point lists).
    """

    points: np.ndarray = field(repr=False)
    pitch: float
    origin: np.ndarray
    index: np.ndarray | None = field(repr=False)
    shape: tuple[int, int, int]
    kind: str
    source: str
    bodies: int = 0
    volume: float = 0.0
    _bounds: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Arrays are shared between jobs and workers: make accidental mutation an error.
        pts = np.ascontiguousarray(self.points, dtype=np.float64)
        pts.setflags(write=False)
        org = np.ascontiguousarray(self.origin, dtype=np.float64).reshape(3)
        org.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "origin", org)
        if self.index is not None:
            idx = np.ascontiguousarray(self.index, dtype=np.int64)
            idx.setflags(write=False)
            object.__setattr__(self, "index", idx)
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        # every way in (constructors, a stored workspace) meets the same limits
        _check_pitch(self.pitch)
        check_coords(pts, "target")
        _check_cells([float(n) for n in self.shape], self.pitch, MAX_CELLS, "workspace")
        bounds = np.stack([pts.min(axis=0), pts.max(axis=0)])
        bounds.setflags(write=False)
        object.__setattr__(self, "_bounds", bounds)

    @property
    def n_targets(self) -> int:
        """Number of targets K."""
        return int(self.points.shape[0])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner of the target points, cm."""
        return self._bounds

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (no points)."""
        return {
            "kind": self.kind,
            "source": self.source,
            "n_targets": self.n_targets,
            "pitch": float(self.pitch),
            "bounds": self.bounds.tolist(),
            "bodies": int(self.bodies),
            "volume": float(self.volume),
        }

    @classmethod
    def from_stl(
        cls,
        source: str | os.PathLike[str] | bytes,
        pitch: float = DEFAULT_PITCH,
        max_voxels: int = MAX_VOXELS,
        max_cells: int = MAX_CELLS,
        *,
        label: str | None = None,
    ) -> Workspace:
        """See :func:`from_stl`."""
        return from_stl(source, pitch, max_voxels, max_cells, label=label)

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        pitch: float = DEFAULT_PITCH,
        max_voxels: int = MAX_VOXELS,
        max_cells: int = MAX_CELLS,
        *,
        label: str = "mesh",
    ) -> Workspace:
        """See :func:`from_mesh`."""
        return from_mesh(mesh, pitch, max_voxels, max_cells, label=label)

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        pitch: float = DEFAULT_PITCH,
        max_points: int = MAX_POINTS,
        *,
        label: str | None = None,
    ) -> Workspace:
        """See :func:`from_points`."""
        return from_points(points, pitch, max_points, label=label)


# ----------------------------------------------------------------------------- placement


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class Placement:
    """Where a file's geometry sits in the robot frame (docs/METHOD.md, Workspaces and
    voxelisation): x_robot = R (f x_file) + t, with f = cm per unit of ``units`` times
    ``scale``.

    units : "mm", "cm", "m" or "in"; None means cm, or for a STEP file the unit it states
        (its reader converts the part to metres). Giving units for a STEP file is an error.
    scale : extra factor after the units, in [MIN_SCALE, MAX_SCALE].
    rotation : (3, 3) proper rotation matrix (orthonormal within ROTATION_TOL, det +1);
        see :meth:`from_euler` for angles.
    translation : (3,) cm, applied after the rotation, each within +-MAX_COORD.
    """

    units: str | None = None
    scale: float = 1.0
    rotation: Matrix3 = _IDENTITY
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.units is not None and self.units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)} (got {self.units!r})")
        scale = _finite_float(self.scale, "scale")
        if not MIN_SCALE <= scale <= MAX_SCALE:
            raise ValueError(f"scale must lie in [{MIN_SCALE:g}, {MAX_SCALE:g}] (got {scale:g})")
        try:
            r = np.array(self.rotation, dtype=np.float64)
            t = np.array(self.translation, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError("rotation must be a 3x3 matrix and translation 3 numbers") from exc
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise ValueError(f"rotation must be a 3x3 matrix of finite numbers, got {r.shape}")
        off = float(np.abs(r.T @ r - np.eye(3)).max())
        if off > ROTATION_TOL:
            raise ValueError(
                "rotation must be a rotation matrix: its columns must be orthonormal "
                f"(R^T R differs from the identity by {off:.3g}, more than {ROTATION_TOL:g})"
            )
        if np.linalg.det(r) < 0:
            raise ValueError(
                "rotation must be a rotation matrix with determinant +1; this one is a "
                "reflection (mirror the part in its CAD program instead)"
            )
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"translation must be 3 finite numbers (cm), got shape {t.shape}")
        if float(np.abs(t).max()) > MAX_COORD:
            raise ValueError(f"translation must lie within +-{MAX_COORD:g} cm per axis")
        rows = tuple(tuple(float(v) for v in row) for row in r)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "rotation", rows)
        object.__setattr__(self, "translation", (float(t[0]), float(t[1]), float(t[2])))

    @classmethod
    def from_euler(
        cls,
        angles: ArrayLike,
        *,
        units: str | None = None,
        scale: float = 1.0,
        translation: ArrayLike = (0.0, 0.0, 0.0),
    ) -> Placement:
        """A placement rotated by intrinsic XYZ Euler angles (degrees): about x, then about
        the new y, then about the newest z, R = Rx(a) Ry(b) Rz(c). Multiples of 90 degrees
        give an exact matrix (a CAD part's Y-up to Z-up turn moves no vertex by rounding)."""
        a = np.array(angles, dtype=np.float64).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError("Euler angles must be 3 finite numbers (degrees)")
        if float(np.abs(a).max()) > MAX_ANGLE:
            raise ValueError(f"Euler angles must lie within +-{MAX_ANGLE:g} degrees")
        t = np.array(translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,):
            raise ValueError(f"translation must be 3 numbers (cm), got {t.size}")
        xyz = (float(t[0]), float(t[1]), float(t[2]))
        return cls(units=units, scale=scale, rotation=euler_xyz(a), translation=xyz)

    @property
    def is_identity(self) -> bool:
        """True when the file's numbers are used as they are (cm, no pose)."""
        return (
            self.units in (None, "cm")
            and self.scale == 1.0
            and self.rotation == _IDENTITY
            and self.translation == (0.0, 0.0, 0.0)
        )

    def factor(self, file_units: str | None = None) -> float:
        """cm per number of a file whose own unit is file_units (None: it states none)."""
        if file_units is not None and self.units is not None:
            raise ValueError(
                f"units: a {FORMATS['step']} file states its own length unit, which its "
                "reader applies; leave units out (scale can still resize the part)"
            )
        return UNITS[self.units or file_units or DEFAULT_UNITS] * self.scale

    def apply(self, xyz: ArrayLike, file_units: str | None = None) -> np.ndarray:
        """(n, 3) points of a file, in its units, to the robot frame, cm: scale about the
        file's origin, rotate, translate. A non-finite result raises ValueError."""
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        f = self.factor(file_units)
        if f == 1.0 and self.rotation == _IDENTITY and self.translation == (0.0, 0.0, 0.0):
            return p.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            out = (p * f) @ np.asarray(self.rotation).T + np.asarray(self.translation)
        if not np.all(np.isfinite(out)):
            raise ValueError("the placed coordinates overflow: check units and scale")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "units": self.units,
            "scale": self.scale,
            "rotation": [list(row) for row in self.rotation],
            "translation": list(self.translation),
        }


def euler_xyz(angles_deg: ArrayLike) -> Matrix3:
    """Rx(a) Ry(b) Rz(c) of intrinsic XYZ Euler angles (a, b, c) in degrees; exact for
    multiples of 90 degrees."""
    a, b, c = (float(v) for v in np.asarray(angles_deg, dtype=np.float64).reshape(3))

    def cos_sin(deg: float) -> tuple[float, float]:
        quarter = deg / 90.0
        if quarter == round(quarter):
            return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(quarter) % 4]
        rad = math.radians(deg)
        return math.cos(rad), math.sin(rad)

    (ca, sa), (cb, sb), (cc, sc) = cos_sin(a), cos_sin(b), cos_sin(c)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    r = rx @ ry @ rz
    return (
        (float(r[0, 0]), float(r[0, 1]), float(r[0, 2])),
        (float(r[1, 0]), float(r[1, 1]), float(r[1, 2])),
        (float(r[2, 0]), float(r[2, 1]), float(r[2, 2])),
    )


def _finite_float(v: Any, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number (got {v!r})") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite (got {v!r})")
    return x


# ----------------------------------------------------------------------------- reading files


@dataclass(frozen=True, eq=False)
class Geometry:
    """A file's content placed in the robot frame (what :func:`read_file` returns).

    format : one of FORMATS. name : the file name or label given.
    vertices : (V, 3) float64, cm, robot frame; a point file's points.
    faces : (F, 3) int64 triangles of a mesh (vertices merged); None for a point file.
    units : the unit the file's numbers were read in (a STEP file: its reader's metres).
    placement : the placement applied.
    directions : (V, 3) unit vectors, robot frame (turned by the placement's rotation): a
        point file's per-point directions (columns nx, ny, nz); None without.
    """

    format: str
    name: str
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray | None = field(repr=False)
    units: str
    placement: Placement
    directions: np.ndarray | None = field(default=None, repr=False)

    @property
    def kind(self) -> str:
        """ "mesh" or "points"."""
        return "points" if self.faces is None else "mesh"

    @property
    def mesh(self) -> trimesh.Trimesh:
        """The placed mesh (ValueError for a point file)."""
        if self.faces is None:
            raise ValueError(f"{self.name}: a {FORMATS[self.format]} file holds points, not a mesh")
        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False)


def detect_format(data: bytes, name: str | None = None) -> str:
    """The format of a file (a key of FORMATS): from its content where that tells (magic
    bytes, a binary STL's exact size, the first line of a text format), else from the
    suffix of name. ValueError when neither tells."""
    head = data[:4096]
    if head.startswith(b"glTF"):
        return "glb"
    start = head.lstrip()
    if start.startswith(b"ISO-10303-21"):
        return "step"
    if re.match(rb"ply\r?\n", start):
        return "ply"
    if len(data) >= 84 and len(data) == 84 + 50 * int.from_bytes(data[80:84], "little"):
        return "stl"  # a binary STL's size is exact, whatever its header says
    line = _first_line(head)
    if line is not None:
        word = line.split(maxsplit=1)[0]
        if word.lower().startswith("solid"):
            return "stl"
        if word in ("OFF", "COFF"):
            return "off"
        if word in ("v", "vn", "vt", "vp", "f", "l", "o", "g", "s", "usemtl", "mtllib"):
            return "obj"
        if "," in line:
            return "csv"
    suffix = PurePath(name).suffix.lower() if name else ""
    if suffix in SUFFIXES:
        return SUFFIXES[suffix]
    raise ValueError(
        "unrecognised file format: the content is none of "
        f"{', '.join(f'{v} ({k})' for k, v in FORMATS.items() if k != 'csv')} or a CSV "
        "point file (x,y,z), and the file name's suffix "
        + (f"{suffix!r} " if suffix else "")
        + f"is not one of {', '.join(SUFFIXES)}"
    )


def _first_line(head: bytes) -> str | None:
    """The first non-blank line of a text file that is not a '#' comment; None for binary
    content (NUL bytes) or no such line."""
    if b"\0" in head:
        return None
    for raw in head.decode("latin-1").splitlines():
        line = raw.strip()
        if line and not line.startswith("#"):
            return line
    return None


def read_file(
    source: str | os.PathLike[str] | bytes,
    placement: Placement | None = None,
    *,
    name: str | None = None,
    fmt: str | None = None,
) -> Geometry:
    """Read a mesh or point file (path or bytes) and place it in the robot frame, cm.

    placement : default: the numbers as they are, in cm. name : the file name for the
    messages and for the format when the content does not tell it (default: the path).
    fmt : a key of FORMATS to skip the detection. Several bodies in one file are kept;
    a mesh's vertices are merged (it is not checked to be closed: see load_mesh).
    Raises ValueError naming the format problem for a corrupt or unsupported file.
    """
    placement = placement or Placement()
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source)
        name = name or "bytes"
    else:
        path = os.fspath(source)
        name = name or path
        try:
            with open(path, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            guess = fmt or SUFFIXES.get(PurePath(path).suffix.lower())
            what = FORMATS[guess] if guess else "mesh or point"
            raise ValueError(f"cannot read {what} file {path!r}: {exc.strerror or exc}") from exc
    if fmt is None:
        fmt = detect_format(data, name)
    elif fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    file_units = STEP_UNITS if fmt == "step" else None
    units = placement.units or file_units or DEFAULT_UNITS
    placement.factor(file_units)  # refuses units given for a file that states its own
    if fmt == "csv":
        table = _parse_csv(data)
        points = placement.apply(table[:, :3], file_units)
        directions = None
        if table.shape[1] == 6:
            directions = _unit_directions(table[:, 3:]) @ np.asarray(placement.rotation).T
        return Geometry(fmt, name, points, None, units, placement, directions)
    if fmt == "stl":
        vertices, faces = parse_stl(data)
    else:
        vertices, faces = _load_with_trimesh(data, fmt)
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"not a valid {FORMATS[fmt]} file: a face refers to a missing vertex")
    if placement.is_identity:
        check_coords(vertices, "mesh vertex")
    # Files may store every triangle with its own vertices (STL always does): merge them,
    # in the file's own numbers, to recover the topology.
    merged = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    vertices = placement.apply(merged.vertices, file_units)
    return Geometry(fmt, name, vertices, np.asarray(merged.faces, np.int64), units, placement)


def _load_with_trimesh(data: bytes, fmt: str) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int64 faces of every mesh in an OBJ, PLY, OFF,
    GLB or STEP file, in the file's numbers (a STEP file's in metres), node transforms
    applied."""
    what = FORMATS[fmt]
    if fmt == "step":
        # trimesh's own STEP loader is cascadio through temporary files: call it on the
        # bytes, which also tells a file OpenCASCADE cannot read (no glTF) from the rest
        import cascadio

        data = cascadio.load(data, file_type="step")
        if not data:
            raise ValueError(
                "not a valid STEP file: OpenCASCADE could not read a part from it (it is "
                "corrupt, or holds no shape)"
            )
        fmt = "glb"
    try:
        scene = trimesh.load_scene(io.BytesIO(data), file_type=fmt, process=False)
    except Exception as exc:  # trimesh's readers raise assorted types on malformed files
        raise ValueError(f"not a valid {what} file: {_reason(exc)}") from exc
    vertices, faces, base, points = [], [], 0, 0
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry.get(geometry_name)
        if not isinstance(geometry, trimesh.Trimesh):
            points += isinstance(geometry, trimesh.PointCloud)
            continue
        v = np.asarray(geometry.vertices, dtype=np.float64)
        if not np.array_equal(transform, np.eye(4)):
            v = trimesh.transform_points(v, transform)
        vertices.append(v)
        faces.append(np.asarray(geometry.faces, dtype=np.int64).reshape(-1, 3) + base)
        base += len(v)
    if not faces or base == 0:
        if what == FORMATS["step"]:
            raise ValueError(
                "not a valid STEP file, or one without a solid: OpenCASCADE read no "
                "surface from it (it may hold only curves or points, or be corrupt)"
            )
        held = "points but no faces" if points else "no triangles"
        raise ValueError(f"the {what} file holds {held}: a workspace mesh needs closed surfaces")
    return np.concatenate(vertices), np.concatenate(faces)


def _reason(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def _parse_csv(data: bytes) -> np.ndarray:
    """(K, 3) points of a CSV point file, or (K, 6) with each point's direction: columns
    x, y, z and optionally nx, ny, nz, a header line optional (with one, the columns may
    come in any order); blank lines and '#' lines are skipped."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not a valid CSV point file: not UTF-8 text (byte {exc.start})") from exc
    rows = csv.reader(io.StringIO(text))
    columns: list[int] | None = None
    header: list[int] | None = None
    width = 3
    points: list[list[float]] = []
    for row in rows:
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        if columns is None:
            header = _csv_header(cells)
            if header is None:
                # no header: x,y,z or x,y,z,nx,ny,nz, as the first line has it
                width = 6 if len(cells) == 6 else 3
                columns = list(range(width))
            else:
                columns, width = header, len(cells)
                continue
        if len(cells) != width:
            expected = (
                f"{width}"
                if header is not None or len(points)
                else "3 (x, y, z) or 6 (x, y, z, nx, ny, nz)"
            )
            raise ValueError(
                f"CSV point file, line {rows.line_num}: {len(cells)} values, expected {expected}"
            )
        try:
            points.append([float(cells[k]) for k in columns])
        except ValueError:
            bad = next(c for c in (cells[k] for k in columns) if not _is_number(c))
            raise ValueError(
                f"CSV point file, line {rows.line_num}: {bad[:40]!r} is not a number"
            ) from None
        if len(points) > MAX_POINTS:
            raise ValueError(f"too many points: the CSV point file has more than {MAX_POINTS}")
    if not points:
        raise ValueError("the CSV point file holds no points (one x,y,z line per target)")
    return np.array(points, dtype=np.float64)


def _unit_directions(d: np.ndarray) -> np.ndarray:
    """Each row normalised; ValueError naming the first that is not a direction."""
    if not np.all(np.isfinite(d)):
        raise ValueError("CSV point file: the directions nx, ny, nz must be finite")
    norm = np.linalg.norm(d, axis=1)
    short = np.flatnonzero(~(norm >= 1e-6))
    if short.size:
        raise ValueError(
            f"CSV point file: the direction of point {int(short[0]) + 1} (nx, ny, nz) must "
            "be a non-zero vector (length at least 1e-6)"
        )
    return np.asarray(d / norm[:, None], dtype=np.float64)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


CSV_COLUMNS = ("x", "y", "z", "nx", "ny", "nz")


def _csv_header(cells: list[str]) -> list[int] | None:
    """The column indices of x, y, z (and nx, ny, nz when named) of a header line; None
    when the line holds numbers."""
    if all(_is_number(c) for c in cells):
        return None
    names = [c.lower() for c in cells]
    keys = set(names)
    if len(keys) != len(names) or keys not in ({"x", "y", "z"}, set(CSV_COLUMNS)):
        raise ValueError(
            "CSV point file: the header must name the columns x, y and z, each once, and "
            f"optionally a direction nx, ny, nz (got {', '.join(cells)}); or leave the "
            "header out and give x,y,z (or x,y,z,nx,ny,nz) per line"
        )
    return [names.index(k) for k in CSV_COLUMNS if k in keys]


def load_mesh(
    source: str | os.PathLike[str] | bytes,
    placement: Placement | None = None,
    *,
    name: str | None = None,
    fmt: str | None = None,
) -> trimesh.Trimesh:
    """A closed mesh read from a file and placed in the robot frame, cm: read_file plus
    the checks a solid must pass (non-empty, coordinates within +-MAX_COORD cm, watertight,
    consistently oriented, a volume). Several disjoint bodies are allowed."""
    geometry = read_file(source, placement, name=name, fmt=fmt)
    mesh = geometry.mesh
    _closed_volume(geometry.vertices, np.asarray(mesh.faces), mesh, geometry.format)
    return mesh


# ----------------------------------------------------------------------------- constructors


def from_file(
    source: str | os.PathLike[str] | bytes,
    pitch: float = DEFAULT_PITCH,
    placement: Placement | None = None,
    max_voxels: int = MAX_VOXELS,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    name: str | None = None,
    label: str | None = None,
    fmt: str | None = None,
) -> Workspace:
    """The workspace of a mesh file (voxelised at pitch cm after its placement) or of a
    CSV point file (its placed points). See :func:`read_file` and :func:`from_mesh`."""
    _check_pitch(pitch)
    geometry = read_file(source, placement, name=name, fmt=fmt)
    return from_geometry(geometry, pitch, max_voxels, max_points, max_cells, label=label)


def from_geometry(
    geometry: Geometry,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
) -> Workspace:
    """The workspace of a file read by :func:`read_file`: a mesh voxelised at pitch cm on
    a grid anchored at the placed mesh's bounding box (as :func:`from_mesh`), or a point
    file's points (as :func:`from_points`). label : default the file's name."""
    label = label or geometry.name
    if geometry.faces is None:
        return from_points(geometry.vertices, pitch, max_points, max_cells, label=label)
    return _voxelised(
        geometry.vertices, geometry.faces, geometry.mesh, pitch, max_voxels, max_cells,
        label=label, fmt=geometry.format, units=geometry.units,
    )  # fmt: skip


def from_stl(
    source: str | os.PathLike[str] | bytes,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
    placement: Placement | None = None,
) -> Workspace:
    """Voxelise an STL (binary or ASCII) given as a path or as the file's bytes.

    pitch : voxel edge, cm. max_voxels : limit on targets; max_cells : limit on grid cells
    (checked before anything is allocated). label overrides ``source`` (default: the path,
    or "bytes"). placement : where the file sits (default: as it is, in cm). Raises
    ValueError with a user-facing message on any bad input.
    """
    return from_file(
        source, pitch, placement, max_voxels, MAX_POINTS, max_cells, label=label, fmt="stl"
    )


def from_mesh(
    mesh: trimesh.Trimesh,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str = "mesh",
    placement: Placement | None = None,
) -> Workspace:
    """Voxelise a watertight trimesh (its numbers in cm, or placed by placement) at
    ``pitch``; same checks as :func:`from_stl`."""
    _check_pitch(pitch)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    units = None
    if placement is not None and not placement.is_identity:
        if not np.all(np.isfinite(vertices)):
            raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
        vertices = placement.apply(vertices)
        units = placement.units or DEFAULT_UNITS
    return _voxelised(vertices, faces, mesh, pitch, max_voxels, max_cells, label=label,
                      units=units)  # fmt: skip


def _closed_volume(
    vertices: np.ndarray,
    faces: np.ndarray,
    topology: trimesh.Trimesh,
    fmt: str | None = None,
    units: str | None = None,
) -> float:
    """The volume, cm^3, of a closed mesh (vertices (V, 3) cm, faces (F, 3)), after the
    checks every solid must pass; topology : a trimesh with the same faces (watertightness
    and orientation do not depend on the vertex positions). units : the unit its file was
    read in (None: cm), for a hint when the part lies too far out."""
    if len(faces) == 0:
        raise ValueError("mesh is empty: it has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
    used = np.unique(faces)
    try:
        check_coords(vertices[used], "mesh vertex")
    except ValueError as exc:
        size = vertices[used].max(axis=0) - vertices[used].min(axis=0)
        raise ValueError(f"{exc}{units_hint(size, units or DEFAULT_UNITS, fmt)}") from None
    solid = " (a STEP part must be a closed solid, not a surface)" if fmt == "step" else ""
    if not topology.is_watertight:
        raise ValueError(
            "mesh is not watertight: every edge must be shared by exactly two triangles "
            f"(close holes and merge duplicate vertices before uploading){solid}"
        )
    if not topology.is_winding_consistent:
        raise ValueError(
            "mesh faces are not consistently oriented: some triangles are flipped relative "
            "to their neighbours (fix the normals before uploading)"
        )
    lo = vertices[used].min(axis=0)
    extent = vertices[used].max(axis=0) - lo
    # Divergence theorem about lo (a closed mesh's volume does not depend on the point; lo
    # keeps the products small). Computed here because trimesh warns on flat meshes.
    tri = vertices[faces] - lo
    volume = abs(float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))) / 6.0
    # Relative test: a flat or collapsed mesh has a volume at rounding level of its size.
    if not volume > 1e-9 * float(extent.max()) ** 3 or float(extent.min()) <= 0.0:
        raise ValueError(f"mesh has zero volume: it is flat or degenerate{solid}")
    return volume


def _voxelised(
    vertices: np.ndarray,
    faces: np.ndarray,
    topology: trimesh.Trimesh,
    pitch: float,
    max_voxels: int,
    max_cells: int,
    *,
    label: str,
    fmt: str | None = None,
    units: str | None = None,
) -> Workspace:
    """The targets of a closed mesh in the robot frame (vertices (V, 3) cm). units : the
    unit its file was read in, for the hints in the messages (None: as given, in cm)."""
    _check_pitch(pitch)
    volume = _closed_volume(vertices, faces, topology, fmt, units)
    used = np.unique(faces)
    lo = vertices[used].min(axis=0)
    hi = vertices[used].max(axis=0)
    extent = hi - lo
    hint = units_hint(extent, units or DEFAULT_UNITS, fmt)
    try:
        shape = _grid_shape(extent, pitch, max_cells)
    except ValueError as exc:
        raise ValueError(f"{exc}{hint}") from None
    tests = column_tests(vertices, faces, lo, pitch, shape)
    if tests > MAX_COLUMN_TESTS:
        raise ValueError(
            f"mesh too costly to voxelise at pitch {pitch:g} cm: its triangles span "
            f"{tests:.3g} grid columns in all, more than the limit of {MAX_COLUMN_TESTS:.3g} "
            f"(large flat faces at a fine pitch); use a coarser pitch or a smaller mesh{hint}"
        )
    inside = inside_grid(vertices, faces, lo, pitch, shape)
    index = np.argwhere(inside).astype(np.int64)
    if len(index) == 0:
        raise ValueError(
            f"no voxel centre lies inside the mesh at pitch {pitch:g} cm "
            f"(extent {extent[0]:g} x {extent[1]:g} x {extent[2]:g} cm): use a finer "
            f"pitch{hint}"
        )
    if len(index) > max_voxels:
        raise ValueError(
            f"too many voxels: {len(index)} targets at pitch {pitch:g} cm exceed the limit "
            f"of {max_voxels}; use a coarser pitch{hint}"
        )
    points = lo + (index + 0.5) * pitch
    return Workspace(
        points=points,
        pitch=float(pitch),
        origin=lo,
        index=index,
        shape=shape,
        kind="mesh",
        source=label,
        bodies=_body_count(faces),
        volume=volume,
    )


def units_hint(extent: ArrayLike, units: str | None, fmt: str | None = None) -> str:
    """ "" for a part whose largest extent (cm) lies in [MIN_EXTENT, MAX_EXTENT]; else a
    clause, starting with "; ", that says so and which units would give a likely size.
    units : the unit its numbers were read in (None: unknown)."""
    e = np.asarray(extent, dtype=np.float64).reshape(3)
    size = float(e.max())
    if MIN_EXTENT <= size <= MAX_EXTENT:
        return ""
    text = f"; the part spans {_dims(e)} cm, {'over 10 m' if size > MAX_EXTENT else 'under 1 cm'}"
    if fmt == "step":
        return f"{text} in the unit its STEP file states: check the part, or resize it with scale"
    if units not in UNITS:
        return f"{text}: check the units of its file"
    fixes = [
        f"units: {u} (it then spans {_dims(e * UNITS[u] / UNITS[units])} cm)"
        for u in UNITS
        if u != units and MIN_EXTENT <= size * UNITS[u] / UNITS[units] <= MAX_EXTENT
    ]
    if not fixes:
        return f"{text} read in {units}: check its units and scale"
    return f"{text} read in {units}: if its numbers are in other units, set " + " or ".join(fixes)


def _dims(e: np.ndarray) -> str:
    return " x ".join(f"{float(v):.4g}" for v in e)


def from_points(
    points: ArrayLike,
    pitch: float = DEFAULT_PITCH,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
    placement: Placement | None = None,
) -> Workspace:
    """Workspace of explicit targets: points (K, 3) cm (or in placement's units, placed by
    it), finite, within MAX_COORD, 1 <= K <= max_points; the grid (pitch cm) that
    reachability seeds IK from is limited to max_cells cells with its margin."""
    _check_pitch(pitch)
    try:
        pts = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("points must have shape (K, 3) and contain numbers") from exc
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise ValueError(f"points must have shape (K, 3) with K >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    if len(pts) > max_points:
        raise ValueError(f"too many points: {len(pts)} exceed the limit of {max_points}")
    if placement is not None and not placement.is_identity:
        pts = placement.apply(pts)
    check_coords(pts, "point")
    origin = pts.min(axis=0) - 0.5 * pitch
    # Cells [origin + i * pitch, origin + (i + 1) * pitch) covering every point; counted in
    # floats and checked before any integer grid exists.
    n = np.floor((pts.max(axis=0) - origin) / pitch) + 1
    _check_cells([float(v) for v in n], pitch, max_cells, "the seeding grid of these points")
    shape = n.astype(np.int64)
    return Workspace(
        points=pts,
        pitch=float(pitch),
        origin=origin,
        index=None,
        shape=(int(shape[0]), int(shape[1]), int(shape[2])),
        kind="points",
        source=label or "points",
        bodies=0,
        volume=0.0,
    )


# ----------------------------------------------------------------------------- helpers


def _check_pitch(pitch: float) -> None:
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


def _check_cells(n: list[float], pitch: float, max_cells: int, what: str) -> None:
    cells = grid_cells(n)
    if not cells <= max_cells:
        raise ValueError(
            f"grid too large: {what} at pitch {pitch:g} cm has "
            f"{n[0]:.4g} x {n[1]:.4g} x {n[2]:.4g} cells ({cells:.3g} with its margin of "
            f"{GRID_MARGIN} per side), more than the limit of {max_cells}; use a coarser "
            "pitch or a smaller workspace (units are cm)"
        )


def _grid_shape(extent: np.ndarray, pitch: float, max_cells: int) -> tuple[int, int, int]:
    """ceil(extent / pitch) per axis (at least 1); raises before anything is allocated."""
    # The small slack keeps 30 / 3 = 10.000000000000002 from adding an empty layer.
    n = [max(1.0, math.ceil(float(e) / pitch - 1e-9)) for e in extent]
    _check_cells(n, pitch, max_cells, "the grid")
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


def parse_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int64 faces of a binary or ASCII STL."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    # Binary STL: the triangle count in the header matches the file size exactly.
    if n >= 0 and len(data) == 84 + 50 * n:
        return _binary_records(data, n)
    # ASCII STL is text without NULs; binary records nearly always hold some
    try:
        text: str | None = None if b"\0" in data else data.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or not text[:4096].lstrip().lower().startswith("solid"):
        # Not ASCII STL text. Binary STLs may start their free-form header with "solid" and
        # some writers pad the records: take the records the header counts.
        if n >= 0 and len(data) > 84 + 50 * n:
            return _binary_records(data, n)
        why = (
            f"; read as binary, its header counts {n} triangles ({84 + 50 * n} bytes) but "
            f"the file has {len(data)} bytes"
            if n >= 0 and text is None
            else ""
        )
        raise ValueError(
            "not an STL file: expected a binary STL (80-byte header, triangle count, records) "
            f"or an ASCII STL starting with 'solid'{why}"
        )
    try:
        # decoded here: trimesh would guess other encodings with an optional module
        loaded = trimesh.exchange.stl.load_stl_ascii(io.StringIO(text))
    except Exception as exc:  # trimesh raises assorted types on malformed text
        raise ValueError(f"not an STL file: the ASCII STL could not be parsed ({exc})") from exc
    parts = [loaded] if "vertices" in loaded else list(loaded.get("geometry", {}).values())
    if not parts:
        if "endsolid" in text.lower():
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        raise ValueError("not an STL file: no 'endsolid' found in the ASCII STL")
    vertices_list, faces_list, base = [], [], 0
    for part in parts:
        v = np.asarray(part["vertices"], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(part["faces"], dtype=np.int64).reshape(-1, 3)
        vertices_list.append(v)
        faces_list.append(f + base)
        base += len(v)
    return np.concatenate(vertices_list), np.concatenate(faces_list)


def _binary_records(data: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    rec = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)
    vertices = rec["vertices"].reshape(-1, 3).astype(np.float64)
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)


def _body_count(faces: np.ndarray) -> int:
    """Connected components of the vertices used by faces (one per closed body)."""
    used, inv = np.unique(faces, return_inverse=True)
    f = inv.reshape(-1, 3)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), (len(used),) * 2)
    count, _ = connected_components(graph, directed=False)
    return int(count)


def inside_grid(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    pitch: float,
    shape: tuple[int, int, int],
) -> np.ndarray:
    """(nx, ny, nz) bool: grid centre origin + (i + 0.5) * pitch lies inside the closed mesh.

    vertices (V, 3) cm, faces (F, 3). One +z ray per grid column; xy snapped to an integer
    lattice so that the covering test is exact, with a top-left fill rule: a column through a
    shared edge or vertex is covered by exactly one triangle on each side, as if it were moved
    by (+eps, +eps^2) in (x, y). Along z a centre counts a crossing when z_centre < z_cross,
    both snapped to the same lattice.
    The result is the half-open rule: a box [a, b) per axis; inside <=> winding number != 0,
    which handles several bodies and inverted normals.
    """
    nx, ny, nz = (int(s) for s in shape)
    if min(nx, ny, nz) < 1:
        raise ValueError(f"inside_grid: the grid shape must be positive, got {tuple(shape)}")
    origin = np.asarray(origin, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(
            f"inside_grid: vertices must be (V, 3) and faces (F, 3), got {vertices.shape} "
            f"and {faces.shape}"
        )
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
        raise ValueError(f"inside_grid: face indices must lie in [0, {vertices.shape[0]})")
    rel = vertices - origin
    centres = [(np.arange(n) + 0.5) * pitch for n in (nx, ny, nz)]
    span = max(float(np.abs(rel).max(initial=0.0)), *(float(c[-1]) for c in centres), 1e-300)
    scale = 2.0 ** min(_MAX_SNAP_EXP, math.floor(math.log2(_MAX_SNAPPED / span)))
    vx = _snap(rel[:, 0], scale).astype(np.int64)
    vy = _snap(rel[:, 1], scale).astype(np.int64)
    cx = _snap(centres[0], scale).astype(np.int64)
    cy = _snap(centres[1], scale).astype(np.int64)
    # z is compared on the same lattice (as exact integers in float64), so float noise of a
    # few ulps in a face's z or in the origin cannot move a centre that sits on a face.
    vz = np.ascontiguousarray(rel[:, 2])
    cz = _snap(centres[2], scale)
    diff = np.zeros((nx, ny, nz + 1), dtype=np.int32)
    _accumulate_crossings(vx, vy, vz, faces, cx, cy, cz, scale, diff)
    return _winding_nonzero(diff)


def _snap(x: np.ndarray, scale: float) -> np.ndarray:
    """Nearest lattice point (half up, as the kernel does), float64 holding an integer."""
    return np.floor(np.asarray(x, dtype=np.float64) * scale + 0.5)


@njit(cache=True)
def _top_left(dx, dy):  # pragma: no cover - numba
    """Edge direction (dx, dy) of a CCW triangle whose points with E == 0 are inside.

    Equivalent to moving the sample point by (+eps, +eps^2): E changes by eps * (-dy) +
    eps^2 * dx, so an E == 0 point is inside iff dy < 0, or dy == 0 and dx > 0.
    """
    return dy < 0 or (dy == 0 and dx > 0)


@njit(cache=True)
def _accumulate_crossings(vx, vy, vz, faces, cx, cy, cz, scale, diff):  # pragma: no cover
    """Add each triangle's orientation sign to diff[ix, iy, 0] and subtract it at the count
    of centres below its crossing, so that cumsum over z is the winding number per centre.

    vx, vy : (V,) int64 snapped xy; vz : (V,) float z relative to the origin, cm; cx, cy :
    snapped column centres (ascending); cz : (nz,) snapped centre z (float64 integers);
    scale : lattice points per cm; diff : (nx, ny, nz + 1) int32, accumulated in place.
    """
    n_v = vx.shape[0]
    if vy.shape[0] != n_v or vz.shape[0] != n_v or faces.shape[1] != 3:
        raise ValueError("_accumulate_crossings: array shapes do not match")
    if diff.shape[0] != cx.shape[0] or diff.shape[1] != cy.shape[0]:
        raise ValueError("_accumulate_crossings: diff does not match the centres")
    if diff.shape[2] != cz.shape[0] + 1:
        raise ValueError("_accumulate_crossings: diff does not match the centres")
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if not (0 <= a < n_v and 0 <= b < n_v and 0 <= c < n_v):
            continue  # the wrapper refuses such faces; the kernel never reads past the end
        ax = vx[a]
        ay = vy[a]
        bx = vx[b]
        by = vy[b]
        qx = vx[c]
        qy = vy[c]
        area = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
        if area == 0:
            continue  # vertical wall (in the snapped projection): no ray crosses it
        az = vz[a]
        bz = vz[b]
        qz = vz[c]
        sign = 1
        if area < 0:
            # Make the projection CCW so the fill rule sees interior on the left of edges.
            sign = -1
            area = -area
            bx, qx = qx, bx
            by, qy = qy, by
            bz, qz = qz, bz
        # Threshold 0 for top-left edges (E >= 0 inside), 1 otherwise (E > 0 inside).
        t0 = 0 if _top_left(qx - bx, qy - by) else 1
        t1 = 0 if _top_left(ax - qx, ay - qy) else 1
        t2 = 0 if _top_left(bx - ax, by - ay) else 1
        ix0 = np.searchsorted(cx, min(ax, bx, qx), side="left")
        ix1 = np.searchsorted(cx, max(ax, bx, qx), side="right")
        iy0 = np.searchsorted(cy, min(ay, by, qy), side="left")
        iy1 = np.searchsorted(cy, max(ay, by, qy), side="right")
        farea = float(area)
        dzb = bz - az
        dzq = qz - az
        for ix in range(ix0, ix1):
            px = cx[ix]
            for iy in range(iy0, iy1):
                py = cy[iy]
                w0 = (qx - bx) * (py - by) - (qy - by) * (px - bx)
                if w0 < t0:
                    continue
                w1 = (ax - qx) * (py - qy) - (ay - qy) * (px - qx)
                if w1 < t1:
                    continue
                w2 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                if w2 < t2:
                    continue
                # Interpolate from vertex a so a horizontal face gives exactly its z.
                z = az + (float(w1) * dzb + float(w2) * dzq) / farea
                m = np.searchsorted(cz, math.floor(z * scale + 0.5), side="left")  # centres below z
                diff[ix, iy, 0] += sign
                diff[ix, iy, m] -= sign


@njit(cache=True)
def _winding_nonzero(diff):  # pragma: no cover - numba
    """(nx, ny, nz) bool from the (nx, ny, nz + 1) difference array: winding != 0."""
    nx, ny, nz1 = diff.shape
    out = np.zeros((nx, ny, nz1 - 1), dtype=np.bool_)
    for ix in range(nx):
        for iy in range(ny):
            w = 0
            for k in range(nz1 - 1):
                w += diff[ix, iy, k]
                out[ix, iy, k] = w != 0
    return out
