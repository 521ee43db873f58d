"""Obstacles: meshes the robot's centre line must clear by a clearance, with their distance
field and exact-distance buckets built once (docs/METHOD.md, "Task constraints")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from core.kinematics import (
    check_lengths,
)

if TYPE_CHECKING:  # trimesh takes most of a second to import: the API's start does not need it
    import trimesh

from .distance import (
    FIELD_CELLS_PER_CLEARANCE,
    MAX_OBSTACLE_FACES,
    MAX_OBSTACLES,
    DistanceField,
    buckets,
    configs_clear,
    exact_distance,
)


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One obstacle: a watertight mesh in the robot frame, cm."""

    mesh: trimesh.Trimesh = field(repr=False)
    label: str = "obstacle"

    def __post_init__(self) -> None:
        mesh = self.mesh
        if len(mesh.faces) == 0:
            raise ValueError(f"obstacle {self.label!r} is empty: it has no triangles")
        if len(mesh.faces) > MAX_OBSTACLE_FACES:
            raise ValueError(
                f"obstacle {self.label!r} has {len(mesh.faces)} triangles, more than the "
                f"limit of {MAX_OBSTACLE_FACES}; simplify it"
            )
        if not np.all(np.isfinite(mesh.vertices)):
            raise ValueError(f"obstacle {self.label!r} has non-finite vertex coordinates")
        if not mesh.is_watertight:
            raise ValueError(
                f"obstacle {self.label!r} is not watertight: every edge must be shared by "
                "exactly two triangles (inside and outside must be defined)"
            )

    @property
    def triangles(self) -> np.ndarray:
        return np.asarray(self.mesh.triangles, dtype=float)

    def contains(self, point) -> bool:
        """Whether the point (3,) lies inside (the voxeliser's exact inside test)."""
        from core.workspace import inside_grid

        p = np.asarray(point, dtype=float).reshape(3)
        v = np.asarray(self.mesh.vertices, dtype=float)
        f = np.asarray(self.mesh.faces, dtype=np.int64)
        return bool(inside_grid(v, f, p - 0.5, 1.0, (1, 1, 1))[0, 0, 0])


@njit(cache=True)
def _distances(tri, bstart, bidx, borg, binv, cap, points, out):  # pragma: no cover - numba
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        out[p] = exact_distance(tri, bstart, bidx, borg, binv, cap, x, y, z)


@dataclass(frozen=True, eq=False)
class Obstacles:
    """The obstacles of a problem and the clearance every centre-line point must keep.

    clearance : cm (body radius plus margin); spacing = clearance / 2 between sampled
    centre-line points; distance_field : the kernels' field (cell clearance / 4 by default);
    the triangles bucketed for exact distances (:func:`exact_distance`).
    """

    items: tuple[Obstacle, ...]
    clearance: float
    distance_field: DistanceField = field(repr=False)
    _triangles: np.ndarray = field(repr=False)
    _buckets: tuple = field(repr=False)

    @classmethod
    def build(
        cls,
        items: list[Obstacle] | tuple[Obstacle, ...],
        clearance: float,
        cell: float | None = None,
    ) -> Obstacles:
        items = tuple(items)
        if not 1 <= len(items) <= MAX_OBSTACLES:
            raise ValueError(f"give 1 to {MAX_OBSTACLES} obstacles, got {len(items)}")
        if not (math.isfinite(clearance) and clearance > 0.0):
            raise ValueError(f"clearance must be a positive length (cm), got {clearance}")
        h = clearance / FIELD_CELLS_PER_CLEARANCE if cell is None else float(cell)
        tri = np.ascontiguousarray(np.concatenate([o.triangles for o in items]))
        tri.setflags(write=False)
        # nodes farther than the clearance plus two cells from every surface are all alike:
        # their bound stays above the clearance, so the field can stop there
        fld = DistanceField.build(tri, h, clearance + 2.0 * h)
        return cls(items, float(clearance), fld, tri, buckets(tri, clearance + 1.0))

    @property
    def spacing(self) -> float:
        """Largest arc length between two sampled centre-line points, cm."""
        return 0.5 * self.clearance

    def geometry(self, exact: bool) -> tuple:
        """What :func:`clearance_at` reads: the field bound (exact False) or exact distances."""
        f = self.distance_field
        bstart, bidx, borg, bcell = self._buckets
        return (
            exact,
            f.values,
            f.origin,
            1.0 / f.cell,
            f.slack,
            f.cap,
            self._triangles,
            bstart,
            bidx,
            borg,
            1.0 / bcell,
            self.clearance + 1.0,
        )

    def distances(self, points: np.ndarray) -> np.ndarray:
        """(P,) exact distances of points (P, 3) to the nearest obstacle surface, cm, capped
        at clearance plus one cm (off the triangles' grid: at least that)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        out = np.empty(p.shape[0])
        bstart, bidx, borg, bcell = self._buckets
        _distances(self._triangles, bstart, bidx, borg, 1.0 / bcell, self.clearance + 1.0, p, out)
        return out

    def clear(self, lengths, kappa, theta, frame0: np.ndarray, exact: bool = True) -> np.ndarray:
        """(N,) bool: N configurations (kappa, theta (N, m)) keep the clearance at every sampled
        centre-line point; exact: by the exact mesh distances (the replay), else by the
        kernels' conservative check (the distance field's bound)."""
        kappa = np.ascontiguousarray(np.atleast_2d(kappa), dtype=float)
        theta = np.ascontiguousarray(np.atleast_2d(theta), dtype=float)
        out = np.zeros(kappa.shape[0], dtype=np.bool_)
        configs_clear(
            check_lengths(lengths),
            kappa,
            theta,
            frame0,
            self.geometry(exact),
            self.clearance,
            self.spacing,
            out,
        )
        return out

    def check_base(self, base_position) -> None:
        """ValueError unless the base lies outside every obstacle by at least the clearance."""
        base = np.asarray(base_position, dtype=float).reshape(3)
        where = ", ".join(f"{v:g}" for v in base)
        for i, o in enumerate(self.items):
            if o.contains(base):
                raise ValueError(
                    f"the robot's base ({where}) lies inside obstacle {i} ({o.label}): move "
                    "the base or the obstacle"
                )
        d = float(self.distances(base[None])[0])
        if d < self.clearance:
            raise ValueError(
                f"the robot's base ({where}) lies {d:.3g} cm from an obstacle, less than the "
                f"clearance of {self.clearance:g} cm: no configuration can keep clear"
            )

    def to_dict(self) -> dict:
        return {
            "clearance": self.clearance,
            "field_cell": self.distance_field.cell,
            "obstacles": [
                {
                    "label": o.label,
                    "faces": len(o.mesh.faces),
                    "bounds": np.asarray(o.mesh.bounds, dtype=float).tolist(),
                }
                for o in self.items
            ],
        }


def no_geometry() -> tuple:
    """A geometry tuple for kernels called without obstacles (never read)."""
    z3 = np.zeros((1, 1, 1))
    return (
        False,
        z3,
        np.zeros(3),
        1.0,
        0.0,
        math.inf,
        np.zeros((1, 3, 3)),
        np.zeros((1, 1, 2), dtype=np.int64),
        np.zeros(1, dtype=np.int64),
        np.zeros(3),
        1.0,
        math.inf,
    )
