"""Recreated workspace geometry of the paper's application problems (docs/METHOD.md), and the
example CAD part of the README (an L-bracket in millimetres)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import trimesh

from core.workspace import STL_RECORD

DATA_DIR = Path(__file__).resolve().parent / "data"

MOBILE_PLATFORM_STL = "mobile_platform.stl"
DEEP_SEA_MINING_STL = "deep_sea_mining.stl"
SPOT_WELDING_JSON = "spot_welding_points.json"
THROUGH_HATCH_STL = "through_hatch.stl"
THROUGH_HATCH_BULKHEAD_STL = "through_hatch_bulkhead.stl"
BRACKET_STL = "bracket_mm.stl"

# Spot-welding panel outline, cm, in the order the targets are laid out.
SPOT_WELDING_CORNERS = np.array(
    [
        [37.7, 10.9, 0.0],
        [37.7, 70.3, 0.0],
        [13.7, 70.3, -120.8],
        [13.7, 10.9, -120.8],
    ]
)
SPOT_WELDING_N = 32
SPOT_WELDING_BASE = np.array([75.0, 45.0, -70.0])
SPOT_WELDING_MAX_ANGLE = 15.0  # degrees between the torch and the panel's inward normal

# through_hatch: a compartment behind a bulkhead (y in [20, 24]) reached through a 16 x 16 cm
# hatch centred on the robot's base axis (+y)
HATCH_HALF = 8.0
BULKHEAD_Y = (20.0, 24.0)
BULKHEAD_HALF = 50.0
COMPARTMENT = ((-15.0, 36.0, -12.0), (15.0, 48.0, 12.0))


def mobile_platform_mesh() -> trimesh.Trimesh:
    """Camera frustum, cm: convex hull of the near rectangle y = 8, x in [30, 60],
    z in [-12, 12] and the far rectangle y = 32, x in [10, 80], z in [-25.5, 25.5]."""
    near = [[x, 8.0, z] for x in (30.0, 60.0) for z in (-12.0, 12.0)]
    far = [[x, 32.0, z] for x in (10.0, 80.0) for z in (-25.5, 25.5)]
    return trimesh.convex.convex_hull(np.array(near + far, dtype=np.float64))


def deep_sea_mining_mesh() -> trimesh.Trimesh:
    """Two z-axis cylinders (2 bodies), cm: the floor zone r = 25.5, z in [51, 61], axis at
    (0, 20); the collector r = 5, z in [10, 50], axis at (0, -35). 64-sided prisms."""
    floor = trimesh.creation.cylinder(radius=25.5, height=10.0, sections=64)
    floor.apply_translation((0.0, 20.0, 56.0))
    collector = trimesh.creation.cylinder(radius=5.0, height=40.0, sections=64)
    collector.apply_translation((0.0, -35.0, 30.0))
    mesh = trimesh.util.concatenate([floor, collector])
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def bracket_mesh() -> trimesh.Trimesh:
    """An L-bracket as a CAD program exports it, in mm with its origin at a corner: a base
    plate 300 x 200 x 20 mm and an upright 20 x 200 x 180 mm along its x = 0 edge, with
    four 17 mm holes through the plate and two through the upright (24-sided). Made with
    manifold3d's booleans (a dev dependency; the file is committed)."""
    plate = trimesh.creation.box(extents=(300.0, 200.0, 20.0))
    plate.apply_translation((150.0, 100.0, 10.0))
    upright = trimesh.creation.box(extents=(20.0, 200.0, 180.0))
    upright.apply_translation((10.0, 100.0, 90.0))
    holes = []
    for x, y in ((120.0, 50.0), (120.0, 150.0), (250.0, 50.0), (250.0, 150.0)):
        hole = trimesh.creation.cylinder(radius=8.5, height=60.0, sections=24)
        hole.apply_translation((x, y, 10.0))
        holes.append(hole)
    for y in (50.0, 150.0):
        hole = trimesh.creation.cylinder(radius=8.5, height=60.0, sections=24)
        hole.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        hole.apply_translation((10.0, y, 120.0))
        holes.append(hole)
    body = trimesh.boolean.union([plate, upright], engine="manifold")
    mesh = trimesh.boolean.difference([body, *holes], engine="manifold")
    assert isinstance(mesh, trimesh.Trimesh) and mesh.is_watertight
    return mesh


def spot_welding_points() -> np.ndarray:
    """(32, 3) targets, cm, evenly spaced by arc length along the closed panel outline,
    starting at its first corner and going in corner order."""
    corners = SPOT_WELDING_CORNERS
    ends = np.roll(corners, -1, axis=0)
    lengths = np.linalg.norm(ends - corners, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.arange(SPOT_WELDING_N) * (cum[-1] / SPOT_WELDING_N)
    edge = np.searchsorted(cum, s, side="right") - 1
    t = (s - cum[edge]) / lengths[edge]
    return corners[edge] + t[:, None] * (ends[edge] - corners[edge])


def spot_welding_normal() -> np.ndarray:
    """(3,) unit normal of the panel's plane pointing away from the robot's base (into the
    panel): the direction a torch travels to weld."""
    c = SPOT_WELDING_CORNERS
    n = np.cross(c[1] - c[0], c[3] - c[0])
    n /= np.linalg.norm(n)
    return -n if np.dot(SPOT_WELDING_BASE - c[0], n) > 0 else n


def _box(lo, hi) -> trimesh.Trimesh:
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    mesh = trimesh.creation.box(extents=hi_a - lo_a)
    mesh.apply_translation((lo_a + hi_a) / 2)
    return mesh


def through_hatch_mesh() -> trimesh.Trimesh:
    """The compartment's targets, cm: the box x in [-15, 15], y in [36, 48], z in [-12, 12]."""
    return _box(*COMPARTMENT)


def through_hatch_bulkhead() -> trimesh.Trimesh:
    """The bulkhead, cm: a 100 x 4 x 100 plate at y in [20, 24] with a 16 x 16 hatch around
    the y axis, as four closed boxes (the top and bottom ones overlap the sides, so no two
    share a vertex and each stays a closed body)."""
    y0, y1 = BULKHEAD_Y
    e, h = BULKHEAD_HALF, HATCH_HALF
    parts = [
        _box((-e, y0, -e), (-h, y1, e)),
        _box((h, y0, -e), (e, y1, e)),
        _box((-h - 2.0, y0, h), (h + 2.0, y1, e)),
        _box((-h - 2.0, y0, -e), (h + 2.0, y1, -h)),
    ]
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def stl_bytes(mesh: trimesh.Trimesh, name: str = "") -> bytes:
    """Binary STL of mesh, byte-deterministic (fixed header, no timestamp or library tag)."""
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    rec = np.zeros(len(tri), dtype=STL_RECORD)  # the layout core.workspace's reader reads
    rec["normal"] = np.asarray(mesh.face_normals, dtype=np.float64)
    rec["vertices"] = tri
    header = f"crdesign {name}".encode("ascii")[:80].ljust(80, b" ")
    return header + np.uint32(len(tri)).astype("<u4").tobytes() + rec.tobytes()


def _points_json(points: np.ndarray) -> str:
    """JSON list of [x, y, z], one point per line (floats in shortest round-trip form)."""
    return "[\n" + ",\n".join(" " + json.dumps(p) for p in points.tolist()) + "\n]\n"


def write_all(directory: str | os.PathLike[str] = DATA_DIR) -> list[Path]:
    """Write the built-in workspaces and the example part into directory; returns the
    paths written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        MOBILE_PLATFORM_STL: stl_bytes(mobile_platform_mesh(), "mobile_platform"),
        DEEP_SEA_MINING_STL: stl_bytes(deep_sea_mining_mesh(), "deep_sea_mining"),
        SPOT_WELDING_JSON: _points_json(spot_welding_points()).encode(),
        THROUGH_HATCH_STL: stl_bytes(through_hatch_mesh(), "through_hatch"),
        THROUGH_HATCH_BULKHEAD_STL: stl_bytes(through_hatch_bulkhead(), "through_hatch_bulkhead"),
        BRACKET_STL: stl_bytes(bracket_mesh(), "bracket, mm"),
    }
    written = []
    for name, data in files.items():
        path = out / name
        path.write_bytes(data)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_all(sys.argv[1] if len(sys.argv) > 1 else DATA_DIR):
        print(p)
