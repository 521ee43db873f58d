"""The reachability modes (how an estimate spends its time) and the reachability defaults.

Light by rule: it imports no numerical library, so the command line and the HTTP API's
schemas read the mode names without loading the engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ModeSettings:
    """How one reachability mode spends its time."""

    n_samples: int
    sampler: str
    ik_every_miss: bool
    ik_seeds: int
    ik_max_iter: int
    # a second IK pass with the next-nearest seeds for targets the first pass missed, on
    # designs whose reachability after the first pass is at least alpha - retry_band
    ik_retry_seeds: int = 0
    retry_band: float = 1.0
    cached: bool = True
    # IK on a seeded sample of the misses, stopped once its failures certify the design lies
    # below alpha - retry_band (then the count is extrapolated and flagged ``estimated``)
    estimate_far: bool = False
    ik_give_up: float = 0.7  # see ik.position_ik; the reference runs every seed's budget
    # the retry pass tries only targets the first pass brought within this many half-widths
    # of the target (half the cube's edge, or eps for points) of its centre: farther misses
    # are practically never rescued by more seeds
    retry_within: float = math.inf
    # within one pass, a target tries its next seed only while its best tip so far lies
    # within this many half-widths of the target
    next_seed_within: float = math.inf
    # IK seeds from the FK pass's nearest cells where they serve (core.reachability.seeds),
    # else from a KD tree of every candidate
    cell_seeds: bool = True


PAPER_MODE = "paper"  # the paper's own setting: what an evaluation runs unless told
MODES: dict[str, ModeSettings] = {
    PAPER_MODE: ModeSettings(3_000_000, "uniform", False, 3, 40),
    "fast": ModeSettings(
        2**15,
        "sobol",
        True,
        3,
        40,
        ik_retry_seeds=9,
        retry_band=0.10,
        estimate_far=True,
        retry_within=2.0,
        next_seed_within=6.0,
    ),
    "reference": ModeSettings(
        30_000_000,
        "uniform",
        True,
        12,
        80,
        ik_retry_seeds=20,
        cached=False,
        ik_give_up=0.0,
        cell_seeds=False,
    ),
}

DEFAULT_ALPHA = 95.0  # percent: the required reachability when a problem gives none
DEFAULT_IK_BAND_LOW = 90.0  # percent: IK runs when the FK estimate is in [this, alpha)
DEFAULT_MODE = "fast"  # what a run (optimize, evaluate, a job) uses unless told
