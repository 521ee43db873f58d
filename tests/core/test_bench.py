"""The benchmark's measuring pieces: false-positive count and boundary designs."""

import numpy as np
import pytest

from core.problem.builtins import builtin
from core.run.bench import false_positives, fk_rate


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


def test_constrained_false_positives_are_counted_by_the_exact_checks():
    """The constrained built-ins' default designs report no false positive; a pose swapped
    for a straight one (off its target) is counted."""
    from core.run.bench import constrained_false_positives

    for name in ("through_hatch", "spot_welding_oriented"):
        p = builtin(name)
        ev = p.evaluate(np.array(p.default_design), mode="fast")
        n, fp = constrained_false_positives(p, ev)
        assert n >= 0.95 * p.workspace.n_targets and fp == 0
    i = int(np.flatnonzero(ev.reached)[0])
    ev.torque["kappa"][i] = [0.0, 0.0, 0.0]  # straight: misses the target
    assert constrained_false_positives(p, ev) == (n, 1)
    p = builtin("through_hatch")
    ev = p.evaluate(np.array(p.default_design), mode="fast")
    i = int(np.flatnonzero(ev.reached)[0])
    ev.detail.kappa[i] = [0.0, 0.0, 0.0]  # straight: through the hatch but off the target
    assert constrained_false_positives(p, ev)[1] == 1


@pytest.mark.parametrize(
    "problem, key, best, algorithm",
    [("mobile_platform", "fast", "best_total_cm", "cma-feasible"),
     ("spot_welding", "torque", "best_nm", "eda")],
)  # fmt: skip
def test_run_figures_time_a_whole_pooled_run(problem, key, best, algorithm):
    """Tiny versions of the bench's mobile_platform and spot_welding runs: every evaluation
    is counted, the CPU figures are consistent, and a feasible best design is exact."""
    from core.run.bench import run_figures

    f = run_figures(False, problem, key, best, algorithm, population=6, generations=2, workers=2)
    assert set(f) == {f"run_{key}_{k}" for k in ("s", "cpu_s", "cpu_ms_per_eval", "workers",
                      "evaluations", "below_band_share", best, "best_exact")}  # fmt: skip
    assert f[f"run_{key}_evaluations"] == 12 and f[f"run_{key}_workers"] == 2
    assert f[f"run_{key}_s"] > 0 and f[f"run_{key}_cpu_s"] > 0
    assert f[f"run_{key}_cpu_ms_per_eval"] == pytest.approx(1000 * f[f"run_{key}_cpu_s"] / 12)
    assert 0.0 <= f[f"run_{key}_below_band_share"] <= 1.0
    assert f[f"run_{key}_best_exact"] in (True, None)


def test_cli_figures_time_the_shipped_command_and_a_bare_interpreter():
    from core.run.bench import cli_figures

    f = cli_figures(repeats=1)  # check=True inside: a failing `crdesign --help` raises
    assert set(f) == {"cli_start_s", "python_start_s"}
    assert 0 < f["python_start_s"] and 0 < f["cli_start_s"] < 60


def test_the_scale_problems_are_the_mobile_platform_finer_and_with_more_joints():
    from core.run.bench import fine_pitch_problem, joints_problem

    base = builtin("mobile_platform")
    fine = fine_pitch_problem(1.5)
    assert fine.workspace.pitch == 1.5
    assert 7.0 < fine.workspace.n_targets / base.workspace.n_targets < 9.0  # half the edge
    six = joints_problem(6)
    assert len(six.robot.lengths) == 6 and six.workspace.n_targets == base.workspace.n_targets
    assert six.robot.r_min == (8.3,) * 6 and len(six.robot.free) == 13  # base+spine each, 1 top
