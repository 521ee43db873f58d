"""Common random numbers: the unit configuration samples every design of one problem shares.

docs/METHOD.md, "Sampling and common random numbers": kappa_i = u_i / R_min,i with
u_i ~ U[0, 1], theta_i ~ U[0, 2 pi). The samples depend only on (seed, number of joints,
sampler, chunk), never on the design, so any process regenerates exactly the same numbers and
design comparisons are free of sampling noise. Uniform samples come in chunks of CHUNK, each
from its own generator seeded by (seed, number of joints, chunk index): the paper's 3,000,000
samples are the first three chunks, and the reference mode's 30,000,000 extend them without
holding them all in memory.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CHUNK = 1_000_000
SAMPLERS = ("uniform", "sobol")


@dataclass(frozen=True)
class Samples:
    """Configuration samples for one robot, joint-major.

    kappa : (m, n) float, 1/cm, in [0, 1 / R_min]
    theta, cos, sin : (m, n) float, rad and its cosine and sine
    start : index of the first sample in the problem's sample sequence
    """

    kappa: np.ndarray
    theta: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    start: int = 0

    @property
    def n(self) -> int:
        return int(self.kappa.shape[1])

    def config(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """(kappa, theta) of samples idx (local indices), each (len(idx), m)."""
        idx = np.asarray(idx, dtype=np.int64)
        return self.kappa[:, idx].T.copy(), self.theta[:, idx].T.copy()


def _unit_uniform_chunk(seed: int, m: int, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng([seed, m, chunk])
    u = rng.random((m, CHUNK))
    theta = rng.random((m, CHUNK)) * (2.0 * np.pi)
    return u, theta


def _unit_sobol(seed: int, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    from scipy.stats import qmc  # scipy.stats takes a second to import: only when sampling

    exp = int(np.ceil(np.log2(max(n, 2))))
    pts = qmc.Sobol(
        d=2 * m, scramble=True, seed=np.random.default_rng([seed, m, 7919])
    ).random_base2(exp)[:n]
    return np.ascontiguousarray(pts[:, :m].T), np.ascontiguousarray(pts[:, m:].T * (2.0 * np.pi))


def _build(u: np.ndarray, theta: np.ndarray, r_min: tuple[float, ...], start: int) -> Samples:
    kmax = 1.0 / np.asarray(r_min, dtype=float)
    u *= kmax[:, None]  # in place: u becomes kappa, no second array
    return Samples(u, theta, np.cos(theta), np.sin(theta), start)


def iter_samples(
    seed: int, r_min: tuple[float, ...], n: int, sampler: str = "uniform"
) -> Iterator[Samples]:
    """Yield the first n samples of the problem's sequence in chunks (not cached)."""
    m = len(r_min)
    if sampler == "sobol":
        yield samples(seed, r_min, n, "sobol")
        return
    if sampler != "uniform":
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    done = 0
    chunk = 0
    while done < n:
        u, theta = _unit_uniform_chunk(seed, m, chunk)
        take = min(CHUNK, n - done)
        part = _build(u[:, :take], theta[:, :take], r_min, done)
        del u, theta  # only the consumer holds the chunk while the next one is made
        yield part
        del part
        done += take
        chunk += 1


@lru_cache(maxsize=4)
def samples(seed: int, r_min: tuple[float, ...], n: int, sampler: str = "uniform") -> Samples:
    """The first n samples as one block, cached per process (a worker keeps its problem's)."""
    m = len(r_min)
    if n < 1:
        raise ValueError(f"number of samples must be positive, got {n}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    if sampler == "sobol":
        u, theta = _unit_sobol(seed, m, n)
        return _build(u, theta, r_min, 0)
    # fill preallocated arrays chunk by chunk, in place: a peak of one chunk's unit numbers
    # on top of the result (this block stays cached for the whole job)
    kmax = 1.0 / np.asarray(r_min, dtype=float)
    kappa, theta, cos, sin = (np.empty((m, n)) for _ in range(4))
    for chunk, lo in enumerate(range(0, n, CHUNK)):
        hi = min(n, lo + CHUNK)
        u, th = _unit_uniform_chunk(seed, m, chunk)
        np.multiply(u[:, : hi - lo], kmax[:, None], out=kappa[:, lo:hi])
        theta[:, lo:hi] = th[:, : hi - lo]
        np.cos(theta[:, lo:hi], out=cos[:, lo:hi])
        np.sin(theta[:, lo:hi], out=sin[:, lo:hi])
    return Samples(kappa, theta, cos, sin, start=0)
