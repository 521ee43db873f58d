"""`crdesign workspace`: a workspace placed in the robot frame, its summary, hints in words
and a picture with the robot's base, before any run."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _refused(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _numbers(text: str | None, n: int, option: str) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise ValueError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return values


# the placement options of `crdesign workspace`, by the placement field each sets
OPTIONS = {
    "units": "--units",
    "scale": "--scale",
    "rotation": "--rotate or --rotation-matrix",
    "translation": "--translate",
    "spacing": "--surface-spacing",
    "normal": "--surface-normal",
    "max_angle": "--surface-max-angle",
}


def _placement(args: argparse.Namespace):
    """The Placement the options give, validated as a problem file's placement block."""
    from core.spec import PlacementSpec

    if args.rotate is not None and args.rotation_matrix is not None:
        raise ValueError("give --rotate (Euler angles) or --rotation-matrix, not both")
    matrix = _numbers(args.rotation_matrix, 9, "--rotation-matrix")
    block: dict[str, Any] = {
        "units": args.units,
        "scale": args.scale,
        "rotation": _numbers(args.rotate, 3, "--rotate")
        or (None if matrix is None else [matrix[0:3], matrix[3:6], matrix[6:9]]),
        "translation": _numbers(args.translate, 3, "--translate"),
    }
    return PlacementSpec.model_validate(
        {k: v for k, v in block.items() if v is not None}
    ).placement()


def _surface(args: argparse.Namespace, geometry: Any, pitch: float) -> tuple[Any, Any]:
    """(the surface targets the --surface-* options ask for, validated as a problem file's
    workspace.surface block, their outward normals)."""
    from core.spec import SurfaceSpec
    from core.workspace import from_surface

    faces = None
    if args.surface_normal is not None or args.surface_max_angle is not None:
        faces = {
            "normal": _numbers(args.surface_normal, 3, "--surface-normal"),
            "max_angle": args.surface_max_angle,
        }
    block = SurfaceSpec.model_validate({"spacing": args.surface_spacing, "faces": faces})
    f = block.faces
    return from_surface(
        geometry,
        float(block.spacing),
        pitch=pitch,
        normal=None if f is None or f.normal is None else f.normal,
        max_angle=None if f is None else f.max_angle,
    )


def cmd_workspace(args: argparse.Namespace) -> int:
    """Preview a workspace in the robot frame: a mesh or point file with a placement, or the
    workspace of a problem (a built-in name or a problem file) with its robot."""
    from pathlib import Path

    import numpy as np
    from pydantic import ValidationError

    from core.problem import builtins as problems
    from core.problem import summary
    from core.run.report import plot_workspace
    from core.spec import format_validation_error, spec_from_arg
    from core.workspace import (
        DEFAULT_PITCH,
        DEFAULT_UNITS,
        STEP_UNITS,
        detect_format,
        from_geometry,
        read_file,
    )

    source = Path(args.file)
    is_problem = args.file in problems.NAMES or source.suffix.lower() in (".yaml", ".yml", ".json")
    placing = [
        o
        for o in (
            "units",
            "scale",
            "rotate",
            "rotation_matrix",
            "translate",
            "pitch",
            "surface_spacing",
            "surface_normal",
            "surface_max_angle",
        )
        if getattr(args, o) is not None
    ]
    try:
        robot = (
            spec_from_arg(args.robot).to_problem(check_reach=False).robot if args.robot else None
        )
        if is_problem:
            if placing:
                raise ValueError(
                    "the placement and pitch of a problem's workspace are in its problem "
                    "file; --units, --scale, --rotate, --translate, --pitch and --surface-* "
                    "are for a mesh or point file"
                )
            spec = spec_from_arg(args.file)
            problem = spec.to_problem(check_reach=False)
            ws, robot = problem.workspace, robot or problem.robot
            approach = problem.constraints.approach if problem.constraints else None
            arrows = None if approach is None else approach.directions
            arrows_label = "approach directions"
            epsilon, alpha, geometry = problem.epsilon, problem.alpha, None
            wspec = spec.workspace
            placement = None if wspec.kind == "id" else wspec.placement()
            units = None if placement is None else placement.units or DEFAULT_UNITS
            fmt = "stl" if wspec.kind == "builtin" and ws.kind == "mesh" else None
            path = wspec.file_path(spec.base_dir)
            if path is not None:
                fmt = detect_format(path.read_bytes(), path.name)
                units = STEP_UNITS if fmt == "step" else units
        else:
            placement = _placement(args)
            geometry = read_file(source, placement)
            pitch = DEFAULT_PITCH if args.pitch is None else args.pitch
            arrows, arrows_label = None, "outward normals"
            if args.surface_spacing is not None:
                ws, arrows = _surface(args, geometry, pitch)
            elif args.surface_normal is not None or args.surface_max_angle is not None:
                raise ValueError("--surface-normal and --surface-max-angle need --surface-spacing")
            else:
                ws = from_geometry(geometry, pitch)
            fmt = units = None
            epsilon, alpha = 1.0, None
    except ValidationError as exc:
        return _refused(format_validation_error(exc, OPTIONS))
    except (ValueError, OSError) as exc:
        return _refused(str(exc))
    info = summary(
        ws,
        geometry,
        fmt=fmt,
        units=units,
        placement=placement,
        robot=robot,
        epsilon=epsilon,
        alpha=alpha,
    )
    if is_problem and spec.workspace.surface is not None:
        info["surface_spacing"] = float(spec.workspace.surface.spacing)
    elif not is_problem and args.surface_spacing is not None:
        info["surface_spacing"] = float(args.surface_spacing)
    out = Path(args.out or f"{source.stem}-workspace.png")
    base = info["base"]
    plot_workspace(
        ws.points,
        out,
        kind=ws.kind,
        title=f"{source.name}: {ws.n_targets} targets, "
        + (
            f"pitch {ws.pitch:g} cm"
            if info.get("surface_spacing") is None
            else f"on the surface, spacing {info['surface_spacing']:g} cm"
        )
        + ", robot frame",
        base=None if base is None else np.array(base["position"]),
        tangent=np.array([0.0, 0.0, 1.0] if base is None else base["tangent"]),
        arrows=arrows,
        arrows_label=arrows_label,
    )
    info["png"] = str(out)
    if args.json:
        print(json.dumps(info))
        return 0
    _print_summary(info)
    return 0


def _print_summary(info: dict[str, Any]) -> None:
    def vec(v: list[float]) -> str:
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    lo, hi = info["bounds"]
    fmt = f"{info['format'].upper()}, " if info["format"] else ""
    units = f"units {info['units']}, " if info["units"] else ""
    if info.get("stated_units"):
        units = f"units {info['stated_units']} (stated by the file), "
    print(f"workspace  {info['source']} ({fmt}{units}{info['kind']})")
    p = info["placement"]
    if p is not None:
        rows = ", ".join("[" + ", ".join(f"{v:.6g}" for v in row) + "]" for row in p["rotation"])
        rot = "none" if p["rotation"] == [[1, 0, 0], [0, 1, 0], [0, 0, 1]] else f"[{rows}]"
        print(
            f"placement  scale {p['scale']:g}, rotation {rot}, translation "
            f"{vec(p['translation'])} cm"
        )
    if info.get("surface_spacing") is not None:
        print(
            f"targets    {info['n_targets']} on the surface, spacing "
            f"{info['surface_spacing']:g} cm, each with its outward normal"
        )
    else:
        print(f"targets    {info['n_targets']} at pitch {info['pitch']:g} cm")
    extent = " x ".join(f"{e:.4g}" for e in info["extent"])
    print(f"bounds     {vec(lo)} to {vec(hi)} cm (extent {extent} cm)")
    if info["kind"] == "mesh":
        print(f"bodies     {info['bodies']}")
        print(f"volume     {info['volume']:.6g} cm^3")
    base = info["base"]
    if base is None:
        print(
            "base       (0, 0, 0), tangent (0, 0, 1): the default pose (--robot PROBLEM "
            "gives a robot's)"
        )
    else:
        print(
            f"base       {vec(base['position'])}, tangent {vec(base['tangent'])}; longest "
            f"reach {base['longest_reach']:.4g} cm, nearest target "
            f"{base['nearest_target']:.4g} cm"
        )
    for w in info["warnings"]:
        print(f"warning: {w}")
    print(f"preview written to {info['png']}")


def add_workspace_command(sub) -> None:
    """The parser of `crdesign workspace` (the in-process commands' add_commands calls it)."""
    from core.workspace.filetypes import mesh_names

    w = sub.add_parser(
        "workspace",
        help="preview a workspace in the robot frame: targets, bounds, hints and a PNG",
        description=f"Place a mesh ({mesh_names()}) or CSV point file in the "
        "robot frame (scale by the units and scale, then rotate, then translate), voxelise "
        "it, print its summary and hints, and draw its targets with the robot's base pose. "
        "FILE may also be a built-in problem or a problem file: its workspace and robot.",
    )
    w.add_argument("file", help="mesh or point file, or a built-in problem or problem file")
    w.add_argument("--units", help="unit of the file's numbers: mm, cm, m or in (default cm)")
    w.add_argument("--scale", type=float, help="extra factor after the units (default 1)")
    w.add_argument("--rotate", help="intrinsic XYZ Euler angles in degrees, e.g. 90,0,0")
    w.add_argument("--rotation-matrix", help="a 3x3 rotation matrix, 9 numbers row by row")
    w.add_argument("--translate", help="translation after the rotation, cm, e.g. 40,0,10")
    w.add_argument("--pitch", type=float, help="voxel edge, cm (default 3)")
    w.add_argument(
        "--surface-spacing",
        type=float,
        help="targets on the mesh's surface about this far apart, cm (each with its face's "
        "outward normal), instead of voxel centres inside it",
    )
    w.add_argument(
        "--surface-normal",
        help="with --surface-spacing: only faces whose outward normal lies within "
        "--surface-max-angle of this direction, e.g. 0,0,1",
    )
    w.add_argument(
        "--surface-max-angle", type=float, help="half-angle of that cone of normals, degrees"
    )
    w.add_argument(
        "--robot",
        help="a built-in problem or problem file whose robot's base "
        "pose and reach to show (default: the base at the origin along +z)",
    )
    w.add_argument("--out", help="PNG to write (default FILE-STEM-workspace.png)")
    w.add_argument("--json", action="store_true", help="print the summary as JSON")
    w.set_defaults(func=cmd_workspace)
