"""Hybrid reachability: certificates, modes, determinism, the paper's IK band."""

import dataclasses

import numpy as np
import pytest
import trimesh

from core.kinematics import base_frame, forward_from
from core.reachability import MODES, estimate, in_target
from core.workspace import Workspace

R_MIN = (10.22, 8.3, 8.3)
LENGTHS = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
FRAME = base_frame([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
SMALL = dataclasses.replace(MODES["paper"], n_samples=200_000)


@pytest.fixture(scope="module")
def box():
    """A 60 x 30 x 48 cm box at the edge of the robot's 185 cm reach: partly reachable."""
    mesh = trimesh.creation.box(extents=(60.0, 30.0, 48.0))
    mesh.apply_translation((20.0, 150.0, 0.0))
    return Workspace.from_mesh(mesh, pitch=3.0)


def replay(k, t, lengths=LENGTHS):
    return forward_from(lengths, k, t, FRAME)


@pytest.mark.parametrize("mode", ["fast", "paper"])
def test_every_certificate_reaches_its_target(box, mode):
    r = estimate(
        LENGTHS, R_MIN, FRAME, box, mode=mode, settings=SMALL if mode == "paper" else None,
        allow_estimate=False,
    )  # fmt: skip
    assert not r.estimated
    idx = np.flatnonzero(r.reached)
    assert 0 < idx.size < box.n_targets
    assert r.n_fk + r.n_ik == idx.size
    assert r.fraction == idx.size / box.n_targets
    tips = replay(r.kappa[idx], r.theta[idx])
    assert np.all(in_target(box, tips, idx, 1.0))
    assert np.all(np.isnan(r.kappa[~r.reached]))


def test_far_below_alpha_the_fraction_is_estimated_from_a_certified_sample(box):
    """The box is about 11 % reachable: with alpha 95 % the fast mode stops IK once its
    failures prove the design lies below alpha - retry_band and extrapolates the sample;
    the certified targets are a subset of the exact ones and the estimate is close."""
    exact = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", alpha=0.95, allow_estimate=False)
    r = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", alpha=0.95)
    k = box.n_targets
    assert r.estimated and not exact.estimated
    assert r.n_ik_tried < exact.n_ik_tried
    assert np.all(exact.reached[r.reached])  # every certified target is one the exact run has
    assert r.n_fk == exact.n_fk and r.n_fk + r.n_ik == r.reached.sum()
    # the stop is a proof: the misses IK failed on leave too few targets for alpha - band
    band = MODES["fast"].retry_band
    failed = r.n_ik_tried - r.n_ik
    assert (k - failed) / k < 0.95 - band
    assert exact.fraction < 0.95 - band
    assert r.fraction >= r.reached.mean()
    assert abs(r.fraction - exact.fraction) < 0.03
    # the extrapolation itself: the share of the sample IK reached, over the untried misses
    n_miss = k - r.n_fk
    expect = r.n_fk + r.n_ik + (n_miss - r.n_ik_tried) * r.n_ik / r.n_ik_tried
    assert r.fraction == pytest.approx(expect / k, rel=1e-12)
    assert r.to_dict(mask=False)["estimated"] is True


def test_near_alpha_the_count_is_exact(box):
    """With alpha just above the exact fraction (inside the band) nothing is estimated and the
    result equals the exact run bit for bit, certificates included; the same holds with
    alpha at or below the fraction (feasible)."""
    exact = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", alpha=0.95, allow_estimate=False)
    for alpha in (exact.fraction + 0.05, exact.fraction + 0.099, exact.fraction, 0.01):
        e = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", alpha=alpha, allow_estimate=False)
        r = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", alpha=alpha)
        assert not r.estimated
        assert r.fraction == e.fraction and r.n_ik_tried == e.n_ik_tried
        np.testing.assert_array_equal(r.reached, e.reached)
        np.testing.assert_array_equal(r.kappa, e.kappa)
        np.testing.assert_array_equal(r.theta, e.theta)


def test_the_sample_of_misses_is_seeded_by_the_problem_seed(box):
    """Same seed, same estimate; the sampled order comes from the seed, not global state."""
    a = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", seed=5)
    np.random.seed(1)  # noqa: NPY002 - disturbs the global state on purpose
    np.random.random(100)  # noqa: NPY002
    b = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", seed=5)
    assert a.estimated and b.estimated
    assert a.fraction == b.fraction and a.n_ik_tried == b.n_ik_tried
    np.testing.assert_array_equal(a.reached, b.reached)
    np.testing.assert_array_equal(a.kappa, b.kappa)


def test_fk_hits_are_in_the_targets_cube(box):
    """Targets FK reached have certificates whose tips are in the cube itself (not IK's eps)."""
    cfg = dataclasses.replace(SMALL, ik_every_miss=False)
    r = estimate(LENGTHS, R_MIN, FRAME, box, settings=cfg, alpha=0.0)
    assert not r.ik_run and r.n_ik == 0
    idx = np.flatnonzero(r.reached)
    tips = replay(r.kappa[idx], r.theta[idx])
    cell = np.floor((tips - box.origin) / box.pitch).astype(int)
    np.testing.assert_array_equal(cell, box.index[idx])


def test_same_inputs_same_mask_and_certificates(box):
    a = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", seed=3)
    b = estimate(LENGTHS, R_MIN, FRAME, box, mode="fast", seed=3)
    np.testing.assert_array_equal(a.reached, b.reached)
    np.testing.assert_array_equal(a.kappa, b.kappa)


def test_more_samples_only_add_fk_hits(box):
    """Samples are a prefix of longer sequences, so FK hits grow monotonically with n."""
    few = estimate(
        LENGTHS,
        R_MIN,
        FRAME,
        box,
        settings=dataclasses.replace(SMALL, n_samples=100_000, ik_every_miss=False),
        alpha=0.0,
    )
    many = estimate(
        LENGTHS,
        R_MIN,
        FRAME,
        box,
        settings=dataclasses.replace(SMALL, n_samples=1_200_000, ik_every_miss=False, cached=False),
        alpha=0.0,
    )
    assert many.n_fk > few.n_fk
    assert np.all(many.reached[few.reached])


def test_paper_band_decides_whether_ik_runs(box):
    r0 = estimate(LENGTHS, R_MIN, FRAME, box, settings=SMALL, alpha=0.0)
    fk = r0.fk_fraction
    assert not r0.ik_run  # FK already above alpha
    below = estimate(LENGTHS, R_MIN, FRAME, box, settings=SMALL, alpha=1.0, ik_band_low=fk + 0.01)
    assert not below.ik_run  # FK below the band: the paper gives up on the design
    inside = estimate(LENGTHS, R_MIN, FRAME, box, settings=SMALL, alpha=1.0, ik_band_low=fk - 0.01)
    assert inside.ik_run and inside.n_ik > 0
    assert inside.fraction > fk


def test_point_lists_use_ik_for_every_point():
    rng = np.random.default_rng(0)
    k = rng.random((40, 3)) / np.array(R_MIN)
    t = rng.random((40, 3)) * 2 * np.pi
    pts = replay(k, t)
    far = FRAME[0] + np.array([[0.0, 400.0, 0.0]])
    ws = Workspace.from_points(np.vstack([pts, far]))
    r = estimate(LENGTHS, R_MIN, FRAME, ws, mode="fast")
    assert r.n_fk == 0 and r.ik_run
    assert r.reached[:40].mean() >= 0.95
    assert not r.reached[40]
    np.testing.assert_array_less(
        np.linalg.norm(
            replay(r.kappa[:40][r.reached[:40]], r.theta[:40][r.reached[:40]])
            - pts[r.reached[:40]],
            axis=1,
        ),
        1.0,
    )


def test_out_of_reach_workspace_is_unreached_in_every_mode():
    mesh = trimesh.creation.box(extents=(30.0, 30.0, 30.0))
    mesh.apply_translation((0.0, 300.0, 0.0))
    ws = Workspace.from_mesh(mesh, pitch=3.0)
    for mode, cfg in (("fast", None), ("paper", SMALL)):
        r = estimate(LENGTHS, R_MIN, FRAME, ws, mode=mode, settings=cfg)
        assert r.fraction == 0.0 and not r.reached.any()


def test_bad_mode_and_r_min():
    ws = Workspace.from_points([[0.0, 50.0, 0.0]])
    with pytest.raises(ValueError, match="mode must be one of"):
        estimate(LENGTHS, R_MIN, FRAME, ws, mode="slow")
    with pytest.raises(ValueError, match="r_min must hold 3 radii"):
        estimate(LENGTHS, (10.0,), FRAME, ws)
    for bad in (0.0, -1.0, np.nan, np.inf, 1e-320):
        with pytest.raises(ValueError, match="r_min must be positive and finite"):
            estimate(LENGTHS, (10.0, bad, 8.0), FRAME, ws)


def test_fk_hits_kernel_matches_numpy_binning(box):
    """First sample per cell and per target, from forward's tips binned with numpy."""
    from core.kinematics import samples
    from core.reachability import MARGIN, PLAIN, fk_hits
    from core.reachability.hybrid import _grid

    s = samples(1, R_MIN, 30_013, "uniform")  # not a multiple of the kernel's block
    lut, origin, pitch = _grid(box)
    first_hit = np.full(box.n_targets, -1, dtype=np.int64)
    cells = np.full((*lut.shape, 1), -1, dtype=np.int64)
    fk_hits(
        LENGTHS, s.kappa, s.cos, s.sin, FRAME, origin, 1.0 / pitch, lut, first_hit, cells, 7, *PLAIN
    )
    tips = replay(s.kappa.T, s.theta.T)
    idx = np.floor((tips - origin) * (1.0 / pitch)).astype(np.int64) + MARGIN
    inside = np.all((idx >= 0) & (idx < lut.shape), axis=1)
    ref_cells = np.full(lut.shape, -1, dtype=np.int64)
    ref_hit = np.full(box.n_targets, -1, dtype=np.int64)
    for q in np.flatnonzero(inside)[::-1]:  # the last write is the first sample
        c = tuple(idx[q])
        ref_cells[c] = q + 7
        if lut[c] >= 0:
            ref_hit[lut[c]] = q + 7
    assert (ref_hit >= 0).sum() > 10
    np.testing.assert_array_equal(cells[..., 0], ref_cells)
    np.testing.assert_array_equal(first_hit, ref_hit)
