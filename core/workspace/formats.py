"""Reading the files a workspace or obstacle comes from, in any of FORMATS (STL, OBJ, PLY, OFF,
GLB, STEP, CSV points), detected from the content or the name, placed in the robot frame."""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import PurePath

import numpy as np
import trimesh

from .filetypes import FORMATS, SUFFIXES
from .inside import closed_volume
from .limits import MAX_POINTS, STEP_UNITS, check_coords
from .placement import Placement
from .stl import parse_stl
from .units import DEFAULT_UNITS


@dataclass(frozen=True, eq=False)
class Geometry:
    """A file's content placed in the robot frame (what :func:`read_file` returns).

    format : one of FORMATS. name : the file name or label given.
    vertices : (V, 3) float64, cm, robot frame; a point file's points.
    faces : (F, 3) int64 triangles of a mesh (vertices merged); None for a point file.
    units : the unit the file's numbers were read in (a STEP file: its reader's metres).
    placement : the placement applied.
    stated_units : the length unit a STEP file's header states (a key of UNITS), which its
        reader converts from; None for other formats or a unit not among UNITS.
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
    stated_units: str | None = None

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
    stated = step_length_unit(data) if fmt == "step" else None
    faces = np.asarray(merged.faces, np.int64)
    return Geometry(fmt, name, vertices, faces, units, placement, stated_units=stated)


# the length unit entity of a STEP file: an SI unit with its prefix, or a named conversion
_SI_LENGTH = re.compile(rb"SI_UNIT\s*\(\s*(\.[A-Z]+\.|\$)\s*,\s*\.METRE\.\s*\)")
_NAMED_LENGTH = re.compile(rb"CONVERSION_BASED_UNIT\s*\(\s*'([A-Za-z ]+)'")
_STEP_UNITS = {b"$": "m", b".CENTI.": "cm", b".MILLI.": "mm", b"INCH": "in"}


def step_length_unit(data: bytes) -> str | None:
    """The length unit a STEP file states ("mm", "cm", "m" or "in"), from its LENGTH_UNIT
    entity; None when it states none of these."""
    for entity in re.findall(rb"\([^;]*LENGTH_UNIT[^;]*;", data):
        named = _NAMED_LENGTH.search(entity)
        if named:
            return _STEP_UNITS.get(named.group(1).strip().upper())
        si = _SI_LENGTH.search(entity)
        if si:
            return _STEP_UNITS.get(si.group(1))
    return None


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
    closed_volume(geometry.vertices, np.asarray(mesh.faces), mesh, geometry.format)
    return mesh
