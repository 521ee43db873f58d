"""Placement: where a file's geometry sits in the robot frame (units, scale, rotation,
translation, applied in that order; docs/METHOD.md, Workspaces and voxelisation)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .filetypes import FORMATS
from .limits import (
    IDENTITY,
    MAX_COORD,
    MAX_EULER_ANGLE,
    MAX_EXTENT,
    MAX_SCALE,
    MIN_EXTENT,
    MIN_SCALE,
    ROTATION_TOL,
)
from .units import DEFAULT_UNITS, UNITS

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
    rotation: Matrix3 = IDENTITY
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
        if float(np.abs(a).max()) > MAX_EULER_ANGLE:
            raise ValueError(f"Euler angles must lie within +-{MAX_EULER_ANGLE:g} degrees")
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
            and self.rotation == IDENTITY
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
        if f == 1.0 and self.rotation == IDENTITY and self.translation == (0.0, 0.0, 0.0):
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


def units_hint(
    extent: ArrayLike, units: str | None, fmt: str | None = None, reach: float | None = None
) -> str:
    """ "" for a part whose largest extent (cm) lies in [MIN_EXTENT, MAX_EXTENT] (and, with
    reach, the longest reach of any design in cm, is no larger than it); else a clause,
    starting with "; ", that says so and which units would give a likely size. units : the
    unit its numbers were read in (None: unknown)."""
    e = np.asarray(extent, dtype=np.float64).reshape(3)
    size = float(e.max())
    if MIN_EXTENT <= size <= MAX_EXTENT and reach is not None and size > reach:
        # a part larger than the robot can reach across: most likely mm read as cm
        if fmt == "step" or units not in UNITS:
            return ""
        fixes = unit_readings(e, units, lambda s: MIN_EXTENT <= s <= reach)
        if not fixes:
            return ""
        return (
            f"; the part spans {_dims(e)} cm read in {units}, larger than the longest reach of "
            f"any design ({reach:.4g} cm): if its numbers are in other units, set "
            + " or ".join(fixes)
        )
    if MIN_EXTENT <= size <= MAX_EXTENT:
        return ""
    text = f"; the part spans {_dims(e)} cm, {'over 10 m' if size > MAX_EXTENT else 'under 1 cm'}"
    if fmt == "step":
        return f"{text} in the unit its STEP file states: check the part, or resize it with scale"
    if units not in UNITS:
        return f"{text}: check the units of its file"
    fixes = unit_readings(e, units, lambda s: MIN_EXTENT <= s <= MAX_EXTENT)
    if not fixes:
        return f"{text} read in {units}: check its units and scale"
    return f"{text} read in {units}: if its numbers are in other units, set " + " or ".join(fixes)


def unit_readings(extent: np.ndarray, units: str, fits) -> list[str]:
    """ "units: U (it then spans ... cm)" for every other unit U in which the numbers of a
    part read in units span a largest extent (cm) for which fits(size) holds."""
    out = []
    for u in UNITS:
        k = UNITS[u] / UNITS[units]
        if u != units and fits(float(extent.max()) * k):
            out.append(f"units: {u} (it then spans {_dims(extent * k)} cm)")
    return out


def _dims(e: np.ndarray) -> str:
    return " x ".join(f"{float(v):.4g}" for v in e)
