"""What a report picture shows, counted from its pixels: blank or not, and how much of it is
drawn in each of matplotlib's tab colours the report uses (reached, missed, robot, lines)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.image import imread


def colours(path: Path) -> dict[str, int]:
    """Pixels of path (a PNG) that are green (reached targets), red (missed ones), blue (the
    robot's centre lines, the convergence line), and the number of distinct colours."""
    im = np.round(imread(str(path))[..., :3] * 255).astype(int)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    return {
        "green": int(((g > r + 25) & (g > b + 25)).sum()),
        "red": int(((r > g + 80) & (r > b + 80)).sum()),
        "blue": int(((b > r + 60) & (b > g + 20)).sum()),
        "distinct": len(np.unique(im.reshape(-1, 3), axis=0)),
    }


LEGEND = 80  # pixels of a legend's marker, about 40 at the report's dpi


def assert_report_pictures(out: Path, n_reached: int, n_missed: int, n_feasible_gens: int):
    """design.png shows the reached targets in green, the missed in red (each target's marker
    draws pixels of its own, the legend's marker fewer than LEGEND) and the robot in blue;
    convergence.png draws its line in blue once some generation has a feasible design."""
    design = colours(out / "design.png")
    assert design["distinct"] > 100, f"design.png looks blank: {design}"
    for colour, n in (("green", n_reached), ("red", n_missed)):
        if n == 0:
            assert design[colour] < LEGEND, f"{colour} markers drawn for no target: {design}"
        elif n >= 20:
            assert design[colour] > 200, f"{n} {colour} targets not drawn: {design}"
    assert design["blue"] > 500, f"no robot drawn in design.png: {design}"
    conv = colours(out / "convergence.png")
    assert conv["distinct"] > 20, f"convergence.png looks blank: {conv}"
    assert (conv["blue"] > 200) == (n_feasible_gens > 0), conv
