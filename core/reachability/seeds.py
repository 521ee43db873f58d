"""Where IK starts on the targets the samples missed (docs/METHOD.md, "IK seeds").

The FK pass keeps, for every cell of the grid around the workspace, the first sample whose
tip lands in it. A missed target of a voxel workspace is seeded from the cells nearest its
own: the samples of the first non-empty cells in order of their centres' distance from its
cell's, within CELL_RADIUS cells, read straight from the table the FK pass filled. A target
with fewer such cells, a point list (whose seed grid may be coarser than its targets'
spacing), a task that seeds by direction as well, and a streamed mode (which keeps no
samples) take the nearest candidates by the task's key instead: every cell's sample and the
first POOL samples, in a KD tree built the first time a target needs it.

Where fewer than a tenth of the table's cells hold a sample (a fine pitch, or a short robot
whose tips reach little of the grid), the lookup reads the table on cells 2, 3 or 4 times the
edge, each holding the first sample of its block, so that a target's nearest seeds are a few
cells away rather than most of its neighbourhood. The cell lookup needs neither the
candidates' tips nor a tree, which were a fifth of a fast evaluation, and its seeds are as
good (docs/METHOD.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from core.workspace import GRID_MARGIN

if TYPE_CHECKING:
    from core.kinematics.sampling import Samples
    from core.workspace import Workspace

CELL_RADIUS = 5  # cells: how far a target's seed cells may lie from its own
# a seed table sparser than this (share of non-empty cells) is read on cells of 2, 3 or 4
# times the edge: at a fine pitch the samples' tips spread over many more cells, and finding
# a target's nearest ones would scan most of its neighbourhood
MIN_OCCUPANCY = 0.1
MAX_COARSEN = 4


def ring_offsets(radius: int) -> np.ndarray:
    """(O, 3) int64 cell offsets within Chebyshev distance radius, by distance between cell
    centres, then lexicographically (a fixed order: the seeds are a function of the table)."""
    r = np.arange(-radius, radius + 1)
    o = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    order = np.lexsort((o[:, 2], o[:, 1], o[:, 0], (o**2).sum(axis=1)))
    return np.ascontiguousarray(o[order], dtype=np.int64)


OFFSETS = ring_offsets(CELL_RADIUS)


@njit(cache=True)
def cell_seeds(cell_sample, cells, offsets, kappa, theta, first, sk, st):  # pragma: no cover
    """Seeds first .. first + S - 1 (S = sk.shape[1]) of each target p into sk, st (P, S, m):
    the samples (kappa, theta (m, N)) of the non-empty cells of cell_sample (gx, gy, gz, 1)
    at cells[p] + offsets, in that order. Returns (P,) bool: the targets with fewer cells."""
    gx, gy, gz = cell_sample.shape[0], cell_sample.shape[1], cell_sample.shape[2]
    last = first + sk.shape[1]
    m = sk.shape[2]
    few = np.zeros(cells.shape[0], dtype=np.bool_)
    for p in range(cells.shape[0]):
        found = 0
        for o in range(offsets.shape[0]):
            ix = cells[p, 0] + offsets[o, 0]
            iy = cells[p, 1] + offsets[o, 1]
            iz = cells[p, 2] + offsets[o, 2]
            if 0 <= ix < gx and 0 <= iy < gy and 0 <= iz < gz:
                g = cell_sample[ix, iy, iz, 0]
                if g >= 0:
                    if found >= first:
                        for i in range(m):
                            sk[p, found - first, i] = kappa[i, g]
                            st[p, found - first, i] = theta[i, g]
                    found += 1
                    if found == last:
                        break
        few[p] = found < last
    return few


@njit(cache=True)
def coarsen(table, f):  # pragma: no cover - numba
    """The seed table on cells f times the edge: each cell's first sample (the lowest index
    of its f^3 cells; -1 for none)."""
    gx, gy, gz = table.shape[0], table.shape[1], table.shape[2]
    out = np.full(((gx + f - 1) // f, (gy + f - 1) // f, (gz + f - 1) // f, 1), -1, np.int64)
    for ix in range(gx):
        for iy in range(gy):
            for iz in range(gz):
                g = table[ix, iy, iz, 0]
                if g >= 0:
                    o = out[ix // f, iy // f, iz // f, 0]
                    if o < 0 or g < o:
                        out[ix // f, iy // f, iz // f, 0] = g
    return out


def seed_table(table: np.ndarray) -> tuple[np.ndarray, int]:
    """(the table the lookup reads, its coarsening factor): the FK table itself, or its
    first coarsening by 2 .. MAX_COARSEN with at least MIN_OCCUPANCY of its cells non-empty."""
    f, t = 1, table
    while f < MAX_COARSEN and np.count_nonzero(t >= 0) < MIN_OCCUPANCY * t.size:
        f += 1
        t = coarsen(table, f)
    return t, f


class Seeds:
    """IK seed configurations for a design's missed targets (see the module).

    candidates : () -> (kappa, theta) (C, m), every candidate (each cell's first sample, then
    the pool), called the first time the KD tree is needed; n_candidates : C;
    cell_sample : the FK pass's table; whole : the samples when the mode keeps them all
    (None: streamed); by_cell : the mode's cell_seeds (the task and workspace must allow it
    too); task, ws, lengths, frame0 : the KD tree's keys and queries.
    """

    def __init__(
        self,
        task: Any,
        ws: Workspace,
        lengths: np.ndarray,
        frame0: np.ndarray,
        candidates: Callable[[], tuple[np.ndarray, np.ndarray]],
        n_candidates: int,
        cell_sample: np.ndarray,
        whole: Samples | None,
        by_cell: bool,
    ) -> None:
        self.task, self.ws, self.lengths, self.frame0 = task, ws, lengths, frame0
        self.candidates, self.n = candidates, int(n_candidates)
        self.cell_sample = cell_sample
        self.whole = whole
        self.by_cell = (
            by_cell
            and task.cell_seeds
            and whole is not None
            and whole.start == 0
            and ws.index is not None
            and cell_sample.shape[3] == 1
        )
        self._tree: tuple[cKDTree | None, np.ndarray, np.ndarray] | None = None
        self._table: tuple[np.ndarray, int] | None = None

    def __len__(self) -> int:
        return self.n

    def _kd(self) -> tuple[cKDTree | None, np.ndarray, np.ndarray]:
        if self._tree is None:
            cand_k, cand_t = self.candidates()
            keys = self.task.seed_keys(self.lengths, cand_k, cand_t, self.frame0)
            # a tip that overflowed cannot seed anything (and a KD tree cannot hold it)
            finite = np.all(np.isfinite(keys), axis=1)
            ck, ct = cand_k[finite], cand_t[finite]
            self._tree = (cKDTree(keys[finite]) if finite.any() else None, ck, ct)
        return self._tree

    def nearest(self, targets: np.ndarray, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """(sk, st) (P, last - first, m): seeds first .. last - 1 of each target, nearest
        first, from the KD tree."""
        tree, ck, ct = self._kd()
        if tree is None or last == 0:
            shape = (targets.size, last - first, ck.shape[1])
            return np.zeros(shape), np.zeros(shape)
        _, nn = tree.query(self.task.queries(self.ws, targets), k=last)
        # a neighbour missing or at an overflowing distance (index n): any seed will do
        nn = np.minimum(np.asarray(nn).reshape(targets.size, last), ck.shape[0] - 1)
        return ck[nn[:, first:]], ct[nn[:, first:]]

    def take(self, targets: np.ndarray, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """(sk, st) (P, last - first, m): seeds first .. last - 1 of each target, from the
        cell lookup where it serves and has last cells, else from the KD tree."""
        if not self.by_cell or last <= first:
            return self.nearest(targets, first, last)
        assert self.whole is not None and self.ws.index is not None
        shape = (targets.size, last - first, self.whole.kappa.shape[0])
        sk, st = np.empty(shape), np.empty(shape)
        if self._table is None:
            self._table = seed_table(self.cell_sample)
        table, f = self._table
        cells = (self.ws.index[targets] + GRID_MARGIN) // f
        few = cell_seeds(table, cells, OFFSETS, self.whole.kappa, self.whole.theta, first, sk, st)
        if few.any():
            sk[few], st[few] = self.nearest(targets[few], first, last)
        return sk, st
