"""The robot as CAD: a solid tube along a design's centre line, as STEP, STL, GLB or OBJ."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.kinematics import arc_terms, base_frame, check_lengths
from core.workspace import UNITS, Placement
from core.workspace.filetypes import words

from .formats import DEFAULT_FORMAT, DEFAULT_UNITS, FORMATS, HOME

# default tube diameter as a fraction of the shortest bend radius: a tube of radius r bent
# to radius R wrinkles its inside unless r << R, and a thinner model hides nothing
DIAMETER_OF_R_MIN = 0.2
MESH_SIDES = 64  # polygon of a mesh tube's section
MESH_ARC_STEP = math.radians(3.0)  # arc angle between two rings of a mesh tube
CAD_EXTRA = "cad"  # pyproject's optional extra that brings the STEP kernel


@dataclass(frozen=True)
class Segment:
    """One piece of a centre line: a line (mid None) or an exact circular arc through mid.

    start, end, mid : (3,) cm; t0, t1 : unit tangents at start and end; angle : the arc's
    bend angle, rad; rho : its radius, cm (1 / |kappa|; any angle, also past a full turn)."""

    start: np.ndarray
    end: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    mid: np.ndarray | None = None
    angle: float = 0.0
    rho: float = 0.0

    def centre(self) -> tuple[np.ndarray, np.ndarray]:
        """An arc's centre c and its unit inward normal n0 at the start: the arc is
        p(a) = c - rho cos(a) n0 + rho sin(a) t0, t(a) = sin(a) n0 + cos(a) t0, a in
        [0, angle]."""
        assert self.mid is not None
        d = self.mid - self.start
        n0 = d - np.dot(d, self.t0) * self.t0
        n0 = n0 / np.linalg.norm(n0)
        return self.start + self.rho * n0, n0


def segments(lengths, kappa, theta, frame0: np.ndarray) -> list[Segment]:
    """A configuration's centre line as lines (base and top parts, straight spines) and arcs
    (bent spines), the same walk as core.kinematics.centerline; zero-length parts are left
    out. lengths (m, 3) cm; kappa, theta (m,) 1/cm, rad."""
    lengths = check_lengths(lengths)
    r, t, u, w = (np.array(frame0[j], dtype=float) for j in range(4))
    out: list[Segment] = []

    def line(p: np.ndarray, d: np.ndarray, length: float) -> np.ndarray:
        q = p + length * d
        if length > 0:
            out.append(Segment(p, q, d, d))
        return q

    for i in range(lengths.shape[0]):
        lb, ls, lt = lengths[i]
        ct, st = math.cos(theta[i]), math.sin(theta[i])
        n = ct * u + st * w
        b = ct * w - st * u
        a = line(r, t, lb)
        c, s, sk, ck = arc_terms(float(kappa[i]), ls)
        e = a + sk * t + ck * n
        t2 = c * t + s * n
        phi = abs(float(kappa[i]) * ls)
        if ls > 0 and phi < 1e-9:
            out.append(Segment(a, e, t, t))
        elif ls > 0:
            _, _, skm, ckm = arc_terms(float(kappa[i]), 0.5 * ls)
            rho = 1.0 / abs(float(kappa[i]))
            out.append(Segment(a, e, t, t2, a + skm * t + ckm * n, phi, rho))
        r = line(e, t2, lt)
        u = c * n - s * t
        t = t2
        w = b
    return out


def to_file_frame(placement: Placement | None, units: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(R, t, k) with y = k R^T (x - t): robot-frame cm to the workspace file's frame in units.

    The placement put a file's geometry into the robot frame as x = R (f p) + t, f = cm per
    file unit times scale. Its inverse (rotation and translation undone, the scale divided
    out) brings the robot into the file's frame, so it sits where the workspace sits in the
    user's own CAD model; the numbers are then written in ``units``."""
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    p = placement or Placement()
    k = 1.0 / (p.scale * UNITS[units])
    return np.asarray(p.rotation, dtype=float), np.asarray(p.translation, dtype=float), k


def transform(segs: list[Segment], rt: tuple[np.ndarray, np.ndarray, float]) -> list[Segment]:
    """The segments moved by a similarity (R, t, k) from :func:`to_file_frame`."""
    rot, tr, k = rt

    def p(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else k * (rot.T @ (x - tr))

    return [
        Segment(p(s.start), p(s.end), rot.T @ s.t0, rot.T @ s.t1, p(s.mid), s.angle, k * s.rho)  # type: ignore[arg-type]
        for s in segs
    ]


def path_length(segs: list[Segment]) -> float:
    """Length of the centre line (exact arcs)."""
    return sum(
        float(np.linalg.norm(s.end - s.start)) if s.mid is None else s.rho * s.angle for s in segs
    )


def _samples(segs: list[Segment]) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents along the centre line: line ends, and arcs every
    MESH_ARC_STEP; the shared point of two pieces once."""
    pts: list[np.ndarray] = [segs[0].start]
    tan: list[np.ndarray] = [segs[0].t0]
    for s in segs:
        if s.mid is None:
            pts.append(s.end)
            tan.append(s.t1)
            continue
        c, n0 = s.centre()
        rho = s.rho
        steps = max(2, math.ceil(s.angle / MESH_ARC_STEP))
        for a in np.linspace(0.0, s.angle, steps + 1)[1:]:
            pts.append(c - rho * math.cos(a) * n0 + rho * math.sin(a) * s.t0)
            tan.append(math.cos(a) * s.t0 + math.sin(a) * n0)
    return np.array(pts), np.array(tan)


def tube_mesh(segs: list[Segment], radius: float, sides: int = MESH_SIDES):
    """A closed (watertight) trimesh of the tube: rings of ``sides`` vertices on the circle of
    the given radius, perpendicular to the tangent and carried along by parallel transport
    (no twist), flat end caps."""
    import trimesh

    pts, tan = _samples(segs)
    # a first normal: any unit vector perpendicular to the first tangent
    seed = np.eye(3)[int(np.argmin(np.abs(tan[0])))]
    nrm = np.cross(tan[0], seed)
    nrm /= np.linalg.norm(nrm)
    ang = 2 * np.pi * np.arange(sides) / sides
    rings = []
    for j in range(len(pts)):
        if j:
            # parallel transport: turn the normal with the tangent, remove the drift
            nrm = nrm - np.dot(nrm, tan[j]) * tan[j]
            nrm /= np.linalg.norm(nrm)
        bi = np.cross(tan[j], nrm)
        rings.append(pts[j] + radius * (np.cos(ang)[:, None] * nrm + np.sin(ang)[:, None] * bi))
    verts = np.vstack([*rings, pts[0], pts[-1]])
    n_r = len(rings)
    faces = []
    i = np.arange(sides)
    nxt = (i + 1) % sides
    for j in range(n_r - 1):
        a, b = j * sides + i, (j + 1) * sides + i
        an, bn = j * sides + nxt, (j + 1) * sides + nxt
        faces += [np.column_stack([a, an, bn]), np.column_stack([a, bn, b])]
    c0, c1 = n_r * sides, n_r * sides + 1
    last = (n_r - 1) * sides
    faces += [np.column_stack([np.full(sides, c0), nxt, i])]
    faces += [np.column_stack([np.full(sides, c1), last + i, last + nxt])]
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _build123d():
    try:
        import build123d
    except ImportError as exc:
        raise RuntimeError(
            "STEP export needs the CAD kernel build123d, an optional extra: "
            f"pip install 'crdesign[{CAD_EXTRA}]' (or choose --format "
            f"{words(f for f in FORMATS if f != 'step')})"
        ) from exc
    return build123d


def tube_solid(segs: list[Segment], radius: float):
    """The tube as an exact solid (build123d): a circle swept along the centre line's lines
    and circular arcs."""
    bd = _build123d()

    def v(x: np.ndarray) -> Any:
        return bd.Vector(*(float(c) for c in x))

    edges = [
        bd.Edge.make_line(v(s.start), v(s.end))
        if s.mid is None
        else bd.Edge.make_three_point_arc(v(s.start), v(s.mid), v(s.end))
        for s in segs
    ]
    path = bd.Wire(edges)
    plane = bd.Plane(origin=v(segs[0].start), z_dir=v(segs[0].t0))
    section = bd.Face(bd.Wire([bd.Edge.make_circle(radius, plane)]))
    return bd.Solid.sweep(section, path, transition=bd.Transition.ROUND)


@dataclass(frozen=True)
class Design:
    """What a run directory's result.json says of its best design, for an export.

    lengths (m, 3) cm; frame0 (4, 3) base frame; r_min (m,) cm; poses : target id ->
    (kappa, theta) (m,) of the pose table; placement : the workspace file's, or None."""

    name: str
    lengths: np.ndarray
    frame0: np.ndarray
    r_min: np.ndarray
    poses: dict[int, tuple[np.ndarray, np.ndarray]]
    placement: Placement | None

    @classmethod
    def from_run(cls, run_dir: str | Path) -> Design:
        """The design of a run directory's result.json."""
        path = Path(run_dir) / "result.json"
        if not path.is_file():
            raise ValueError(f"{path} is missing: give a run directory crdesign optimize wrote")
        return cls.from_result(json.loads(path.read_text()), str(path))

    @classmethod
    def from_result(cls, res: dict[str, Any], path: str = "the result") -> Design:
        """The design of a result dict (core.report.result_dict: result.json, a job's)."""
        best = res.get("best") or res.get("best_infeasible")
        prob = res["problem"]
        if not best or "joint_lengths" not in best or "robot" not in prob:
            raise ValueError(
                f"{path} holds no design to export (a run without a design, or one written "
                "before crdesign recorded its joint lengths: run it again)"
            )
        rb = prob["robot"]
        table = best.get("poses") or {"columns": [], "rows": []}
        col = {c: i for i, c in enumerate(table["columns"])}
        m = len(rb["r_min"])
        poses = {}
        for row in table["rows"]:
            if row[col["reached"]] and row[col["kappa_1"]] is not None:
                kap = np.array([row[col[f"kappa_{i + 1}"]] for i in range(m)], dtype=float)
                th = np.array([row[col[f"theta_{i + 1}"]] for i in range(m)], dtype=float)
                poses[int(row[0])] = (kap, th)
        pl = prob.get("placement")
        placement = None
        if pl is not None:
            placement = Placement(
                units=pl["units"],
                scale=pl["scale"],
                rotation=tuple(tuple(r) for r in pl["rotation"]),  # type: ignore[arg-type]
                translation=tuple(pl["translation"]),
            )
        frame0 = base_frame(rb["base_position"], rb["base_tangent"], rb["base_normal"])
        return cls(
            prob["name"],
            np.array(best["joint_lengths"], dtype=float),
            frame0,
            np.array(rb["r_min"], dtype=float),
            poses,
            placement,
        )

    @property
    def default_diameter(self) -> float:
        """cm: DIAMETER_OF_R_MIN times the shortest bend radius."""
        return DIAMETER_OF_R_MIN * float(self.r_min.min())

    def configuration(self, pose: str) -> tuple[np.ndarray, np.ndarray]:
        """(kappa, theta) of "home" (straight) or of a target id of the pose table."""
        m = len(self.r_min)
        if pose == HOME:
            return np.zeros(m), np.zeros(m)
        try:
            return self.poses[int(pose)]
        except (ValueError, KeyError):
            ids = sorted(self.poses)
            some = ", ".join(str(i) for i in ids[:5]) + (", ..." if len(ids) > 5 else "")
            raise ValueError(
                f"pose {pose!r}: give {HOME} or the id of a reached target (the id column of "
                f"poses.csv; reached: {some or 'none'})"
            ) from None


def export_run(
    run_dir: str | Path,
    fmt: str = DEFAULT_FORMAT,
    units: str = DEFAULT_UNITS,
    diameter: float | None = None,
    poses: tuple[str, ...] = (HOME,),
    out_dir: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Write the design of a run as one file per pose into out_dir (default RUN_DIR/cad);
    see :func:`export_design`."""
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "cad"
    return export_design(Design.from_run(run_dir), out, fmt, units, diameter, poses)


def export_design(
    design: Design,
    out: Path,
    fmt: str = DEFAULT_FORMAT,
    units: str = DEFAULT_UNITS,
    diameter: float | None = None,
    poses: tuple[str, ...] = (HOME,),
) -> list[dict[str, Any]]:
    """Write a design as one file per pose into out (created), in the workspace file's frame
    (:func:`to_file_frame`), numbers in units; diameter cm (default
    :attr:`Design.default_diameter`). Returns what each file holds: path, pose, bounds
    (units, the tube's exact box: :func:`centreline_bounds`), centre-line length, bytes."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    d_cm = design.default_diameter if diameter is None else float(diameter)
    if not (math.isfinite(d_cm) and d_cm > 0):
        raise ValueError(f"diameter must be a positive length (cm), got {diameter}")
    rt = to_file_frame(design.placement, units)
    radius = 0.5 * d_cm * rt[2]
    configs = [(pose, design.configuration(pose)) for pose in poses]  # refuse before writing
    if fmt == "step":
        _build123d()
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for pose, (kap, th) in configs:
        segs = transform(segments(design.lengths, kap, th, design.frame0), rt)
        path = out / f"{design.name}-{pose if pose == HOME else 'target' + pose}.{fmt}"
        if fmt == "step":
            bd = _build123d()
            solid = tube_solid(segs, radius)
            solid.label = f"{design.name} {pose}"
            bd.export_step(solid, str(path), unit=getattr(bd.Unit, units.upper()))
        else:
            tube_mesh(segs, radius).export(str(path), file_type=fmt)
        written.append(
            {
                "path": str(path),
                "pose": pose,
                "format": fmt,
                "units": units,
                "diameter": 2 * radius,
                "length": path_length(segs),
                "bounds": centreline_bounds(segs, radius).tolist(),
                "bytes": path.stat().st_size,
            }
        )
    return written


def centreline_bounds(segs: list[Segment], radius: float) -> np.ndarray:
    """(2, 3) the exact bounding box of the tube: the centre line's (arcs included) grown by
    the radius, except where an extreme is a flat end of the tube, whose disc reaches
    radius sqrt(1 - t_e^2) along an axis e (t the end's tangent). Along a line or an arc the
    extent p.e + radius sqrt(1 - (t.e)^2) peaks at its ends or where t.e = 0."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)

    def add(p: np.ndarray, t: np.ndarray | None) -> None:
        g = radius * (np.ones(3) if t is None else np.sqrt(np.clip(1.0 - t * t, 0.0, 1.0)))
        np.minimum(lo, p - g, out=lo)
        np.maximum(hi, p + g, out=hi)

    for s in segs:
        add(s.start, s.t0)
        add(s.end, s.t1)
        if s.mid is None:
            continue
        c, n0 = s.centre()
        rho = s.rho
        # p(a) = c - rho cos(a) n0 + rho sin(a) t0, t(a) = sin(a) n0 + cos(a) t0:
        # t.e = 0 where tan(a) = -t0_e / n0_e
        for ax in range(3):
            a0 = math.atan2(-s.t0[ax], n0[ax])
            for a in (a0, a0 + math.pi, a0 - math.pi, a0 + 2 * math.pi):
                if 0.0 < a < s.angle:
                    add(c - rho * math.cos(a) * n0 + rho * math.sin(a) * s.t0, None)
    return np.stack([lo, hi])
