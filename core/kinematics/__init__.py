"""The robot's geometry: forward kinematics of the constant-curvature chain (fk) and the
common-random-number configuration samples every design shares (sampling), and the
kernels' array copies (arrays)."""

from .arrays import copy_mat, copy_vec
from .fk import (
    BLOCK,
    SERIES_PHI,
    Centerline,
    along,
    arc_end_derivs,
    arc_terms,
    base_frame,
    canonical,
    centerline,
    check_lengths,
    check_r_min,
    forward,
    forward_from,
    frame_state,
    plane_point,
    rotate,
    sincos,
    tip_and_jacobian,
    tip_and_jacobian_into,
    tips_block,
    tips_kernel,
)
from .sampling import CHUNK, iter_samples, samples

__all__ = [
    "BLOCK",
    "CHUNK",
    "SERIES_PHI",
    "Centerline",
    "along",
    "arc_end_derivs",
    "arc_terms",
    "base_frame",
    "canonical",
    "centerline",
    "check_lengths",
    "check_r_min",
    "copy_mat",
    "copy_vec",
    "forward",
    "forward_from",
    "frame_state",
    "iter_samples",
    "plane_point",
    "rotate",
    "samples",
    "sincos",
    "tip_and_jacobian",
    "tip_and_jacobian_into",
    "tips_block",
    "tips_kernel",
]
