"""crdesign export: the best design of a run as a CAD model (core.handoff.export)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from core.handoff.export import Design, export_run, segments, tube_mesh
from core.kinematics import centerline, forward_from
from core.spec import load_spec
from core.workspace import load_mesh

CRDESIGN = Path(sys.executable).with_name("crdesign")
DATA = Path(__file__).resolve().parents[2] / "core" / "problem" / "builtins" / "data"
# STEP bounding boxes: cascadio's tessellation of the exact tube keeps its vertices on the
# surface but may cut a curved extreme by a chord; measured 5e-4 of the radius
BBOX_TOL = 0.01  # of the radius
MESH_VOLUME_TOL = 0.005  # 64-gon section (-0.16 %) and 3 degree arc steps


def crdesign(*args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([CRDESIGN, *args], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def bracket_run(tmp_path_factory) -> tuple[Path, str]:
    """A short run on the bracket example (a CAD part in mm, turned and moved by its
    placement block): its folder and crdesign optimize's stderr."""
    out = tmp_path_factory.mktemp("bracket") / "run"
    args = ["--population", "8", "--generations", "2", "--workers", "1", "--quiet"]
    proc = crdesign("optimize", str(DATA / "bracket.yaml"), *args, "--out", str(out))
    return out, proc.stderr


def tube_bounds(lengths, kap, th, frame0, radius: float) -> np.ndarray:
    """The tube's bounding box from a dense walk of core.kinematics.centerline: every point
    p with tangent t spans p +- radius sqrt(1 - t^2) along each axis (its section disc)."""
    cl = centerline(lengths=lengths, kappa=kap, theta=th, base_position=frame0[0],
                    base_tangent=frame0[1], base_normal=frame0[2],
                    samples_per_arc=4000)  # fmt: skip
    p = cl.points
    keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-12]
    p = p[keep]
    t = np.gradient(p, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    g = radius * np.sqrt(np.clip(1 - t * t, 0, 1))
    return np.stack([(p - g).min(axis=0), (p + g).max(axis=0)])


def test_the_run_reports_sizing_and_poses(bracket_run):
    out, err = bracket_run
    assert "motor sizing" in err and "joint 3" in err
    res = json.loads((out / "result.json").read_text())
    best = res["best"]
    n = res["problem"]["workspace"]["n_targets"]
    lines = (out / "poses.csv").read_text().splitlines()
    assert len(lines) == n + 1 and lines[0].startswith("id,x,y,z,reached,kappa_1")
    assert len(best["poses"]["rows"]) == n
    sizing = best["motor_sizing"]
    assert set(sizing) >= {"worst_case", "certified", "rating"}
    assert all(a <= b for a, b in zip(sizing["rating"], sizing["worst_case"], strict=True))
    assert res["problem"]["placement"]["translation"] == [60.0, 5.0, -9.0]


def test_the_centre_line_pieces_end_at_the_forward_kinematics_tip(bracket_run):
    d = Design.from_run(bracket_run[0])
    for kap, th in list(d.poses.values())[:20]:
        tip = forward_from(d.lengths, kap[None], th[None], d.frame0)[0]
        assert np.abs(segments(d.lengths, kap, th, d.frame0)[-1].end - tip).max() < 1e-9


def test_step_bounding_box_is_the_centre_line_grown_by_the_radius(bracket_run, tmp_path):
    """The STEP file, read back by the project's own STEP reader (cascadio), spans the
    centre line's bounding box grown by the tube radius (a flat end by r sqrt(1 - t_e^2)).
    Exported in cm with no placement undone, so the box is in the robot frame."""
    run, _ = bracket_run
    res = json.loads((run / "result.json").read_text())
    res["problem"]["placement"] = None
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "result.json").write_text(json.dumps(res))
    d = Design.from_run(plain)
    target = min(d.poses)
    files = export_run(plain, "step", "cm", 1.5, ("home", str(target)))
    for f, (kap, th) in zip(files, [d.configuration("home"), d.poses[target]], strict=True):
        got = load_mesh(f["path"]).bounds
        want = tube_bounds(d.lengths, kap, th, d.frame0, 0.75)
        assert np.abs(got - want).max() <= BBOX_TOL * 0.75, (got, want)
        assert np.abs(np.array(f["bounds"]) - want).max() <= 1e-6
    # straight along the base tangent (+y): no growth at the flat ends, r across
    home = np.array(files[0]["bounds"])
    assert home[:, 1] == pytest.approx([0.0, d.lengths.sum()], abs=1e-9)
    assert home[:, 0] == pytest.approx([-0.75, 0.75], abs=1e-9)


def test_step_solid_has_the_exact_tube_volume(bracket_run):
    from core.handoff.export import tube_solid

    d = Design.from_run(bracket_run[0])
    kap, th = d.poses[max(d.poses)]
    solid = tube_solid(segments(d.lengths, kap, th, d.frame0), 0.5)
    assert solid.is_valid
    # Pappus: a disc swept along a curve without self-overlap encloses pi r^2 L
    assert solid.volume == pytest.approx(np.pi * 0.25 * d.lengths.sum(), rel=1e-9)


@pytest.mark.parametrize("fmt", ["stl", "obj", "glb"])
def test_mesh_is_watertight_with_the_tube_volume(bracket_run, tmp_path, fmt):
    d = Design.from_run(bracket_run[0])
    target = sorted(d.poses)[len(d.poses) // 2]
    (f,) = export_run(bracket_run[0], fmt, "mm", 2.0, (str(target),), tmp_path)
    mesh = trimesh.load(f["path"], force="mesh")
    assert mesh.is_watertight and mesh.is_winding_consistent
    r_mm, l_mm = 10.0, 10.0 * d.lengths.sum()  # 2 cm across, in mm
    assert f["length"] == pytest.approx(l_mm, rel=1e-12)
    assert mesh.volume == pytest.approx(np.pi * r_mm**2 * l_mm, rel=MESH_VOLUME_TOL)


def test_export_undoes_the_placement_into_the_parts_frame(bracket_run, tmp_path):
    """bracket.yaml puts the part (mm) in the robot frame by Rz(90 deg) then (60, 5, -9) cm;
    undone, the robot's base (the origin) sits at Rz(-90) (-600, -50, 90) = (-50, 600, 90)
    mm of the part's file, and a reached pose ends at its target inside the part."""
    run, _ = bracket_run
    d = Design.from_run(run)
    target = min(d.poses)
    files = export_run(run, "stl", "mm", None, ("home", str(target)), tmp_path)
    assert files[0]["diameter"] == pytest.approx(10 * 8.3 / 5)  # r_min 8.3 cm / 5, in mm
    home = trimesh.load(files[0]["path"], force="mesh")
    assert np.linalg.norm(home.vertices - [-50.0, 600.0, 90.0], axis=1).min() < 1e-9
    part = trimesh.load(DATA / "bracket_mm.stl", force="mesh")
    res = json.loads((run / "result.json").read_text())
    row = res["best"]["poses"]["rows"][target]
    x, y, z = row[1:4]  # the target, robot frame cm, and its point in the part's frame, mm
    in_part = np.array([y - 5.0, -(x - 60.0), z + 9.0]) * 10.0
    # the project's own placement (file -> robot frame) maps it back onto the target
    placement = load_spec(DATA / "bracket.yaml").workspace.placement()
    assert placement.apply(in_part)[0] == pytest.approx([x, y, z], abs=1e-9)
    assert np.all((part.bounds[0] <= in_part) & (in_part <= part.bounds[1]))
    pose = trimesh.load(files[1]["path"], force="mesh")
    near = np.linalg.norm(pose.vertices - in_part, axis=1).min()
    assert near <= 10 * res["problem"]["epsilon"] + 1e-6  # the tip's end within eps


def test_export_refuses_an_unknown_pose_and_names_the_missing_extra(bracket_run, monkeypatch):
    with pytest.raises(ValueError, match="id of a reached target"):
        export_run(bracket_run[0], "stl", poses=("home", "99999"))
    monkeypatch.setitem(sys.modules, "build123d", None)
    with pytest.raises(RuntimeError, match=r"crdesign\[cad\]"):
        export_run(bracket_run[0], "step")


def test_export_command(bracket_run, tmp_path):
    run, _ = bracket_run
    proc = crdesign("export", str(run), "--format", "glb", "--units", "in", "--out",
                    str(tmp_path), "--json")  # fmt: skip
    (f,) = json.loads(proc.stdout)
    assert f["pose"] == "home" and f["units"] == "in" and Path(f["path"]).stat().st_size > 1000
    assert Path(f["path"]).name == "bracket-home.glb"


def test_tube_mesh_of_a_straight_piece_is_a_prism():
    from core.kinematics import base_frame

    f = base_frame((0, 0, 0), (0, 0, 1), (1, 0, 0))
    mesh = tube_mesh(segments([[0.0, 10.0, 0.0]], [0.0], [0.0], f), 1.0, sides=4)
    # a square of circumradius 1 (area 2) along 10 cm
    assert mesh.is_watertight and mesh.volume == pytest.approx(20.0, rel=1e-12)


def test_step_states_its_unit(bracket_run, tmp_path):
    """The same pose in mm and in inches reads back (cascadio converts by the unit the file
    states) to the same part, cm."""
    run, _ = bracket_run
    target = str(min(Design.from_run(run).poses))
    (mm,) = export_run(run, "step", "mm", 1.0, (target,), tmp_path / "mm")
    (inch,) = export_run(run, "step", "in", 1.0, (target,), tmp_path / "in")
    a, b = load_mesh(mm["path"]).bounds, load_mesh(inch["path"]).bounds
    assert np.abs(a - b).max() <= BBOX_TOL * 0.5
    assert np.array(mm["bounds"]) / 10 == pytest.approx(np.array(inch["bounds"]) * 2.54)
