"""Tests of workspace construction: exact, deterministic voxelisation and input validation."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cad_files import CORRUPT_MESSAGES, copies, corrupt, obj_text, step_text

from core.problem.builtins import DATA, geometry
from core.workspace import (
    GRID_MARGIN,
    MAX_CELLS,
    MAX_COORD,
    UNITS,
    Placement,
    Workspace,
    column_tests,
    detect_format,
    euler_xyz,
    from_file,
    from_geometry,
    from_mesh,
    from_points,
    from_stl,
    grid_cells,
    inside_grid,
    load_mesh,
    read_file,
    units_hint,
)

PITCH = 3.0


# ----------------------------------------------------------------------------- helpers


def box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box [lo, hi], outward normals."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return m


def prism(poly, z0: float, z1: float, apex: int) -> trimesh.Trimesh:
    """Extrude a CCW polygon (star-shaped from vertex apex) over [z0, z1]; caps fanned at apex."""
    poly = np.asarray(poly, float)
    n = len(poly)
    verts = np.vstack([np.c_[poly, np.full(n, z0)], np.c_[poly, np.full(n, z1)]])
    faces = []
    for k in range(1, n - 1):
        a, b, c = apex, (apex + k) % n, (apex + k + 1) % n
        faces += [[n + a, n + b, n + c], [a, c, b]]
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i]]
    m = trimesh.Trimesh(verts, np.array(faces), process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    return m


def union_mesh(*meshes) -> trimesh.Trimesh:
    return trimesh.util.concatenate(list(meshes))


def grid_centres(ws: Workspace) -> np.ndarray:
    """(nx, ny, nz, 3) centres of every cell of ws's grid."""
    axes = [ws.origin[d] + (np.arange(ws.shape[d]) + 0.5) * ws.pitch for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def half_open_mask(ws: Workspace, boxes) -> np.ndarray:
    """(nx, ny, nz) bool: centre in the union of half-open boxes [lo, hi) (the rule's answer).

    The 1e-9 cm slack absorbs float noise in shifted coordinates: a centre within it of a
    face counts as on the face.
    """
    c = grid_centres(ws)
    mask = np.zeros(ws.shape, bool)
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float) - 1e-9, np.asarray(hi, float) - 1e-9
        mask |= np.all((c >= lo) & (c < hi), axis=-1)
    return mask


def target_mask(ws: Workspace) -> np.ndarray:
    mask = np.zeros(ws.shape, bool)
    mask[tuple(ws.index.T)] = True
    return mask


def inverted(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices.copy(), mesh.faces[:, ::-1].copy(), process=False)


# ----------------------------------------------------------------------------- boxes and ties


def test_box_gives_1000_centres_on_the_grid():
    lo = np.array([5.0, -7.0, 2.0])
    ws = from_mesh(box(lo, lo + 30.0), PITCH)
    assert ws.n_targets == 1000
    assert ws.shape == (10, 10, 10)
    np.testing.assert_array_equal(ws.origin, lo)
    k = np.arange(10)
    expected_idx = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_array_equal(ws.index, expected_idx)  # C order over (ix, iy, iz)
    np.testing.assert_array_equal(ws.points, lo + 1.5 + 3.0 * expected_idx)
    np.testing.assert_array_equal(ws.bounds, [lo + 1.5, lo + 28.5])
    assert ws.kind == "mesh" and ws.bodies == 1 and ws.volume == pytest.approx(27000.0)


def test_max_faces_on_centres_are_outside():
    # [0, 31.5]^3: grid 11^3, the last centre 31.5 lies on the max faces -> half-open: out.
    ws = from_mesh(box([0, 0, 0], [31.5, 31.5, 31.5]), PITCH)
    assert ws.shape == (11, 11, 11)
    assert ws.n_targets == 1000
    assert ws.index.max() == 9


def test_min_faces_on_centres_are_inside():
    # An anchor body at the origin puts the second box's min faces (4.5) and max faces
    # (13.5) on grid centres: 4.5, 7.5, 10.5 in, 13.5 out -> 3^3 plus the anchor's 1.
    boxes = [([0, 0, 0], [3, 3, 3]), ([4.5, 4.5, 4.5], [13.5, 13.5, 13.5])]
    ws = from_mesh(union_mesh(*(box(*b) for b in boxes)), PITCH)
    assert ws.bodies == 2
    assert ws.n_targets == 28
    np.testing.assert_array_equal(target_mask(ws), half_open_mask(ws, boxes))


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (13.7, -2.9, 0.3)])
def test_mixed_ties_follow_the_half_open_rule(offset):
    # Second body with some faces on centres and some not, per axis.
    boxes = [([0, 0, 0], [2, 2, 2]), ([1.5, 6.2, 4.5], [10.5, 14.0, 7.0])]
    off = np.asarray(offset)
    shifted = [(np.add(lo, off), np.add(hi, off)) for lo, hi in boxes]
    ws = from_mesh(union_mesh(*(box(*b) for b in shifted)), PITCH)
    expected = half_open_mask(ws, shifted)
    np.testing.assert_array_equal(target_mask(ws), expected)
    assert ws.n_targets == 1 + 3 * 3 * 1  # x 1.5..7.5, y 7.5..13.5, z 4.5


L_POLY = [(0, 0), (9, 0), (9, 4.5), (4.5, 4.5), (4.5, 9), (0, 9)]
L_RECTS = [((0, 0), (9, 4.5)), ((0, 4.5), (4.5, 9))]


@pytest.mark.parametrize("turns", [0, 1, 2, 3])
@pytest.mark.parametrize("apex", [0, 3])
@pytest.mark.parametrize("offset", [(0.0, 0.0), (13.7, -2.9)])
def test_l_prism_columns_through_edges_and_vertices(turns, apex, offset):
    # Columns run exactly through the reflex vertex (where the fan meets when apex == 3),
    # through the diagonal fan edges and along the inner walls; each must be counted once
    # per cap, in every orientation of the edges.
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    r = np.linalg.matrix_power(rot, turns)
    poly = np.asarray(L_POLY, float) @ r.T
    shift = -poly.min(axis=0) + np.asarray(offset)
    poly = poly + shift
    boxes = []
    for lo, hi in L_RECTS:
        corners = np.array([lo, hi], float) @ r.T + shift
        boxes.append((np.r_[corners.min(0), 0.0], np.r_[corners.max(0), 6.0]))
    ws = from_mesh(prism(poly, 0.0, 6.0, apex), PITCH)
    np.testing.assert_array_equal(target_mask(ws), half_open_mask(ws, boxes))
    # Which boundary centres are in depends on the orientation ([min, max) per axis): the
    # unrotated L keeps 5 of its 9 centres x 2 layers; the half-turned L, whose boundary
    # centres lie on min faces, keeps 8 x 2.
    assert ws.n_targets == {0: 10, 1: 14, 2: 16, 3: 14}[turns]


@pytest.mark.parametrize("h", [4.5, 7.5])
def test_octahedron_apex_on_a_column(h):
    # All 8 faces meet in projection at the apex column; the reference has no 3D ties.
    c = np.array([10.0, -4.0, 7.0])
    v = c + np.array([[h, 0, 0], [-h, 0, 0], [0, h, 0], [0, -h, 0], [0, 0, h], [0, 0, -h]])
    mesh = trimesh.convex.convex_hull(v)
    ws = from_mesh(mesh, PITCH)
    ref = np.abs(grid_centres(ws) - c).sum(axis=-1) < h
    np.testing.assert_array_equal(target_mask(ws), ref)
    assert ws.n_targets == {4.5: 7, 7.5: 25}[h]


def test_two_disjoint_boxes_sum():
    a, b = box([0, 0, 0], [9, 9, 9]), box([12, 0, 0], [21, 9, 9])
    ws = from_mesh(union_mesh(a, b), PITCH)
    wa, wb = from_mesh(a, PITCH), from_mesh(b, PITCH)
    assert ws.bodies == 2
    assert ws.n_targets == wa.n_targets + wb.n_targets == 54
    assert ws.volume == pytest.approx(2 * 729.0)


def test_repeat_runs_are_identical():
    boxes = [([0, 0, 0], [3, 3, 3]), ([4.5, 4.5, 4.5], [13.5, 13.5, 13.5])]
    mesh = union_mesh(*(box(*b) for b in boxes))
    runs = [from_mesh(mesh, PITCH) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].points, runs[1].points)
    np.testing.assert_array_equal(runs[0].index, runs[1].index)


# ----------------------------------------------------------------------------- curved shapes


def test_sphere_volume_and_brute_force():
    r = 30.0
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=r)
    ws = from_mesh(mesh, 1.5)
    # Tolerance 2 %: voxel-count volume vs the mesh's own volume.
    assert ws.n_targets * 1.5**3 == pytest.approx(mesh.volume, rel=0.02)
    rng = np.random.default_rng(7)
    cells = rng.integers(0, ws.shape, size=(400, 3))
    d = np.linalg.norm(grid_centres(ws)[tuple(cells.T)], axis=1)
    # The icosphere is inscribed: its faces sag below r by < 0.02 cm; skip that band.
    sure_in, sure_out = d < r - 0.1, d > r
    got = target_mask(ws)[tuple(cells.T)]
    assert (sure_in | sure_out).sum() > 350
    np.testing.assert_array_equal(got[sure_in | sure_out], sure_in[sure_in | sure_out])


def test_rotated_cube_matches_analytic():
    rot = trimesh.transformations.random_rotation_matrix(np.random.default_rng(3).random(3))
    mesh = box([-10, -10, -10], [10, 10, 10])
    mesh.apply_transform(rot)
    ws = from_mesh(mesh, 1.0)
    local = grid_centres(ws) @ rot[:3, :3]  # inverse rotation of the centres
    dist = np.abs(local).max(axis=-1)
    sure = np.abs(dist - 10.0) > 1e-6
    np.testing.assert_array_equal(target_mask(ws)[sure], (dist < 10.0)[sure])
    assert ws.n_targets == pytest.approx(8000, rel=0.01)


def test_inverted_normals_give_the_same_targets():
    meshes = [
        trimesh.creation.icosphere(subdivisions=3, radius=12.0),
        prism(L_POLY, 0.0, 6.0, 3),
        geometry.deep_sea_mining_mesh(),
    ]
    for mesh in meshes:
        a = from_mesh(mesh, 1.5)
        b = from_mesh(inverted(mesh), 1.5)
        assert a.n_targets > 0
        np.testing.assert_array_equal(a.points, b.points)
        assert b.volume == pytest.approx(a.volume)


def test_inside_grid_shape_and_dtype():
    mesh = box([0, 0, 0], [6, 3, 9])
    inside = inside_grid(mesh.vertices, mesh.faces, np.zeros(3), 3.0, (2, 1, 3))
    assert inside.shape == (2, 1, 3) and inside.dtype == bool and inside.all()


# ----------------------------------------------------------------------------- built-ins


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def test_mobile_platform():
    path = geometry.DATA_DIR / geometry.MOBILE_PLATFORM_STL
    mesh = trimesh.load(path, file_type="stl", force="mesh")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(47160.0)  # prismatoid: h/6 (A1 + A2 + 4 Am)
    ws, dt = _timed(lambda: from_stl(path, PITCH, label="mobile_platform"))
    print(f"mobile_platform: {ws.n_targets} targets at pitch 3 in {dt * 1e3:.1f} ms")
    assert ws.bodies == 1
    assert ws.source == "mobile_platform"
    assert ws.n_targets == 1758  # pinned: the determinism contract
    # Tolerance 5 %: voxel-count volume vs mesh volume.
    assert ws.n_targets * PITCH**3 == pytest.approx(ws.volume, rel=0.05)
    np.testing.assert_array_equal(ws.origin, [10.0, 8.0, -25.5])
    assert ws.shape == (24, 8, 17)


def test_deep_sea_mining():
    path = geometry.DATA_DIR / geometry.DEEP_SEA_MINING_STL
    mesh = trimesh.load(path, file_type="stl", force="mesh")
    assert mesh.is_watertight
    ws, dt = _timed(lambda: from_stl(path, PITCH, label="deep_sea_mining"))
    print(f"deep_sea_mining: {ws.n_targets} targets at pitch 3 in {dt * 1e3:.1f} ms")
    assert ws.bodies == 2
    assert ws.n_targets == 789  # pinned: the determinism contract
    # Centres at x = 0 run through the caps' fan edges and the rims' vertices; compare
    # with the 64-gon away from its boundary band (between inradius and circumradius).
    rng_in = np.cos(np.pi / 64)
    mask = target_mask(ws)
    c = grid_centres(ws)
    ref = np.zeros(ws.shape, bool)
    sure = np.ones(ws.shape, bool)
    for r, (cx, cy), (z0, z1) in [(25.5, (0, 20), (51, 61)), (5.0, (0, -35), (10, 50))]:
        d = np.hypot(c[..., 0] - cx, c[..., 1] - cy)
        inz = (c[..., 2] >= z0) & (c[..., 2] < z1)
        ref |= inz & (d < r * rng_in)
        sure &= ~(inz & (d >= r * rng_in) & (d <= r))
    assert sure.sum() > 0.99 * sure.size
    np.testing.assert_array_equal(mask[sure], ref[sure])
    # At pitch 3 the 10 cm floor slab holds only 3 layers (9 cm): -10 % by construction.
    # At pitch 1 every slab is a whole number of layers. Tolerance 5 %.
    fine = from_stl(path, 1.0)
    assert fine.n_targets * 1.0**3 == pytest.approx(fine.volume, rel=0.05)


def test_builtin_files_are_up_to_date_and_deterministic():
    for name, mesh in [
        ("mobile_platform", geometry.mobile_platform_mesh()),
        ("deep_sea_mining", geometry.deep_sea_mining_mesh()),
    ]:
        data = geometry.stl_bytes(mesh, name)
        assert data == geometry.stl_bytes(mesh, name)
        assert data == (geometry.DATA_DIR / f"{name}.stl").read_bytes()
        # The float32 round trip through the file does not move any target.
        a, b = from_mesh(mesh, PITCH), from_stl(data, PITCH)
        np.testing.assert_array_equal(a.index, b.index)
    assert geometry.deep_sea_mining_mesh().body_count == 2


def test_write_all_is_byte_deterministic(tmp_path):
    first = {p.name: p.read_bytes() for p in geometry.write_all(tmp_path / "a")}
    second = {p.name: p.read_bytes() for p in geometry.write_all(tmp_path / "b")}
    assert set(first) == {
        "mobile_platform.stl", "deep_sea_mining.stl", "spot_welding_points.json",
        "through_hatch.stl", "through_hatch_bulkhead.stl", "bracket_mm.stl",
    }  # fmt: skip
    assert first == second


def test_spot_welding_points():
    pts = geometry.spot_welding_points()
    corners = geometry.SPOT_WELDING_CORNERS
    assert pts.shape == (32, 3)
    np.testing.assert_array_equal(pts[0], corners[0])
    ends = np.roll(corners, -1, axis=0)
    lengths = np.linalg.norm(ends - corners, axis=1)
    perimeter = lengths.sum()
    assert perimeter == pytest.approx(2 * 59.4 + 2 * np.hypot(24.0, 120.8))
    # Arc-length position of each point: it lies on some edge (distance < 1e-9).
    start = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    s = np.full(32, np.nan)
    for i, p in enumerate(pts):
        for j in range(4):
            d = ends[j] - corners[j]
            t = np.clip(np.dot(p - corners[j], d) / np.dot(d, d), 0.0, 1.0)
            if np.linalg.norm(corners[j] + t * d - p) < 1e-9 and np.isnan(s[i]):
                s[i] = start[j] + t * lengths[j]
    assert not np.isnan(s).any()
    gaps = np.diff(np.r_[s, perimeter])  # includes the closing gap back to the start
    np.testing.assert_allclose(gaps, perimeter / 32, rtol=0, atol=1e-9)
    stored = json.loads((geometry.DATA_DIR / geometry.SPOT_WELDING_JSON).read_text())
    np.testing.assert_array_equal(np.array(stored), pts)
    ws = from_points(stored, label="spot_welding")
    assert ws.n_targets == 32 and ws.source == "spot_welding"


# ----------------------------------------------------------------------------- sources


def test_path_str_pathlib_and_bytes_agree(tmp_path):
    mesh = geometry.deep_sea_mining_mesh()
    data = geometry.stl_bytes(mesh)
    path = tmp_path / "ws.stl"
    path.write_bytes(data)
    a = from_stl(str(path))
    b = Workspace.from_stl(Path(path))
    c = from_stl(data)
    for other in (b, c):
        np.testing.assert_array_equal(a.points, other.points)
        np.testing.assert_array_equal(a.index, other.index)
        assert other.shape == a.shape
    assert a.source == str(path) and c.source == "bytes"
    assert Workspace.from_stl(data, label="x").source == "x"


def test_ascii_stl_matches_binary():
    mesh = prism(L_POLY, 0.0, 6.0, 3)
    text = trimesh.exchange.stl.export_stl_ascii(mesh).encode()
    a = from_stl(text)
    b = from_stl(geometry.stl_bytes(mesh))
    np.testing.assert_array_equal(a.index, b.index)
    assert a.n_targets == 10


def test_workspace_is_immutable_and_summarises():
    ws = from_mesh(box([0, 0, 0], [9, 9, 9]), PITCH, label="cube")
    with pytest.raises(ValueError):
        ws.points[0, 0] = 1.0
    with pytest.raises(AttributeError):
        ws.pitch = 1.0  # type: ignore[misc]
    d = ws.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d == {
        "kind": "mesh",
        "source": "cube",
        "n_targets": 27,
        "pitch": 3.0,
        "bounds": [[1.5, 1.5, 1.5], [7.5, 7.5, 7.5]],
        "bodies": 1,
        "volume": pytest.approx(729.0),
    }


def test_from_points():
    pts = [[0.0, 0.0, 0.0], [3.0, 10.0, -1.0], [1.0, 2.0, 3.0]]
    ws = Workspace.from_points(pts, pitch=2.0)
    assert ws.kind == "points" and ws.source == "points" and ws.index is None
    assert ws.bodies == 0 and ws.volume == 0.0
    np.testing.assert_array_equal(ws.points, pts)
    np.testing.assert_array_equal(ws.origin, [-1.0, -1.0, -2.0])
    assert ws.shape == (3, 6, 3)
    # Every point lies in a cell of the grid.
    cell = np.floor((ws.points - ws.origin) / ws.pitch)
    assert (cell >= 0).all() and (cell < ws.shape).all()
    np.testing.assert_array_equal(ws.bounds, [[0, 0, -1], [3, 10, 3]])
    assert from_points([[1.0, 2.0, 3.0]]).shape == (1, 1, 1)


# ----------------------------------------------------------------------------- validation


def _binary(tri: np.ndarray) -> bytes:
    """Binary STL of (F, 3, 3) triangles."""
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    return b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes()


def _stl(mesh: trimesh.Trimesh) -> bytes:
    return _binary(mesh.vertices[mesh.faces])


@pytest.mark.parametrize(
    "data",
    [b"hello, this is not a mesh", b"", b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 3, b"solid x\n"],
)
def test_not_an_stl(data):
    with pytest.raises(ValueError, match="not an STL file"):
        from_stl(data)


@pytest.mark.parametrize("data", [b"\0" * 80 + b"\0\0\0\0", b"solid empty\nendsolid empty\n"])
def test_empty_mesh(data):
    with pytest.raises(ValueError, match="mesh is empty"):
        from_stl(data)


def test_not_watertight():
    mesh = box([0, 0, 0], [9, 9, 9])
    holed = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)
    with pytest.raises(ValueError, match="mesh is not watertight"):
        from_stl(_stl(holed))
    with pytest.raises(ValueError, match="mesh is not watertight"):
        from_mesh(holed)


def test_inconsistent_winding():
    mesh = box([0, 0, 0], [9, 9, 9])
    faces = mesh.faces.copy()
    faces[0] = faces[0, ::-1]
    with pytest.raises(ValueError, match="not consistently oriented"):
        from_stl(_stl(trimesh.Trimesh(mesh.vertices, faces, process=False)))


def test_zero_volume():
    # A tetrahedron with 4 coplanar vertices is closed and oriented, but flat.
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [3, 3, 0]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    flat = trimesh.Trimesh(v, f, process=False)
    assert flat.is_watertight and flat.is_winding_consistent
    with pytest.raises(ValueError, match="mesh has zero volume"):
        from_stl(_stl(flat))
    # A double-sided triangle too.
    with pytest.raises(ValueError, match="mesh has zero volume"):
        from_stl(_binary(np.array([v[[0, 1, 2]], v[[0, 2, 1]]])))


def test_non_finite_vertices():
    tri = box([0, 0, 0], [9, 9, 9]).triangles.copy()
    tri[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        from_stl(_binary(tri))


def test_too_many_voxels():
    data = _stl(box([0, 0, 0], [30, 30, 30]))
    with pytest.raises(ValueError, match="grid too large: the grid at pitch 3 cm has 10 x 10"):
        from_stl(data, 3.0, max_cells=999)
    with pytest.raises(ValueError, match="too many voxels"):
        from_stl(data, 3.0, max_voxels=999)
    # An absurd grid is refused before allocating it.
    with pytest.raises(ValueError, match="grid too large"):
        from_stl(data, 0.1)
    # the cap counts the grid with its margin: 10 + 2 * 3 cells per axis
    assert from_stl(data, 3.0, max_voxels=1000, max_cells=16**3).n_targets == 1000
    with pytest.raises(ValueError, match="limit of 4095"):
        from_stl(data, 3.0, max_cells=16**3 - 1)


def test_pitch_too_coarse():
    with pytest.raises(ValueError, match="no voxel centre lies inside the mesh"):
        from_stl(_stl(box([0, 0, 0], [1, 1, 1])), 3.0)


@pytest.mark.parametrize("pitch", [0.0, -3.0, float("nan"), float("inf"), 0.0999, 100.01])
def test_bad_pitch(pitch):
    data = _stl(box([0, 0, 0], [9, 9, 9]))
    with pytest.raises(ValueError, match=r"pitch must lie in \[0.1, 100\] cm"):
        from_stl(data, pitch)
    with pytest.raises(ValueError, match=r"pitch must lie in \[0.1, 100\] cm"):
        from_points([[0, 0, 0]], pitch)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read STL file"):
        from_stl(tmp_path / "nope.stl")


@pytest.mark.parametrize(
    "points",
    [[1.0, 2.0, 3.0], [[1.0, 2.0]], np.zeros((0, 3)), np.zeros((2, 3, 1)), [["a", "b", "c"]]],
)
def test_bad_point_arrays(points):
    with pytest.raises(ValueError, match=r"points must have shape \(K, 3\)"):
        from_points(points)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_points(bad):
    with pytest.raises(ValueError, match="points must be finite"):
        from_points([[0.0, 0.0, 0.0], [1.0, bad, 0.0]])


def test_too_many_points():
    with pytest.raises(ValueError, match="too many points"):
        from_points(np.zeros((6, 3)), max_points=5)
    assert from_points(np.zeros((5, 3)), max_points=5).n_targets == 5


# ----------------------------------------------------------------------------- hostile input


def _timed_call(fn):
    t0 = time.perf_counter()
    try:
        fn()
    except ValueError as exc:
        return str(exc), time.perf_counter() - t0
    raise AssertionError("expected a ValueError")


def test_the_seeding_grid_of_far_apart_points_is_refused_before_allocation():
    # the critical case, at the finest allowed pitch: a (100006)^3 grid
    msg, dt = _timed_call(lambda: from_points([[0, 0, 0], [1e4, 1e4, 1e4]], 0.1))
    assert msg.startswith(
        "grid too large: the seeding grid of these points at pitch 0.1 cm has "
        "1e+05 x 1e+05 x 1e+05 cells (1e+15 with its margin of 3 per side), more than the "
        "limit of 20000000"
    ), msg
    assert dt < 0.5
    # the last cell count under the cap passes: 259 + 6 = 265 cells per axis
    ok = from_points([[0, 0, 0], [129, 129, 129]], 0.5)
    assert ok.shape == (259, 259, 259) and grid_cells(ok.shape) == 265**3 <= MAX_CELLS


def test_spot_welding_points_at_a_fine_pitch_hit_the_cell_cap():
    pts = json.loads((DATA / "spot_welding_points.json").read_text())
    with pytest.raises(ValueError, match="grid too large"):
        from_points(pts, 0.1)  # 240 x 594 x 1208 cells: 2 GiB of lookup tables
    assert grid_cells(from_points(pts, 0.3).shape) < MAX_CELLS


@pytest.mark.parametrize("far", [MAX_COORD * 1.0001, -1e308])
def test_coordinates_are_bounded(far):
    with pytest.raises(ValueError, match=r"point coordinates must lie within \+-10000 cm"):
        from_points([[0.0, 0.0, 0.0], [0.0, far, 0.0]])
    far_box = box([0, 0, 0], [9, 9, 9]).apply_translation([max(far, -2e4), 0, 0])
    with pytest.raises(ValueError, match=r"mesh vertex coordinates must lie within \+-10000"):
        from_stl(_stl(far_box))
    with pytest.raises(ValueError, match=r"mesh vertex coordinates must lie within \+-10000"):
        from_mesh(far_box)
    assert from_points([[MAX_COORD, -MAX_COORD, 0.0]], 100.0).n_targets == 1


def test_every_workspace_meets_the_limits_also_when_built_directly():
    # a stored workspace is rebuilt from its arrays: the same limits hold there
    good = from_points([[0.0, 0.0, 0.0]])
    fields = {"points": good.points, "origin": good.origin, "index": None, "kind": "points",
              "source": "x"}  # fmt: skip
    with pytest.raises(ValueError, match="grid too large"):
        Workspace(pitch=3.0, shape=(1000, 1000, 1000), **fields)
    with pytest.raises(ValueError, match="pitch must lie in"):
        Workspace(pitch=1e-300, shape=(1, 1, 1), **fields)
    with pytest.raises(ValueError, match="target coordinates must lie within"):
        Workspace(**{**fields, "points": [[1e6, 0.0, 0.0]]}, pitch=3.0, shape=(1, 1, 1))


def _slabs(n: int, side: float, thick: float, gap: float) -> trimesh.Trimesh:
    """n stacked square slabs side x side x thick cm, gap cm apart (separate bodies)."""
    return union_mesh(*(box([0, 0, k * (thick + gap)], [side, side, k * (thick + gap) + thick])
                        for k in range(n)))  # fmt: skip


def test_column_tests_count_the_columns_of_each_triangles_box():
    # a 9 cm cube at pitch 3: 3 x 3 columns; its 4 horizontal triangles span all 9, its 8
    # walls are lines in xy on the grid's edges, between column centres: none
    mesh = box([0, 0, 0], [9, 9, 9])
    tests = column_tests(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(3), 3.0,
                         (3, 3, 3))  # fmt: skip
    assert tests == 4 * 9 + 8 * 0


def test_stacked_slabs_that_cost_minutes_to_voxelise_are_refused_at_once():
    # 25 stacked 15 m slabs in a 1.75 cm high stack: the grid (1500 x 1500 x 2 cells) is
    # under the cell cap, but every flat triangle spans 2.25 million columns: 225 million tests
    data = _stl(_slabs(25, 1500.0, 0.03, 0.04))
    assert len(data) < 16_000
    msg, dt = _timed_call(lambda: from_stl(data, 1.0))
    expected = ("mesh too costly to voxelise at pitch 1 cm: its triangles span 2.25e+08 grid "
                "columns in all, more than the limit of 5e+07")  # fmt: skip
    assert msg.startswith(expected), msg
    assert dt < 1.0
    # the 44 m slabs do not even pass the cell cap
    with pytest.raises(ValueError, match="grid too large"):
        from_stl(_stl(_slabs(25, 4400.0, 0.5, 1.0)), 1.0)


def test_margin_matches_reachability():
    from core.reachability import hybrid as reachability

    assert reachability.MARGIN <= GRID_MARGIN


def test_binary_stl_whose_header_says_solid_loads():
    cube = _stl(box([0, 0, 0], [9, 9, 9]))
    solid = b"solid exported by a CAD program".ljust(80, b" ") + cube[80:]
    ref = from_stl(cube, 3.0)
    for data in (solid, solid + b"\n", solid + b"\0" * 10):
        np.testing.assert_array_equal(from_stl(data, 3.0).points, ref.points)
    with pytest.raises(ValueError, match=r"read as binary, its header counts 12 triangles "
                                         r"\(684 bytes\) but the file has 600 bytes"):  # fmt: skip
        from_stl(cube[:600])


# ----------------------------------------------------------------------------- placement


def _builtin(name: str):
    """(the built-in STL's workspace, its mesh with the file's float32-exact vertices)."""
    path = DATA / f"{name}.stl"
    return from_stl(path), trimesh.load(path, process=True)


def _same_targets(a: Workspace, b: Workspace, tol: float) -> None:
    np.testing.assert_array_equal(a.index, b.index)
    assert a.shape == b.shape
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=tol)


# Today's targets of the built-in STLs (sha256 of points, index and origin before the
# placement and the other formats existed): the STL path must not move a bit.
BUILTIN_DIGESTS = {
    ("mobile_platform", 3.0): (1758, "197bf1d52c78fe21"),
    ("mobile_platform", 1.5): (13996, "57d42df3187afcbc"),
    ("deep_sea_mining", 3.0): (789, "2264cdf05ca27216"),
    ("deep_sea_mining", 1.5): (7300, "368cb52c6a95d4dc"),
}


@pytest.mark.parametrize(("name", "pitch"), list(BUILTIN_DIGESTS))
def test_builtin_stl_targets_are_bit_identical_to_before(name, pitch):
    import hashlib

    for ws in (from_stl(DATA / f"{name}.stl", pitch),
               from_file(DATA / f"{name}.stl", pitch, Placement(units="cm"))):  # fmt: skip
        raw = ws.points.tobytes() + ws.index.tobytes() + ws.origin.tobytes()
        assert (ws.n_targets, hashlib.sha256(raw).hexdigest()[:16]) == BUILTIN_DIGESTS[name, pitch]


def test_euler_angles_are_intrinsic_xyz_as_scipy_has_them():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    for angles in rng.uniform(-360, 360, (20, 3)):
        ref = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()
        np.testing.assert_allclose(euler_xyz(angles), ref, atol=1e-15)
    # about x, then the new y, then the newest z: the same as R = Rx Ry Rz
    rx = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    ry = Rotation.from_euler("y", 40, degrees=True).as_matrix()
    rz = Rotation.from_euler("z", 50, degrees=True).as_matrix()
    np.testing.assert_allclose(euler_xyz([30, 40, 50]), rx @ ry @ rz, atol=1e-15)


def test_quarter_turns_are_exact():
    # Y-up to Z-up: +90 about x takes y to z, exactly
    assert euler_xyz([90, 0, 0]) == ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    assert euler_xyz([0, 0, -270]) == euler_xyz([0, 0, 90])
    r = np.array(euler_xyz([180, 90, -90]))
    assert set(np.unique(np.abs(r))) <= {0.0, 1.0}
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(r, Rotation.from_euler("XYZ", [180, 90, -90], degrees=True)
                               .as_matrix(), atol=1e-15)  # fmt: skip


def test_placement_scales_then_rotates_then_translates():
    p = Placement.from_euler([0, 0, 90], units="mm", scale=2.0, translation=(1, 2, 3))
    # (10, 0, 0) mm -> 1 cm -> x2 = 2 cm -> turned to (0, 2, 0) -> moved to (1, 4, 3)
    np.testing.assert_array_equal(p.apply([[10.0, 0.0, 0.0]]), [[1.0, 4.0, 3.0]])
    np.testing.assert_allclose(Placement(units="in").apply([[1.0, 2.0, -3.0]]),
                               [[2.54, 5.08, -7.62]], rtol=1e-15)  # fmt: skip
    assert Placement().is_identity and Placement(units="cm").is_identity
    assert not Placement(units="m").is_identity
    assert Placement(units="m").apply([[0.25, 0.0, 0.0]]).tolist() == [[25.0, 0.0, 0.0]]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"units": "km"}, "units must be one of mm, cm, m, in"),
        ({"scale": 0.0}, r"scale must lie in \[1e-06, 1e\+06\]"),
        ({"scale": float("nan")}, "scale must be finite"),
        ({"rotation": ((1, 0, 0), (0, 1, 0), (0, 0, -1))}, "this one is a reflection"),
        ({"rotation": ((1, 0.1, 0), (0, 1, 0), (0, 0, 1))}, "columns must be orthonormal"),
        ({"rotation": ((1, 0, 0), (0, 1, 0))}, "rotation must be a 3x3 matrix"),
        ({"translation": (0, 0, 2e4)}, r"translation must lie within \+-10000 cm"),
        ({"translation": (0, float("inf"), 0)}, "translation must be 3 finite numbers"),
    ],
)
def test_bad_placements_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Placement(**kwargs)


def test_a_rotation_matrix_printed_to_six_digits_is_accepted():
    c = round(np.cos(np.pi / 4), 6)
    p = Placement(rotation=((c, -c, 0.0), (c, c, 0.0), (0.0, 0.0, 1.0)))
    assert p.rotation[0][0] == 0.707107
    with pytest.raises(ValueError, match="Euler angles must lie within"):
        Placement.from_euler([0, 0, 361])


@pytest.mark.parametrize("name", ["mobile_platform", "deep_sea_mining"])
@pytest.mark.parametrize("units", ["mm", "m", "in"])
def test_a_mesh_in_other_units_gives_the_cm_targets(name, units):
    ref, mesh = _builtin(name)
    data = obj_text(mesh.vertices / UNITS[units], mesh.faces)  # the same part in `units`
    ws = from_file(data, 3.0, Placement(units=units))
    _same_targets(ws, ref, 1e-9)
    assert ws.volume == pytest.approx(ref.volume, rel=1e-12)
    assert ws.bodies == ref.bodies


@pytest.mark.parametrize("form", ["matrix", "euler"])
def test_a_moved_copy_with_the_inverse_pose_gives_the_same_targets(form):
    ref, mesh = _builtin("mobile_platform")
    angles, t = (30.0, -45.0, 120.0), np.array([12.5, -40.0, 7.25])
    r = np.array(euler_xyz(angles))
    if form == "matrix":
        moved = mesh.vertices @ r.T + t  # the file: the part turned by r, then moved by t
        pose = Placement(rotation=tuple(map(tuple, r.T)), translation=tuple(-r.T @ t))
    else:
        moved = (mesh.vertices - t) @ r  # the file: r^-1 (x - t); r then t puts it back
        pose = Placement.from_euler(angles, translation=t)
    ws = from_file(obj_text(moved, mesh.faces), 3.0, pose)
    _same_targets(ws, ref, 1e-9)


def test_every_format_gives_the_stl_targets():
    ref, mesh = _builtin("mobile_platform")
    for fmt, data in copies(mesh).items():
        assert detect_format(data) == fmt
        ws = from_file(data)
        _same_targets(ws, ref, 0.0)  # the files hold the STL's float32 numbers exactly
        assert ws.source == "bytes" and ws.volume == ref.volume
    # STEP: cascadio meshes the faceted solid and hands it over in float32 metres
    for units, scale in (("mm", 10.0), ("cm", 1.0), ("m", 0.01)):
        part = trimesh.Trimesh(mesh.vertices * scale, mesh.faces, process=False)
        data = step_text(part, units).encode()
        assert detect_format(data) == "step"
        _same_targets(from_file(data), ref, 1e-5)


def test_several_bodies_in_one_file_stay_allowed():
    ref, mesh = _builtin("deep_sea_mining")
    floor, collector = mesh.split(only_watertight=True)
    scene = trimesh.Scene([floor, collector])
    for data in (scene.export(file_type="glb"), scene.export(file_type="obj").encode()):
        ws = from_file(data)
        assert ws.bodies == 2
        _same_targets(ws, ref, 0.0)
    # STEP's float32 metres move its vertices by up to 6e-7 cm: the many centres that lie
    # exactly on these cylinders' faces may then fall on either side (3 of 789 here)
    ws = from_file(step_text(mesh, "cm").encode())
    assert ws.bodies == 2 and abs(ws.n_targets - ref.n_targets) <= 5
    # a node transform of the glTF scene graph moves its mesh
    moved = trimesh.Scene()
    moved.add_geometry(mesh, transform=trimesh.transformations.translation_matrix([0, 0, 100]))
    got = from_file(moved.export(file_type="glb"))
    np.testing.assert_array_equal(got.points, ref.points + np.array([0.0, 0.0, 100.0]))


def test_the_content_tells_the_format_before_the_name(tmp_path):
    ref, mesh = _builtin("mobile_platform")
    ply = copies(mesh)["ply"]
    wrong = tmp_path / "part.stl"  # a PLY with an STL's name
    wrong.write_bytes(ply)
    assert detect_format(ply, "part.stl") == "ply"
    _same_targets(from_file(wrong), ref, 0.0)
    assert from_file(wrong).source == str(wrong)
    # a binary STL whose header says "solid" is binary: its size is exact
    solid = b"solid part".ljust(80, b" ") + geometry.stl_bytes(mesh)[80:]
    assert detect_format(solid) == "stl"
    _same_targets(from_file(solid), ref, 0.0)
    # content that tells nothing: the name decides, and its reader names the problem
    assert detect_format(b"\x00\x01garbage", "part.obj") == "obj"
    with pytest.raises(ValueError, match="not an STL file"):
        from_file(b"\x00\x01garbage", name="part.stl")
    with pytest.raises(ValueError, match="unrecognised file format: the content is none of"):
        from_file(b"\x00\x01garbage", name="part.dwg")


def _corrupt(fmt: str) -> bytes:
    return corrupt(fmt, _builtin("mobile_platform")[1])


@pytest.mark.parametrize(("fmt", "message"), list(CORRUPT_MESSAGES.items()))
def test_a_corrupt_file_of_each_format_names_the_problem(fmt, message):
    with pytest.raises(ValueError, match=message):
        from_file(_corrupt(fmt), name=f"part.{fmt}")


def test_a_step_file_that_is_not_a_solid_is_refused():
    _, mesh = _builtin("mobile_platform")
    surface = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)  # one face gone
    for closed in (True, False):
        with pytest.raises(ValueError, match=r"mesh is not watertight.*\(a STEP part must be a "
                                             r"closed solid, not a surface\)"):  # fmt: skip
            from_file(step_text(surface, "mm", closed=closed).encode())
    header = step_text(mesh, "mm").split("DATA;")[0]
    points_only = header + "DATA;\n#1=CARTESIAN_POINT('',(0.,0.,0.));\nENDSEC;\nEND-ISO-10303-21;\n"
    with pytest.raises(ValueError, match="not a valid STEP file: OpenCASCADE could not read"):
        from_file(points_only.encode())
    with pytest.raises(ValueError, match="a STEP file states its own length unit"):
        from_file(step_text(mesh, "mm").encode(), placement=Placement(units="mm"))


@pytest.mark.parametrize(
    "text",
    [
        b"1.5,2,3\n-4,5e1,6\n",
        b"x,y,z\n1.5,2,3\n-4,50,6\n",
        b"\xef\xbb\xbfZ, X, Y\r\n3, 1.5, 2\r\n6, -4, 50\r\n",  # a BOM, another order, CRLF
        b"# two targets\n\nx,y,z\n1.5,2,3\n\n# the second\n-4,50,6\n",
    ],
)
def test_csv_point_files_with_and_without_a_header(text):
    ws = from_file(text, 3.0, name="targets.csv")
    assert ws.kind == "points" and ws.source == "targets.csv"
    np.testing.assert_array_equal(ws.points, [[1.5, 2.0, 3.0], [-4.0, 50.0, 6.0]])
    placed = from_file(text, 3.0, Placement.from_euler([0, 0, 90], units="mm",
                                                        translation=(1, 0, 0)))  # fmt: skip
    np.testing.assert_allclose(placed.points, [[0.8, 0.15, 0.3], [-4.0, -0.4, 0.6]], atol=1e-15)


@pytest.mark.parametrize(
    "text",
    [
        b"1.5,2,3,0,0,2\n-4,50,6,3,4,0\n",
        b"nz,x,ny,y,nx,z\n2,1.5,0,2,0,3\n0,-4,4,50,3,6\n",  # any order, with a header
    ],
)
def test_csv_point_files_may_give_each_point_a_direction(text):
    geometry = read_file(text, name="targets.csv")
    np.testing.assert_array_equal(geometry.vertices, [[1.5, 2, 3], [-4, 50, 6]])
    np.testing.assert_array_equal(geometry.directions, [[0, 0, 1], [0.6, 0.8, 0]])
    # placed: the points move, the directions turn with them (and only turn)
    turned = read_file(text, Placement.from_euler([0, 0, 90], units="mm", translation=(1, 0, 0)),
                       name="targets.csv")  # fmt: skip
    np.testing.assert_allclose(turned.vertices, [[0.8, 0.15, 0.3], [-4.0, -0.4, 0.6]], atol=1e-15)
    np.testing.assert_array_equal(turned.directions, [[0, 0, 1], [-0.8, 0.6, 0]])
    assert read_file(b"1,2,3\n", name="t.csv").directions is None
    ws = from_geometry(geometry, 3.0)
    np.testing.assert_array_equal(ws.points, geometry.vertices)  # in the file's order


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"1,2,3,0,0,0\n", "the direction of point 1 \\(nx, ny, nz\\) must be a non-zero"),
        (b"1,2,3,0,0,1\n4,5,6,0,0,0\n", "the direction of point 2"),
        (b"1,2,3,0,0,nan\n", "the directions nx, ny, nz must be finite"),
        (b"x,y,z,nx\n1,2,3,1\n", "optionally a direction nx, ny, nz"),
        (b"1,2,3,0,0,1\n4,5,6\n", "CSV point file, line 2: 3 values, expected 6"),
        (b"1,2,3,4,5\n", "line 1: 5 values, expected 3 \\(x, y, z\\) or 6 \\(x, y, z, nx"),
    ],
)
def test_bad_point_directions(text, message):
    with pytest.raises(ValueError, match=message):
        read_file(text, name="targets.csv")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"x,y,w\n1,2,3\n", "the header must name the columns x, y and z, each once"),
        (b"x,y,z,z\n1,2,3,4\n", "the header must name the columns x, y and z, each once"),
        (b"1,2,3\n4,5,six\n", "CSV point file, line 2: 'six' is not a number"),
        (b"1,2,3,4\n", "CSV point file, line 1: 4 values, expected 3"),
        (b"x,y,z\n", "the CSV point file holds no points"),
        (b"1,2,nan\n", "points must be finite"),
        ("1,2,3\n".encode("utf-16"), "not a valid CSV point file: not UTF-8 text"),
    ],
)
def test_bad_csv_point_files(text, message):
    with pytest.raises(ValueError, match=message):
        from_file(text, name="targets.csv")


def test_load_mesh_places_and_checks_a_solid(tmp_path):
    _, mesh = _builtin("mobile_platform")
    path = tmp_path / "frustum.obj"
    path.write_bytes(obj_text(mesh.vertices * 10, mesh.faces))
    solid = load_mesh(path, Placement(units="mm", translation=(0, 0, 100)))
    np.testing.assert_allclose(solid.bounds, mesh.bounds + np.array([0, 0, 100]), atol=1e-12)
    assert solid.is_watertight
    with pytest.raises(ValueError, match="holds points, not a mesh"):
        load_mesh(b"1,2,3\n")
    with pytest.raises(ValueError, match="mesh is not watertight"):
        load_mesh(obj_text(mesh.vertices, mesh.faces[1:]))
    with pytest.raises(ValueError, match="cannot read OBJ file"):
        load_mesh(tmp_path / "missing.obj")


def test_sizes_that_hint_at_the_wrong_units():
    box_mm = obj_text(box([0, 0, 0], [2030, 3050, 130]).vertices,
                      box([0, 0, 0], [2030, 3050, 130]).faces)  # fmt: skip
    with pytest.raises(ValueError, match=r"the part spans 2030 x 3050 x 130 cm, over 10 m "
                                         r"read in cm: .* set units: mm \(it then spans 203 x "
                                         r"305 x 13 cm\)"):  # fmt: skip
        from_file(box_mm, 3.0)
    assert from_file(box_mm, 3.0, Placement(units="mm")).n_targets == 68 * 102 * 4
    assert units_hint([0.3, 0.2, 0.1], "cm") == (
        "; the part spans 0.3 x 0.2 x 0.1 cm, under 1 cm read in cm: if its numbers are in "
        "other units, set units: m (it then spans 30 x 20 x 10 cm)"
    )
    assert units_hint([0.5, 0.1, 0.1], "cm").endswith(
        "set units: m (it then spans 50 x 10 x 10 cm) or units: in (it then spans 1.27 x "
        "0.254 x 0.254 cm)"
    )
    assert units_hint([30, 20, 10], "cm") == ""
    assert units_hint([3e3, 1, 1], None).endswith("check the units of its file")
    assert "STEP file states" in units_hint([3e3, 1, 1], "m", "step")


@pytest.mark.parametrize(("entity", "unit"), [
    (b"#9=( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) );", "mm"),
    (b"#9=(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT($,.METRE.));", "m"),
    (b"#9=( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.CENTI.,.METRE.) );", "cm"),
    (b"#9=( CONVERSION_BASED_UNIT('INCH',#10) LENGTH_UNIT() NAMED_UNIT(#11) );\n"
     b"#10=LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#12);", "in"),
    (b"#9=( CONVERSION_BASED_UNIT('FOOT',#10) LENGTH_UNIT() NAMED_UNIT(#11) );", None),
    (b"#9=( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );", None),
])  # fmt: skip
def test_a_step_files_stated_length_unit(entity, unit):
    from core.workspace.formats import step_length_unit

    angle = b"#8=( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );\n"
    assert step_length_unit(b"ISO-10303-21;\nDATA;\n" + angle + entity + b"\nENDSEC;") == unit


def test_a_step_part_says_the_unit_its_file_states():
    """A STEP file's numbers reach the engine in metres (its reader converts them); the
    summary says which unit the file itself states, not only "m"."""
    import trimesh
    from cad_files import step_text

    from core.problem import summary
    from core.workspace import from_geometry, read_file

    text = step_text(trimesh.creation.box(extents=(100, 100, 100)), units="mm").encode()
    geometry = read_file(text, name="part.step")
    info = summary(from_geometry(geometry, 3.0), geometry)
    assert (info["format"], info["units"], info["stated_units"]) == ("step", "m", "mm")
    assert info["extent"] == pytest.approx([10.0, 10.0, 10.0])


def test_a_views_mesh_is_the_placed_one_or_its_hull_beyond_the_limit():
    """place_file's mesh for a view: the placed triangles up to the limit, then the convex
    hull's (an outline with fewer), and none when even the hull has more."""
    from core.problem.preview import view_mesh
    from core.workspace import Placement, read_file

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)  # 1280 triangles
    data = sphere.export(file_type="stl")
    geometry = read_file(data, Placement(translation=(0.0, 0.0, 50.0)), name="ball.stl")
    full = view_mesh(geometry, 2000)
    assert full is not None and len(full["faces"]) == 1280
    np.testing.assert_allclose(np.min(full["vertices"], axis=0), [-10, -10, 40], atol=1e-6)
    # a convex part's hull has every one of its faces: over the cap, nothing to draw
    assert view_mesh(geometry, 1000) is None
    # two boxes apart (24 triangles) over a cap of 20: their hull's 12, spanning both
    cube = trimesh.creation.box(extents=(4, 4, 4))
    pair = trimesh.util.concatenate([cube, cube.copy().apply_translation((10.0, 0.0, 0.0))])
    two = read_file(pair.export(file_type="stl"), Placement(), name="pair.stl")
    assert len(two.faces) == 24
    outline = view_mesh(two, 20)
    assert outline is not None and len(outline["faces"]) == 12
    np.testing.assert_allclose(np.max(outline["vertices"], axis=0), [12, 2, 2], atol=1e-9)
