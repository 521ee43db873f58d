"""IK seeds of missed targets: the cell lookup against a brute-force reading of the FK
table, its fallback to the exact KD nearest, and where each applies."""

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from core.constraints import Approach, TaskConstraints
from core.kinematics import base_frame, forward_from, samples
from core.reachability import MODES, ConstrainedTask, PositionTask, estimate, in_target
from core.reachability.seeds import (
    MAX_COARSEN,
    MIN_OCCUPANCY,
    OFFSETS,
    Seeds,
    cell_seeds,
    coarsen,
    ring_offsets,
    seed_table,
)
from core.workspace import GRID_MARGIN, Workspace

R_MIN = (10.22, 8.3, 8.3)
LENGTHS = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
FRAME = base_frame([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box(extents=(60.0, 30.0, 48.0))
    mesh.apply_translation((20.0, 150.0, 0.0))
    return Workspace.from_mesh(mesh, pitch=3.0)


def test_ring_offsets_run_outwards_by_centre_distance():
    o = ring_offsets(2)
    assert o.shape == (125, 3) and len({tuple(v) for v in o}) == 125
    d = (o**2).sum(axis=1)
    assert np.all(np.diff(d) >= 0)  # nearest cells first
    assert o[0].tolist() == [0, 0, 0]
    assert sorted(map(tuple, o[1:7])) == sorted(
        [(-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)]
    )
    # ties keep one fixed order: lexicographic
    assert [tuple(v) for v in o[1:7]] == sorted(tuple(v) for v in o[1:7])
    assert np.abs(OFFSETS).max() == np.abs(ring_offsets(OFFSETS.max())).max()


def brute_cell_seeds(table, cells, offsets, kappa, theta, first, last):
    """The definition: each target's non-empty cells at cells + offsets, in that order."""
    m = kappa.shape[0]
    sk = np.zeros((len(cells), last - first, m))
    st = np.zeros_like(sk)
    few = np.zeros(len(cells), dtype=bool)
    for p, c in enumerate(cells):
        got = []
        for o in offsets:
            i = c + o
            if np.all(i >= 0) and np.all(i < table.shape[:3]) and table[tuple(i)][0] >= 0:
                got.append(table[tuple(i)][0])
        few[p] = len(got) < last
        for j, g in enumerate(got[first:last]):
            sk[p, j], st[p, j] = kappa[:, g], theta[:, g]
    return sk, st, few


@pytest.mark.parametrize("first,last,fill", [(0, 3, 0.3), (3, 12, 0.3), (0, 3, 0.02)])
def test_cell_lookup_reads_the_table_as_defined(first, last, fill):
    rng = np.random.default_rng(7)
    table = np.where(rng.random((9, 7, 8, 1)) < fill, rng.integers(0, 500, (9, 7, 8, 1)), -1)
    kappa, theta = rng.random((3, 500)), rng.random((3, 500))
    cells = rng.integers(-1, 10, (40, 3))  # some off the grid's edge
    sk = np.zeros((40, last - first, 3))
    st = np.zeros_like(sk)
    few = cell_seeds(table, cells, OFFSETS, kappa, theta, first, sk, st)
    want_k, want_t, want_few = brute_cell_seeds(table, cells, OFFSETS, kappa, theta, first, last)
    assert np.array_equal(few, want_few)
    assert np.array_equal(sk[~few], want_k[~few]) and np.array_equal(st[~few], want_t[~few])
    if fill < 0.05:
        assert few.any()  # a sparse table leaves targets for the KD tree


def _seeds(box, by_cell, table, task=None, whole=None):
    """Seeds over the problem's first samples, with table as the FK pass's cell table."""
    s = whole or samples(0, R_MIN, 4096, "sobol")
    used = np.unique(table[table >= 0])
    pool = np.arange(64)
    cand = np.concatenate([used, pool])

    def candidates():
        return s.config(cand)

    return (
        Seeds(
            task or PositionTask(), box, LENGTHS, FRAME, candidates, cand.size, table, s, by_cell
        ),
        s,
        cand,
    )


def test_a_target_with_too_few_cells_gets_the_exact_kd_nearest(box):
    s = samples(0, R_MIN, 4096, "sobol")
    table = np.full((*(np.asarray(box.shape) + 2 * GRID_MARGIN), 1), -1, dtype=np.int64)
    cell = box.index[0] + GRID_MARGIN
    table[tuple(cell)] = 5  # one non-empty cell: target 0 has 1 of the 3 it needs
    targets = np.array([0, box.n_targets - 1])
    seeds, s, cand = _seeds(box, True, table, whole=s)
    sk, st = seeds.take(targets, 0, 3)
    ck, ct = s.config(cand)
    keys = forward_from(LENGTHS, ck, ct, FRAME)
    _, nn = cKDTree(keys).query(box.points[targets], k=3)
    assert np.array_equal(sk, ck[nn]) and np.array_equal(st, ct[nn])
    # the same seeds as the KD path itself gives
    kd_k, kd_t = seeds.nearest(targets, 0, 3)
    assert np.array_equal(sk, kd_k) and np.array_equal(st, kd_t)


def test_a_target_with_enough_cells_is_seeded_from_them_without_a_tree(box):
    shape = (*(np.asarray(box.shape) + 2 * GRID_MARGIN), 1)
    table = np.arange(np.prod(shape), dtype=np.int64).reshape(shape) % 4096  # all full
    seeds, s, _ = _seeds(box, True, table)
    sk, st = seeds.take(np.array([3]), 0, 3)
    c = box.index[3] + GRID_MARGIN
    want = [table[tuple(c + o)][0] for o in OFFSETS[:3]]
    assert np.array_equal(sk[0], s.kappa[:, want].T) and np.array_equal(st[0], s.theta[:, want].T)
    assert seeds._tree is None  # no candidate tips, no tree


def test_the_lookup_serves_only_position_seeds_of_kept_samples_on_voxel_grids(box):
    shape = (*(np.asarray(box.shape) + 2 * GRID_MARGIN), 1)
    table = np.zeros(shape, dtype=np.int64)
    assert _seeds(box, True, table)[0].by_cell
    assert not _seeds(box, False, table)[0].by_cell  # the mode says no
    dirs = np.tile([0.0, 1.0, 0.0], (box.n_targets, 1))
    oriented = ConstrainedTask(TaskConstraints(Approach(dirs, 30.0)), box)
    assert not _seeds(box, True, np.zeros((*shape[:3], 6), dtype=np.int64), oriented)[0].by_cell
    pts = Workspace.from_points(box.points[:50])
    seeds = Seeds(PositionTask(), pts, LENGTHS, FRAME, lambda: None, 1, table, None, True)
    assert not seeds.by_cell  # a point list, and a streamed mode


def test_cell_seeded_and_kd_seeded_estimates_are_both_certified(box):
    """Either source only changes where IK starts: every target either counts is replayed,
    and they reach nearly the same targets."""
    out = {}
    for by_cell in (True, False):
        cfg = dataclasses.replace(MODES["fast"], cell_seeds=by_cell)
        r = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", settings=cfg, allow_estimate=False)
        idx = np.flatnonzero(r.reached)
        tips = forward_from(LENGTHS, r.kappa[idx], r.theta[idx], FRAME)
        assert np.all(in_target(box, tips, idx, 1.0))
        out[by_cell] = r
    a, b = out[True].reached, out[False].reached
    assert out[True].n_fk == out[False].n_fk  # the FK pass is the same
    assert (a ^ b).sum() <= 0.01 * a.size and a.sum() > 0.05 * a.size


def test_a_sparse_table_is_read_on_coarser_cells_holding_each_blocks_first_sample():
    rng = np.random.default_rng(3)
    table = np.where(rng.random((10, 7, 9, 1)) < 0.03, rng.integers(0, 900, (10, 7, 9, 1)), -1)
    for f in (2, 3):
        c = coarsen(table, f)
        assert c.shape == (-(-10 // f), -(-7 // f), -(-9 // f), 1)
        for ix, iy, iz in np.ndindex(*c.shape[:3]):
            block = table[ix * f : (ix + 1) * f, iy * f : (iy + 1) * f, iz * f : (iz + 1) * f]
            vals = block[block >= 0]
            assert c[ix, iy, iz, 0] == (vals.min() if vals.size else -1)
    t, f = seed_table(table)
    assert f > 1 and (np.count_nonzero(t >= 0) >= MIN_OCCUPANCY * t.size or f == MAX_COARSEN)
    assert np.array_equal(t, coarsen(table, f))
    dense = np.where(rng.random((10, 7, 9, 1)) < 0.5, 1, -1)
    assert seed_table(dense)[1] == 1 and seed_table(dense)[0] is dense
