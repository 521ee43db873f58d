"""Common random numbers: determinism, chunk layout and ranges."""

import numpy as np
import pytest

from core.kinematics import CHUNK, iter_samples, samples

R_MIN = (10.22, 8.3, 8.3)


def test_same_seed_same_samples_and_other_seed_differs():
    a = samples(3, R_MIN, 1000)
    samples.cache_clear()
    b = samples(3, R_MIN, 1000)
    c = samples(4, R_MIN, 1000)
    np.testing.assert_array_equal(a.kappa, b.kappa)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.kappa, c.kappa)


def test_longer_sequences_extend_shorter_ones():
    """The paper's samples are a prefix of the reference mode's: same unit numbers."""
    short = samples(1, R_MIN, 1000)
    long = samples(1, R_MIN, CHUNK + 500)
    np.testing.assert_array_equal(long.kappa[:, :1000], short.kappa)
    chunks = list(iter_samples(1, R_MIN, CHUNK + 500))
    assert [c.start for c in chunks] == [0, CHUNK]
    assert [c.n for c in chunks] == [CHUNK, 500]
    np.testing.assert_array_equal(chunks[1].theta, long.theta[:, CHUNK:])


@pytest.mark.parametrize("sampler", ["uniform", "sobol"])
def test_ranges_and_trig(sampler):
    s = samples(0, R_MIN, 5000, sampler)
    kmax = 1.0 / np.array(R_MIN)
    assert s.kappa.shape == (3, 5000)
    assert np.all(s.kappa >= 0) and np.all(s.kappa <= kmax[:, None])
    assert np.all(s.theta >= 0) and np.all(s.theta < 2 * np.pi)
    np.testing.assert_array_equal(s.cos, np.cos(s.theta))
    np.testing.assert_array_equal(s.sin, np.sin(s.theta))
    # uniform in u = kappa R_min: mean 1/2 within 5 standard errors (sd 1/sqrt(12 n))
    u = s.kappa * np.array(R_MIN)[:, None]
    assert np.all(np.abs(u.mean(axis=1) - 0.5) < 5 / np.sqrt(12 * 5000))


def test_sobol_is_deterministic_and_balanced():
    a = samples(5, R_MIN, 4096, "sobol")
    samples.cache_clear()
    b = samples(5, R_MIN, 4096, "sobol")
    np.testing.assert_array_equal(a.theta, b.theta)
    # a scrambled Sobol net puts exactly n/4 points in each quarter of every coordinate
    u = a.kappa[0] * R_MIN[0]
    counts = np.histogram(u, bins=4, range=(0, 1))[0]
    np.testing.assert_array_equal(counts, [1024] * 4)


def test_bad_arguments():
    with pytest.raises(ValueError, match="sampler must be one of"):
        samples(0, R_MIN, 10, "halton")
    with pytest.raises(ValueError, match="number of samples must be positive"):
        samples(0, R_MIN, 0)


def test_config_returns_rows_per_sample():
    s = samples(0, R_MIN, 100)
    k, t = s.config([3, 7])
    np.testing.assert_array_equal(k, s.kappa[:, [3, 7]].T)
    np.testing.assert_array_equal(t, s.theta[:, [3, 7]].T)
