"""The benchmark's measuring pieces: false-positive count and boundary designs."""

import numpy as np

from core.bench import false_positives, fk_rate
from core.problems import builtin


def test_false_positive_count_catches_a_wrong_certificate():
    p = builtin("mobile_platform")
    x = np.array(p.default_design)
    ev = p.evaluate(x, mode="fast")
    r = ev.detail
    assert false_positives(p, x, r) == 0
    i = int(np.flatnonzero(r.reached)[0])
    j = int(np.flatnonzero(r.reached)[-1])  # a far-away target's configuration
    r.kappa[i], r.theta[i] = r.kappa[j].copy(), r.theta[j].copy()
    assert false_positives(p, x, r) == 1


def test_fk_rate_is_a_positive_rate():
    assert fk_rate(20_000, repeats=1) > 1e5
