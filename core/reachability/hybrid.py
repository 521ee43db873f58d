"""Hybrid reachability estimate: FK sampling, then IK on the misses (docs/METHOD.md).

One compiled pass pushes the problem's common samples through the chain and bins each tip:
a tip inside a target's cube reaches that target (its sample is the target's certificate),
and the first sample to land in every cell of a padded grid around the workspace is kept
as an IK seed. Every certificate is replayed through ``kinematics.forward`` before it counts.
IK then tries the targets FK missed, seeded from the nearest recorded tips (.seeds), and
counts a target reached when the replayed tip is in its cube or within epsilon of its centre.

Modes:
- ``paper``: 3,000,000 uniform samples; IK only when the FK fraction lies in
  [ik_band_low, alpha), as the paper does.
- ``fast``: 2**15 scrambled Sobol samples and IK on every miss (tuned by ``crdesign bench``),
  except on a design certified to lie more than retry_band below alpha: there IK stops once
  its failures prove that, and the fraction is extrapolated from the seeded sample of misses
  tried (``estimated``; docs/METHOD.md, "Estimated reachability far below alpha").
- ``reference``: the paper's samples extended to 30,000,000 and multi-start IK on every
  remaining target; the ground truth the other two are measured against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from core.constraints import config_clear, no_geometry
from core.ik import DEFAULT_EPSILON, position_ik
from core.kinematics import (
    BLOCK,
    check_lengths,
    check_r_min,
    forward_from,
    iter_samples,
    samples,
    tips_block,
)
from core.workspace import GRID_MARGIN

from .modes import DEFAULT_ALPHA, DEFAULT_IK_BAND_LOW, MODES, PAPER_MODE, ModeSettings
from .seeds import Seeds

if TYPE_CHECKING:
    from core.workspace import Workspace


MARGIN = GRID_MARGIN  # padding cells around the workspace grid where tips are kept as IK seeds
POOL = 512  # the first samples are always IK seed candidates, for targets far from any tip
MAX_GRID_CELLS = 2**25  # a voxel grid (padded) the FK pass bins into: 400 MB of tables
SEED_CELLS = 2**20  # a point list's seed grid is coarsened to at most this many cells
MIN_BATCH = 64  # the smallest batch of sampled misses IK tries before the stopping test
SAMPLE_STREAM = 0x5A3D1E  # mixed into the problem's seed for the order misses are sampled in


@dataclass
class Reachability:
    """Reachability of one design.

    fraction : reached / targets; reached : (K,) bool aligned with workspace.points
    kappa, theta : (K, m) the certificate configuration of each reached target (NaN if not)
    n_fk, n_ik : targets reached by FK samples and by IK; fk_fraction : before IK
    estimated : fraction is extrapolated from IK on a sample of the misses (only on designs
    certified to lie below alpha - retry_band); reached then holds the certified targets
    only, and fraction >= reached.mean(). n_ik_tried : misses IK tried.
    """

    mode: str
    fraction: float
    reached: np.ndarray
    kappa: np.ndarray
    theta: np.ndarray
    n_fk: int
    n_ik: int
    fk_fraction: float
    ik_run: bool
    n_samples: int
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    estimated: bool = False
    n_ik_tried: int = 0

    def to_dict(self, mask: bool = True) -> dict:
        d = {
            "mode": self.mode,
            "fraction": self.fraction,
            "n_targets": int(self.reached.size),
            "n_reached": int(self.reached.sum()),
            "n_fk": self.n_fk,
            "n_ik": self.n_ik,
            "fk_fraction": self.fk_fraction,
            "ik_run": self.ik_run,
            "estimated": self.estimated,
            "n_ik_tried": self.n_ik_tried,
            "n_samples": self.n_samples,
            "seconds": self.seconds,
            "timings": self.timings,
        }
        if mask:
            d["reached"] = self.reached.astype(int).tolist()
        return d


@njit(cache=True, inline="always")
def tip_cell(st, q, origin, inv_pitch, gx, gy, gz):  # pragma: no cover - numba
    """The cell (ix, iy, iz) of a (gx, gy, gz) grid padded by MARGIN that tip q of a
    kinematics.tips_block state (rows 0:3) lies in; ix is -1 for a tip outside the grid.

    The in-grid test is written so that NaN fails it, and it runs on the float before any
    conversion: a huge or non-finite tip never becomes an index.
    """
    lo = -float(MARGIN)
    fx = (st[0, q] - origin[0]) * inv_pitch
    fy = (st[1, q] - origin[1]) * inv_pitch
    fz = (st[2, q] - origin[2]) * inv_pitch
    if not (
        lo <= fx < float(gx - MARGIN)
        and lo <= fy < float(gy - MARGIN)
        and lo <= fz < float(gz - MARGIN)
    ):
        return -1, 0, 0
    ix = math.floor(fx) + MARGIN
    iy = math.floor(fy) + MARGIN
    iz = math.floor(fz) + MARGIN
    if not (0 <= ix < gx and 0 <= iy < gy and 0 <= iz < gz):
        return -1, 0, 0
    return ix, iy, iz


@njit(cache=True, inline="always")
def _direction_bin(tx, ty, tz, bins):  # pragma: no cover - numba
    """Which of the six sextants (+-x, +-y, +-z: the largest component) t points into."""
    if bins == 1:
        return 0
    ax, ay, az = abs(tx), abs(ty), abs(tz)
    if ax >= ay and ax >= az:
        return 0 if tx >= 0 else 1
    if ay >= az:
        return 2 if ty >= 0 else 3
    return 4 if tz >= 0 else 5


@njit(cache=True)
def fk_hits(
    lengths,
    kT,
    cT,
    sT,
    frame0,
    origin,
    inv_pitch,
    lut,
    first_hit,
    cell_sample,
    offset,
    oriented,
    dirs,
    cos_max,
    has_obst,
    geo,
    clearance,
    spacing,
):  # pragma: no cover - numba
    """Compiled FK-and-bin pass over one chunk of samples.

    lengths (m, 3); kT, cT, sT (m, N) joint-major kappa, cos and sin theta; frame0 (4, 3);
    lut : (gx, gy, gz) int32 target id per cell of the workspace grid padded by MARGIN
    (-1: no target); first_hit : (K,) first sample whose tip is in each target's cube;
    cell_sample : (gx, gy, gz, bins) first sample whose tip is in each cell (and, with
    bins 6, whose tip tangent points into each sextant); -1 means none yet. Sample q of this
    chunk has the global index offset + q.
    Task constraints (core.reachability.constrained; PLAIN for none): oriented, dirs (K, 3) target
    directions and cos_max: a hit must also have its tip tangent t with t . d >= cos_max;
    has_obst, geo, clearance, spacing (see constraints.config_clear): a sample is recorded
    only if its centre line is clear, checked only when it would be recorded. The tips and
    tip tangents come a block at a time from kinematics.tips_block (rows 0:3 and 3:6).
    """
    gx, gy, gz, bins = cell_sample.shape
    if (
        origin.shape[0] != 3
        or lut.shape[0] != gx
        or lut.shape[1] != gy
        or lut.shape[2] != gz
        or dirs.shape[1] != 3
    ):
        raise ValueError("fk_hits: array shapes do not match")
    if oriented and dirs.shape[0] != first_hit.shape[0]:
        raise ValueError("fk_hits: dirs must have one row per target")
    n = kT.shape[1]
    n_targets = first_hit.shape[0]
    st = np.empty((12, BLOCK))
    for q0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - q0)
        tips_block(lengths, kT, cT, sT, frame0, q0, nb, st)
        for j in range(nb):
            ix, iy, iz = tip_cell(st, j, origin, inv_pitch, gx, gy, gz)
            if ix < 0:
                continue
            tx, ty, tz = st[3, j], st[4, j], st[5, j]
            b = _direction_bin(tx, ty, tz, bins)
            need_seed = cell_sample[ix, iy, iz, b] < 0
            t = lut[ix, iy, iz]
            need_hit = 0 <= t < n_targets and first_hit[t] < 0
            if need_hit and oriented:
                need_hit = tx * dirs[t, 0] + ty * dirs[t, 1] + tz * dirs[t, 2] >= cos_max
            if not (need_seed or need_hit):
                continue
            q = q0 + j
            if has_obst and not config_clear(
                lengths, kT[:, q], cT[:, q], sT[:, q], frame0, geo, clearance, spacing
            ):
                continue
            g = offset + q
            if need_seed:
                cell_sample[ix, iy, iz, b] = g
            if need_hit:
                first_hit[t] = g


# fk_hits's task arguments for a problem without task constraints
PLAIN = (False, np.zeros((0, 3)), -2.0, False, no_geometry(), 0.0, 1.0)


def _lookup_table(ws: Workspace) -> np.ndarray:
    """(gx, gy, gz) int32 target id per cell of the workspace grid padded by MARGIN (-1: none)."""
    shape = np.asarray(ws.shape, dtype=float) + 2 * MARGIN
    if not np.prod(shape) <= MAX_GRID_CELLS:
        raise ValueError(
            f"workspace grid of {ws.shape} cells is too large (limit {MAX_GRID_CELLS})"
        )
    lut = np.full(tuple(int(v) for v in shape), -1, dtype=np.int32)
    if ws.index is not None:
        idx = np.asarray(ws.index) + MARGIN
        lut[idx[:, 0], idx[:, 1], idx[:, 2]] = np.arange(ws.n_targets, dtype=np.int32)
    return lut


def _grid(ws: Workspace) -> tuple[np.ndarray, np.ndarray, float]:
    """(lut, origin, pitch) of the grid the FK pass bins tips into (see :func:`fk_hits`).

    A mesh workspace's grid is its voxel grid. A point list's grid only collects IK seeds,
    so a fine pitch over a large extent is coarsened to at most SEED_CELLS cells rather than
    allocated cell for cell.
    """
    origin = np.asarray(ws.origin, dtype=float)
    pitch = float(ws.pitch)
    if ws.index is not None:
        return _lookup_table(ws), origin, pitch
    with np.errstate(over="ignore", invalid="ignore"):
        span = (ws.bounds[1] - origin) / pitch
        cells = float(np.prod(np.floor(span) + 1 + 2 * MARGIN))
    if not np.all(np.isfinite(span)) or not cells < math.inf:
        raise ValueError("workspace points span too large an extent for their pitch")
    if cells > SEED_CELLS:
        pitch *= math.ceil((cells / SEED_CELLS) ** (1.0 / 3.0))
    shape = np.floor((ws.bounds[1] - origin) / pitch) + 1 + 2 * MARGIN
    return np.full(tuple(int(v) for v in shape), -1, dtype=np.int32), origin, pitch


def in_target(ws: Workspace, tips: np.ndarray, targets: np.ndarray, eps: float) -> np.ndarray:
    """(P,) bool: each tip is inside its target's cube or within eps of its centre.

    The cube test repeats the FK kernel's arithmetic exactly, so a replayed certificate
    lands in the same cell it was binned to.
    """
    tips = np.asarray(tips, dtype=float).reshape(-1, 3)
    finite = np.all(np.isfinite(tips), axis=1)
    # an overflowed tip reaches nothing, whatever its cast to a cell index gives
    with np.errstate(over="ignore", invalid="ignore"):
        ok = np.linalg.norm(tips - ws.points[targets], axis=1) <= eps
        if ws.index is not None:
            cell = np.floor((tips - ws.origin) * (1.0 / ws.pitch)).astype(np.int64)
            ok |= np.all(cell == ws.index[targets], axis=1)
    return ok & finite


def replay_certificates(
    lengths, r_min, frame0, ws: Workspace, kappa, theta, targets, eps: float, task=None
) -> np.ndarray:
    """(N,) bool: which certificates (kappa, theta (N, m)) of targets (N,) count.

    A certificate counts when its curvatures lie in [0, 1 / r_min], its tip replayed through
    forward passes :func:`in_target` and the task's exact checks pass (``task`` a
    PositionTask or core.constrained's ConstrainedTask; None: the tip alone).
    """
    task = POSITION if task is None else task
    kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    targets = np.asarray(targets, dtype=np.int64)
    kmax = 1.0 / np.asarray(r_min, dtype=float)
    # a NaN fails both comparisons, so a missing certificate counts for nothing
    ok = np.all((kappa >= 0.0) & (kappa <= kmax), axis=1)
    if ok.any():
        tips = forward_from(lengths, kappa[ok], theta[ok], frame0)
        ok[ok] = in_target(ws, tips, targets[ok], eps)
    if ok.any():
        ok[ok] = task.replay(lengths, kappa[ok], theta[ok], frame0, targets[ok])
    return ok


class PositionTask:
    """The parts of :func:`estimate` a problem without task constraints plugs in: the plain
    FK-and-bin pass, every certificate replayed by the tip alone, IK seeds nearest in position
    and the position IK of core.ik. core.reachability.constrained's ConstrainedTask has the
    same methods for approach directions and obstacles."""

    kernel_args = PLAIN  # fk_hits's task arguments
    cell_seeds = True  # IK seeds may come from the FK table's cells (core.reachability.seeds)

    def cell_table(self, lut: np.ndarray) -> np.ndarray:
        """The table of each cell's first sample (-1: none yet) the FK pass fills."""
        return np.full((*lut.shape, 1), -1, dtype=np.int64)

    def fk(self, lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample):
        fk_hits(
            lengths,
            chunk.kappa,
            chunk.cos,
            chunk.sin,
            frame0,
            origin,
            inv_pitch,
            lut,
            first_hit,
            cell_sample,
            chunk.start,
            *self.kernel_args,
        )

    def replay(self, lengths, kappa, theta, frame0, targets) -> np.ndarray:
        """(N,) bool: the task's exact checks of certificates whose tips already passed."""
        return np.ones(len(targets), dtype=bool)

    def seed_keys(self, lengths, kappa, theta, frame0) -> np.ndarray:
        """(N, D) what the KD tree of IK seed candidates is built on: the tips."""
        return forward_from(lengths, kappa, theta, frame0)

    def queries(self, ws: Workspace, targets: np.ndarray) -> np.ndarray:
        """(P, D) the KD tree queries of these targets: their points."""
        return ws.points[targets]

    def solve(self, lengths, r_min, frame0, ws, targets, sk, st, *, eps, cfg, box_half):
        """IK of these targets from seeds sk, st (P, S, m): an IKSolution."""
        return position_ik(
            lengths,
            r_min,
            frame0,
            ws.points[targets],
            sk,
            st,
            eps=eps,
            max_iter=cfg.ik_max_iter,
            box_half=box_half,
            give_up=cfg.ik_give_up,
            next_seed_within=cfg.next_seed_within * max(box_half, eps),
        )


POSITION = PositionTask()


def estimate(
    lengths,
    r_min,
    frame0: np.ndarray,
    ws: Workspace,
    *,
    mode: str = PAPER_MODE,
    seed: int = 0,
    alpha: float = DEFAULT_ALPHA / 100,
    ik_band_low: float = DEFAULT_IK_BAND_LOW / 100,
    eps: float = DEFAULT_EPSILON,
    settings: ModeSettings | None = None,
    allow_estimate: bool = True,
    task: PositionTask = POSITION,
) -> Reachability:
    """Hybrid reachability of the robot with these lengths over the workspace's targets.

    lengths : (m, 3) cm; r_min : (m,) cm; frame0 : (4, 3) base frame; alpha, ik_band_low :
    fractions (the paper band [0.90, 0.95)); eps : cm, IK tolerance; seed : the problem's
    common-random-number seed. allow_estimate : False keeps the count exact even where the
    mode would estimate it far below alpha (the torque objective needs every target's IK).
    task : what a target's reach means beyond its tip position (core.reachability.constrained's
    ConstrainedTask for approach directions and obstacles).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    cfg = settings or MODES[mode]
    t0 = time.perf_counter()
    lengths = check_lengths(lengths)
    m = lengths.shape[0]
    r_min_t = tuple(float(r) for r in check_r_min(r_min, m))
    k_targets = ws.n_targets
    lut, origin, pitch = _grid(ws)
    first_hit = np.full(k_targets, -1, dtype=np.int64)
    cell_sample = task.cell_table(lut)
    cert_k = np.full((k_targets, m), np.nan)
    cert_t = np.full((k_targets, m), np.nan)
    inv_pitch = 1.0 / pitch

    # FK pass; configurations of new certificates and seed cells are copied out per chunk so
    # that the reference mode never holds all of its samples at once (a mode that keeps its
    # samples keeps the seed cells' sample indices: most designs never read them)
    seed_k: list[np.ndarray] = []
    seed_t: list[np.ndarray] = []
    seed_idx: list[np.ndarray] = []
    pool: tuple[np.ndarray, np.ndarray] | None = None
    chunks = (
        [samples(seed, r_min_t, cfg.n_samples, cfg.sampler)]
        if cfg.cached
        else iter_samples(seed, r_min_t, cfg.n_samples, cfg.sampler)
    )
    seen_cells = 0
    whole = None  # the samples, when the mode keeps them all (one chunk)
    for chunk in chunks:
        task.fk(lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample)
        lo, hi = chunk.start, chunk.start + chunk.n
        new = np.flatnonzero((first_hit >= lo) & (first_hit < hi))
        if new.size:
            cert_k[new], cert_t[new] = chunk.config(first_hit[new] - lo)
        flat = cell_sample.ravel()
        fresh = np.flatnonzero((flat >= lo) & (flat < hi))
        seen_cells += fresh.size
        if fresh.size and cfg.cached:
            seed_idx.append(flat[fresh])
        elif fresh.size:
            kk, tt = chunk.config(flat[fresh] - lo)
            seed_k.append(kk)
            seed_t.append(tt)
        if pool is None:
            pool = chunk.config(np.arange(min(POOL, chunk.n)))
        if cfg.cached:
            whole = chunk
        del chunk  # a streamed chunk must be freed before the next one is generated
    t_fk = time.perf_counter()

    # replay every certificate through forward, then the task's exact checks: only what they
    # confirm counts
    hit = np.flatnonzero(first_hit >= 0)
    reached = np.zeros(k_targets, dtype=bool)
    if hit.size:
        reached[hit] = replay_certificates(
            lengths, r_min_t, frame0, ws, cert_k[hit], cert_t[hit], hit, eps, task
        )
    cert_k[~reached] = np.nan
    cert_t[~reached] = np.nan
    n_fk = int(reached.sum())
    fk_fraction = n_fk / k_targets
    t_verify = time.perf_counter()

    run_ik = cfg.ik_every_miss or ws.kind == "points" or ik_band_low <= fk_fraction < alpha
    n_ik = 0
    n_ik_tried = 0
    estimate_of: float | None = None  # the extrapolated reached count, when IK stopped early
    missed = np.flatnonzero(~reached)
    if run_ik and missed.size:
        assert pool is not None
        pk, pt = pool

        def candidates() -> tuple[np.ndarray, np.ndarray]:
            """(kappa, theta) (C, m) of every seed candidate: the cells' samples, the pool."""
            if seed_idx:
                assert whole is not None
                kk, tt = whole.config(np.concatenate(seed_idx) - whole.start)
                seed_k.append(kk)
                seed_t.append(tt)
                seed_idx.clear()
            return np.concatenate([*seed_k, pk]), np.concatenate([*seed_t, pt])

        n_cand = sum(a.shape[0] for a in (*seed_k, *seed_idx)) + pk.shape[0]
        seeds = Seeds(
            task, ws, lengths, frame0, candidates, n_cand, cell_sample, whole, cfg.cell_seeds
        )
        n_first = min(cfg.ik_seeds, len(seeds))
        n_all = min(cfg.ik_seeds + cfg.ik_retry_seeds, len(seeds))
        box_half = 0.5 * float(ws.pitch) if ws.index is not None else 0.0
        residual = np.full(k_targets, np.inf)  # cm, each tried target's best tip distance

        def solve(targets: np.ndarray, first: int, last: int) -> int:
            """IK on these targets from their seeds first .. last - 1; returns how many it
            reached."""
            sk, st = seeds.take(targets, first, last)
            sol = task.solve(
                lengths,
                r_min_t,
                frame0,
                ws,
                targets,
                sk,
                st,
                eps=eps,
                cfg=cfg,
                box_half=box_half,
            )
            residual[targets] = sol.residual
            got = targets[sol.success]
            reached[got] = True
            cert_k[got] = sol.kappa[sol.success]
            cert_t[got] = sol.theta[sol.success]
            return int(sol.success.sum())

        def solve_first(targets: np.ndarray) -> int:
            """The first pass on these misses, from their nearest seeds: queried here, for
            the misses it tries only (a design found far below alpha tries a sample), and
            only the first ones (the few the retry pass tries query the rest)."""
            return solve(targets, 0, n_first)

        if n_first:
            if cfg.estimate_far and allow_estimate:
                n_ik, n_ik_tried, estimate_of = _sampled_first_pass(
                    solve_first,
                    missed,
                    k_targets,
                    n_fk,
                    alpha - cfg.retry_band,
                    seed,
                )
            else:
                n_ik, n_ik_tried = solve_first(missed), missed.size
        if n_all > n_first > 0 and estimate_of is None:
            # the retry pass only where accuracy can still change the verdict
            if reached.sum() / k_targets >= alpha - cfg.retry_band:
                keep = ~reached[missed]
                keep &= residual[missed] <= cfg.retry_within * max(box_half, eps)
                if keep.any():
                    n_ik += solve(missed[keep], n_first, n_all)
    t_ik = time.perf_counter()
    n_reached = float(reached.sum()) if estimate_of is None else estimate_of
    return Reachability(
        mode=mode,
        fraction=n_reached / k_targets,
        reached=reached,
        kappa=cert_k,
        theta=cert_t,
        n_fk=n_fk,
        n_ik=n_ik,
        fk_fraction=fk_fraction,
        ik_run=bool(run_ik and missed.size > 0),
        n_samples=cfg.n_samples,
        seconds=t_ik - t0,
        timings={
            "fk": t_fk - t0,
            "verify": t_verify - t_fk,
            "ik": t_ik - t_verify,
            "seed_cells": float(seen_cells),
        },
        estimated=estimate_of is not None,
        n_ik_tried=int(n_ik_tried),
    )


def _sampled_first_pass(
    solve: Callable[[np.ndarray], int],
    missed: np.ndarray,
    k_targets: int,
    n_fk: int,
    cut: float,
    seed: int,
) -> tuple[int, int, float | None]:
    """The first IK pass over the misses in a seeded random order, in batches, stopped as soon
    as its failures alone put the design's reachability below the fraction ``cut``.

    However the rest of the misses turned out, the count could then not reach cut, and in
    particular the design is infeasible and the retry pass would not run: the stop changes no
    verdict. Per-target IK does not depend on the batch, so a pass that does not stop reaches
    exactly the targets a single call would. The order is drawn from the problem's common-
    random-number seed only, so the result is a pure function of (problem, design).
    Returns (targets reached, misses tried, extrapolated reached count or None if exact).
    """
    n = missed.size
    # the fewest failures f with (k - f) / k < cut, the retry pass's own test negated
    fails_needed = max(0, math.floor(k_targets * (1.0 - cut)))
    while fails_needed > 0 and (k_targets - fails_needed + 1) / k_targets < cut:
        fails_needed -= 1
    while not (k_targets - fails_needed) / k_targets < cut:
        fails_needed += 1
    if fails_needed > n:
        return solve(missed), n, None  # the failures can never prove it: exact
    order = np.random.default_rng([seed, SAMPLE_STREAM]).permutation(n)
    done = ok = 0
    while done < n:
        rest = n - done
        need = fails_needed - (done - ok)
        rate = (done - ok) / done if done else 1.0
        # enough misses for the failures still needed at the failure rate seen so far
        batch = min(rest, max(MIN_BATCH, math.ceil(need / max(rate, 1.0 / 16.0))))
        sel = order[done : done + batch]
        ok += solve(missed[sel])
        done += batch
        if done - ok >= fails_needed:
            break
    if done == n:
        return ok, n, None
    return ok, done, n_fk + ok + (n - done) * ok / done
